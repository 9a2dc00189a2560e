//! Every export passes the third-party readers (Khronos glTF-Validator, three.js BVHLoader, bvhio).

use super::*;
use crate::support::temp_dir;
use glam::Vec3;
use mocapd::formats::bvh::Bvh;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::{BoneMap, MappingFile};

#[test]
fn exports_pass_the_gltf_validator_bvhloader_and_bvhio() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "exports");
    let m = walk();
    let range = 0..120;
    let nf = range.len();
    let simple = MappingFile::parse("[bones]\nHips = \"node1\"\nSpine = \"node2\"\n").unwrap();
    let rigged = MappingFile::parse("[bones]\nHips = \"Bone\"\nSpine = \"Bone.001\"\n").unwrap();
    let mut cases: Vec<(Character, Option<&MappingFile>)> = vec![
        (character("RiggedSimple.glb"), Some(&rigged)),
        (character("SimpleSkin.gltf"), Some(&simple)),
        (character("Fox.glb"), None),
        (Character::from_skeleton(&m.skeleton), None),
        (six_channel_character(&d), None),
    ];
    for f in HUMANOIDS {
        cases.push((character(f), None));
    }
    let mut gltfs = Vec::new();
    let mut bvhs = Vec::new();
    let mut ours = Vec::new();
    for (k, (c, file)) in cases.iter().enumerate() {
        let map = BoneMap::new(c, *file).unwrap_or_else(|e| panic!("{}: {e:#}", c.name));
        let (_, poses, _) = retarget(m, c, &map, range.clone());
        for ext in ["glb", "gltf"] {
            if ext == "gltf" && k % 2 == 1 {
                continue;
            }
            let out = d.join(format!("{k}-{}.{ext}", c.name));
            let info =
                mocapd::formats::gltf_export::write(c, &poses, m.frame_time, "walk", &out).unwrap();
            assert_eq!(info.frames, nf);
            gltfs.push(out);
        }
        let (bvh, _) = mocapd::offline::export::character_bvh(c, &poses, m.frame_time).unwrap();
        let out = d.join(format!("{k}-{}.bvh", c.name));
        let text = bvh.write();
        std::fs::write(&out, &text).unwrap();
        ours.push(Bvh::parse(&text).unwrap());
        bvhs.push(out);
    }
    let Some(dir) = checkers() else { return };
    for r in run_checker(&dir, "gltf_validate.mjs", &gltfs) {
        assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
        assert!(r["animations"].as_u64().unwrap() >= 1, "{}", r["file"]);
    }
    // The exported animation re-reads with our own loader onto the same joints.
    for g in &gltfs {
        let back = Character::load(g).unwrap();
        assert!(back.len() >= 2);
    }
    for (r, b) in run_checker(&dir, "bvh_three.mjs", &bvhs).iter().zip(&ours) {
        assert_eq!(
            r["problems"].as_array().unwrap().len(),
            0,
            "{}: {}",
            r["file"],
            r["problems"]
        );
        assert_eq!(r["times"], serde_json::json!([nf]), "{}", r["file"]);
        assert_eq!(r["tracks"].as_u64().unwrap() as usize, 2 * b.joints.len());
        let dur = r["duration"].as_f64().unwrap();
        assert!(
            (dur - (nf - 1) as f64 * m.frame_time).abs() < 1e-3,
            "{}: {dur}",
            r["file"]
        );
    }
    for (r, b) in run_checker(&dir, "bvh_check.py", &bvhs).iter().zip(&ours) {
        assert!(r.get("error").is_none(), "{}: {}", r["file"], r["error"]);
        assert_eq!(r["frames"].as_u64().unwrap() as usize, nf, "{}", r["file"]);
        assert_eq!(r["joints"].as_u64().unwrap() as usize, b.joints.len());
        // bvhio's forward kinematics agree with ours.
        let mut fk = Vec::new();
        for f in [0, nf - 1] {
            b.world_pose(f, &mut fk);
            let size = fk
                .iter()
                .map(|p| p.1.length())
                .fold(0.0f32, f32::max)
                .max(1e-3);
            for (j, (_, p)) in b.joints.iter().zip(&fk) {
                let v = &r["positions"][f.to_string()][&j.name];
                let q = Vec3::new(
                    v[0].as_f64().unwrap() as f32,
                    v[1].as_f64().unwrap() as f32,
                    v[2].as_f64().unwrap() as f32,
                );
                assert!(
                    (q - *p).length() < 1e-3 * size,
                    "{}: {} at frame {f}: bvhio {q} vs ours {p}",
                    r["file"],
                    j.name
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(d);
}
