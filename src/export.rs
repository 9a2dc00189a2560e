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
    for (i, j) in skel.joints().iter().enumerate() {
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
            parent: j.parent,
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
    let t0 = poses[0].t_us;
    let t1 = poses[poses.len() - 1].t_us;
    let step_us = 1e6 / rate_hz;
    let nframes = ((t1 - t0) as f64 / step_us).round() as usize + 1;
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
    let mut k = 0usize;
    let mut prev_row: Vec<f32> = vec![0.0; ch];
    for f in 0..nframes {
        let t = t0 as f64 + f as f64 * step_us;
        while k + 1 < poses.len() && (poses[k + 1].t_us as f64) <= t {
            k += 1;
        }
        let a = &poses[k];
        let b = &poses[(k + 1).min(poses.len() - 1)];
        let span = b.t_us.saturating_sub(a.t_us) as f64;
        let s = if span > 0.0 {
            ((t - a.t_us as f64) / span).clamp(0.0, 1.0) as f32
        } else {
            0.0
        };
        let root = a.root.lerp(b.root, s);
        let base = f * ch;
        bvh.frames[base] = root.x;
        bvh.frames[base + 1] = root.y;
        bvh.frames[base + 2] = root.z;
        for ji in 0..skel.len() {
            let q = a.local[ji].slerp(b.local[ji], s).normalize();
            let prev = (f > 0).then_some(prev_row.as_slice());
            bvh.set_local_rotation(f, ji, q, prev);
        }
        prev_row.copy_from_slice(&bvh.frames[base..base + ch]);
    }
    Ok(bvh)
}
