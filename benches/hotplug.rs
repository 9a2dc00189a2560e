//! Reconnect latency: a port appearing (a pty's device end symlinked into the folder the daemon watches) → the
//! first bytes the daemon writes on it, read on the pty's master end. `cargo bench --bench hotplug`.
//!
//! Three cases, each with hot-plug (inotify) and the baseline, the 250 ms poll alone (`watch_port: false`), in
//! the same process; the table gives the baseline ÷ hot-plug:
//! - suit, `--exo DIR/suit*`: the real capture loop (`capture::capture_reconnecting` with `run`'s reopen over a
//!   glob) on its own thread, disconnected; appearance → the HELLO frame;
//! - suit, `--exo DIR/by-id/suit*` with no `by-id/` (as `/dev/serial/by-id` before udev's first link): each
//!   trial makes the folder, then the link (stamped before `mkdir`), and the unplug removes both, so the watch
//!   goes down and up the path every trial;
//! - glove, `--glove cyberglove22:DIR/glove0`: the glove thread of a capture (`capture::capture_with_gloves`,
//!   its suit away) reopening it; appearance → the CyberGlove driver's first command (its STOP).
//!
//! Each trial links a new pty in, reads the master end until the awaited bytes arrive and stamps that, then
//! unplugs (closes the master, removes the link) and waits a pseudo-random 50-300 ms, so the port appears at
//! every phase of the poll.

use mocap_drivers::exo1::{encode, Message, MAX_FRAME};
use mocap_drivers::{GloveModel, Hand, SerialTransport, Transport, TransportError};
use mocapd::capture::{self, CaptureOptions, GloveSpec, SuitPorts};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Trials per case and mode.
const TRIALS: usize = 40;
/// The goal (issue 13): appearance → HELLO.
const GOAL: Duration = Duration::from_millis(20);

/// Where the port appears: its link, and the folder made for it first (the nested case).
struct Appear {
    link: PathBuf,
    folder: Option<PathBuf>,
}

/// Links a new pty in `TRIALS` times (see the module doc); appearance → `seen(bytes so far)` for each trial.
fn trials(
    seed: &mut u64,
    at: impl Fn(usize) -> Appear,
    seen: impl Fn(&[u8]) -> bool,
) -> Vec<Duration> {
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
        let Appear { link, folder } = at(i);
        let mut dev = SerialTransport::from_tty(master);
        // Stamped before the calls: the inotify event is raised inside them, and the daemon may open the port and
        // write before they return (so this counts the syscalls too: an upper bound).
        let appeared = Instant::now();
        if let Some(f) = &folder {
            std::fs::create_dir(f).unwrap();
        }
        std::os::unix::fs::symlink(&pts, &link).unwrap();
        let mut got: Vec<u8> = Vec::new();
        let when = loop {
            match dev.read(&mut buf, Duration::from_millis(5)) {
                Ok(k) => got.extend_from_slice(&buf[..k]),
                Err(e) => panic!("trial {i}: {e}"),
            }
            if seen(&got) {
                break Instant::now();
            }
            assert!(
                appeared.elapsed() < Duration::from_secs(10),
                "trial {i}: nothing in 10 s"
            );
        };
        out.push(when - appeared);
        drop(dev);
        drop(slave);
        std::fs::remove_file(&link).unwrap();
        if let Some(f) = &folder {
            std::fs::remove_dir(f).unwrap();
        }
    }
    out
}

/// The suit's case: `nested` puts the port under a `by-id/` folder made and removed with each trial.
fn suit(dir: &Path, nested: bool, watch_port: bool, seed: &mut u64) -> Vec<Duration> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let folder = if nested {
        dir.join("by-id")
    } else {
        dir.to_path_buf()
    };
    let spec = format!("{}/suit*", folder.display());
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
    let out = trials(
        seed,
        |i| Appear {
            link: folder.join(format!("suit{i}")),
            folder: nested.then(|| folder.clone()),
        },
        |got| got.windows(hello.len()).any(|w| w == hello.as_slice()),
    );
    stop.store(true, Ordering::Relaxed);
    // Each trial's HELLO was checked above. The linked ports never answer with an IDENT, so none of them is a
    // reconnect (`capture::link`: a reconnect is the take's suit answering on a reopened port).
    let report = capture.join().unwrap();
    assert_eq!(report.reconnects, 0, "{report:?}");
    let _ = std::fs::remove_dir_all(dir);
    out
}

/// The glove's case: a capture whose suit stays away, with one CyberGlove on `DIR/glove0`.
fn glove(dir: &Path, watch_port: bool, seed: &mut u64) -> Vec<Duration> {
    static STOP: AtomicBool = AtomicBool::new(false);
    STOP.store(false, Ordering::Relaxed);
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let link = dir.join("glove0");
    let spec = GloveSpec {
        model: GloveModel::CyberGlove22,
        path: link.to_string_lossy().into_owned(),
        hand: Some(Hand::Right),
        full_scale: GloveModel::CyberGlove22.default_full_scale(),
    };
    let (gone, first) = serialport::TTYPort::pair().unwrap();
    drop(gone);
    let capture = {
        let spec = spec.clone();
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || {
                let opener = capture::hardware_opener(&spec, Hand::Right);
                let opts = CaptureOptions {
                    quiet: true,
                    port: "suit".into(),
                    gloves: vec![spec],
                    watch_port,
                    ..CaptureOptions::default()
                };
                // The suit never comes back: only the glove thread works.
                let mut reopen = || -> Result<SerialTransport, TransportError> {
                    Err(TransportError::Disconnected)
                };
                capture::capture_with_gloves(
                    SerialTransport::from_tty(first),
                    Some(&mut reopen),
                    vec![opener],
                    &opts,
                    &STOP,
                    &mut |_| {},
                )
                .unwrap()
            })
            .unwrap()
    };
    let out = trials(
        seed,
        |_| Appear {
            link: link.clone(),
            folder: None,
        },
        |got| !got.is_empty(),
    );
    STOP.store(true, Ordering::Relaxed);
    capture.join().unwrap();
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

/// A case: its name, what is awaited on the port, and its trials (with hot-plug or not).
type Case<'a> = (
    &'static str,
    &'static str,
    Box<dyn Fn(bool, &mut u64) -> Vec<Duration> + 'a>,
);

fn main() {
    let dir = std::env::temp_dir().join(format!("mocapd-bench-hotplug-{}", std::process::id()));
    let mut seed = 0x5eed_u64;
    let cases: [Case; 3] = [
        (
            "suit",
            "HELLO",
            Box::new(|w, s: &mut u64| suit(&dir, false, w, s)),
        ),
        (
            "suit, by-id/ made",
            "HELLO",
            Box::new(|w, s: &mut u64| suit(&dir, true, w, s)),
        ),
        (
            "glove",
            "first command",
            Box::new(|w, s: &mut u64| glove(&dir, w, s)),
        ),
    ];
    println!("appearance → first bytes on the port, {TRIALS} trials each (pty symlinked into the watched folder)");
    println!(
        "{:<46} {:>9} {:>9} {:>9} {:>9}",
        "", "p50 ms", "p90 ms", "max ms", "mean ms"
    );
    let mut summary = Vec::new();
    for (name, what, run) in &cases {
        let watched = row(run(true, &mut seed));
        let polled = row(run(false, &mut seed));
        for (mode, r) in [
            ("hot-plug (inotify)", &watched),
            ("polling 250 ms", &polled),
        ] {
            println!(
                "{:<46} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
                format!("{name} → {what}: {mode}"),
                r.p50,
                r.p90,
                r.max,
                r.mean
            );
        }
        summary.push(format!(
            "{name}: polling ÷ hot-plug p50 {:.0}×, mean {:.0}×; goal ≤ {} ms: max {:.2} ms, {}",
            polled.p50 / watched.p50,
            polled.mean / watched.mean,
            GOAL.as_millis(),
            watched.max,
            if watched.max <= ms(GOAL) {
                "met"
            } else {
                "NOT met"
            }
        ));
    }
    for l in summary {
        println!("{l}");
    }
}
