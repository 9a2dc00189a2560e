//! Hostile calibration JSON, bone map TOML and Leap JSON, and missing files and directories.

use super::*;
use std::path::PathBuf;

fn hostile_json() -> Vec<(String, Vec<u8>)> {
    vec![
        ("empty".into(), vec![]),
        ("truncated".into(), br#"{"zeros":[1.0,2.0"#.to_vec()),
        ("wrong type".into(), b"[]".to_vec()),
        ("non-UTF-8".into(), b"{\"zeros\xff\":[]}".to_vec()),
        ("nested 100000 deep".into(), {
            let mut s = "[".repeat(100_000);
            s.push_str(&"]".repeat(100_000));
            s.into_bytes()
        }),
        (
            "number 1e999".into(),
            br#"{"zeros":[1e999],"gloves":[]}"#.to_vec(),
        ),
        ("NaN literal".into(), br#"{"zeros":[NaN]}"#.to_vec()),
    ]
}

#[test]
fn hostile_calibrations_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let take = small_take().to_str().unwrap().to_owned();
    let mut cases = hostile_json();
    let good = std::fs::read_to_string(write_calibration()).unwrap();
    cases.push((
        "cut in half".into(),
        good.as_bytes()[..good.len() / 2].to_vec(),
    ));
    // Parses, but holds values no suit or glove can have.
    for (what, from, to) in [
        ("spine -1e30 m", "\"spine\":", "\"spine\":-1e30,\"x\":"),
        (
            "zero leg lengths",
            "\"upper_leg\":[",
            "\"upper_leg\":[0,0],\"x\":[",
        ),
        ("a million zeros", "\"zeros\":[", "\"zeros\":[REPEAT"),
        (
            "glove with 100000 sensors",
            "\"open\":[",
            "\"open\":[REPEAT",
        ),
        ("glove gain 1e38", "\"gain\":[", "\"gain\":[1e38,"),
    ] {
        let repeat = "0.5,".repeat(if what.contains("million") {
            1_000_000
        } else {
            100_000
        });
        let s = good.replacen(from, &to.replace("REPEAT", &repeat), 1);
        assert_ne!(s, good, "{what}: {from} not in the calibration");
        cases.push((what.into(), s.into_bytes()));
    }
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("calibration{i}.json"), &bytes);
        let cmds = vec![args(&[
            "replay",
            &take,
            "--calibration",
            f.to_str().unwrap(),
        ])];
        problems.extend(expect_error(&format!("calibration {label}"), &f, &cmds));
    }
    report(problems);
}

/// The calibration a replay of the small take finds, as `replay --out` stores it.
fn write_calibration() -> PathBuf {
    let t = mocapd::recording::Take::open(&small_take()).unwrap();
    let r = mocapd::offline::resolve(&t, None).unwrap();
    let c = r.calibration.expect("calibration");
    write(
        "good-calibration.json",
        serde_json::to_string(&c.to_json()).unwrap(),
    )
}

#[test]
fn hostile_bone_maps_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("truncated", b"[bones".to_vec()),
        ("unknown bone", b"[bones]\nLeftArm = \"x\"\n".to_vec()),
        (
            "unknown joint",
            b"[bones]\nLeftUpperArm = \"no such joint\"\n".to_vec(),
        ),
        ("non-UTF-8", b"[bones]\nLeftUpperArm = \"\xff\"\n".to_vec()),
        ("nested arrays 100000 deep", {
            let mut s = "x = ".to_string() + &"[".repeat(100_000);
            s.push_str(&"]".repeat(100_000));
            s.into_bytes()
        }),
        ("nested tables 100000 deep", {
            let mut s = "x = ".to_string() + &"{a=".repeat(100_000);
            s.push('1');
            s.push_str(&"}".repeat(100_000));
            s.into_bytes()
        }),
        (
            "NaN rotation",
            b"[pose]\nrotations = { Hips = [nan, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        (
            "inf rotation",
            b"[pose]\nrotations = { Hips = [inf, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        (
            "zero rotation",
            b"[pose]\nrotations = { Hips = [0.0, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        ("bad rest", b"[pose]\nrest = \"sideways\"\n".to_vec()),
        (
            "binary",
            (0..2048u32)
                .map(|i| (i.wrapping_mul(2_654_435_761) >> 11) as u8)
                .collect(),
        ),
    ];
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("bad{i}.toml"), &bytes);
        let cmds = vec![args(&[
            "retarget",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--character",
            &character("RiggedFigure.glb"),
            "--map",
            f.to_str().unwrap(),
            "--out",
            &out("m.glb"),
        ])];
        problems.extend(expect_error(&format!("bone map {label}"), &f, &cmds));
    }
    report(problems);
}

#[test]
fn hostile_leap_recordings_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut cases = hostile_json();
    let good = std::fs::read_to_string(motion("hand/leap_pinch-57fps.json")).unwrap();
    cases.push((
        "cut in half".into(),
        good.as_bytes()[..good.len() / 2].to_vec(),
    ));
    cases.push((
        "no frames".into(),
        br#"{"metadata":{},"frames":[]}"#.to_vec(),
    ));
    cases.push((
        "frames not an array".into(),
        br#"{"frames":{"a":1}}"#.to_vec(),
    ));
    cases.push((
        "one header row only".into(),
        br#"{"frames":[["timestamp",{"hands":["id"]},{"pointables":["id"]}]]}"#.to_vec(),
    ));
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("leap{i}.json"), &bytes);
        let cmds = vec![args(&[
            "synth",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--seconds",
            "0.2",
            "--left-hand",
            f.to_str().unwrap(),
            "--glove",
            "cyberglove22",
            "--out",
            &out("l.mcap"),
        ])];
        problems.extend(expect_error(&format!("Leap {label}"), &f, &cmds));
    }
    report(problems);
}

/// A missing file and a directory are one-line errors too.
#[test]
fn missing_files_and_directories_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let missing = dir().join("missing.bvh");
    let mut problems = expect_error("missing BVH", &missing, &bvh_commands(&missing));
    let d = dir().join("adir.mcap");
    std::fs::create_dir_all(&d).unwrap();
    problems.extend(expect_error("directory as a take", &d, &take_commands(&d)));
    report(problems);
}
