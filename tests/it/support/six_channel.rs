//! Test support: a CMU clip rewritten, in code, in the convention of the Bandai Namco motion datasets (which are
//! licensed non-commercial, so they are not in the repository and no test may need them), so the cases those
//! clips covered stay covered on redistributable data.
//!
//! The convention (as the Bandai Namco Research Motion Datasets write BVH): a `joint_Root` at the origin above the
//! hips; 21 joints named `Hips, Spine, Chest, Neck, Head, Shoulder/UpperArm/LowerArm/Hand_L/_R,
//! UpperLeg/LowerLeg/Foot/Toes_L/_R`; **every joint has 6 channels** (`Xposition Yposition Zposition Zrotation
//! Xrotation Yrotation`) whose position channels carry the joint's translation in every frame, while the OFFSETs
//! are laid along +X and are no usable rest pose; centimetres; keys and values separated by tabs
//! (`Frames:\t195`). The CMU joints that convention does not have (the hip joints, `Chest2`, `lowerneck`, the
//! hands' fingers and thumbs) are folded into the joints below them, so every kept joint has exactly the world
//! position and rotation it had in the CMU clip (times the unit scale).

use glam::{Quat, Vec3};
use mocapd::formats::bvh::{quat_to_euler, Bvh, Channel};

/// CMU "3dsMax-friendly" joint → the Bandai-style name it becomes; CMU joints not listed are folded away.
pub(crate) const BANDAI_NAMES: [(&str, &str); 21] = [
    ("Hips", "Hips"),
    ("lowerback", "Spine"),
    ("Chest", "Chest"),
    ("Neck", "Neck"),
    ("Head", "Head"),
    ("LeftCollar", "Shoulder_L"),
    ("LeftShoulder", "UpperArm_L"),
    ("LeftElbow", "LowerArm_L"),
    ("LeftWrist", "Hand_L"),
    ("RightCollar", "Shoulder_R"),
    ("RightShoulder", "UpperArm_R"),
    ("RightElbow", "LowerArm_R"),
    ("RightWrist", "Hand_R"),
    ("LeftHip", "UpperLeg_L"),
    ("LeftKnee", "LowerLeg_L"),
    ("LeftAnkle", "Foot_L"),
    ("LeftToe", "Toes_L"),
    ("RightHip", "UpperLeg_R"),
    ("RightKnee", "LowerLeg_R"),
    ("RightAnkle", "Foot_R"),
    ("RightToe", "Toes_R"),
];

/// CMU's length unit in centimetres (the database's unit is inches / 0.45).
pub(crate) const CMU_TO_CM: f32 = 2.54 / 0.45;

/// The Bandai-style rewrite of `cmu` (a clip on the CMU 3dsMax skeleton), every `step`-th frame, lengths times
/// `scale`. Returns the BVH text and, per joint of the new clip, the index of its joint in `cmu` (`None` for
/// `joint_Root`).
pub(crate) fn bandai_style(cmu: &Bvh, scale: f32, step: usize) -> (String, Vec<Option<usize>>) {
    let index = |name: &str| {
        cmu.joints
            .iter()
            .position(|j| j.name == name)
            .unwrap_or_else(|| panic!("no joint {name} in the CMU clip"))
    };
    // Kept joints in the CMU clip's (topological) order, so a parent always comes before its children.
    let mut kept: Vec<(usize, &str)> = BANDAI_NAMES.iter().map(|(c, b)| (index(c), *b)).collect();
    kept.sort_by_key(|k| k.0);
    let is_kept = |i: usize| kept.iter().position(|k| k.0 == i);
    // The nearest kept ancestor of each kept joint (new indices, +1 for joint_Root).
    let parent_of = |i: usize| -> usize {
        let mut p = cmu.joints[i].parent;
        while let Some(q) = p {
            if let Some(k) = is_kept(q) {
                return k + 1;
            }
            p = cmu.joints[q].parent;
        }
        0
    };
    let parents: Vec<usize> = kept.iter().map(|k| parent_of(k.0)).collect();
    let has_children = |k: usize| parents.contains(&(k + 1));
    // An end site for each kept leaf: its own, or the offset of its first (folded) child, in its frame.
    let end_site = |i: usize| -> Vec3 {
        cmu.joints[i].end_site.unwrap_or_else(|| {
            cmu.joints
                .iter()
                .find(|j| j.parent == Some(i))
                .map_or(Vec3::Y, |j| j.offset)
        }) * scale
    };

    let mut text = String::from("HIERARCHY\nROOT joint_Root\n{\n\tOFFSET\t0\t0\t0\n");
    text += "\tCHANNELS\t6\tXposition\tYposition\tZposition\tZrotation\tXrotation\tYrotation\n";
    // Depth-first writing: children follow their parent, closing braces as the depth falls.
    let mut open: Vec<usize> = vec![0];
    for (k, &(i, name)) in kept.iter().enumerate() {
        while *open.last().unwrap() != parents[k] {
            open.pop();
            text += &format!("{}}}\n", "\t".repeat(open.len()));
        }
        let tabs = "\t".repeat(open.len());
        let len = cmu.joints[i].offset.length() * scale;
        text += &format!("{tabs}JOINT {name}\n{tabs}{{\n");
        text += &format!("{tabs}\tOFFSET\t{len}\t0\t0\n");
        text += &format!(
            "{tabs}\tCHANNELS\t6\tXposition\tYposition\tZposition\tZrotation\tXrotation\tYrotation\n"
        );
        if !has_children(k) {
            let e = end_site(i);
            text += &format!(
                "{tabs}\tEnd Site\n{tabs}\t{{\n{tabs}\t\tOFFSET\t{}\t{}\t{}\n{tabs}\t}}\n",
                e.x, e.y, e.z
            );
        }
        open.push(k + 1);
    }
    while open.pop().is_some() {
        text += &format!("{}}}\n", "\t".repeat(open.len()));
    }

    let frames: Vec<usize> = (0..cmu.num_frames()).step_by(step.max(1)).collect();
    text += &format!(
        "MOTION\nFrames:\t{}\nFrame Time:\t{}\n",
        frames.len(),
        cmu.frame_time * step.max(1) as f64
    );
    let order = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let mut prev: Vec<Option<[f32; 3]>> = vec![None; kept.len()];
    let mut world = Vec::new();
    for f in frames {
        cmu.world_pose(f, &mut world);
        let mut row: Vec<String> = vec!["0".into(); 6];
        for (k, &(i, _)) in kept.iter().enumerate() {
            let (pr, pt) = match parents[k] {
                0 => (Quat::IDENTITY, Vec3::ZERO),
                p => world[kept[p - 1].0],
            };
            let (wr, wt) = world[i];
            let r = (pr.inverse() * wr).normalize();
            let t = pr.inverse() * (wt - pt) * scale;
            let e = quat_to_euler(r, order, prev[k]);
            prev[k] = Some(e);
            row.extend(
                [t.x, t.y, t.z, e[0], e[1], e[2]]
                    .iter()
                    .map(|v| v.to_string()),
            );
        }
        text += &row.join("\t");
        text.push('\n');
    }
    let mut map = vec![None];
    map.extend(kept.iter().map(|k| Some(k.0)));
    (text, map)
}
