//! Where `.ci/install-checkers` put the third-party readers and receivers the tests run, shared by the test
//! binaries that need them (`#[path]` included).

use std::path::{Path, PathBuf};

/// The checkers folder (`$MOCAPD_CHECKERS`, default `target/checkers`), asserting that each of `needs` (paths
/// inside it) is installed; `None` when `MOCAPD_SKIP_CHECKERS=1`. `what` names them in the messages.
pub(crate) fn checkers(what: &str, needs: &[&str]) -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("third-party {what} skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    for n in needs {
        assert!(
            dir.join(n).is_dir(),
            "{what} are not installed in {} ({n} missing): run .ci/install-checkers (or set MOCAPD_SKIP_CHECKERS=1)",
            dir.display()
        );
    }
    Some(dir)
}

/// A UDP port on loopback that nothing listens on now.
#[allow(dead_code)]
pub(crate) fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
