//! The `retarget`, `replay` and `run` commands write characters' motion that passes the checkers.

use super::*;
use crate::support::temp_dir;
use mocapd::formats::bvh::Bvh;
use mocapd::formats::character::Character;
use mocapd::recording::Take;
use std::path::{Path, PathBuf};
use std::process::Command;

#[test]
fn retarget_command_writes_glb_and_bvh_and_prints_the_report() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "cli");
    let clip = format!("{MOTION}/cmu_max_jumping_jacks.bvh");
    let figure = format!("{CHARACTERS}/RiggedFigure.glb");
    let map = d.join("map.toml");
    std::fs::write(&map, "[bones]\nLeftToes = \"\"\n").unwrap();
    for out in [d.join("jj.glb"), d.join("jj.bvh")] {
        let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["retarget", &clip, "--character", &figure, "--out"])
            .arg(&out)
            .arg("--map")
            .arg(&map)
            .output()
            .unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        assert!(o.status.success(), "{stderr}");
        assert!(stdout.contains("mapping onto RiggedFigure"), "{stdout}");
        assert!(
            stdout.contains("LeftUpperArm") && stdout.contains("arm_joint_L_1"),
            "{stdout}"
        );
        assert!(
            stdout.contains("unfilled:") && stdout.contains("LeftToes"),
            "{stdout}"
        );
        assert!(stderr.contains("125 frames"), "{stderr}");
    }
    let bvh = Bvh::from_path(&d.join("jj.bvh")).unwrap();
    assert_eq!(bvh.num_frames(), 125);
    assert_eq!(bvh.joints[0].name, "torso_joint_1");
    let back = Character::load(&d.join("jj.glb")).unwrap();
    assert_eq!(back.len(), 19);
    // A wrong output extension is refused before anything is written.
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["retarget", &clip, "--character", &figure, "--out"])
        .arg(d.join("jj.obj"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains(".glb, .gltf, .bvh, .fbx or .vrm"));
    assert!(!d.join("jj.obj").exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn replay_exports_a_take_on_a_character() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "replay");
    let take = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-walk.mcap");
    let out = d.join("walk.glb");
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["replay", take, "--character"])
        .arg(format!("{CHARACTERS}/CesiumMan.glb"))
        .arg("--export")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("mapping onto CesiumMan"));
    let c = Character::load(&out).unwrap();
    let mocapd::formats::character::CharacterSource::Gltf { document, .. } = &c.source else {
        panic!("not glTF")
    };
    let anims = document["animations"].as_array().unwrap();
    assert_eq!(anims.len(), 2, "CesiumMan's own animation plus ours");
    let ours = &anims[1];
    let t = &document["accessors"][ours["samplers"][0]["input"].as_u64().unwrap() as usize];
    let frames = t["count"].as_u64().unwrap();
    assert!(stderr.contains(&format!("{frames} frames")), "{stderr}");
    assert!(frames > 240, "{frames} frames");
    assert_eq!(
        ours["channels"].as_array().unwrap().len(),
        c.len() + 1,
        "a rotation per joint and the root translation"
    );
    let _ = std::fs::remove_dir_all(d);
}

/// `N frames` in a command's stderr line about `out`.
fn frames_written(stderr: &str, out: &Path) -> usize {
    let name = out.display().to_string();
    let line = stderr
        .lines()
        .find(|l| l.starts_with(&format!("{name}: ")) && l.contains(" frames"))
        .unwrap_or_else(|| panic!("no frame count for {name} in:\n{stderr}"));
    line[name.len() + 2..]
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"))
}

fn mocapd(args: &[&std::ffi::OsStr]) -> (String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "mocapd {args:?}: {stderr}");
    (stdout, stderr)
}

#[test]
fn command_exports_through_ik_pass_the_checkers() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
                                          // Every entry point now retargets through the IK stage: `retarget`, `replay --character` and the live
                                          // `demo --character --export`; their files must still pass the validator and the BVH readers.
    let d = temp_dir("retarget", "cli-ik");
    let walk_bvh = format!("{MOTION}/cmu_max_131_01_mj_walk.bvh");
    let take = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-walk.mcap");
    let ch = |f: &str| std::ffi::OsString::from(format!("{CHARACTERS}/{f}"));
    let os = |s: &str| std::ffi::OsString::from(s);
    let mut gltfs = Vec::new();
    let mut bvhs = Vec::new();
    let mut run = |args: Vec<std::ffi::OsString>, out: PathBuf| {
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let (stdout, stderr) = mocapd(&refs);
        let n = frames_written(&stderr, &out);
        let both = format!("{stdout}{stderr}");
        assert!(both.contains("mapping onto "), "{both}");
        assert!(both.contains("retarget quality on"), "{both}");
        assert!(both.contains("two-bone solves"), "{both}");
        if out.extension().unwrap() == "bvh" {
            bvhs.push((out, n));
        } else {
            gltfs.push((out, n));
        }
    };
    for (character, ext) in [
        ("quaternius_modular_women_Soldier.glb", "glb"),
        ("RiggedFigure.glb", "bvh"),
    ] {
        let out = d.join(format!("walk-{ext}.{ext}"));
        run(
            vec![
                os("retarget"),
                os(&walk_bvh),
                os("--character"),
                ch(character),
                os("--out"),
                out.clone().into(),
            ],
            out,
        );
    }
    for (character, ext) in [("CesiumMan.glb", "gltf"), ("RiggedFigure.glb", "bvh")] {
        let out = d.join(format!("replay-{ext}.{ext}"));
        run(
            vec![
                os("replay"),
                os(take),
                os("--character"),
                ch(character),
                os("--export"),
                out.clone().into(),
            ],
            out,
        );
    }
    let out = d.join("demo.glb");
    run(
        vec![
            os("demo"),
            os("--seconds"),
            os("2.5"),
            os("--record"),
            d.join("demo.mcap").into(),
            os("--character"),
            ch("CesiumMan.glb"),
            os("--export"),
            out.clone().into(),
        ],
        out.clone(),
    );
    let back = Character::load(&out).unwrap();
    let mocapd::formats::character::CharacterSource::Gltf { document, .. } = &back.source else {
        panic!("not glTF")
    };
    assert_eq!(document["animations"].as_array().unwrap().len(), 2);
    let Some(dir) = checkers() else { return };
    let files: Vec<PathBuf> = gltfs.iter().map(|g| g.0.clone()).collect();
    for (r, (_, n)) in run_checker(&dir, "gltf_validate.mjs", &files)
        .iter()
        .zip(&gltfs)
    {
        assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
        assert!(r["animations"].as_u64().unwrap() >= 1);
        assert!(*n > 100, "{}: {n} frames", r["file"]);
    }
    let files: Vec<PathBuf> = bvhs.iter().map(|b| b.0.clone()).collect();
    for (r, (_, n)) in run_checker(&dir, "bvh_three.mjs", &files).iter().zip(&bvhs) {
        assert_eq!(
            r["problems"].as_array().unwrap().len(),
            0,
            "{}",
            r["problems"]
        );
        assert_eq!(r["times"], serde_json::json!([n]), "{}", r["file"]);
    }
    for (r, (_, n)) in run_checker(&dir, "bvh_check.py", &files).iter().zip(&bvhs) {
        assert!(r.get("error").is_none(), "{}: {}", r["file"], r["error"]);
        assert_eq!(r["frames"].as_u64().unwrap() as usize, *n, "{}", r["file"]);
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn run_retargets_a_live_suit_onto_a_character() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
                                          // A virtual suit (the bundled walk's bytes, in real time) on a pseudo-terminal; `mocapd run` opens the
                                          // other end by its path, retargets every pose live and writes the character take at the end.
    use crate::support::suit::{pty_pair, VirtualSuit};
    use mocap_drivers::exo1::EmulatorConfig;
    use mocap_drivers::SerialTransport;
    let d = temp_dir("retarget", "run");
    let take = Take::open(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/recordings/exo1-walk.mcap"
    )))
    .unwrap();
    let dev = take.devices.iter().find(|d| d.name == "exo").unwrap();
    let (descriptor, samples) =
        mocapd::capture::suit_session(dev.raw.iter().map(|(_, b)| b.as_slice())).unwrap();
    let (suit, port) = pty_pair();
    let path = serialport::SerialPort::name(&port).expect("pty path");
    let cfg = EmulatorConfig {
        descriptor,
        realtime: true,
        ..EmulatorConfig::default()
    };
    let emulator = VirtualSuit::spawn(SerialTransport::from_tty(suit), samples, false, cfg);
    let out = d.join("live.bvh");
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args([
            "run",
            "--exo",
            &path,
            "--seconds",
            "2.5",
            "--quiet",
            "--character",
        ])
        .arg(format!("{CHARACTERS}/RiggedFigure.glb"))
        .arg("--export")
        .arg(&out)
        .output()
        .unwrap();
    let _ = emulator.finish_with_transport();
    drop(port);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    // --quiet: no mapping report or figures, only the take.
    assert!(!stderr.contains("retarget quality"), "{stderr}");
    let bvh = Bvh::from_path(&out).unwrap();
    assert!(bvh.num_frames() > 240, "{} frames", bvh.num_frames());
    assert_eq!(bvh.joints[0].name, "torso_joint_1");
    let _ = std::fs::remove_dir_all(d);
}
