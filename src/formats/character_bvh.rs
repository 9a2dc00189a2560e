//! Retargeted poses as BVH on the character's own skeleton (`replay --character OUT.bvh`, `retarget`), in
//! memory: one frame per pose.

use crate::formats::bvh::{Bvh, BvhJoint, Channel};
use glam::{Quat, Vec3};

/// What a character BVH export left out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CharacterBvhInfo {
    /// Joints outside the translated joint's subtree (the BVH root is that joint).
    pub dropped: Vec<String>,
}

/// Retargeted poses as BVH on the character's skeleton: the root is the joint that carries the translation
/// (the hips; static ancestors are baked into it), with OFFSET 0 0 0 and its world position and rotation in
/// its channels; other joints have ZXY rotation channels and their rest offsets; the character's world
/// frame and units (scales above a joint are multiplied into its offset). One frame per pose.
pub fn character_bvh(
    c: &crate::formats::character::Character,
    poses: &[crate::formats::character::CharacterPose],
    frame_time: f64,
) -> anyhow::Result<(Bvh, CharacterBvhInfo)> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    anyhow::ensure!(
        frame_time > 0.0 && frame_time.is_finite(),
        "bad frame time {frame_time}"
    );
    let root = poses[0].translated_joint;
    let n = c.len();
    // The root's subtree in depth-first order.
    let mut order = Vec::with_capacity(n);
    let mut stack = vec![root];
    while let Some(j) = stack.pop() {
        order.push(j);
        let kids: Vec<usize> = c.children(j).collect();
        stack.extend(kids.into_iter().rev());
    }
    let mut pos_of = vec![usize::MAX; n];
    for (k, &j) in order.iter().enumerate() {
        pos_of[j] = k;
    }
    let dropped = (0..n)
        .filter(|&j| pos_of[j] == usize::MAX)
        .map(|j| c.joints[j].name.clone())
        .collect();
    // Scales of the rest pose's world matrices, multiplied into the offsets.
    let rest: Vec<Quat> = c.joints.iter().map(|j| j.rest.rotation).collect();
    let mut fk = Vec::new();
    c.forward(&rest, None, &mut fk);
    let scale_of = |m: &glam::Mat4| {
        let (s, _, _) = m.to_scale_rotation_translation();
        (s.x + s.y + s.z) / 3.0
    };
    let rot = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let mut joints = Vec::with_capacity(order.len());
    let mut ch = 0;
    for (k, &j) in order.iter().enumerate() {
        let cj = &c.joints[j];
        let channels: Vec<Channel> = if k == 0 {
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                rot[0],
                rot[1],
                rot[2],
            ]
        } else {
            rot.to_vec()
        };
        let parent_scale = cj.parent.map(|p| scale_of(&fk[p])).unwrap_or(1.0);
        let offset = if k == 0 {
            Vec3::ZERO
        } else {
            cj.rest.translation * parent_scale
        };
        let own_scale = scale_of(&fk[j]);
        let leaf = c.children(j).next().is_none();
        let end_site = leaf.then(|| {
            cj.tail.map(|t| t * own_scale).unwrap_or_else(|| {
                let d = offset * 0.25;
                if d.length() > 1e-6 {
                    d
                } else {
                    Vec3::Y * 0.01 * own_scale.max(1e-3)
                }
            })
        });
        let n_ch = channels.len();
        joints.push(BvhJoint {
            name: cj.name.clone(),
            parent: (k > 0).then(|| pos_of[cj.parent.expect("non-root")]),
            offset,
            channels,
            end_site,
            channel_offset: ch,
        });
        ch += n_ch;
    }
    let mut bvh = Bvh {
        joints,
        frame_time,
        frames: vec![0.0; poses.len() * ch],
        num_channels: ch,
    };
    let mut prev_row: Vec<f32> = vec![0.0; ch];
    for (f, p) in poses.iter().enumerate() {
        anyhow::ensure!(p.local.len() == n, "pose has the wrong joint count");
        c.forward(&p.local, Some((p.translated_joint, p.translation)), &mut fk);
        let (_, r0, t0) = fk[root].to_scale_rotation_translation();
        let base = f * ch;
        bvh.frames[base] = t0.x;
        bvh.frames[base + 1] = t0.y;
        bvh.frames[base + 2] = t0.z;
        for (k, &j) in order.iter().enumerate() {
            let q = if k == 0 { r0.normalize() } else { p.local[j] };
            let prev = (f > 0).then_some(prev_row.as_slice());
            bvh.set_local_rotation(f, k, q, prev);
        }
        prev_row.copy_from_slice(&bvh.frames[base..base + ch]);
    }
    Ok((bvh, CharacterBvhInfo { dropped }))
}
