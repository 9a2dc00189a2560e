//! Hot-plug without hardware: `mocapd run --wait-for-suit` on a glob over an empty folder, or on a path whose
//! folder does not exist yet, connects to a virtual EXO-1 suit the moment its pty is symlinked in; a glove whose
//! link is removed and made again reconnects and its hand poses go on (`hotplug/gloves.rs`); `mocapd devices
//! --watch-dir` prints a node's arrival and departure. The USB path needs real hardware and is `#[ignore]`d.

mod gloves;

use crate::support::suit::VirtualSuit;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::SerialTransport;
use mocapd::capture;
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions, SynthOutput};
use mocapd::recording::Take;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A fresh folder for one test.
fn temp_dir(test: &str) -> crate::support::TempDir {
    crate::support::temp_dir("hotplug", test)
}

/// A synthesized session at 250 Hz (whole µs suit clocks, so live and replay agree exactly).
fn synthesize(seconds: f32) -> SynthOutput {
    let clip = "cmu_max_jumping_jacks.bvh";
    let bvh = Bvh::from_path(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/motion")
            .join(clip),
    )
    .unwrap();
    let mut descriptor = default_layout();
    descriptor.ident.rate_hz = 250;
    let opts = SynthOptions {
        rate_hz: 250,
        seconds: Some(seconds),
        descriptor,
        ..SynthOptions::default()
    };
    synth::synthesize(&bvh, clip, &opts).unwrap()
}

/// Waits (up to `secs`) until `ok` holds for the lines so far; whether it did.
fn wait_until(lines: &Mutex<Vec<String>>, secs: u64, ok: impl Fn(&[String]) -> bool) -> bool {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        if ok(&lines.lock().unwrap()) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    ok(&lines.lock().unwrap())
}

fn interrupt(child: &mut Child) -> std::process::ExitStatus {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    child.wait().unwrap()
}

/// The poses count of a status line (`... | poses N | ...`).
fn poses_of(line: &str) -> Option<u64> {
    let rest = &line[line.find("| poses ")? + 8..];
    rest.split_whitespace().next()?.parse().ok()
}

#[test]
fn run_connects_to_a_suit_symlinked_into_the_watched_folder() {
    let dir = temp_dir("run");
    let ports = dir.join("ports");
    std::fs::create_dir_all(&ports).unwrap();
    let spec = format!("{}/suit*", ports.display());
    let watching = format!("inotify on {}", ports.display());
    waits_for_the_suit_and_records_it(&dir, &spec, &watching, |pts| {
        std::os::unix::fs::symlink(pts, ports.join("suit0")).unwrap();
    });
}

/// `/dev/serial/by-id/NAME` before udev made `by-id/`: the daemon watches the nearest folder that exists and
/// follows the path down as udev (here the test) creates the folder and then the link.
#[test]
fn run_waits_for_a_port_whose_folder_does_not_exist_yet() {
    let dir = temp_dir("nested");
    let by_id = dir.join("serial/by-id");
    let spec = format!("{}/usb-Exo_EXO-1_0001-if00", by_id.display());
    let watching = format!(
        "inotify on {} (until {} appears)",
        dir.display(),
        by_id.display()
    );
    waits_for_the_suit_and_records_it(&dir, &spec, &watching, |pts| {
        std::fs::create_dir_all(&by_id).unwrap();
        std::os::unix::fs::symlink(pts, &spec).unwrap();
    });
}

/// `mocapd run --exo SPEC --wait-for-suit --record` with no port yet: it says it waits (and `watching`, how),
/// then `plug(pts)` links a virtual suit's pty in; the take must hold that suit's poses, the same as a replay
/// of the synthesized session.
fn waits_for_the_suit_and_records_it(
    dir: &Path,
    spec: &str,
    watching: &str,
    plug: impl FnOnce(&str),
) {
    let _alone = crate::support::alone(); // a mocapd process on a pty of ours
    let s = synthesize(3.0);
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    let n = samples.len() as u64;
    let take_path = dir.join("take.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--exo", spec, "--wait-for-suit", "--seconds", "300"])
        .arg("--record")
        .arg(&take_path)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    // No port yet: the daemon waits (and says how it watches) instead of failing.
    let waiting = wait_until(&lines, 120, |l| {
        l.iter().any(|x| x.contains("waiting for the suit on"))
    });
    assert!(
        waiting && child.try_wait().unwrap().is_none(),
        "not waiting:\n{}",
        lines.lock().unwrap().join("\n")
    );
    assert!(
        lines.lock().unwrap().iter().any(|x| x.contains(watching)),
        "no {watching:?}: {:?}",
        lines.lock().unwrap()
    );

    // Plug the suit in: the emulator on the pty's master end, its device end linked into the folder.
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let pts = {
        use serialport::SerialPort;
        slave.name().unwrap()
    };
    let cfg = EmulatorConfig {
        descriptor: descriptor.clone(),
        realtime: false,
        boot_log: true,
        t0_us: s.options.suit_t0_us,
        status_every_s: 1.0,
    };
    // The port stays plugged after the samples until the daemon has read everything (`finish` below).
    let suit = VirtualSuit::spawn(SerialTransport::from_tty(master), samples, false, cfg);
    plug(&pts);
    let all_in = wait_until(&lines, 120, |l| {
        l.iter().filter_map(|x| poses_of(x)).any(|p| p >= n)
    });
    let status = interrupt(&mut child);
    let stats = suit.finish();
    drop(slave);
    let stderr = lines.lock().unwrap().join("\n");
    assert!(all_in, "never saw {n} poses:\n{stderr}");
    assert!(status.success(), "exit {status:?}:\n{stderr}");
    assert_eq!(stats.samples, n);
    assert!(stats.hellos >= 1, "{stats:?}");

    // The take holds this suit's poses, the same as a replay of the synthesized session.
    let replayed = crate::support::replay_synthesized(&s, dir, "tests/hotplug.rs");
    let take = Take::open(&take_path).unwrap();
    assert_eq!(take.solved.len(), replayed.poses.len(), "{stderr}");
    assert!(replayed.poses.len() > 500);
    for (r, w) in take.solved.iter().zip(&replayed.poses) {
        assert_eq!(r.seq, w.seq);
        assert!(
            (r.root - w.root).abs().max_element() <= 1e-5,
            "seq {}",
            w.seq
        );
        for (b, (q, x)) in r.rotations.iter().zip(&w.local).enumerate() {
            let d = (glam::Vec4::from(*q) - glam::Vec4::from(*x))
                .abs()
                .max_element();
            assert!(d <= 1e-6, "seq {} bone {b}: {q} vs {x}", w.seq);
        }
    }
    let dev = take.devices.iter().find(|d| d.name == "exo").unwrap();
    assert_eq!(dev.port, spec);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn devices_watch_prints_a_node_arriving_and_leaving() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("watch");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["devices", "--watch-dir"])
        .arg(&dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = crate::support::lines_of(child.stdout.take().unwrap());
    let err = crate::support::lines_of(child.stderr.take().unwrap());
    let watching = wait_until(&err, 120, |l| l.iter().any(|x| x.starts_with("watching (")));
    assert!(watching, "{:?}", err.lock().unwrap());
    assert!(
        err.lock()
            .unwrap()
            .iter()
            .any(|x| x.contains(&format!("inotify on {}", dir.display()))),
        "{:?}",
        err.lock().unwrap()
    );
    // The listing came first, with its USB section (here, most likely, saying why there is no USB).
    assert!(
        out.lock().unwrap().iter().any(|x| x == "USB devices:"),
        "{:?}",
        out.lock().unwrap()
    );
    let node = dir.join("ttyVIRT0");
    std::os::unix::fs::symlink("/dev/null", &node).unwrap();
    let arrived = format!("arrived  {}", node.display());
    let came = wait_until(&out, 60, |l| l.iter().any(|x| x.starts_with(&arrived)));
    std::fs::remove_file(&node).unwrap();
    let left = format!("left     {}", node.display());
    let went = wait_until(&out, 60, |l| l.iter().any(|x| x == &left));
    let status = interrupt(&mut child);
    let stdout = out.lock().unwrap().join("\n");
    assert!(came, "no arrival:\n{stdout}");
    assert!(went, "no departure:\n{stdout}");
    assert!(status.success(), "exit {status:?}");
    // Each once.
    assert_eq!(
        out.lock()
            .unwrap()
            .iter()
            .filter(|x| x.ends_with("ttyVIRT0"))
            .count(),
        2,
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// FIXME(needs real USB hardware): plug a USB device in while this runs (`cargo test --release --test it
/// hotplug::a_usb -- --ignored --nocapture`, within 60 s); checks that libusb's hot-plug callback fires and the device's strings read. The
/// code was reviewed against libusb's hot-plug documentation instead (see `mocapd::capture::usb`'s module doc).
#[test]
#[ignore = "needs real USB hardware: plug a device in while it runs"]
fn a_usb_arrival_fires_the_hotplug_callback() {
    let (tx, rx) = crossbeam_channel::bounded(mocapd::capture::hotplug::USB_EVENTS);
    let _usb = mocapd::capture::hotplug::UsbHotplug::start(move |ev| {
        if let mocapd::capture::hotplug::UsbEvent::Arrived(d) = ev {
            let _ = tx.try_send(d);
        }
    })
    .expect("libusb hot-plug on this machine");
    eprintln!("plug a USB device in now");
    let d = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("a USB arrival within 60 s");
    let u = mocapd::capture::usb::describe(&d);
    eprintln!("arrived: {}", u.line());
    assert!(u.vid != 0 || u.pid != 0, "{u:?}");
}
