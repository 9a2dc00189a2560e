//! The command line as a user runs it: synth → replay → export → eval on real clips and on the bundled
//! recordings, including a take that lost samples on the way.

use crate::support::temp_dir;
use mocapd::formats::bvh::Bvh;
use mocapd::recording::Take;
use std::path::{Path, PathBuf};
use std::process::Command;

const MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
const RECORDINGS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings");

fn mocapd(args: &[&str]) -> (String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .output()
        .expect("run mocapd");
    let (o, e) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "mocapd {args:?} failed: {e}");
    (o, e)
}

fn p(x: &Path) -> &str {
    x.to_str().unwrap()
}

fn eval_json(take: &Path) -> serde_json::Value {
    let (o, _) = mocapd(&["eval", p(take), "--json"]);
    serde_json::from_str(&o).expect("eval --json prints JSON")
}

fn assert_three_stage_bones(r: &serde_json::Value, what: &str) {
    for b in r["bones"].as_array().unwrap() {
        if b["stages"] == 3 {
            let (m, p95) = (
                b["error_deg"]["mean"].as_f64().unwrap(),
                b["error_deg"]["p95"].as_f64().unwrap(),
            );
            assert!(
                m <= 0.5 && p95 <= 1.5,
                "{what}: {} mean {m} p95 {p95}",
                b["bone"]
            );
        }
    }
}

#[test]
fn synth_replay_export_eval() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("cli", "chain");
    let take = d.join("jj.mcap");
    let bvh_out = d.join("jj.bvh");
    mocapd(&[
        "synth",
        &format!("{MOTION}/cmu_max_jumping_jacks.bvh"),
        "--out",
        p(&take),
        "--rate",
        "240",
        "--seed",
        "3",
    ]);
    let (_, e) = mocapd(&["replay", p(&take), "--export", p(&bvh_out)]);
    assert!(e.contains("decode errors 0"), "{e}");
    let t = Take::open(&take).unwrap();
    let bvh = Bvh::from_path(&bvh_out).unwrap();
    // Uniform timeline at the take's rate, one frame per sample.
    assert_eq!(bvh.num_frames(), t.truth.len());
    assert!((bvh.frame_time - 1.0 / 240.0).abs() < 1e-9);
    assert_eq!(bvh.joints[0].name, "Hips");
    assert_eq!(bvh.joints[0].offset, glam::Vec3::ZERO);
    assert!(bvh.joints.iter().any(|j| j.name == "LeftUpperArm"));
    // The exported motion is the solved motion: the left forearm's world direction matches the truth.
    let r = eval_json(&take);
    assert_three_stage_bones(&r, "jumping jacks");
    assert!(r["samples"].as_u64().unwrap() > 900);
    // `export` on a take without recorded poses re-solves it and gives the same file.
    let bvh2 = d.join("jj2.bvh");
    mocapd(&["export", p(&take), "--out", p(&bvh2)]);
    assert_eq!(
        std::fs::read_to_string(&bvh_out).unwrap(),
        std::fs::read_to_string(&bvh2).unwrap()
    );
    // Replay --out writes a take with solved poses; export then uses those.
    let solved = d.join("jj-solved.mcap");
    mocapd(&["replay", p(&take), "--out", p(&solved)]);
    let ts = Take::open(&solved).unwrap();
    assert_eq!(ts.solved.len(), t.truth.len());
    assert!(ts.calibration.is_some() && ts.skeleton.is_some());
    let bvh3 = d.join("jj3.bvh");
    mocapd(&["export", p(&solved), "--out", p(&bvh3)]);
    assert_eq!(Bvh::from_path(&bvh3).unwrap().num_frames(), t.truth.len());
}

#[test]
fn lost_samples_are_filled_on_the_timeline() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("cli", "lost");
    let bvh = Bvh::from_path(Path::new(&format!("{MOTION}/cmu_max_131_01_mj_walk.bvh"))).unwrap();
    let mut s = mocapd::offline::synth::synthesize(
        &bvh,
        "walk",
        &mocapd::offline::synth::SynthOptions {
            seconds: Some(4.0),
            ..Default::default()
        },
    )
    .unwrap();
    let samples_before = s.truth.len();
    // Drop every 37th SAMPLE frame after the hold, and a run of 20 (a USB hiccup).
    let mut k = 0;
    s.chunks.retain(|(_, b)| {
        let is_sample = b.len() > 60;
        if is_sample {
            k += 1;
        }
        !(is_sample && k > 500 && (k % 37 == 0 || (700..720).contains(&k)))
    });
    let take = d.join("lossy.mcap");
    mocapd::offline::synth::write_take(&s, &take, "test").unwrap();
    let out = d.join("lossy.bvh");
    let (_, e) = mocapd(&["replay", p(&take), "--export", p(&out)]);
    assert!(
        !e.contains("lost samples 0,"),
        "the replay should report lost samples: {e}"
    );
    let b = Bvh::from_path(&out).unwrap();
    assert_eq!(
        b.num_frames(),
        samples_before,
        "every sample period has a frame: motion keeps its speed"
    );
    let r = eval_json(&take);
    assert_three_stage_bones(&r, "lossy walk");
}

#[test]
fn bundled_recordings_replay_to_their_truth() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    for name in ["exo1-walk", "exo1-hop", "exo1-wave"] {
        let take = PathBuf::from(format!("{RECORDINGS}/{name}.mcap"));
        let t = Take::open(&take).unwrap();
        assert!(
            !t.truth.is_empty() && t.devices[0].raw.len() > 2000,
            "{name}"
        );
        let r = eval_json(&take);
        assert_three_stage_bones(&r, name);
        if name == "exo1-walk" {
            let root = &r["root"];
            assert!(
                root["rms_pct_of_distance"].as_f64().unwrap() <= 5.0,
                "{name}: {root}"
            );
        }
    }
}

#[test]
fn bad_input_gives_one_line_errors() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("cli", "bad");
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    for args in [
        vec!["replay", p(&junk)],
        vec!["eval", p(&junk)],
        vec!["synth", p(&junk), "--out", "/dev/null"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} should fail");
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(e.trim().lines().count(), 1, "{args:?}: one line, got {e}");
        assert!(e.contains("junk.mcap"), "{args:?}: names the file: {e}");
    }
}

#[test]
fn synth_with_gloves_then_eval_reports_every_finger() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("cli", "gloves");
    let take = d.join("g.mcap");
    let hand = format!("{MOTION}/hand");
    mocapd(&[
        "synth",
        &format!("{MOTION}/cmu_max_131_01_mj_walk.bvh"),
        "--seconds",
        "4",
        "--left-hand",
        &format!("{hand}/leap_grab.json"),
        "--right-hand",
        &format!("{hand}/leap_HandSplay-110fps.json"),
        "--glove",
        "opengloves",
        "--out",
        p(&take),
    ]);
    let t = Take::open(&take).unwrap();
    let names: Vec<&str> = t.devices.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(names, ["exo", "glove-left", "glove-right"]);
    assert!(!t.hand_truth.is_empty());
    let r = eval_json(&take);
    let hands = r["hands"].as_array().expect("hands in eval --json");
    assert_eq!(hands.len(), 2);
    for h in hands {
        assert_eq!(h["model"], "opengloves");
        let fingers: Vec<&str> = h["fingers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["finger"].as_str().unwrap())
            .collect();
        assert_eq!(fingers, ["Thumb", "Index", "Middle", "Ring", "Little"]);
        let mean = h["measured_flexion_deg"]["mean"].as_f64().unwrap();
        let p95 = h["measured_flexion_deg"]["p95"].as_f64().unwrap();
        assert!(mean <= 3.0 && p95 <= 8.0, "{h}");
    }
    let (text, _) = mocapd(&["eval", p(&take)]);
    assert!(
        text.contains("glove-left (left, opengloves)") && text.contains("Little"),
        "{text}"
    );
    // Gloves without hand clips, or hands without a model: one-line errors.
    for args in [
        vec!["synth", "x.bvh", "--glove", "5dt14", "--out", "/dev/null"],
        vec![
            "synth",
            "x.bvh",
            "--left-hand",
            "l.json",
            "--out",
            "/dev/null",
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(e.trim().lines().count(), 1, "{args:?}: {e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn progress_bars_stay_off_pipes() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
                                          // stderr is a pipe here, not a terminal: indicatif hides the bars, so scripts see only the summaries.
    let d = temp_dir("cli", "progress");
    let take = format!("{RECORDINGS}/exo1-walk.mcap");
    let bvh = d.join("walk.bvh");
    let (o, e) = mocapd(&["replay", &take, "--export", p(&bvh)]);
    assert!(o.is_empty(), "replay wrote to stdout: {o}");
    assert!(!e.contains('\r') && !e.contains("solving ["), "{e:?}");
    assert_eq!(e.lines().count(), 2, "the take's and the BVH's lines: {e}");
    let (o, e) = mocapd(&["export", &take, "--out", p(&d.join("e.bvh"))]);
    assert!(o.is_empty(), "export wrote to stdout: {o}");
    assert!(!e.contains('\r') && !e.contains("solving ["), "{e:?}");
    let _ = std::fs::remove_dir_all(d);
}
