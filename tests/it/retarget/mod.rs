//! Retargeting onto characters: every shared character loads and maps (the Fox maps what maps), the
//! performer's own skeleton round-trips within 1e-4 rad, A-poses land on the T-pose, feet plant, mapping files
//! override, and every export passes third-party readers (Khronos glTF-Validator, three.js BVHLoader, bvhio).

use glam::{Quat, Vec3};
use mocap_solve::humanoid::bone_index;
use mocapd::formats::bvh::Bvh;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::BoneMap;
use mocapd::retarget::motion::{self, HumanoidMotion};
use mocapd::retarget::{CharacterPose, RetargetInput, Retargeter};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::support::six_channel;

mod commands;
mod exports;
mod mapping;
mod pose;

const CHARACTERS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/characters");
const MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
const HUMANOIDS: [&str; 3] = [
    "RiggedFigure.glb",
    "CesiumMan.glb",
    "quaternius_modular_women_Soldier.glb",
];

fn character(file: &str) -> Character {
    Character::load(&Path::new(CHARACTERS).join(file)).unwrap_or_else(|e| panic!("{file}: {e:#}"))
}

/// The CMU walk as humanoid motion (read once per test binary).
fn walk() -> &'static HumanoidMotion {
    static W: OnceLock<HumanoidMotion> = OnceLock::new();
    W.get_or_init(|| {
        let p = format!("{MOTION}/cmu_max_131_01_mj_walk.bvh");
        let bvh = Bvh::from_path(Path::new(&p)).expect("clip");
        motion::from_bvh(&bvh, "walk", motion::Hinges::default()).expect("motion")
    })
}

/// Frames `range` of a motion as (root, local rotations).
fn frames(m: &HumanoidMotion, range: std::ops::Range<usize>) -> Vec<(Vec3, [Quat; 55])> {
    range
        .map(|f| {
            let mut l = [Quat::IDENTITY; 55];
            m.local(f, &mut l);
            (m.root[f], l)
        })
        .collect()
}

fn retarget(
    m: &HumanoidMotion,
    c: &Character,
    map: &BoneMap,
    range: std::ops::Range<usize>,
) -> (
    Retargeter,
    Vec<CharacterPose>,
    Vec<mocapd::retarget::IkGoals>,
) {
    let mut r = Retargeter::new(&m.skeleton, c, map).expect("retargeter");
    let mut poses = Vec::new();
    let mut goals = Vec::new();
    for (root, local) in frames(m, range) {
        let mut p = CharacterPose {
            local: Vec::new(),
            translated_joint: 0,
            translation: Vec3::ZERO,
        };
        let input = RetargetInput {
            root,
            local: &local,
            feet: None,
            dt: m.frame_time as f32,
        };
        r.step(&input, &mut p, None);
        goals.push(*r.goals());
        poses.push(p);
    }
    (r, poses, goals)
}

fn joint<'a>(c: &'a Character, map: &BoneMap, bone: &str) -> Option<&'a str> {
    map.bones[bone_index(bone).expect("bone")].map(|j| c.joints[j].name.as_str())
}

/// A BVH character with six channels per joint and `_L`/`_R` names (the convention of the non-commercial Bandai
/// Namco clips, which are not in the repository): the CMU walk rewritten in code, 30 fps, written to `dir`.
fn six_channel_character(dir: &Path) -> Character {
    let cmu = Bvh::from_path(&Path::new(MOTION).join("cmu_max_131_01_mj_walk.bvh")).unwrap();
    let (text, _) = six_channel::bandai_style(&cmu, six_channel::CMU_TO_CM, 4);
    let path = dir.join("six_channel_walk.bvh");
    std::fs::write(&path, text).unwrap();
    Character::load(&path).unwrap()
}

/// Where `.ci/install-checkers` put the checkers, or `None` when `MOCAPD_SKIP_CHECKERS=1`.
fn checkers() -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("third-party glTF/BVH checkers skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    let installed = dir.join("py/bvhio").is_dir()
        && dir.join("node/node_modules/gltf-validator").is_dir()
        && dir.join("node/node_modules/three").is_dir();
    assert!(
        installed,
        "third-party glTF/BVH checkers are not installed in {}: run .ci/install-checkers \
         (or set MOCAPD_SKIP_CHECKERS=1 to skip them)",
        dir.display()
    );
    Some(dir)
}

fn run_checker(dir: &Path, script: &str, files: &[PathBuf]) -> Vec<Value> {
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers");
    let mut cmd = if script.ends_with(".py") {
        let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
        let mut cmd = Command::new(python);
        cmd.env("PYTHONPATH", dir.join("py"));
        cmd
    } else {
        let mut cmd = Command::new("node");
        cmd.env("MOCAPD_CHECKERS", dir);
        cmd
    };
    let out = cmd
        .arg(scripts.join(script))
        .args(files)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    assert!(
        out.status.success(),
        "{script} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{script} printed bad JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    let a = v.as_array().expect("a report per file").clone();
    assert_eq!(a.len(), files.len());
    a
}
