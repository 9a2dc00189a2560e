//! Live capture without hardware: a suit emulator on one end of a pseudo-terminal pair, the live path on the
//! other, checked against replay of the same bytes; and `mocapd demo` end to end.

use crate::support::suit::{pty_pair, VirtualSuit};
use crate::support::temp_dir;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::SerialTransport;
use mocap_solve::layout::descriptor_json;
use mocap_solve::pipeline;
use mocap_solve::solver::{SolvedPose, SolverConfig};
use mocapd::capture::{self, CaptureOptions};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions, SynthOutput};
use mocapd::recording::Take;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn motion(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/motion")
        .join(name)
}

/// A synthesized session at `rate` Hz. At 250 Hz the suit clock of every sample is a whole number of µs, so the
/// emulator's clock (floored) and the synthesizer's (rounded) agree and the poses can be compared exactly.
fn synthesize(clip: &str, seconds: f32, rate: u16) -> SynthOutput {
    let bvh = Bvh::from_path(&motion(clip)).unwrap();
    let mut descriptor = default_layout();
    descriptor.ident.rate_hz = rate;
    let opts = SynthOptions {
        rate_hz: rate,
        seconds: Some(seconds),
        descriptor,
        ..SynthOptions::default()
    };
    synth::synthesize(&bvh, clip, &opts).unwrap()
}

fn assert_same_poses(what: &str, got: &[(u64, glam::Vec3, Vec<glam::Quat>)], want: &[SolvedPose]) {
    assert_eq!(got.len(), want.len(), "{what}: pose count");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.0, w.seq, "{what}: seq");
        assert!(
            (g.1 - w.root).abs().max_element() <= 1e-5,
            "{what}: seq {} root {} vs {}",
            w.seq,
            g.1,
            w.root
        );
        assert_eq!(g.2.len(), w.local.len(), "{what}: bones");
        for (b, (q, r)) in g.2.iter().zip(&w.local).enumerate() {
            let d = (glam::Vec4::from(*q) - glam::Vec4::from(*r))
                .abs()
                .max_element();
            assert!(d <= 1e-6, "{what}: seq {} bone {b}: {q} vs {r}", w.seq);
        }
    }
}

#[test]
fn live_capture_over_a_pty_gives_the_poses_of_replay() {
    let dir = temp_dir("live", "pty");
    let s = synthesize("cmu_max_jumping_jacks.bvh", 3.0, 250);
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    assert_eq!(descriptor, s.descriptor);
    assert_eq!(samples.len(), s.truth.len());

    // The virtual suit on the pty's slave end, as fast as the port takes it; the live path on the master end.
    // The suit end stays open until the capture is done (see `support::suit`).
    let cfg = EmulatorConfig {
        descriptor,
        realtime: false,
        boot_log: true,
        t0_us: s.options.suit_t0_us,
        status_every_s: 1.0,
    };
    let (host, emulator) = VirtualSuit::on_pty(samples, false, cfg);
    let take_path = dir.join("live.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        ..CaptureOptions::default()
    };
    let expected = s.truth.len();
    let mut live_poses: Vec<SolvedPose> = Vec::new();
    let done = AtomicBool::new(false);
    let report = capture::capture(SerialTransport::from_tty(host), &opts, &done, &mut |p| {
        live_poses.push(*p);
        if live_poses.len() == expected {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let emulated = emulator.finish();
    assert_eq!(emulated.samples, s.truth.len() as u64);
    assert_eq!(
        report.samples,
        s.truth.len() as u64,
        "samples lost on the way: {report:?}"
    );
    assert_eq!(
        (
            report.decode_errors,
            report.lost_samples,
            report.recorder_drops
        ),
        (0, 0, 0),
        "{report:?}"
    );
    assert_eq!(report.poses, live_poses.len() as u64);
    assert_eq!(report.path(), Some(take_path.as_path()));

    // Replay of the synthesized bytes themselves.
    let replayed = crate::support::replay_synthesized(&s, &dir, "tests/live.rs");
    assert!(replayed.poses.len() > 500, "{} poses", replayed.poses.len());
    let live_rows: Vec<_> = live_poses
        .iter()
        .map(|p| (p.seq, p.root, p.local.to_vec()))
        .collect();
    assert_same_poses("live vs replay", &live_rows, &replayed.poses);
    assert_eq!(report.calibration, replayed.calibration);

    // The live take holds the raw bytes, descriptor, calibration, skeleton and the poses it was captured with,
    // and replays into them.
    let take = Take::open(&take_path).unwrap();
    assert!(!take.recovered);
    let dev = take
        .devices
        .iter()
        .find(|d| d.name == "exo")
        .expect("device exo");
    assert_eq!(dev.port, "pty");
    let raw_bytes: usize = dev.raw.iter().map(|(_, b)| b.len()).sum();
    let sample_frames: usize = s
        .chunks
        .iter()
        .skip(3 + s.descriptor.channels.len() + 1)
        .map(|(_, b)| b.len())
        .sum();
    assert!(
        raw_bytes >= sample_frames,
        "{raw_bytes} raw bytes recorded, the samples alone are {sample_frames}"
    );
    assert_eq!(
        dev.descriptors.first(),
        Some(&descriptor_json(&s.descriptor))
    );
    let cal = mocap_solve::solver::Calibration::from_json(
        take.calibration.as_ref().expect("calibration"),
    )
    .unwrap();
    assert_eq!(Some(cal), replayed.calibration);
    let skel: mocap_solve::skeleton::Skeleton =
        serde_json::from_value(take.skeleton.clone().expect("skeleton")).unwrap();
    assert_eq!(&skel, replayed.skeleton.as_ref().unwrap());
    let recorded: Vec<_> = take
        .solved
        .iter()
        .map(|p| (p.seq, p.root, p.rotations.clone()))
        .collect();
    assert_same_poses("recorded vs replay", &recorded, &replayed.poses);
    assert!(take
        .solved
        .iter()
        .zip(&live_poses)
        .all(|(r, l)| r.flags == l.flags && r.t_us == l.t_us));
    assert!(
        !take.events.iter().any(|e| e["kind"] == "dropped"),
        "{:?}",
        take.events
    );
    let again = pipeline::replay(&take, "exo", SolverConfig::default(), |_, _| {}).unwrap();
    assert_same_poses("live take replayed", &recorded, &again.poses);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_runs_end_to_end() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("live", "demo");
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join(capture::DEMO_TAKE);
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"));
    let record = dir.join("d.mcap");
    cmd.args(["demo", "--seconds", "3", "--record"])
        .arg(&record)
        .current_dir(&dir);
    if !bundled.is_file() {
        let s = synthesize("cmu_max_131_01_mj_walk.bvh", 4.0, 240);
        let take = dir.join("walk.mcap");
        synth::write_take(&s, &take, "tests/live.rs").unwrap();
        cmd.arg("--take").arg(&take);
    }
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed: {stderr}");
    let status_lines = stderr
        .lines()
        .filter(|l| l.contains(" Hz | poses "))
        .count();
    assert!(
        status_lines >= 2,
        "{status_lines} status lines in:\n{stderr}"
    );
    assert!(
        stderr.contains("mocapd replay"),
        "no replay hint in:\n{stderr}"
    );
    let take = Take::open(&record).unwrap();
    assert!(!take.solved.is_empty(), "no poses recorded:\n{stderr}");
    assert!(take.calibration.is_some() && take.skeleton.is_some());
    assert!(!take.devices[0].raw.is_empty() && !take.devices[0].descriptors.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_without_seconds_loops_until_ctrl_c_names_its_devices_and_says_no_receiver() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("live", "demo-loop");
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join(capture::DEMO_TAKE);
    let length_s = {
        let t = Take::open(&bundled).unwrap();
        t.solved.len() as f32 / 240.0
    };
    let record = dir.join("loop.mcap");
    // A VMC target where nothing listens: a port bound and closed again.
    let vmc = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--vmc", &vmc.to_string(), "--record"])
        .arg(&record)
        .current_dir(&dir)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    let is_status = |l: &String| l.contains(" Hz | poses ");
    // Past the recording's end: it starts over, and the capture goes on for three more status lines.
    let past_the_loop = |l: &[String]| {
        l.iter()
            .position(|x| x.contains("the recording starts over"))
            .is_some_and(|i| l[i..].iter().filter(|x| is_status(x)).count() >= 3)
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(length_s as u64 + 120);
    while !past_the_loop(&lines.lock().unwrap()) && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let running = child.try_wait().unwrap().is_none();
    let _ = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let lines = lines.lock().unwrap().clone();
    let stderr = lines.join("\n");
    assert!(
        past_the_loop(&lines),
        "the demo never played past its recording:\n{stderr}"
    );
    assert!(running, "the demo ended by itself:\n{stderr}");
    assert!(status.success(), "exit {status:?} after Ctrl-C:\n{stderr}");
    let last = lines.iter().rev().find(|l| is_status(l)).unwrap();
    let elapsed: f32 = last[1..last.find(" s]").unwrap()].trim().parse().unwrap();
    assert!(
        elapsed > length_s + 1.0,
        "{elapsed} s of a {length_s} s recording"
    );

    // Device lines name their device, with a readable summary instead of the descriptor's JSON.
    for hand in ["left", "right"] {
        let who = format!("cyberglove22 {hand}: ");
        for what in [
            "connected on /dev/",
            "22 sensors, 100 Hz, full scale 254",
            "calibrated (",
        ] {
            assert!(
                lines
                    .iter()
                    .any(|l| l.starts_with(&who) && l.contains(what)),
                "no `{who}{what}` line:\n{stderr}"
            );
        }
    }
    assert!(
        !lines
            .iter()
            .any(|l| l.contains('{') || l.starts_with("exo: glove")),
        "raw JSON or a glove line under the suit's name:\n{stderr}"
    );
    assert!(
        lines.iter().any(|l| l.starts_with("exo: suit EXO1-")),
        "{stderr}"
    );
    // Nothing listens at the VMC target: the status line says so instead of counting errors.
    let vmc_parts: Vec<&str> = lines
        .iter()
        .filter(|l| is_status(l))
        .filter_map(|l| l.split(" | ").find(|p| p.starts_with("vmc ")))
        .collect();
    assert!(vmc_parts.len() >= 3, "{stderr}");
    for p in &vmc_parts[2..] {
        assert!(p.ends_with(" no receiver") && !p.contains("errors"), "{p}");
    }

    // The take: finished, the restart marked as a suit reboot (an /events entry, a pose with flag bit1 where the
    // suit's clock starts again), and it replays into the same poses.
    let take = Take::open(&record).unwrap();
    assert!(!take.recovered, "Ctrl-C leaves a finished take");
    assert!(
        take.events.iter().any(|e| e["kind"] == "rebooted"),
        "{:?}",
        take.events
    );
    let restarts: Vec<usize> = (1..take.solved.len())
        .filter(|&i| take.solved[i].t_us < take.solved[i - 1].t_us)
        .collect();
    assert_eq!(restarts.len(), 1, "one loop restart in the take");
    let i = restarts[0];
    assert!(
        take.solved[i].flags & mocap_solve::solver::FLAG_GAP != 0,
        "the first pose after the restart has flag bit1: {:#x}",
        take.solved[i].flags
    );
    assert!(i as f32 / 240.0 > length_s - 1.0, "restart after {i} poses");
    // `/pose/solved` holds its rotations in the order of the take's `/skeleton` joints (docs/take-format.md).
    let joints: Vec<&str> = take.skeleton.as_ref().expect("/skeleton")["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["name"].as_str().unwrap())
        .collect();
    assert_eq!(joints, mocap_solve::humanoid::BONES, "skeleton order");
    assert!(take
        .solved
        .iter()
        .all(|p| p.rotations.len() == joints.len()));
    let replayed = mocapd::offline::resolve(&take, None).unwrap();
    assert_eq!(replayed.poses.len(), take.solved.len(), "replay pose count");
    for (r, p) in replayed.poses.iter().zip(&take.solved) {
        assert_eq!((r.seq, r.t_us, r.flags), (p.seq, p.t_us, p.flags));
        assert!(
            (r.root - p.root).abs().max_element() <= 1e-5,
            "seq {}",
            p.seq
        );
    }
    // An export keeps both passes, each at the time the host received it (`replay --export`, `export`): as long
    // as the take really was (the reboot's gap held): every pose, and the host's span within 50 ms (read delays).
    let frames = mocapd::offline::take_frames(&replayed, 240.0).unwrap();
    let (first, last) = (replayed.host_ns[0], *replayed.host_ns.last().unwrap());
    assert!(first > 0 && last > first, "host times {first}..{last}");
    let real = ((last - first) as f64 / 1e9 * 240.0).round() as usize + 1;
    assert!(
        frames.len() + 10 >= take.solved.len() && frames.len().abs_diff(real) <= 12,
        "{} frames exported of {} poses over {real} frames of host time",
        frames.len(),
        take.solved.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn devices_lists_without_hardware() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("devices")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("serial ports:") && stdout.contains("HID devices:"),
        "{stdout}"
    );
    assert_eq!(capture::driver_for(0x1209, 0x0001), "exo1");
    assert!(capture::driver_for(0x5D70, 0x0011).starts_with("5dt5 (left hand"));
    assert_eq!(capture::driver_for(0x046d, 0xc52b), "-");
}

/// A virtual suit playing `samples` on the slave end of a new pty pair, kept open until `release` says so; returns
/// the host end.
fn virtual_suit(
    descriptor: mocap_drivers::Descriptor,
    samples: Vec<mocap_drivers::Sample>,
    release: impl Fn() -> bool + Send + 'static,
) -> (SerialTransport, VirtualSuit) {
    let (host, suit) = pty_pair();
    let cfg = EmulatorConfig {
        descriptor,
        realtime: false,
        boot_log: true,
        t0_us: 0,
        status_every_s: 1.0,
    };
    let suit = VirtualSuit::spawn_released(SerialTransport::from_tty(suit), samples, cfg, release);
    (SerialTransport::from_tty(host), suit)
}

#[test]
fn unplugging_the_suit_keeps_the_calibration() {
    // The unplug must hang the pty up: no child process may hold its end meanwhile.
    let _ptys = crate::support::ptys();
    let dir = temp_dir("live", "reconnect");
    let s = synthesize("cmu_max_jumping_jacks.bvh", 3.0, 250);
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    let (first, second) = (600, 400);
    let seen = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let done = Arc::new(AtomicBool::new(false));
    // The first connection plays the T-pose hold and some motion, then the suit is unplugged once its poses are in.
    let seen1 = seen.clone();
    let (t1, suit1) = virtual_suit(descriptor.clone(), samples[..first].to_vec(), move || {
        seen1.load(Ordering::Relaxed) >= first
    });
    let mut suits = vec![suit1];
    let mut plugged = 0;
    let mut reopen = || {
        plugged += 1;
        if plugged > 1 {
            return Err(mocap_drivers::TransportError::Disconnected);
        }
        let d = done.clone();
        let (t, suit) = virtual_suit(
            descriptor.clone(),
            samples[first..first + second].to_vec(),
            move || d.load(Ordering::Relaxed),
        );
        suits.push(suit);
        Ok(t)
    };
    let take_path = dir.join("reconnect.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        ..CaptureOptions::default()
    };
    let mut poses: Vec<SolvedPose> = Vec::new();
    let report = capture::capture_reconnecting(t1, &mut reopen, &opts, &done, &mut |p| {
        poses.push(*p);
        seen.store(poses.len(), Ordering::Relaxed);
        if poses.len() == first + second {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    done.store(true, Ordering::Relaxed);
    let sent: Vec<u64> = suits.into_iter().map(|t| t.join().samples).collect();
    assert_eq!(sent, vec![first as u64, second as u64]);
    assert_eq!(report.reconnects, 1, "{report:?}");
    assert_eq!(poses.len(), first + second, "{report:?}");

    // The calibration is the first connection's (the second starts mid-motion, no T-pose to calibrate from), and
    // the second connection's poses come out with the same rotations as a replay of the whole session.
    let replayed = crate::support::replay_synthesized(&s, &dir, "tests/live.rs");
    assert_eq!(report.calibration, replayed.calibration);
    for (k, (l, r)) in poses.iter().zip(&replayed.poses).enumerate() {
        for (b, (q, w)) in l.local.iter().zip(&r.local).enumerate() {
            let d = (glam::Vec4::from(*q) - glam::Vec4::from(*w))
                .abs()
                .max_element();
            assert!(d <= 1e-6, "pose {k} bone {b}: {q} vs {w}");
        }
    }
    let take = Take::open(&take_path).unwrap();
    let kinds: Vec<&str> = take
        .events
        .iter()
        .filter_map(|e| e["kind"].as_str())
        .collect();
    assert_eq!(kinds, vec!["disconnected", "reconnected"]);
    assert_eq!(take.solved.len(), first + second);
    assert_eq!(
        take.devices[0].descriptors.len(),
        2,
        "one descriptor per connection"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
