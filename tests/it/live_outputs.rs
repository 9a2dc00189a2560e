//! The live outputs for animation tools, received by third-party code: Rokoko Studio Live from `demo` (decoded
//! with the `lz4` package, checked against the structure Rokoko's plugins parse, joint positions against the
//! take's solved poses), VRChat OSC trackers (python-osc: addresses, float32 tags, a known pose's trackers, the
//! rate), and a capture whose receivers are gone loses nothing.

use glam::{Quat, Vec3};
use mocap_solve::humanoid::{self, Proportions, BONES};
use mocap_solve::skeleton::{Pose, Skeleton};
use mocap_solve::solver::SolvedPose;
use mocapd::recording::Take;
use mocapd::sinks::vrchat::{VrchatConfig, VrchatSender};
use mocapd::sinks::{Sinks, SINK_QUEUE};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::support::checkers as support_checkers;
use crate::support::temp_dir;
use support_checkers::free_udp_port;

fn checkers() -> Option<PathBuf> {
    support_checkers::checkers(
        "Rokoko/VRChat receivers (python-osc, lz4)",
        &["live-py/pythonosc", "live-py/lz4"],
    )
}

/// Starts a receiver script on `port`; returns once it says it listens.
fn receiver(
    dir: &Path,
    script: &str,
    port: u16,
    seconds: f32,
) -> (Child, BufReader<std::process::ChildStdout>) {
    let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut child = Command::new(python)
        .env("PYTHONPATH", dir.join("live-py"))
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/checkers")
                .join(script),
        )
        .arg(port.to_string())
        .arg(seconds.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "{script} did not start");
    (child, out)
}

fn report(mut child: Child, mut out: BufReader<std::process::ChildStdout>, what: &str) -> Value {
    let mut text = String::new();
    std::io::Read::read_to_string(&mut out, &mut text).unwrap();
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{what} failed: {err}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{what}: {e}: {text:?} {err}"))
}

/// Studio's joint name -> our bone, and whether the joint is that bone's end (a toe end or finger tip); written
/// from the plugins' naming (their chest is UpperChest, UpLeg/Leg the upper and lower leg, Medial Intermediate).
fn studio_to_ours(name: &str) -> (String, bool) {
    let fixed = [
        ("hip", "Hips"),
        ("spine", "Spine"),
        ("chest", "UpperChest"),
        ("neck", "Neck"),
        ("head", "Head"),
    ];
    if let Some((_, o)) = fixed.iter().find(|(s, _)| *s == name) {
        return ((*o).into(), false);
    }
    let (side, rest) = if let Some(r) = name.strip_prefix("left") {
        ("Left", r)
    } else {
        ("Right", name.strip_prefix("right").expect("left or right"))
    };
    let part = |p: &str| format!("{side}{p}");
    match rest {
        "UpLeg" => (part("UpperLeg"), false),
        "Leg" => (part("LowerLeg"), false),
        "Toe" => (part("Toes"), false),
        "ToeEnd" => (part("Toes"), true),
        r if r.ends_with("Medial") => (part(&r.replace("Medial", "Intermediate")), false),
        r if r.ends_with("Tip") => (part(&r.replace("Tip", "Distal")), true),
        r => (part(r), false),
    }
}

#[test]
fn demo_streams_rokoko_studio_live_that_the_plugins_parse() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = temp_dir("live-out", "rokoko");
    let port = free_udp_port();
    let take = d.join("take.mcap");
    // The performer and the target from a studio config, as a studio would set it up.
    let cfg = d.join("studio.toml");
    std::fs::write(
        &cfg,
        format!("[performer]\nname = \"Ana\"\n\n[sinks.rokoko]\ntarget = \"127.0.0.1:{port}\"\n"),
    )
    .unwrap();
    let (child, out) = receiver(&dir, "rokoko_receive.py", port, 3.0);
    // The page/feed too (on a free port), to see the performer's name in its status.
    let mut demo = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "5", "--web", "127.0.0.1:0", "--config"])
        .arg(&cfg)
        .arg("--record")
        .arg(&take)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (url_tx, url_rx) = std::sync::mpsc::channel();
    let stderr = demo.stderr.take().unwrap();
    let lines = std::thread::spawn(move || {
        let mut all = String::new();
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(u) = l.strip_prefix("web: http://") {
                let _ = url_tx.send(u.split_whitespace().next().unwrap_or("").to_owned());
            }
            all += &l;
            all.push('\n');
        }
        all
    });
    let url = url_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the page's URL");
    let (host, token) = url.split_once("/?token=").expect("host/?token=");
    let mut performer = Value::Null;
    let until = Instant::now() + Duration::from_secs(20);
    while performer.is_null() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(300));
        let Ok(mut s) = std::net::TcpStream::connect(host) else {
            continue;
        };
        let req = format!(
            "GET /api/status?token={token} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
        );
        let _ = std::io::Write::write_all(&mut s, req.as_bytes());
        let mut resp = String::new();
        let _ = std::io::Read::read_to_string(&mut s, &mut resp);
        if let Some((_, body)) = resp.split_once("\r\n\r\n") {
            if let Ok(v) = serde_json::from_str::<Value>(body) {
                performer = v["performer"].clone();
            }
        }
    }
    let status = demo.wait().unwrap();
    let err = lines.join().unwrap();
    assert!(status.success(), "{err}");
    assert_eq!(performer, "Ana", "the page's status names the performer");
    assert!(
        err.contains("rokoko: Rokoko Studio Live to 127.0.0.1:"),
        "{err}"
    );
    assert!(
        !err.contains("vmc:"),
        "only the configured sink runs: {err}"
    );
    let r = report(child, out, "rokoko_receive.py");
    assert_eq!(r["problems"], serde_json::json!([]), "{}", r["problems"]);
    let frames = r["frames"].as_array().unwrap();
    assert!(frames.len() >= 100, "{} frames", frames.len());
    assert!(r["max_size"].as_u64().unwrap() <= 32 * 1024);
    // The rate: 60 a second by default, never more than Blender's 100.
    let arrivals: Vec<f64> = r["arrivals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let rate = (arrivals.len() - 1) as f64 / (arrivals[arrivals.len() - 1] - arrivals[0]);
    // (Generous below: a loaded machine delays ticks; never above the configured rate's margin.)
    assert!((30.0..=70.0).contains(&rate), "{rate} datagrams/s");
    assert_eq!(frames[0]["fps"], 60);

    // The performer's name reaches the actor and the take's /meta.
    let t = Take::open(&take).unwrap();
    assert_eq!(t.meta.as_ref().unwrap()["performer_name"], "Ana");
    let skel: Skeleton = serde_json::from_value(t.skeleton.clone().expect("/skeleton")).unwrap();
    for (j, name) in skel.joints().iter().zip(BONES) {
        assert_eq!(j.name, name, "the skeleton is in HumanBodyBones order");
    }
    // Every joint of every frame against forward kinematics of the recorded solved pose at that time.
    let mut worst = 0.0f32;
    let mut matched = 0;
    let mut fk = Vec::new();
    let mut rot_worst = 0.0f32;
    for f in frames {
        let a = &f["actor"];
        assert_eq!(a["name"], "Ana");
        assert_eq!(a["meta"]["hasBody"], true);
        assert_eq!(a["meta"]["hasLeftGlove"], true, "the demo has two gloves");
        let t_us = (f["timestamp"].as_f64().unwrap() * 1e6).round() as u64;
        let Some(p) = t.solved.iter().find(|p| p.t_us == t_us) else {
            panic!("no solved pose at {t_us} µs");
        };
        matched += 1;
        let mut pose = Pose::rest(skel.len());
        pose.rotations.copy_from_slice(&p.rotations);
        pose.translations[0] = p.root;
        skel.forward(&pose, &mut fk);
        let body = a["body"].as_object().unwrap();
        for (name, j) in body {
            let (ours, tip) = studio_to_ours(name);
            let b = skel
                .index_of(&ours)
                .unwrap_or_else(|| panic!("{name} -> {ours}"));
            let w = fk[b];
            let at = if tip {
                w.position + w.rotation * skel.joints()[b].tail
            } else {
                w.position
            };
            let got = Vec3::new(
                j["position"]["x"].as_f64().unwrap() as f32,
                j["position"]["y"].as_f64().unwrap() as f32,
                j["position"]["z"].as_f64().unwrap() as f32,
            );
            // Unity's frame: ours mirrored in X.
            let e = (got - Vec3::new(-at.x, at.y, at.z)).length();
            if e > 1e-3 && worst <= 1e-3 {
                eprintln!("{name} at {t_us}: {got} vs {at} (mirrored)");
            }
            worst = worst.max(e);
            // The hips' rotation: Studio's hip T-pose is the identity, so it is the mirrored world rotation.
            if name == "hip" {
                let r = &j["rotation"];
                let q = Quat::from_xyzw(
                    r["x"].as_f64().unwrap() as f32,
                    r["y"].as_f64().unwrap() as f32,
                    r["z"].as_f64().unwrap() as f32,
                    r["w"].as_f64().unwrap() as f32,
                );
                let m = Quat::from_xyzw(w.rotation.x, -w.rotation.y, -w.rotation.z, w.rotation.w);
                rot_worst = rot_worst.max(q.angle_between(m));
            }
        }
        // Blender's hip position scaling needs the hip height: the T-pose hips above the feet.
        let hh = a["dimensions"]["hipHeight"].as_f64().unwrap();
        assert!((0.7..1.2).contains(&hh), "{hh}");
    }
    eprintln!(
        "rokoko: {} frames at {rate:.1}/s, largest datagram {} bytes, max joint position error {:.4} mm, hip rotation {:.5}°",
        matched,
        r["max_size"],
        worst * 1e3,
        rot_worst.to_degrees()
    );
    assert!(
        worst < 1e-3,
        "joints {:.3} mm from the solved pose",
        worst * 1e3
    );
    assert!(rot_worst.to_degrees() < 0.01, "{}", rot_worst.to_degrees());
    let _ = std::fs::remove_dir_all(d);
}

/// A pose whose trackers are known: standing at (0.3, 0.95, 1.0), turned 90° to its left (to face +X), the left
/// forearm hanging straight down.
fn known_pose(seq: u64) -> SolvedPose {
    let mut p = SolvedPose {
        seq,
        t_us: seq * 10_000,
        root: Vec3::new(0.3, 0.95, 1.0),
        ..SolvedPose::default()
    };
    let turn = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
    p.local[0] = turn;
    // World rotations: every bone turned with the hips, the left forearm and hand also hanging down.
    let down = turn * Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2);
    for (i, w) in p.world.iter_mut().enumerate() {
        *w = match i {
            humanoid::idx::L_LOWER_ARM | humanoid::idx::L_HAND => down,
            _ => turn,
        };
    }
    p.local[humanoid::idx::L_LOWER_ARM] = Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2);
    p
}

#[test]
fn vrchat_trackers_reach_python_osc_in_vrchats_frame_at_the_rate() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let port = free_udp_port();
    let (child, out) = receiver(&dir, "vrchat_receive.py", port, 2.0);
    let mut sinks = Sinks::new();
    let cfg = VrchatConfig::new(&format!("127.0.0.1:{port}"), 50.0).unwrap();
    let stats = sinks
        .spawn(VrchatSender::new(cfg, None).unwrap(), SINK_QUEUE)
        .unwrap();
    let until = Instant::now() + Duration::from_secs(4);
    let mut seq = 0;
    while Instant::now() < until {
        sinks.push(&known_pose(seq));
        seq += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    sinks.finish();
    let r = report(child, out, "vrchat_receive.py");
    assert_eq!(r["problems"], serde_json::json!([]), "{}", r["problems"]);
    let addrs = r["addresses"].as_object().unwrap();
    let mut want: Vec<String> = Vec::new();
    for id in ["1", "2", "3", "4", "5", "6", "7", "8", "head"] {
        for what in ["position", "rotation"] {
            want.push(format!("/tracking/trackers/{id}/{what}"));
        }
    }
    let mut got: Vec<String> = addrs.keys().cloned().collect();
    got.sort();
    want.sort();
    assert_eq!(got, want);
    for (a, v) in addrs {
        assert_eq!(v["tags"], serde_json::json!([",fff"]), "{a}: float32 only");
    }
    // The rate: 50 frames a second (each frame one /1/position), within a generous margin on a loaded machine.
    let frames: Vec<f64> = r["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let rate = (frames.len() - 1) as f64 / (frames[frames.len() - 1] - frames[0]);
    assert!((25.0..=55.0).contains(&rate), "{rate} frames/s");
    assert!(
        stats.sent.load(Ordering::Relaxed) >= 80,
        "{}",
        stats.summary()
    );

    // The frame: expected positions from the humanoid template's own forward kinematics, X mirrored (Unity).
    let skel = humanoid::skeleton(&Proportions::for_height(1.75));
    let p = known_pose(0);
    let mut pose = Pose::rest(skel.len());
    for (i, name) in BONES.iter().enumerate() {
        pose.rotations[skel.index_of(name).unwrap()] = p.local[i];
    }
    pose.translations[0] = p.root;
    let mut fk = Vec::new();
    skel.forward(&pose, &mut fk);
    let at = |n: &str| fk[skel.index_of(n).unwrap()].position;
    let unity = |v: Vec3| [-v.x, v.y, v.z];
    let eyes = (at("LeftEye") + at("RightEye")) * 0.5;
    let cases: [(&str, [f32; 3], [f32; 3]); 9] = [
        ("1", unity(at("Hips")), [0.0, -90.0, 0.0]),
        ("2", unity(at("UpperChest")), [0.0, -90.0, 0.0]),
        ("3", unity(at("LeftFoot")), [0.0, -90.0, 0.0]),
        ("4", unity(at("RightFoot")), [0.0, -90.0, 0.0]),
        ("5", unity(at("LeftLowerLeg")), [0.0, -90.0, 0.0]),
        ("6", unity(at("RightLowerLeg")), [0.0, -90.0, 0.0]),
        // Turned 90° left, then the forearm down: in Unity's Euler terms, Z 90° first, then Y -90°.
        ("7", unity(at("LeftLowerArm")), [0.0, -90.0, 90.0]),
        ("8", unity(at("RightLowerArm")), [0.0, -90.0, 0.0]),
        ("head", unity(eyes), [0.0, -90.0, 0.0]),
    ];
    for (id, pos, rot) in cases {
        let get = |what: &str| -> Vec<f32> {
            addrs[&format!("/tracking/trackers/{id}/{what}")]["last"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect()
        };
        let (gp, gr) = (get("position"), get("rotation"));
        for k in 0..3 {
            assert!(
                (gp[k] - pos[k]).abs() < 1e-4,
                "tracker {id} position {gp:?}, expected {pos:?}"
            );
            assert!(
                (gr[k] - rot[k]).abs() < 1e-3,
                "tracker {id} rotation {gr:?}, expected {rot:?}"
            );
        }
    }
    // The hips at x = 0.3 in our frame are at -0.3 in Unity's.
    assert!(
        (addrs["/tracking/trackers/1/position"]["last"][0]
            .as_f64()
            .unwrap()
            + 0.3)
            .abs()
            < 1e-6
    );
}

/// Receivers that are gone: the capture still solves and records every sample, the senders say `no receiver`.
#[test]
fn rokoko_and_vrchat_with_nobody_listening_never_cost_a_sample() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("live-out", "gone");
    let take = d.join("take.mcap");
    let (p1, p2) = (free_udp_port(), free_udp_port());
    let run = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "3", "--rokoko"])
        .arg(format!("127.0.0.1:{p1}"))
        .arg("--vrchat")
        .arg(format!("127.0.0.1:{p2}"))
        .arg("--record")
        .arg(&take)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("captured "))
        .unwrap_or_else(|| panic!("{err}"));
    // "captured 3.0 s: N samples, N poses, ..."
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    assert!(
        nums.len() >= 4 && nums[2] > 100 && nums[2] == nums[3],
        "{line}"
    );
    let t = Take::open(&take).unwrap();
    assert_eq!(t.solved.len() as u64, nums[3], "every pose recorded");
    for sink in ["rokoko", "vrchat"] {
        let l = err
            .lines()
            .find(|l| l.starts_with(&format!("{sink} sent ")))
            .unwrap_or_else(|| panic!("no {sink} counters: {err}"));
        // Refused datagrams are counted, and shown as "no receiver", not as an error count that grows every
        // frame (the same as VMC).
        assert!(
            l.ends_with(" no receiver") && !l.contains("errors"),
            "{l}: nobody listens"
        );
    }
    let _ = std::fs::remove_dir_all(d);
}

/// `demo` without sink flags turns the new sinks on at their default targets and says where; `--no-sinks`
/// contradicts their flags.
#[test]
fn demo_defaults_include_rokoko_and_vrchat() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("live-out", "defaults");
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "1.5", "--record", "a.mcap"])
        .current_dir(&d)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{e}");
    assert!(
        e.contains("rokoko: Rokoko Studio Live to 127.0.0.1:14043 at 60 Hz"),
        "{e}"
    );
    assert!(
        e.contains("vrchat: OSC trackers to 127.0.0.1:9000 at 60 Hz"),
        "{e}"
    );
    for flag in ["--rokoko", "--vrchat"] {
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["demo", "--no-sinks", flag])
            .output()
            .unwrap();
        assert!(!out.status.success(), "--no-sinks {flag}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--rokoko", "--rokoko-rate", "150", "--seconds", "1"])
        .current_dir(&d)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{e}");
    assert!(
        e.trim().lines().count() == 1 && e.contains("at most 100 datagrams"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(d);
}
