//! The VMC sender with real third-party receivers (Python `vmcp`, osc.js), and capture with a VMC receiver that
//! never reads: the take still has every sample.

use mocap_solve::humanoid::BONES;
use mocap_solve::solver::SolvedPose;
use mocapd::sinks::vmc::{VmcConfig, VmcSender};
use mocapd::sinks::{Sinks, SINK_QUEUE};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::support::checkers as support_checkers;
use support_checkers::free_udp_port;

fn checkers() -> Option<PathBuf> {
    support_checkers::checkers(
        "VMC receivers",
        &["vmc-py/vmcp", "vmc-node/node_modules/osc"],
    )
}

/// Runs a receiver on a free port, streams moving poses to it through the VMC sink until it exits, returns its
/// JSON report.
fn receive_with(mut cmd: Command, what: &str, max_datagram: usize) -> Value {
    let port = free_udp_port();
    let mut child = cmd
        .arg(port.to_string())
        .arg("5")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "{what} did not start");
    let mut cfg = VmcConfig::new(&format!("127.0.0.1:{port}"), 50.0).unwrap();
    cfg.max_datagram = max_datagram;
    let mut sinks = Sinks::new();
    let stats = sinks
        .spawn(VmcSender::new(cfg).unwrap(), SINK_QUEUE)
        .unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let feeder = {
        let done = done.clone();
        std::thread::spawn(move || {
            let until = Instant::now() + Duration::from_secs(60);
            let mut seq = 0;
            while !done.load(Ordering::Relaxed) && Instant::now() < until {
                let mut p = SolvedPose {
                    seq,
                    t_us: seq * 5000,
                    root: glam::Vec3::new(0.0, 0.95, seq as f32 * 0.001),
                    ..SolvedPose::default()
                };
                p.local[10] = glam::Quat::from_rotation_z(seq as f32 * 0.01);
                sinks.push(&p);
                seq += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            sinks.finish();
        })
    };
    let mut report = String::new();
    out.read_line(&mut report).unwrap();
    let status = child.wait().unwrap();
    done.store(true, Ordering::Relaxed);
    feeder.join().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{what} failed: {err}");
    assert!(
        stats.sent.load(Ordering::Relaxed) >= 5,
        "{}",
        stats.summary()
    );
    serde_json::from_str(&report).unwrap_or_else(|e| panic!("{what}: {e}: {report:?} {err}"))
}

#[test]
fn vmcp_receives_every_bone_each_frame() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    // 8 KB bundles (one per frame) and 1 KB ones (a frame split over several).
    for max in [mocapd::sinks::vmc::MAX_DATAGRAM, 1024] {
        let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
        let mut cmd = Command::new(python);
        cmd.env("PYTHONPATH", dir.join("vmc-py"))
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/vmc_vmcp.py"));
        let r = receive_with(cmd, "vmcp", max);
        let frames = r["frames"].as_array().unwrap();
        assert!(frames.len() >= 5, "{max}: {r}");
        // The first frame may have started before the receiver was up; every later one is whole.
        for f in &frames[1..] {
            let names: Vec<&str> = f
                .as_array()
                .unwrap()
                .iter()
                .map(|b| b.as_str().unwrap())
                .collect();
            assert_eq!(names, BONES.to_vec(), "{max}: a frame's bones");
        }
        assert!(
            r["root"].as_u64().unwrap() >= 5 && r["ok"].as_u64().unwrap() >= 5,
            "{r}"
        );
    }
}

#[test]
fn osc_js_sees_only_s_f_i_type_tags() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let mut cmd = Command::new("node");
    cmd.env("MOCAPD_CHECKERS", &dir)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/vmc_oscjs.mjs"));
    let r = receive_with(cmd, "osc.js", mocapd::sinks::vmc::MAX_DATAGRAM);
    let tags = r["tags"].as_object().unwrap();
    let want = [
        ("/VMC/Ext/Root/Pos", "sfffffff"),
        ("/VMC/Ext/Bone/Pos", "sfffffff"),
        ("/VMC/Ext/OK", "i"),
        ("/VMC/Ext/T", "f"),
    ];
    assert_eq!(tags.len(), want.len(), "{r}");
    for (addr, t) in want {
        assert_eq!(tags[addr], serde_json::json!([t]), "{addr}: {r}");
    }
    assert!(
        r["bones"].as_u64().unwrap() >= 4 * BONES.len() as u64,
        "{r}"
    );
}

#[test]
fn a_vmc_receiver_that_never_reads_loses_nothing_from_the_take() {
    let dir = crate::support::temp_dir("vmc", "deaf");
    // One receiver bound and never read (its buffer fills), one port nobody listens on.
    let deaf = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let closed = free_udp_port();
    let mut sinks = Sinks::new();
    for target in [
        deaf.local_addr().unwrap().to_string(),
        format!("127.0.0.1:{closed}"),
    ] {
        let cfg = VmcConfig::new(&target, 1000.0).unwrap();
        sinks
            .spawn(VmcSender::new(cfg).unwrap(), SINK_QUEUE)
            .unwrap();
    }
    // The suit at full speed (not paced) over a pty.
    let (_, take) =
        crate::support::stalled::capture_1000_hz(&mut sinks, false, &dir.join("deaf.mcap"));
    let stats = sinks.stats();
    sinks.finish();
    for st in &stats {
        assert!(
            st.sent.load(Ordering::Relaxed) + st.errors.load(Ordering::Relaxed) > 0,
            "{}",
            st.summary()
        );
    }
    assert!(
        !take.events.iter().any(|e| e["kind"] == "dropped"),
        "{:?}",
        take.events
    );
    drop(deaf);
}

#[test]
fn vmc_flag_defaults_to_the_marionette_port() {
    use clap::Parser;
    let cli =
        mocapd::cli::Cli::try_parse_from(["mocapd", "demo", "--vmc", "--seconds", "1"]).unwrap();
    let mocapd::cli::Command::Demo { sinks, .. } = cli.command else {
        panic!("not demo")
    };
    assert_eq!(sinks.vmc.as_deref(), Some("127.0.0.1:39539"));
    let cli = mocapd::cli::Cli::try_parse_from([
        "mocapd",
        "run",
        "--exo",
        "/dev/null",
        "--vmc",
        "10.0.0.2:40000",
        "--vmc-rate",
        "90",
    ])
    .unwrap();
    let mocapd::cli::Command::Run(args) = cli.command else {
        panic!("not run")
    };
    assert_eq!(args.sinks.vmc.as_deref(), Some("10.0.0.2:40000"));
    assert_eq!(args.sinks.vmc_rate, 90.0);
}

#[test]
fn demo_streams_vmc_and_shows_the_counters() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = std::env::temp_dir().join(format!("mocapd-vmc-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let target = rx.local_addr().unwrap().to_string();
    let child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "3", "--record"])
        .arg(dir.join("d.mcap"))
        .args(["--vmc", &target])
        .current_dir(&dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 65536];
    let mut bones = 0;
    while bones < BONES.len() {
        let n = rx.recv(&mut buf).expect("a VMC datagram from the demo");
        assert!(n <= mocapd::sinks::vmc::MAX_DATAGRAM);
        if let Ok((_, rosc::OscPacket::Bundle(b))) = rosc::decoder::decode_udp(&buf[..n]) {
            bones += b
                .content
                .iter()
                .filter(
                    |p| matches!(p, rosc::OscPacket::Message(m) if m.addr == "/VMC/Ext/Bone/Pos"),
                )
                .count();
        }
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr
            .lines()
            .any(|l| l.contains(" Hz | poses ") && l.contains("| vmc sent ")),
        "no VMC counters on the status line:\n{stderr}"
    );
    // A receiver listened all along: never `no receiver` (tests/live.rs checks the opposite case).
    assert!(
        !stderr
            .lines()
            .any(|l| l.contains(" Hz | poses ") && l.contains("no receiver")),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_without_sink_flags_streams_to_every_sink_and_says_where() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = std::env::temp_dir().join(format!("mocapd-vmc-all-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let demo = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["demo", "--seconds", "1.5"])
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "demo {args:?}: {stderr}");
        stderr
    };
    let e = demo(&["--record", "a.mcap"]);
    assert!(
        e.lines().any(|l| l
            == "vmc: sending to 127.0.0.1:39539 at 60 Hz (VSeeFace, VMC-compatible receivers)"),
        "{e}"
    );
    assert!(e.contains("vmc sent "), "{e}");
    // --no-sinks: none; --record-dir: a new take-YYYYMMDD-HHMMSS.mcap there.
    let e = demo(&["--no-sinks", "--record-dir", "takes"]);
    assert!(!e.contains("vmc"), "{e}");
    let takes: Vec<String> = std::fs::read_dir(dir.join("takes"))
        .unwrap()
        .map(|d| d.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        takes.len() == 1 && takes[0].starts_with("take-") && takes[0].ends_with(".mcap"),
        "{takes:?}"
    );
    // --no-sinks with a sink flag is a contradiction.
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--no-sinks", "--vmc"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn udev_rules_cover_the_suit_and_the_gloves() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("udev-rules")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("/etc/udev/rules.d/70-mocapd.rules")
            && text.contains("udevadm control --reload-rules")
    );
    let rules: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .collect();
    for id in [
        "\"1209\", ATTRS{idProduct}==\"0001\"",
        "\"5d70\"",
        "\"10c4\", ATTRS{idProduct}==\"ea60\"",
        "\"1a86\", ATTRS{idProduct}==\"7523\"",
        "\"0403\", ATTRS{idProduct}==\"6001\"",
        "\"0403\", ATTRS{idProduct}==\"6015\"",
    ] {
        assert!(rules.iter().any(|r| r.contains(id)), "no rule for {id}");
    }
    for r in &rules {
        assert!(
            r.contains("TAG+=\"uaccess\"") && r.contains("GROUP=\"plugdev\", MODE=\"0660\""),
            "{r}"
        );
        for key in ["ATTRS{idVendor}==\"", "ATTRS{idProduct}==\""] {
            for hex in r.split(key).skip(1).map(|t| &t[..4]) {
                assert_eq!(hex, hex.to_lowercase(), "hex in lower case: {r}");
            }
        }
    }
    assert!(rules[0].contains("ENV{ID_MM_DEVICE_IGNORE}=\"1\""));
}
