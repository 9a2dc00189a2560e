//! Reconnect latency: a suit's port appearing (a pty's device end symlinked into the folder `--exo DIR/suit*`
//! watches) → the HELLO the daemon writes on it, read on the pty's master end. `cargo bench --bench hotplug`.
//!
//! The real capture loop (`capture::capture_reconnecting` with `run`'s reopen over a glob) runs on its own thread,
//! disconnected: each trial links a new pty in (stamped just before `symlink`), reads the master end until
//! the HELLO frame's bytes arrive and stamps that, then unplugs (closes the master, removes the link) and waits a
//! pseudo-random 50-300 ms so the port appears at every phase of the poll. Two runs in the same process: with
//! hot-plug (inotify on the folder) and the baseline, the 250 ms poll alone (`watch_port: false`); the table gives
//! the baseline ÷ hot-plug.

use mocap_drivers::exo1::{encode, Message, MAX_FRAME};
use mocap_drivers::{SerialTransport, Transport};
use mocapd::capture::{self, CaptureOptions, SuitPorts};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Trials per mode.
const TRIALS: usize = 40;
/// The goal (issue 13): appearance → HELLO.
const GOAL: Duration = Duration::from_millis(20);

/// Appearance → HELLO for each trial of one mode.
fn run(dir: &Path, watch_port: bool, seed: &mut u64) -> Vec<Duration> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let spec = format!("{}/suit*", dir.display());
    let mut hello = [0u8; MAX_FRAME];
    let n = encode(&Message::Hello, &mut hello).unwrap();
    let hello = hello[..n].to_vec();
    // The capture starts on a port that is unplugged at once, so it is reconnecting from the start.
    let (gone, first) = serialport::TTYPort::pair().unwrap();
    drop(gone);
    let stop = Arc::new(AtomicBool::new(false));
    let capture = {
        let (stop, spec) = (stop.clone(), spec.clone());
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || {
                let opts = CaptureOptions {
                    quiet: true,
                    port: spec.clone(),
                    watch_port,
                    ..CaptureOptions::default()
                };
                let mut reopen = capture::reopen_suit(SuitPorts::new(&spec), true);
                capture::capture_reconnecting(
                    SerialTransport::from_tty(first),
                    &mut reopen,
                    &opts,
                    &stop,
                    &mut |_| {},
                )
                .unwrap()
            })
            .unwrap()
    };
    let mut out = Vec::with_capacity(TRIALS);
    let mut buf = [0u8; 4096];
    for i in 0..TRIALS {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        std::thread::sleep(Duration::from_millis(50 + (*seed >> 33) % 250));
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let pts = {
            use serialport::SerialPort;
            slave.name().unwrap()
        };
        let link: PathBuf = dir.join(format!("suit{i}"));
        let mut suit = SerialTransport::from_tty(master);
        // Stamped before the call: the inotify event is raised inside it, and the capture thread may open the port
        // and write HELLO before it returns (so this counts the syscall too: an upper bound).
        let appeared = Instant::now();
        std::os::unix::fs::symlink(&pts, &link).unwrap();
        let mut got: Vec<u8> = Vec::new();
        let seen = loop {
            match suit.read(&mut buf, Duration::from_millis(5)) {
                Ok(k) => got.extend_from_slice(&buf[..k]),
                Err(e) => panic!("trial {i}: {e}"),
            }
            if got.windows(hello.len()).any(|w| w == hello.as_slice()) {
                break Instant::now();
            }
            assert!(
                appeared.elapsed() < Duration::from_secs(10),
                "trial {i}: no HELLO in 10 s"
            );
        };
        out.push(seen - appeared);
        drop(suit);
        drop(slave);
        std::fs::remove_file(&link).unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    // Each trial's HELLO was checked above. The linked ports never answer with an IDENT, so none of them is a
    // reconnect (`capture::link`: a reconnect is the take's suit answering on a reopened port).
    let report = capture.join().unwrap();
    assert_eq!(report.reconnects, 0, "{report:?}");
    let _ = std::fs::remove_dir_all(dir);
    out
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

struct Row {
    p50: f64,
    p90: f64,
    max: f64,
    mean: f64,
}

fn row(mut v: Vec<Duration>) -> Row {
    v.sort();
    Row {
        p50: ms(v[v.len() / 2]),
        p90: ms(v[v.len() * 9 / 10]),
        max: ms(v[v.len() - 1]),
        mean: ms(v.iter().sum::<Duration>()) / v.len() as f64,
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("mocapd-bench-hotplug-{}", std::process::id()));
    let mut seed = 0x5eed_u64;
    let watched = row(run(&dir, true, &mut seed));
    let polled = row(run(&dir, false, &mut seed));
    println!("appearance → HELLO, {TRIALS} trials each (pty symlinked into the watched folder)");
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9}",
        "", "p50 ms", "p90 ms", "max ms", "mean ms"
    );
    for (name, r) in [
        ("hot-plug (inotify)", &watched),
        ("polling 250 ms", &polled),
    ] {
        println!(
            "{name:<22} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            r.p50, r.p90, r.max, r.mean
        );
    }
    println!(
        "polling ÷ hot-plug: p50 {:.0}×, mean {:.0}×; goal ≤ {} ms: max {:.2} ms, {}",
        polled.p50 / watched.p50,
        polled.mean / watched.mean,
        GOAL.as_millis(),
        watched.max,
        if watched.max <= ms(GOAL) {
            "met"
        } else {
            "NOT met"
        }
    );
}
