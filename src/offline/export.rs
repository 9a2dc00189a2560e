//! Export of solved poses as BVH: the performer skeleton with humanoid names, T-pose rest with world-aligned
//! joint frames, Y up, metres, on a uniform timeline at the take's sample rate.
//!
//! The timeline ([`timeline`]): a take is one or more segments, split where the timeline restarts (a pose flagged
//! [`crate::solver::FLAG_GAP`]: a reconnect, a suit reboot, a gap beyond `max_fill`; or a suit clock that goes
//! back). Within a segment the suit's clock places the poses (it is the accurate one); each segment starts at its
//! host receive time (the take's log times: the earliest `host − suit` offset of its poses), snapped to the frame
//! grid, so the file is as long as the take really was and every pose sits at its real time within one frame.
//! Suit clocks of different segments are never subtracted from each other. Frames between two segments hold the
//! last pose before the gap (no invented motion); within a segment each frame is interpolated from the poses
//! around it, so a lost sample is filled, never skipped, and motion keeps its speed. Poses without a host time
//! (takes written without log times) start their segment one frame after the previous one ends.

use crate::bvh::{Bvh, BvhJoint, Channel};
use crate::skeleton::Skeleton;
use glam::{Quat, Vec3};

/// A pose on the take's timeline.
#[derive(Debug, Clone, Copy)]
pub struct TimedPose<'a> {
    /// The suit's clock, µs: meaningful within a segment only.
    pub t_us: u64,
    /// When the host received the sample, ns since the UNIX epoch (a take's log time), if known.
    pub host_ns: Option<u64>,
    /// The timeline restarts at this pose ([`crate::solver::FLAG_GAP`]).
    pub restart: bool,
    pub root: Vec3,
    pub local: &'a [Quat],
}

/// Where one frame of the uniform timeline comes from: `a` blended towards `b` by `s` (indices into the poses;
/// `a == b` where a pose is held across a gap). `a` is the latest pose at or before the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSource {
    pub a: usize,
    pub b: usize,
    pub s: f32,
}

/// Most values an export may hold (frames × channels), so a bad clock fails instead of filling the disk.
const MAX_VALUES: f64 = 1e8;

/// The take's uniform timeline at `rate_hz` (frame k at k / rate from the first pose; see the module docs): the
/// source of each frame.
pub fn timeline(poses: &[TimedPose<'_>], rate_hz: f64) -> anyhow::Result<Vec<FrameSource>> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    anyhow::ensure!(
        rate_hz > 0.0 && rate_hz.is_finite(),
        "bad sample rate {rate_hz}"
    );
    let step_us = 1e6 / rate_hz;
    // Segment of each pose, and each pose's time on the timeline (µs from frame 0).
    let mut seg = vec![0usize; poses.len()];
    let mut at_us = vec![0f64; poses.len()];
    // Host time (ns) of frame 0, from the first segment that has host times.
    let mut origin_ns: Option<i128> = None;
    let mut start = 0usize;
    let mut next_frame = 0f64;
    let mut n_seg = 0usize;
    while start < poses.len() {
        let end = (start + 1..poses.len())
            .find(|&i| poses[i].restart || poses[i].t_us < poses[i - 1].t_us)
            .unwrap_or(poses.len());
        let part = &poses[start..end];
        let t_first = part[0].t_us;
        // The host time of the segment's first sample: its earliest host − suit offset (the least delayed read).
        let host_start = part
            .iter()
            .filter_map(|p| p.host_ns.map(|h| h as i128 - p.t_us as i128 * 1000))
            .min()
            .map(|offset| offset + t_first as i128 * 1000);
        let mut frame = next_frame;
        if let Some(h) = host_start {
            let origin = *origin_ns.get_or_insert(h - (next_frame * step_us * 1e3) as i128);
            frame = frame.max(((h - origin) as f64 / 1e3 / step_us).round());
        }
        let start_us = frame * step_us;
        for (i, p) in part.iter().enumerate() {
            seg[start + i] = n_seg;
            at_us[start + i] = start_us + (p.t_us - t_first) as f64;
        }
        // The next segment starts a frame after this one's last pose at the earliest (a late host clock, or none).
        next_frame = (at_us[end - 1] / step_us).floor() + 1.0;
        anyhow::ensure!(
            next_frame * poses[0].local.len().max(1) as f64 * 3.0 <= MAX_VALUES,
            "take too long to export ({next_frame} frames)"
        );
        n_seg += 1;
        start = end;
    }
    let nframes = (at_us[poses.len() - 1] / step_us).round() as usize + 1;
    let mut out = Vec::with_capacity(nframes);
    let mut k = 0usize;
    for f in 0..nframes {
        let t = f as f64 * step_us;
        while k + 1 < poses.len() && at_us[k + 1] <= t {
            k += 1;
        }
        let b = k + 1;
        out.push(if b < poses.len() && seg[b] == seg[k] {
            let span = at_us[b] - at_us[k];
            let s = if span > 0.0 {
                ((t - at_us[k]) / span).clamp(0.0, 1.0) as f32
            } else {
                0.0
            };
            FrameSource { a: k, b, s }
        } else {
            FrameSource { a: k, b: k, s: 0.0 }
        });
    }
    Ok(out)
}

/// The frames of `timeline` (root lerped, rotations slerped between each frame's poses): (root, local rotations).
pub fn resample(poses: &[TimedPose<'_>], timeline: &[FrameSource]) -> Vec<(Vec3, Vec<Quat>)> {
    timeline
        .iter()
        .map(|f| {
            let (a, b) = (&poses[f.a], &poses[f.b]);
            let local = a
                .local
                .iter()
                .zip(b.local)
                .map(|(qa, qb)| qa.slerp(*qb, f.s).normalize())
                .collect();
            (a.root.lerp(b.root, f.s), local)
        })
        .collect()
}

/// Poses resampled onto the take's uniform timeline ([`timeline`], [`resample`]): (root, local rotations) per
/// frame.
pub fn uniform_frames(
    poses: &[TimedPose<'_>],
    rate_hz: f64,
) -> anyhow::Result<Vec<(Vec3, Vec<Quat>)>> {
    Ok(resample(poses, &timeline(poses, rate_hz)?))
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

    /// Timeline cases at 100 Hz (10 ms frames): each pose is (suit µs, host ms, restart); the frames' sources
    /// as the pose each frame comes from (`a`, or `a→b` while blending; `=a` marks a held pose).
    #[test]
    fn timeline_places_each_segment_at_its_host_time() {
        type Case = (
            &'static str,
            &'static [(u64, Option<u64>, bool)],
            &'static str,
        );
        let cases: &[Case] = &[
            (
                "one segment",
                &[(0, Some(5), false), (10_000, Some(15), false)],
                "0 1",
            ),
            (
                "lost sample blended",
                &[(0, None, false), (20_000, None, false)],
                "0 0→1 1",
            ),
            // A reboot: the clock restarts below the previous one; the host says 30 ms later.
            (
                "reboot, clock back",
                &[
                    (900_000, Some(100), false),
                    (910_000, Some(110), false),
                    (5_000, Some(130), true),
                    (15_000, Some(140), false),
                ],
                "0 1 =1 2 3",
            ),
            // A reconnect whose suit clock jumped 2000 s ahead: the host time places it, not the clock.
            (
                "clock far ahead",
                &[(0, Some(1000), false), (2_000_000_000, Some(1020), true)],
                "0 =0 1",
            ),
            // The clock goes back without a flag: still a new segment, never a negative span.
            (
                "unflagged clock back",
                &[(50_000, Some(0), false), (10_000, Some(20), false)],
                "0 =0 1",
            ),
            // Without host times a segment starts one frame after the previous one.
            (
                "no host times",
                &[(0, None, false), (7_000_000, None, true)],
                "0 1",
            ),
            // A host time that would overlap the previous segment is pushed after it.
            (
                "late host clock",
                &[
                    (0, Some(100), false),
                    (10_000, Some(110), false),
                    (0, Some(90), true),
                ],
                "0 1 2",
            ),
        ];
        let local = [Quat::IDENTITY];
        for (name, poses, want) in cases {
            let timed: Vec<TimedPose<'_>> = poses
                .iter()
                .map(|&(t_us, host_ms, restart)| TimedPose {
                    t_us,
                    host_ns: host_ms.map(|ms| 1_700_000_000_000_000_000 + ms * 1_000_000),
                    restart,
                    root: Vec3::ZERO,
                    local: &local,
                })
                .collect();
            let frames = timeline(&timed, 100.0).unwrap();
            let got: Vec<String> = frames
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    if f.s > 0.0 {
                        format!("{}→{}", f.a, f.b)
                    } else if i > 0 && frames[i - 1].a == f.a {
                        format!("={}", f.a)
                    } else {
                        f.a.to_string()
                    }
                })
                .collect();
            assert_eq!(got.join(" "), *want, "{name}");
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
            host_ns: None,
            restart: false,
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
