//! VRM files map from their extensions; the Soldier as VRM 0.x and 1.0.

use super::*;
use crate::support::temp_dir;
use glam::Vec3;
use mocap_solve::humanoid::BONES;
use mocapd::retarget::bonemap::{BoneMap, MappedBy};
use serde_json::{json, Value};
use std::path::Path;
use std::path::PathBuf;
use std::process::Command;

fn glb_split(b: &[u8]) -> (Value, Vec<u8>) {
    let jl = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let json: Value = serde_json::from_slice(&b[20..20 + jl]).unwrap();
    let rest = &b[20 + jl..];
    let bl = u32::from_le_bytes(rest[0..4].try_into().unwrap()) as usize;
    (json, rest[8..8 + bl].to_vec())
}

fn glb_join(json: &Value, bin: &[u8]) -> Vec<u8> {
    let mut j = serde_json::to_vec(json).unwrap();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut bin = bin.to_vec();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut v = Vec::new();
    v.extend_from_slice(b"glTF");
    v.extend_from_slice(&2u32.to_le_bytes());
    v.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    v.extend_from_slice(&(j.len() as u32).to_le_bytes());
    v.extend_from_slice(b"JSON");
    v.extend_from_slice(&j);
    v.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    v.extend_from_slice(b"BIN\0");
    v.extend_from_slice(&bin);
    v
}

/// The CC0 Quaternius Soldier as a VRM file (`version` 0: the `VRM` extension, facing -Z as VRM 0.x
/// models do; 1: `VRMC_vrm`): every node renamed `n<index>` so that only the extension can map it.
pub(super) fn soldier_vrm(version: u32, dir: &Path) -> PathBuf {
    let path = format!("{}/characters/quaternius_modular_women_Soldier.glb", DATA);
    let c = load(&path);
    let named = BoneMap::new(&c, None).unwrap();
    let (mut json, bin) = glb_split(&std::fs::read(&path).unwrap());
    for (i, n) in json["nodes"].as_array_mut().unwrap().iter_mut().enumerate() {
        n["name"] = json!(format!("n{i}"));
    }
    let lower = |b: &str| {
        let mut s = b.to_string();
        s[..1].make_ascii_lowercase();
        s
    };
    let bones: Vec<(String, usize)> = (0..55)
        .filter_map(|b| {
            let node = c.joints[named.bones[b]?].node.unwrap();
            let mut name = lower(BONES[b]);
            if version == 1 {
                for (from, to) in [
                    ("ThumbProximal", "ThumbMetacarpal"),
                    ("ThumbIntermediate", "ThumbProximal"),
                ] {
                    if name.ends_with(from) {
                        name = name.replace(from, to);
                        break;
                    }
                }
            }
            Some((name, node))
        })
        .collect();
    let used = if version == 0 { "VRM" } else { "VRMC_vrm" };
    json["extensionsUsed"] = json!([used]);
    if version == 0 {
        json["extensions"] = json!({"VRM": {
            "exporterVersion": "mocapd test",
            "specVersion": "0.0",
            "meta": {"title": "Soldier (Quaternius, CC0)", "author": "Quaternius", "licenseName": "CC0"},
            "humanoid": {"humanBones": bones.iter().map(|(b, n)| json!({"bone": b, "node": n})).collect::<Vec<_>>()}
        }});
        // VRM 0.x models face -Z.
        json["nodes"][0]["rotation"] = json!([0.0, 1.0, 0.0, 0.0]);
    } else {
        let map: serde_json::Map<String, Value> = bones
            .iter()
            .map(|(b, n)| (b.clone(), json!({"node": n})))
            .collect();
        json["extensions"] = json!({"VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {"name": "Soldier (Quaternius, CC0)", "authors": ["Quaternius"],
                     "licenseUrl": "https://creativecommons.org/publicdomain/zero/1.0/"},
            "humanoid": {"humanBones": map}
        }});
    }
    let out = dir.join(format!("soldier-vrm{version}.vrm"));
    std::fs::write(&out, glb_join(&json, &bin)).unwrap();
    out
}

#[test]
fn vrm_files_map_from_their_extension_exactly() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "vrm-map");
    let soldier = load(&format!(
        "{DATA}/characters/quaternius_modular_women_Soldier.glb"
    ));
    let named = BoneMap::new(&soldier, None).unwrap();
    for version in [0, 1] {
        let c = load(soldier_vrm(version, &d).to_str().unwrap());
        let m = BoneMap::new(&c, None).unwrap();
        let text = m.report(&c).to_text();
        assert!(text.contains("(file extension)"), "{text}");
        assert!(m.missing_core().is_empty(), "VRM {version}: {text}");
        for (b, bone) in BONES.iter().enumerate() {
            assert_eq!(
                m.bones[b], named.bones[b],
                "VRM {version}: {}\n{text}",
                bone
            );
            if m.bones[b].is_some() {
                assert_eq!(
                    m.how[b],
                    Some(MappedBy::Extension),
                    "VRM {version}: {}",
                    bone
                );
            }
        }
        // The renamed joints alone say nothing: the extension did it (no names, no keyword fingers).
        assert!(c.joints.iter().all(|j| j.name.starts_with('n')));
        // Facing from the mapped sides: VRM 0.x faces -Z.
        let fwd = m.facing * Vec3::Z;
        let want = if version == 0 { -1.0 } else { 1.0 };
        assert!((fwd.z - want).abs() < 1e-3, "VRM {version}: facing {fwd}");
    }
    // As a user runs it: `retarget` onto the .vrm, written as .vrm (GLB, the extension kept).
    for version in [0, 1] {
        let vrm = soldier_vrm(version, &d);
        let out = d.join(format!("walk-{version}.vrm"));
        let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args([
                "retarget",
                &format!("{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh"),
                "--character",
            ])
            .arg(&vrm)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            stdout.contains("LeftUpperArm") && stdout.contains("(file extension)"),
            "{stdout}"
        );
        let (json, _) = glb_split(&std::fs::read(&out).unwrap());
        let ext = if version == 0 { "VRM" } else { "VRMC_vrm" };
        assert!(
            json["extensions"][ext]["humanoid"]["humanBones"].is_array()
                || json["extensions"][ext]["humanoid"]["humanBones"].is_object()
        );
        assert_eq!(json["animations"].as_array().map(|a| a.len()), Some(1));
        let back = load(out.to_str().unwrap());
        assert_eq!(
            BoneMap::new(&back, None).unwrap().bones,
            BoneMap::new(&load(vrm.to_str().unwrap()), None)
                .unwrap()
                .bones
        );
    }
    // A humanBones node that is no joint of the skin is an error naming it.
    let p = soldier_vrm(1, &d);
    let (mut json, bin) = glb_split(&std::fs::read(&p).unwrap());
    json["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"]["head"]["node"] = json!(53);
    std::fs::write(&p, glb_join(&json, &bin)).unwrap();
    let e = BoneMap::new(&load(p.to_str().unwrap()), None).unwrap_err();
    assert!(format!("{e:#}").contains("head"), "{e:#}");
    let _ = std::fs::remove_dir_all(d);
}
