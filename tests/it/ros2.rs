//! ROS 2 over DDS, checked by an independent DDS implementation and third-party ROS 2 readers, on loopback only
//! (each test on its own DDS domain): Eclipse Cyclone DDS (PyPI `cyclonedds`) receives `demo --ros2`'s
//! `joint_states`, `/tf` and a late-joiner's transient-local `robot_description`, whose URDF `yourdfpy` parses and
//! whose forward kinematics of the received joint states lands on the take's solved joints, and `encoders`, named
//! after the suit's descriptor, carries the calibrated channel values the solver gives re-solving the take; two performers at once
//! are told apart at their rates; `run --from-ros2` reproduces the publisher's poses and retargets them; the take's
//! ROS 2 channels decode with `mcap-ros2-support`; a subscriber that never reads costs a 1000 Hz capture nothing.

use glam::{Quat, Vec3};
use mocap_solve::humanoid::BONES;
use mocap_solve::skeleton::{Pose, Skeleton};
use mocapd::recording::Take;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::support;

fn checkers() -> Option<PathBuf> {
    support::checkers(
        "ROS 2 checkers (cyclonedds, yourdfpy, mcap-ros2-support)",
        &[
            "ros2-py/cyclonedds",
            "ros2-py/yourdfpy",
            "ros2-py/mcap_ros2",
        ],
    )
}

fn tmp(name: &str) -> support::TempDir {
    support::temp_dir("ros2", name)
}

fn python(dir: &Path, script: &str, args: &[String]) -> Command {
    let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut c = Command::new(python);
    c.env("PYTHONPATH", dir.join("ros2-py"))
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/checkers")
                .join(script),
        )
        .args(args);
    c
}

/// A Cyclone DDS subscriber process and its report's stream.
struct Subscriber {
    child: Child,
    out: BufReader<std::process::ChildStdout>,
}

/// Starts the Cyclone DDS subscriber; returns once its readers exist. `seconds` is how long it reads, or with
/// `--until N` in `extra` only its timeout.
fn subscriber(
    dir: &Path,
    domain: u16,
    seconds: f32,
    performers: &str,
    extra: &[&str],
) -> (Child, BufReader<std::process::ChildStdout>) {
    let mut s = loaded_subscriber(dir, domain, seconds, performers, extra, false);
    expect_line(&mut s, "ready");
    (s.child, s.out)
}

/// Starts the subscriber; with `go`, returns once Python has imported everything but before the readers exist
/// (they are created at [`join`]), so that a late join happens when the test says, whatever the load.
fn loaded_subscriber(
    dir: &Path,
    domain: u16,
    seconds: f32,
    performers: &str,
    extra: &[&str],
    go: bool,
) -> Subscriber {
    let mut args = vec![
        domain.to_string(),
        seconds.to_string(),
        performers.to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    if go {
        args.push("--go".into());
    }
    let mut child = python(dir, "ros2_subscribe.py", &args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    let out = BufReader::new(child.stdout.take().unwrap());
    let mut s = Subscriber { child, out };
    if go {
        expect_line(&mut s, "loaded");
    }
    s
}

/// Creates a loaded subscriber's readers now; returns once they exist.
fn join(mut s: Subscriber) -> (Child, BufReader<std::process::ChildStdout>) {
    let mut stdin = s.child.stdin.take().unwrap();
    std::io::Write::write_all(&mut stdin, b"go\n").unwrap();
    drop(stdin);
    expect_line(&mut s, "ready");
    (s.child, s.out)
}

fn expect_line(s: &mut Subscriber, want: &str) {
    let mut line = String::new();
    s.out.read_line(&mut line).unwrap();
    if line.trim() != want {
        let _ = s.child.kill();
        let mut err = String::new();
        let _ = std::io::Read::read_to_string(&mut s.child.stderr.take().unwrap(), &mut err);
        panic!("ros2_subscribe.py did not say {want:?} (got {line:?}): {err}");
    }
}

fn report(mut child: Child, mut out: BufReader<std::process::ChildStdout>) -> Value {
    let mut text = String::new();
    std::io::Read::read_to_string(&mut out, &mut text).unwrap();
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "ros2_subscribe.py failed: {err}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text:?} {err}"))
}

/// `demo` with a studio config naming the performer and turning the ROS 2 sink on.
fn demo(d: &Path, performer: &str, domain: u16, extra: &[&str], seconds: f32) -> Child {
    let cfg = d.join(format!("{performer}.toml"));
    std::fs::write(
        &cfg,
        format!("[performer]\nname = \"{performer}\"\n\n[sinks.ros2]\ndomain = {domain}\n"),
    )
    .unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_mocapd"));
    c.args(["demo", "--seconds", &seconds.to_string(), "--config"])
        .arg(&cfg)
        .args(extra);
    if !extra.contains(&"--record") {
        c.arg("--record")
            .arg(d.join(format!("{performer}-take.mcap")));
    }
    c.stderr(Stdio::piped()).spawn().unwrap()
}

fn finish(mut c: Child) -> String {
    let mut err = String::new();
    std::io::Read::read_to_string(&mut c.stderr.take().unwrap(), &mut err).unwrap();
    let status = c.wait().unwrap();
    assert!(status.success(), "{err}");
    err
}

/// Every joint of every solved pose of a take, in the ROS world (Z up, X forward), by our FK.
fn take_positions(t: &Take) -> (Skeleton, Vec<Vec<Vec3>>) {
    let skel: Skeleton = serde_json::from_value(t.skeleton.clone().expect("/skeleton")).unwrap();
    let to_ros = mocapd::ros2::to_ros();
    let mut fk = Vec::new();
    let all = t
        .solved
        .iter()
        .map(|p| {
            let mut pose = Pose::rest(skel.len());
            pose.rotations.copy_from_slice(&p.rotations);
            pose.translations[0] = p.root;
            skel.forward(&pose, &mut fk);
            fk.iter().map(|w| to_ros * w.position).collect()
        })
        .collect();
    (skel, all)
}

#[test]
fn cyclone_dds_receives_demo_and_yourdfpy_fk_of_the_joint_states_lands_on_the_solved_joints() {
    let _forks = support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = tmp("demo");
    let take = d.join("take.mcap");
    let domain = 41;
    // Python's imports first (slow on a loaded machine), the readers later: the window is the demo's.
    let sub = loaded_subscriber(&dir, domain, 60.0, "ana", &["--until", "300"], true);
    let run = demo(
        &d,
        "ana",
        domain,
        &["--record", take.to_str().unwrap()],
        12.0,
    );
    // Join late: the transient-local robot_description must still arrive.
    std::thread::sleep(Duration::from_secs(3));
    let (child, out) = join(sub);
    let r = report(child, out);
    let err = finish(run);
    assert!(err.contains("ros2: DDS domain 41"), "{err}");
    let a = &r["ana"];
    eprintln!(
        "ana: joint_states {} at {:.1} Hz, /tf {} at {:.1} Hz, URDF {} bytes, {} links; FK {} messages, max error {} mm",
        a["joint_states"], a["joint_rate_hz"].as_f64().unwrap(), a["tf"], a["tf_rate_hz"].as_f64().unwrap(),
        a["description_bytes"], a["urdf_links"], a["fk_checked"], a["fk_max_err_mm"]
    );
    assert!(a["joint_states"].as_u64().unwrap() > 100, "{a}");
    assert!(a["tf"].as_u64().unwrap() > 50, "{a}");
    // 100 Hz by default, from a 240 Hz suit: never above it (below on a loaded machine: the Python reader's
    // decoding is the bottleneck, /tf's 167 transforms most of all).
    // By the publisher's stamps: a reader that falls behind and catches up reads faster than it was sent.
    let rate = a["joint_stamp_rate_hz"].as_f64().unwrap();
    assert!((20.0..=105.0).contains(&rate), "{rate}");
    assert!(a["description_bytes"].as_u64().unwrap() > 10_000, "{a}");
    assert_eq!(a["urdf_base_link"], "ana/Hips");
    let names: Vec<&str> = a["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(names.contains(&"ana/LeftUpperArm_rz"), "{names:?}");
    assert!(names.iter().all(|n| n.starts_with("ana/")));
    assert_eq!(
        a["urdf_actuated_joints"].as_u64().unwrap(),
        names.len() as u64
    );
    let frames = a["frame_names"].as_array().unwrap();
    assert!(frames.iter().any(|f| f == "ana/root") && frames.iter().any(|f| f == "ana/LeftHand"));
    // Diagnostics once a second: the suit's rate (240 Hz) and lost samples.
    assert!(a["diagnostics_count"].as_u64().unwrap() >= 3, "{a}");
    let diag = a["diagnostics"][0].as_array().unwrap();
    let exo = diag
        .iter()
        .find(|s| {
            s["values"]["rate_hz"]
                .as_str()
                .and_then(|v| v.parse::<f64>().ok())
                .is_some_and(|r| r > 200.0)
        })
        .unwrap_or_else(|| panic!("no device at the suit's rate: {diag:?}"));
    assert!(exo["name"].as_str().unwrap().starts_with("ana/"), "{exo}");
    assert_eq!(exo["values"]["lost"], "0", "{exo}");
    assert!(a["fk_checked"].as_u64().unwrap() >= 10, "{a}");
    assert!(a["fk_max_err_mm"].as_f64().unwrap() < 1.0, "{a}");

    // yourdfpy's joint positions against our FK of the take's solved poses: the best-matching pose of the take
    // for each sample (the stamps are the suit clock on host time, the take's the receive time).
    let t = Take::open(&take).unwrap();
    let (skel, all) = take_positions(&t);
    let samples = a["samples"].as_array().unwrap();
    assert!(!samples.is_empty());
    let mut worst = 0.0f32;
    for s in samples {
        let pos = s["positions"].as_object().unwrap();
        let got: Vec<(usize, Vec3)> = pos
            .iter()
            .map(|(k, v)| {
                let bone = k.strip_prefix("ana/").unwrap();
                let j = skel.index_of(bone).unwrap_or_else(|| panic!("{bone}"));
                let v: Vec<f32> = v
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                (j, Vec3::new(v[0], v[1], v[2]))
            })
            .collect();
        assert!(got.len() >= 40, "{} links", got.len());
        let best = all
            .iter()
            .map(|p| {
                got.iter()
                    .map(|(j, g)| (p[*j] - *g).length())
                    .fold(0.0f32, f32::max)
            })
            .fold(f32::MAX, f32::min);
        worst = worst.max(best);
    }
    eprintln!(
        "yourdfpy FK vs the take's solved joints: max {:.4} mm over {} samples",
        worst * 1000.0,
        samples.len()
    );
    assert!(worst < 1e-3, "{} mm", worst * 1000.0);
    check_encoders(a, &t);
    let _ = std::fs::remove_dir_all(d);
}

/// `encoders`: named after the take's suit descriptor (`ana/<bone>_<stage>`, `ana/<bone>_length`, in descriptor
/// order), each message the calibrated channel values of one pose as the solver re-solving the take's suit
/// samples with the take's calibration gives them (the best-matching pose, as the stamps are not the take's).
fn check_encoders(a: &Value, t: &Take) {
    use mocap_solve::solver::{Calibration, Solver, SolverConfig};
    assert!(a["encoders"].as_u64().unwrap() > 100, "{a}");
    assert_eq!(a["encoder_names_constant"], true);
    let suit = &t.devices[0];
    let desc_json = suit.descriptors.last().expect("the suit's descriptor");
    let expected: Vec<String> = desc_json["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| match c["kind"].as_str().unwrap() {
            "linear" => format!("ana/{}_length", c["bone"].as_str().unwrap()),
            _ => format!("ana/{}_{}", c["bone"].as_str().unwrap(), c["stage"]),
        })
        .collect();
    let names: Vec<String> = a["encoder_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names, expected,
        "encoders names vs the descriptor's channels"
    );
    let (desc, samples) =
        mocapd::capture::suit_session(suit.raw.iter().map(|(_, b)| b.as_slice())).unwrap();
    let cal = Calibration::from_json(t.calibration.as_ref().expect("/calibration")).unwrap();
    let mut solver = Solver::new(
        &desc,
        SolverConfig {
            calibration: Some(cal),
            ..SolverConfig::default()
        },
    );
    let index: Vec<usize> = solver.encoder_channels().iter().map(|c| c.0).collect();
    assert_eq!(index.len(), names.len());
    let mut truth: Vec<Vec<f64>> = Vec::new();
    for (k, s) in samples.iter().enumerate() {
        solver.push(k as u64, k as u64 * 4167, 0, s, &mut |p| {
            truth.push(index.iter().map(|&i| p.encoders[i] as f64).collect())
        });
    }
    assert!(truth.len() > 1000, "{} poses re-solved", truth.len());
    let got = a["encoder_positions"].as_array().unwrap();
    assert!(got.len() >= 50, "{} encoders messages kept", got.len());
    let (mut worst, mut spread) = (0.0f64, 0.0f64);
    let first: Vec<f64> = got[0]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for m in got {
        let v: Vec<f64> = m
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(v.len(), names.len());
        assert!(v.iter().all(|x| x.is_finite() && x.abs() <= 10.0), "{v:?}");
        spread = v
            .iter()
            .zip(&first)
            .map(|(a, b)| (a - b).abs())
            .fold(spread, f64::max);
        let best = truth
            .iter()
            .map(|p| {
                p.iter()
                    .zip(&v)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(f64::MAX, f64::min);
        worst = worst.max(best);
    }
    eprintln!(
        "encoders: {} names, {} messages checked against the re-solved take: max error {worst:.3e} (values move by up to {spread:.3})",
        names.len(),
        got.len()
    );
    // The received values move (a performance, not a held pose) and each message is one re-solved pose's.
    assert!(spread > 0.1, "{spread}");
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn two_performers_at_once_are_told_apart_at_their_rates() {
    let _forks = support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = tmp("two");
    let domain = 42;
    // The readers exist before either performer starts, and read until both have enough (60 s at most): no
    // window to miss on a loaded machine.
    let (child, out) = subscriber(&dir, domain, 60.0, "ana,bo", &["--until", "100"]);
    let ana = demo(&d, "ana", domain, &["--ros2-rate", "100"], 10.0);
    let bo = demo(&d, "bo", domain, &["--ros2-rate", "50"], 10.0);
    let r = report(child, out);
    finish(ana);
    finish(bo);
    let mut rates = Vec::new();
    for (p, hz) in [("ana", 100.0), ("bo", 50.0)] {
        let a = &r[p];
        // By the publisher's stamps: a loaded reader that falls behind and catches up reads faster than sent.
        let rate = a["joint_stamp_rate_hz"].as_f64().unwrap();
        let tf = a["tf_stamp_rate_hz"].as_f64().unwrap();
        eprintln!(
            "{p}: joint_states {} at {rate:.1} Hz, /tf {} at {tf:.1} Hz by their stamps (configured {hz}; {:.1} and {:.1} Hz as read)",
            a["joint_states"], a["tf"], a["joint_rate_hz"], a["tf_rate_hz"]
        );
        assert!(a["joint_states"].as_u64().unwrap() >= 100, "{p}: {a}");
        // Never above the configured rate; a loaded machine's Python reader may take fewer.
        assert!(rate > 0.25 * hz && rate < 1.05 * hz, "{p}: {rate} Hz");
        assert!(tf > 5.0 && tf < 1.05 * hz, "{p}: /tf {tf} Hz");
        let names = a["joint_names"].as_array().unwrap();
        assert!(names
            .iter()
            .all(|n| n.as_str().unwrap().starts_with(&format!("{p}/"))));
        let frames = a["frame_names"].as_array().unwrap();
        assert!(frames
            .iter()
            .all(|n| n.as_str().unwrap().starts_with(&format!("{p}/"))));
        assert!(a["description_bytes"].as_u64().unwrap() > 10_000);
        assert!(a["fk_max_err_mm"].as_f64().unwrap() < 1.0, "{a}");
        rates.push(rate);
    }
    // Told apart at their rates: ana's twice bo's.
    assert!(rates[0] > 1.3 * rates[1], "{rates:?}");
}

/// Quaternion components' largest difference, sign-aligned.
fn quat_diff(a: Quat, b: Quat) -> f32 {
    let b = if a.dot(b) < 0.0 { -b } else { b };
    (a - b)
        .to_array()
        .iter()
        .fold(0.0f32, |m, x| m.max(x.abs()))
}

#[test]
fn from_ros2_on_a_second_process_reproduces_the_poses_and_retargets_them() {
    let _forks = support::forks(); // it spawns processes: not while a pty test runs
    let d = tmp("from");
    let (a, b, bvh) = (d.join("a.mcap"), d.join("b.mcap"), d.join("b.bvh"));
    let domain = 43;
    let publisher = demo(&d, "ana", domain, &["--record", a.to_str().unwrap()], 10.0);
    let character =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/characters/RiggedFigure.glb");
    let sub = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--from-ros2", "/mocap/ana", "--ros2-domain", "43"])
        .args(["--seconds", "7", "--record"])
        .arg(&b)
        .arg("--character")
        .arg(&character)
        .arg("--export")
        .arg(&bvh)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = finish(sub);
    finish(publisher);
    assert!(err.contains("retarget: live onto"), "{err}");
    let ta = Take::open(&a).unwrap();
    let tb = Take::open(&b).unwrap();
    assert_eq!(tb.meta.as_ref().unwrap()["performer_name"], "ana");
    assert!(tb.solved.len() > 300, "{} poses received", tb.solved.len());
    // The publisher's stamps are its suit clock plus a fixed offset: find it from one pose in the middle, then
    // every received pose has the publisher's pose at that suit time.
    let mid = &tb.solved[tb.solved.len() / 2];
    let anchor = ta
        .solved
        .iter()
        .min_by(|x, y| {
            let e = |p: &mocapd::recording::PoseRecord| {
                (0..BONES.len())
                    .map(|i| quat_diff(p.rotations[i], mid.rotations[i]))
                    .fold(0.0f32, f32::max)
            };
            e(x).total_cmp(&e(y))
        })
        .unwrap();
    let offset = mid.t_us as i64 - anchor.t_us as i64;
    let (mut worst, mut root_worst, mut matched) = (0.0f32, 0.0f32, 0);
    for p in &tb.solved {
        let Some(q) = ta
            .solved
            .iter()
            .find(|q| (q.t_us as i64 + offset - p.t_us as i64).abs() <= 1)
        else {
            continue;
        };
        matched += 1;
        for i in 0..BONES.len() {
            worst = worst.max(quat_diff(p.rotations[i], q.rotations[i].normalize()));
        }
        root_worst = root_worst.max((p.root - q.root).length());
    }
    eprintln!(
        "from-ros2: {} poses, {matched} matched the publisher's; rotations within {worst:e}, root within {root_worst:e} m",
        tb.solved.len()
    );
    assert!(matched as f32 > 0.9 * tb.solved.len() as f32, "{matched}");
    assert!(worst < 1e-5, "{worst}");
    assert!(root_worst < 1e-5, "{root_worst}");
    // Retargeted: the character's take was exported.
    let text = std::fs::read_to_string(&bvh).unwrap();
    let frames: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("Frames:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap();
    assert!(frames > 300, "{frames} retargeted frames");
}

#[test]
fn the_takes_ros2_channels_decode_with_mcap_ros2_support() {
    let _forks = support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = tmp("take");
    let take = d.join("take.mcap");
    let run = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "3", "--no-sinks", "--record"])
        .arg(&take)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let out = python(
        &dir,
        "mcap_ros2_check.py",
        &[take.to_str().unwrap().to_string()],
    )
    .output()
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = Take::open(&take).unwrap();
    let n = t.solved.len() as u64;
    let js = &r["/mocap/performer/joint_states"];
    let tf = &r["/mocap/performer/tf"];
    assert_eq!(js["schema"], "sensor_msgs/msg/JointState");
    assert_eq!(js["encoding"], "ros2msg");
    assert_eq!(tf["schema"], "tf2_msgs/msg/TFMessage");
    assert_eq!(
        (js["count"].as_u64(), tf["count"].as_u64()),
        (Some(n), Some(n))
    );
    let frames = tf["frames"].as_array().unwrap();
    assert_eq!(frames[0], serde_json::json!(["world", "performer/root"]));
    assert_eq!(
        frames[1],
        serde_json::json!(["performer/root", "performer/Hips"])
    );
    let names: Vec<&str> = js["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    // The decoded positions are the take's solved rotations as Z, Y, X angles, at the same log time.
    for s in js["samples"].as_array().unwrap() {
        let log = s["log_time"].as_u64().unwrap();
        assert_eq!(s["stamp"].as_u64(), Some(log));
        let k = t
            .solved_log_ns
            .iter()
            .position(|&x| x == log)
            .expect("a solved pose at that log time");
        let p = &t.solved[k];
        let pos: Vec<f64> = s["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (name, chunk) in names.chunks(3).zip(pos.chunks(3)) {
            let bone = name[0]
                .strip_prefix("performer/")
                .unwrap()
                .strip_suffix("_rz")
                .unwrap();
            let i = mocap_solve::humanoid::bone_index(bone).unwrap();
            let want = mocapd::ros2::joint_angles(p.rotations[i]);
            for (g, w) in chunk.iter().zip(want) {
                assert!((g - w).abs() < 1e-6, "{bone}: {chunk:?} vs {want:?}");
            }
        }
    }
}

/// A subscriber that joins and never reads, while the suit runs at 1000 Hz: every sample solved and recorded.
#[test]
fn a_stalled_subscriber_costs_a_1000_hz_capture_nothing() {
    let _alone = support::alone(); // a subscriber process while its own pty must hang up
    use mocapd::ros2::sink::{Ros2Config, Ros2Sink};
    use mocapd::sinks::{Sinks, SINK_QUEUE};
    use std::sync::atomic::Ordering;

    let Some(dir) = checkers() else { return };
    let d = tmp("stall");
    let domain = 44;
    let (stalled, stalled_out) = subscriber(&dir, domain, 30.0, "stall", &["--stall"]);
    let mut sinks = Sinks::new();
    let cfg = Ros2Config::new(domain, None, Some("stall"), 1000.0).unwrap();
    let stats = sinks
        .spawn(Ros2Sink::new(cfg, None).unwrap(), SINK_QUEUE)
        .unwrap();
    // Our own reader of the stalled subscriber's discovery, to know it is matched before the suit starts.
    let dp = rustdds::DomainParticipant::new(domain).unwrap();
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while !dp
        .discovered_readers()
        .iter()
        .any(|r| r.subscription_topic_data.topic_name() == "rt/mocap/stall/joint_states")
    {
        assert!(
            std::time::Instant::now() < until,
            "the stalled subscriber was never discovered"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(1));

    // In real time: the suit at 1000 Hz, the sink at 1000 Hz.
    let (report, _) = support::stalled::capture_1000_hz(&mut sinks, true, &d.join("stall.mcap"));
    sinks.finish();
    let (sent, dropped, errors) = (
        stats.sent.load(Ordering::Relaxed),
        stats.dropped.load(Ordering::Relaxed),
        stats.errors.load(Ordering::Relaxed),
    );
    eprintln!(
        "1000 Hz with a stalled subscriber: {} samples, lost {}, recorder drops {}; ros2 sent {sent} dropped {dropped} errors {errors}",
        report.samples, report.lost_samples, report.recorder_drops
    );
    assert!(sent > 0, "the sink published");
    drop(dp);
    let mut c = stalled;
    let _ = c.kill();
    let _ = c.wait();
    drop(stalled_out);
}
