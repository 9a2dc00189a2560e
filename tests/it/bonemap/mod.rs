//! Bone mapping (issue 12): the structure alone maps every shared humanoid as the names do, names map across
//! rig conventions with helper joints in the way, VRM files map from their extensions, and a mapping that
//! misses core bones is an error unless `--partial`.

use mocapd::formats::character::Character;
use std::path::Path;

mod names;
mod partial;
mod quality;
mod structure;
mod template;
mod vrm;

fn load(path: &str) -> Character {
    Character::load(Path::new(path)).unwrap_or_else(|e| panic!("{path}: {e:#}"))
}

fn renamed(c: &Character) -> Character {
    let mut r = c.clone();
    for (i, j) in r.joints.iter_mut().enumerate() {
        j.name = format!("joint_{i:03}");
    }
    r
}

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
const MOTION_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
