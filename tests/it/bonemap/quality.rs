//! Every humanoid and both VRMs walk with planted feet within the quality limits, checked by the third-party readers.

use super::vrm::soldier_vrm;
use super::*;
use crate::support::temp_dir;
use glam::Vec3;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::BoneMap;
use mocapd::retarget::{CharacterIk, CharacterPose, QualityMeter, QualityReport, Retargeter};
use serde_json::Value;
use std::path::Path;
use std::path::PathBuf;
use std::process::Command;

/// A walk to retarget: the performer skeleton, frames (root, local rotations), the suit's foot switches.
struct Walk {
    name: &'static str,
    skeleton: mocap_solve::skeleton::Skeleton,
    frames: Vec<(Vec3, [glam::Quat; 55])>,
    feet: Option<Vec<u8>>,
    dt: f64,
}

/// The CMU walk clip, and the bundled EXO-1 walk take re-solved from its bytes with its foot switches.
fn walks() -> &'static [Walk] {
    static W: std::sync::OnceLock<Vec<Walk>> = std::sync::OnceLock::new();
    W.get_or_init(|| {
        let bvh = mocapd::formats::bvh::Bvh::from_path(Path::new(&format!(
            "{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh"
        )))
        .unwrap();
        let m = mocapd::retarget::motion::from_bvh(
            &bvh,
            "walk",
            mocapd::retarget::motion::Hinges::default(),
        )
        .unwrap();
        let mut l = [glam::Quat::IDENTITY; 55];
        let frames = (0..m.frames())
            .map(|f| {
                m.local(f, &mut l);
                (m.root[f], l)
            })
            .collect();
        let clip = Walk {
            name: "CMU walk",
            skeleton: m.skeleton.clone(),
            frames,
            feet: None,
            dt: m.frame_time,
        };
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/exo1-walk.mcap");
        let take = mocapd::recording::Take::open(&path).unwrap();
        let r = mocapd::offline::resolve(&take, None).unwrap();
        let rate = 240.0;
        let frames = mocapd::offline::take_frames(&r, rate).unwrap();
        let feet = mocapd::offline::feet_of(&frames);
        assert!(feet.is_some(), "the take has foot switches");
        let frames = frames.iter().map(|f| (f.root, f.local)).collect();
        let take = Walk {
            name: "exo1-walk take",
            skeleton: r.skeleton.unwrap(),
            frames,
            feet,
            dt: 1.0 / rate,
        };
        vec![clip, take]
    })
}

/// A walk retargeted onto a character through the IK stage, measured.
fn walk_onto(w: &Walk, c: &Character) -> (QualityReport, Vec<CharacterPose>) {
    let map = BoneMap::new(c, None).unwrap();
    let mut r = Retargeter::new(&w.skeleton, c, &map).unwrap();
    let mut ik = CharacterIk::new(&r);
    let mut meter = QualityMeter::new(&r, w.frames.len());
    let mut poses = Vec::new();
    let frames = w
        .frames
        .iter()
        .enumerate()
        .map(|(f, (root, local))| (*root, *local, w.feet.as_ref().map(|b| b[f])));
    mocapd::retarget::retarget_clip(
        &mut r,
        frames,
        w.dt as f32,
        Some(&mut ik),
        Some(&mut meter),
        |p| poses.push(p),
    );
    (meter.report(Some(ik.stats())), poses)
}

/// Where `.ci/install-checkers` put the checkers, or `None` when `MOCAPD_SKIP_CHECKERS=1`.
fn checkers() -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("glTF-Validator skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    assert!(
        dir.join("node/node_modules/gltf-validator").is_dir(),
        "glTF-Validator is not installed in {}: run .ci/install-checkers (or set MOCAPD_SKIP_CHECKERS=1)",
        dir.display()
    );
    Some(dir)
}

fn validate(files: &[PathBuf]) -> Option<Vec<Value>> {
    let dir = checkers()?;
    let out = Command::new("node")
        .env("MOCAPD_CHECKERS", &dir)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/gltf_validate.mjs"))
        .args(files)
        .output()
        .expect("node");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    Some(v.as_array().unwrap().clone())
}

#[test]
fn every_humanoid_and_both_vrms_walk_with_planted_feet_within_the_limits() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "quality");
    let mut cases: Vec<(String, PathBuf)> = [
        "RiggedFigure.glb",
        "CesiumMan.glb",
        "quaternius_modular_women_Soldier.glb",
    ]
    .iter()
    .map(|f| {
        (
            f.to_string(),
            PathBuf::from(format!("{DATA}/characters/{f}")),
        )
    })
    .collect();
    for v in [0, 1] {
        cases.push((
            format!("Soldier as VRM {}", if v == 0 { "0.x" } else { "1.0" }),
            soldier_vrm(v, &d),
        ));
    }
    let mut files = Vec::new();
    let mut summary = Vec::new();
    for (what, path) in &cases {
        let c = load(path.to_str().unwrap());
        let map = BoneMap::new(&c, None).unwrap();
        assert!(
            map.missing_core().is_empty(),
            "{what}: {}",
            map.report(&c).to_text()
        );
        for w in walks() {
            let (q, poses) = walk_onto(w, &c);
            let ours = &q.character_quality;
            let planted: usize = q.planted_frames.iter().sum();
            summary.push(format!(
                "{:<15} onto {what:<37} {planted:>4} foot-frames planted in {:>4} frames; skate mean {:.3} p95 {:.2} max {:.2} mm/s; violations {} of {}",
                w.name,
                q.frames,
                ours.foot_skate_mm_s.mean,
                ours.foot_skate_mm_s.p95,
                ours.foot_skate_mm_s.max,
                ours.limit_violations,
                ours.joint_frames_checked
            ));
            let what = format!("{} onto {what}", w.name);
            assert!(
                planted as f32 >= 0.3 * q.frames as f32,
                "{what}: {planted} planted frames"
            );
            assert!(ours.foot_skate_mm_s.mean <= 2.0, "{what}: {}", q.to_text());
            assert!(ours.foot_skate_mm_s.max <= 50.0, "{what}: {}", q.to_text());
            assert_eq!(ours.limit_violations, 0, "{what}: {}", q.to_text());
            let ext = if path.extension().unwrap() == "vrm" {
                "vrm"
            } else {
                "glb"
            };
            let out = d.join(format!("{}.{ext}", files.len()));
            mocapd::formats::gltf_export::write(&c, &poses, w.dt, "walk", &out).unwrap();
            files.push(out);
        }
    }
    eprintln!("{}", summary.join("\n"));
    if let Some(reports) = validate(&files) {
        for r in reports {
            assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
            assert!(r["animations"].as_u64().unwrap() >= 1, "{}", r["file"]);
        }
    }
    let _ = std::fs::remove_dir_all(d);
}
