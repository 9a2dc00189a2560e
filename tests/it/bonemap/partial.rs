//! A mapping that misses core bones is an error unless `--partial`; non-humanoids map by names or not at all.

use super::*;
use crate::support::temp_dir;
use mocapd::retarget::bonemap::{BoneMap, MappedBy};
use std::path::Path;
use std::process::Command;

/// A BVH hierarchy with the named joints' subtrees cut out, and one frame of zeros.
fn bvh_without(text: &str, cut: &[&str]) -> String {
    let hierarchy = &text[..text.find("MOTION").unwrap()];
    let mut out = String::new();
    let mut skip_depth: Option<usize> = None;
    let mut depth = 0usize;
    for line in hierarchy.lines() {
        let t = line.trim();
        let starts = t.starts_with("JOINT ") && cut.contains(&t[6..].trim());
        if skip_depth.is_none() && starts {
            skip_depth = Some(depth);
        }
        if t == "{" {
            depth += 1;
        }
        if t == "}" {
            depth -= 1;
        }
        if let Some(d) = skip_depth {
            if t == "}" && depth == d {
                skip_depth = None;
            }
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    let channels: usize = out
        .lines()
        .filter_map(|l| l.trim().strip_prefix("CHANNELS "))
        .map(|c| {
            c.split_whitespace()
                .next()
                .unwrap()
                .parse::<usize>()
                .unwrap()
        })
        .sum();
    out.push_str("MOTION\nFrames: 1\nFrame Time: 0.0333333\n");
    out.push_str(&vec!["0"; channels].join(" "));
    out.push('\n');
    out
}

#[test]
fn retarget_onto_a_character_missing_core_bones_fails_unless_partial() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "partial");
    let cmu = std::fs::read_to_string(format!("{MOTION_DIR}/cmu_max_jumping_jacks.bvh")).unwrap();
    let armless = d.join("armless.bvh");
    std::fs::write(&armless, bvh_without(&cmu, &["LeftCollar", "RightCollar"])).unwrap();
    assert_eq!(load(armless.to_str().unwrap()).len(), 31 - 14);
    let clip = format!("{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh");
    let mocapd = |out: &Path, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["retarget", &clip, "--character"])
            .arg(&armless)
            .arg("--out")
            .arg(out)
            .args(extra)
            .output()
            .unwrap()
    };
    for ext in ["bvh", "glb"] {
        let out = d.join(format!("out.{ext}"));
        let o = mocapd(&out, &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "one line: {stderr}");
        for b in [
            "LeftShoulder",
            "LeftUpperArm",
            "LeftLowerArm",
            "LeftHand",
            "RightShoulder",
            "RightUpperArm",
            "RightLowerArm",
            "RightHand",
        ] {
            assert!(lines[0].contains(b), "{b}: {stderr}");
        }
        assert!(lines[0].contains("--partial"), "{stderr}");
        assert!(
            !lines[0].contains("Hips") && !lines[0].contains("LeftFoot"),
            "{stderr}"
        );
        assert!(!out.exists(), "{} written", out.display());
    }
    // --partial retargets what mapped.
    let out = d.join("out.bvh");
    let o = mocapd(&out, &["--partial"]);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{stderr}");
    assert!(
        stdout.contains("core bones NOT mapped: LeftShoulder"),
        "{stdout}"
    );
    let back = mocapd::formats::bvh::Bvh::from_path(&out).unwrap();
    assert!(back.num_frames() > 100);
    // A mapping file that fills them is as good: here it maps the arms' bones onto what is left, which a
    // user may do (the hands ride on the chest).
    let map = d.join("map.toml");
    std::fs::write(
        &map,
        "[bones]\nLeftShoulder = \"Chest2\"\nRightShoulder = \"lowerneck\"\nLeftUpperArm = \"LHipJoint\"\n",
    )
    .unwrap();
    let o = mocapd(&d.join("still.bvh"), &["--map", map.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("LeftLowerArm") && !stderr.contains("LeftUpperArm,"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn non_humanoids_map_by_names_or_not_at_all() {
    // The Fox is a quadruped: its rest pose is no standing humanoid's, so the structure does not take it,
    // but its rig names a humanoid's bones (b_LeftUpperArm_09, b_LeftForeArm_010, ...): the names map them
    // all, and retargeting onto it is allowed as before.
    let fox = load(&format!("{DATA}/characters/Fox.glb"));
    let m = BoneMap::new(&fox, None).unwrap();
    assert!(
        m.require_core(&fox, false).is_ok(),
        "{}",
        m.report(&fox).to_text()
    );
    assert!(m.how.iter().flatten().all(|h| *h == MappedBy::Name));
    // Renamed, nothing says what it is: no humanoid, so no mapping.
    let blind = renamed(&fox);
    match BoneMap::new(&blind, None) {
        Err(_) => {}
        Ok(m) => assert!(!m.missing_core().is_empty()),
    }
    // The two-joint rigs map nothing without a file.
    for f in ["RiggedSimple.glb", "SimpleSkin.gltf"] {
        let c = load(&format!("{DATA}/characters/{f}"));
        match BoneMap::new(&c, None) {
            Err(_) => {}
            Ok(m) => assert!(!m.missing_core().is_empty(), "{f}"),
        }
    }
}
