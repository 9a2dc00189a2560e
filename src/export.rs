//! Export of solved poses as BVH: the performer skeleton with humanoid names, T-pose rest with world-aligned
//! joint frames, Y up, metres, on a uniform timeline at the take's sample rate.
//!
//! The timeline comes from the suit's clock: frame k is at `t0 + k / rate`, and each frame is interpolated from
//! the poses around it, so a lost sample is filled, never skipped, and motion keeps its speed.

use crate::bvh::{Bvh, BvhJoint, Channel};
use crate::skeleton::Skeleton;
use glam::{Quat, Vec3};

/// A pose on the take's timeline.
#[derive(Debug, Clone, Copy)]
pub struct TimedPose<'a> {
    pub t_us: u64,
    pub root: Vec3,
    pub local: &'a [Quat],
}

/// The poses' times on one continuous timeline, µs. Where the suit clock restarts (it goes back or stands still:
/// a reboot, a reconnect, the demo's loop; the pose has flag bit1) the poses after it go on `step_us` after the
/// pose before, so every segment is kept, in order, instead of folding onto the earlier ones.
pub fn continuous_times(poses: &[TimedPose<'_>], step_us: f64) -> Vec<f64> {
    let mut shift = 0.0;
    let mut out: Vec<f64> = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        let t = p.t_us as f64;
        if let Some(&prev) = out.last() {
            if t + shift <= prev && p.t_us <= poses[i - 1].t_us {
                shift = prev + step_us - t;
            }
        }
        out.push(t + shift);
    }
    out
}

/// Poses resampled onto the uniform timeline `t0 + k / rate` (root lerped, rotations slerped between the
/// poses around each frame time): (root, local rotations) per frame. Restarts of the suit clock are joined end to
/// end ([`continuous_times`]).
pub fn uniform_frames(
    poses: &[TimedPose<'_>],
    rate_hz: f64,
) -> anyhow::Result<Vec<(Vec3, Vec<Quat>)>> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    anyhow::ensure!(
        rate_hz > 0.0 && rate_hz.is_finite(),
        "bad sample rate {rate_hz}"
    );
    let step_us = 1e6 / rate_hz;
    let times = continuous_times(poses, step_us);
    let t0 = times[0];
    let t1 = times[times.len() - 1];
    let nframes = ((t1 - t0) / step_us).round() as usize + 1;
    anyhow::ensure!(
        nframes.saturating_mul(poses[0].local.len().max(1) * 3) <= 100_000_000,
        "take too long to export ({nframes} frames)"
    );
    let mut out = Vec::with_capacity(nframes);
    let mut k = 0usize;
    for f in 0..nframes {
        let t = t0 + f as f64 * step_us;
        while k + 1 < poses.len() && times[k + 1] <= t {
            k += 1;
        }
        let kb = (k + 1).min(poses.len() - 1);
        let (a, b) = (&poses[k], &poses[kb]);
        let span = times[kb] - times[k];
        let s = if span > 0.0 {
            ((t - times[k]) / span).clamp(0.0, 1.0) as f32
        } else {
            0.0
        };
        let local = a
            .local
            .iter()
            .zip(b.local)
            .map(|(qa, qb)| qa.slerp(*qb, s).normalize())
            .collect();
        out.push((a.root.lerp(b.root, s), local));
    }
    Ok(out)
}

/// Bones exported: all joints of the skeleton (fingers included).
pub fn to_bvh(skel: &Skeleton, poses: &[TimedPose<'_>], rate_hz: f64) -> anyhow::Result<Bvh> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    anyhow::ensure!(
        rate_hz > 0.0 && rate_hz.is_finite(),
        "bad sample rate {rate_hz}"
    );
    let rot = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    let mut joints = Vec::with_capacity(skel.len());
    let mut ch = 0;
    let leaves: Vec<bool> = (0..skel.len())
        .map(|i| skel.children(i).next().is_none())
        .collect();
    // BVH nests each joint inside its parent, so the file lists joints depth-first; the skeleton is only
    // topological (the humanoid's fingers come after its legs). `order[k]` is the skeleton joint written k-th.
    let mut order = Vec::with_capacity(skel.len());
    let mut stack: Vec<usize> = (0..skel.len())
        .filter(|&i| skel.parent(i).is_none())
        .rev()
        .collect();
    while let Some(i) = stack.pop() {
        order.push(i);
        let kids: Vec<usize> = skel.children(i).collect();
        stack.extend(kids.into_iter().rev());
    }
    anyhow::ensure!(order.len() == skel.len(), "skeleton is not a tree");
    let mut position = vec![0usize; skel.len()];
    for (k, &i) in order.iter().enumerate() {
        position[i] = k;
    }
    for &i in &order {
        let j = &skel.joints()[i];
        let channels: Vec<Channel> = if j.parent.is_none() {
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
        let n = channels.len();
        joints.push(BvhJoint {
            name: j.name.clone(),
            parent: j.parent.map(|p| position[p]),
            offset: if j.parent.is_none() {
                Vec3::ZERO
            } else {
                j.offset
            },
            channels,
            end_site: leaves[i].then_some(j.tail),
            channel_offset: ch,
        });
        ch += n;
    }
    let frames = uniform_frames(poses, rate_hz)?;
    let nframes = frames.len();
    anyhow::ensure!(
        nframes <= 100_000_000 / ch.max(1),
        "take too long to export ({nframes} frames)"
    );
    let mut bvh = Bvh {
        joints,
        frame_time: 1.0 / rate_hz,
        frames: vec![0.0; nframes * ch],
        num_channels: ch,
    };
    let mut prev_row: Vec<f32> = vec![0.0; ch];
    for (f, (root, local)) in frames.iter().enumerate() {
        let base = f * ch;
        bvh.frames[base] = root.x;
        bvh.frames[base + 1] = root.y;
        bvh.frames[base + 2] = root.z;
        for (ji, q) in local.iter().enumerate().take(skel.len()) {
            let prev = (f > 0).then_some(prev_row.as_slice());
            bvh.set_local_rotation(f, position[ji], *q, prev);
        }
        prev_row.copy_from_slice(&bvh.frames[base..base + ch]);
    }
    Ok(bvh)
}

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
    c: &crate::character::Character,
    poses: &[crate::retarget::CharacterPose],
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::humanoid::{self, Proportions};

    #[test]
    fn a_restarted_clock_is_joined_end_to_end() {
        // 1000 Hz; the clock restarts (a reboot, the demo's loop) after the third pose.
        let rot: Vec<[Quat; 1]> = (0..5)
            .map(|i| [Quat::from_rotation_y(0.1 * i as f32)])
            .collect();
        let poses: Vec<TimedPose<'_>> = [5_000u64, 6_000, 7_000, 0, 1_000]
            .iter()
            .zip(&rot)
            .enumerate()
            .map(|(i, (&t_us, r))| TimedPose {
                t_us,
                root: Vec3::X * i as f32,
                local: r,
            })
            .collect();
        assert_eq!(
            continuous_times(&poses, 1000.0),
            [5000.0, 6000.0, 7000.0, 8000.0, 9000.0]
        );
        let frames = uniform_frames(&poses, 1000.0).unwrap();
        assert_eq!(frames.len(), 5, "every pose of both segments");
        for (i, (root, local)) in frames.iter().enumerate() {
            assert!(
                (*root - Vec3::X * i as f32).length() < 1e-6,
                "frame {i}: {root}"
            );
            assert!(local[0].angle_between(rot[i][0]) < 1e-5, "frame {i}");
        }
    }

    #[test]
    fn humanoid_bvh_keeps_every_parent_and_rotation() {
        let skel = humanoid::skeleton(&Proportions::for_height(1.75));
        let mut local = [Quat::IDENTITY; 55];
        for (i, q) in local.iter_mut().enumerate() {
            *q = Quat::from_euler(
                glam::EulerRot::XYZ,
                0.01 * i as f32,
                -0.02 * i as f32,
                0.015 * i as f32,
            );
        }
        let poses = [TimedPose {
            t_us: 0,
            root: Vec3::new(0.1, 0.9, 0.2),
            local: &local,
        }];
        let bvh = to_bvh(&skel, &poses, 60.0).unwrap();
        let back = Bvh::parse(&bvh.write()).unwrap();
        assert_eq!(back.joints.len(), skel.len());
        for (i, j) in skel.joints().iter().enumerate() {
            let k = back
                .joints
                .iter()
                .position(|b| b.name == j.name)
                .expect(&j.name);
            let parent = back.joints[k].parent.map(|p| back.joints[p].name.clone());
            assert_eq!(
                parent,
                j.parent.map(|p| skel.joints()[p].name.clone()),
                "{}",
                j.name
            );
            let q = back.local_rotation(0, k);
            // Printed to 4 decimals of a degree: equal to float precision.
            assert!(
                1.0 - q.dot(local[i]).abs() < 1e-6,
                "{}: {q} vs {}",
                j.name,
                local[i]
            );
        }
    }
}
