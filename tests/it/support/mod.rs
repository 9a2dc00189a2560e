//! Test support shared by every module of the integration binary, each piece defined once: virtual suits and
//! gloves on pseudo-terminals ([`suit`], [`glove`]), temp folders, the seeded rng, the host clock, the third-party checkers
//! ([`checkers`]) and the six-channel BVH rewrite
//! ([`six_channel`]).
//!
//! Pseudo-terminals are opened without `O_CLOEXEC` (serialport's `pair()`), so a child process spawned while one is
//! open keeps it open for its whole life, and closing "our" end no longer hangs the pty up. One binary runs every
//! test, so the lock lives here: tests that spawn children hold [`forks`], tests with ptys whose unplug matters hold
//! [`ptys`], a test that is both holds [`alone`].

#![allow(dead_code, unused_imports)] // each test module uses a part

pub(crate) mod checkers;
pub(crate) mod glove;
pub(crate) mod six_channel;
pub(crate) mod stalled;
pub(crate) mod suit;

use std::path::PathBuf;
use std::sync::{Condvar, Mutex};

pub(crate) use checkers::{checkers, free_udp_port};
/// The host clock, ns since the UNIX epoch (the drivers' receive-time stamp).
pub(crate) use mocap_drivers::wall_ns;
/// The seeded PRNG of the synthesizer (splitmix64), for test data.
pub(crate) use mocap_solve::rng::Rng;

/// Collects a child's stream (its stdout or stderr), line by line, on a thread; the lines so far.
pub(crate) fn lines_of(
    r: impl std::io::Read + Send + 'static,
) -> std::sync::Arc<Mutex<Vec<String>>> {
    use std::io::BufRead;
    let lines = std::sync::Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(r).lines().map_while(Result::ok) {
            l.lock().unwrap_or_else(|e| e.into_inner()).push(line);
        }
    });
    lines
}

/// A fresh, empty folder `mocapd-<group>-<pid>-<test>` under the system's temp folder, removed when the
/// returned guard drops, unless the test is failing (then it is kept, and its path printed, to look at).
pub(crate) fn temp_dir(group: &str, test: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("mocapd-{group}-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// A test's temp folder (see [`temp_dir`]); derefs to its path.
#[derive(Debug)]
pub(crate) struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TempDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept the failing test's folder {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// The reference a live capture is compared with: the synthesized session `s` written as a take in `dir`
/// (`synth.mcap`, its writer named `command`) and replayed with the default solver.
pub(crate) fn replay_synthesized(
    s: &mocapd::offline::synth::SynthOutput,
    dir: &std::path::Path,
    command: &str,
) -> mocap_solve::pipeline::Replayed {
    let path = dir.join("synth.mcap");
    mocapd::offline::synth::write_take(s, &path, command).unwrap();
    let take = mocapd::recording::Take::open(&path).unwrap();
    mocap_solve::pipeline::replay(&take, "exo", Default::default(), |_, _| {}).unwrap()
}

/// Who holds the pty/fork lock: tests with ptys whose unplug matters, tests spawning children, or one test alone.
#[derive(Default)]
struct Holders {
    ptys: usize,
    forks: usize,
    alone: bool,
}

static HOLDERS: Mutex<Holders> = Mutex::new(Holders {
    ptys: 0,
    forks: 0,
    alone: false,
});
static RELEASED: Condvar = Condvar::new();

/// A held share of the pty/fork lock (see the module docs); released when dropped.
#[must_use = "the lock is released when this is dropped"]
pub(crate) struct Held(fn(&mut Holders));

impl Drop for Held {
    fn drop(&mut self) {
        let mut h = HOLDERS.lock().unwrap_or_else(|e| e.into_inner());
        (self.0)(&mut h);
        RELEASED.notify_all();
    }
}

fn hold(blocked: fn(&Holders) -> bool, take: fn(&mut Holders), give: fn(&mut Holders)) -> Held {
    let mut h = HOLDERS.lock().unwrap_or_else(|e| e.into_inner());
    while blocked(&h) {
        h = RELEASED.wait(h).unwrap_or_else(|e| e.into_inner());
    }
    take(&mut h);
    Held(give)
}

/// Held by a test whose ptys must hang up when it closes them: no child process starts meanwhile (other such
/// tests may run).
pub(crate) fn ptys() -> Held {
    hold(|h| h.forks > 0 || h.alone, |h| h.ptys += 1, |h| h.ptys -= 1)
}

/// Held by a test while it spawns child processes: no [`ptys`] test runs meanwhile (other spawning tests may).
pub(crate) fn forks() -> Held {
    hold(
        |h| h.ptys > 0 || h.alone,
        |h| h.forks += 1,
        |h| h.forks -= 1,
    )
}

/// Held by a test that spawns children while its own ptys must hang up: it runs with no [`ptys`] or [`forks`]
/// test.
pub(crate) fn alone() -> Held {
    hold(
        |h| h.ptys > 0 || h.forks > 0 || h.alone,
        |h| h.alone = true,
        |h| h.alone = false,
    )
}
