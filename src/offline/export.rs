//! Export of solved poses as BVH: the performer skeleton with humanoid names, T-pose rest with world-aligned
//! joint frames, Y up, metres, on a uniform timeline at the take's sample rate.
//!
//! The timeline ([`timeline`]): a take is one or more segments, split where the timeline restarts (a pose flagged
//! [`mocap_solve::solver::FLAG_GAP`]: a reconnect, a suit reboot, a gap beyond `max_fill`; or a suit clock that goes
//! back). Within a segment the suit's clock places the poses (it is the accurate one); each segment starts at its
//! host receive time (the take's log times: the earliest `host − suit` offset of its poses), snapped to the frame
//! grid, so the file is as long as the take really was and every pose sits at its real time within one frame.
//! Suit clocks of different segments are never subtracted from each other. Frames between two segments hold the
//! last pose before the gap (no invented motion); within a segment each frame is interpolated from the poses
//! around it, so a lost sample is filled, never skipped, and motion keeps its speed. Poses without a host time
//! (takes written without log times) start their segment one frame after the previous one ends.
//!
//! Streaming: the timeline is planned from the poses' times in one pass ([`PlanBuilder`]: one entry per
//! segment), then the frames are made as the poses arrive a second time ([`Resampler`]: two poses held), so
//! an export's memory does not grow with the take ([`super::bvh_out`] writes them).

use crate::formats::bvh::{Bvh, BvhJoint, Channel};
use crate::recording::PoseRecord;
use glam::{Quat, Vec3};
use mocap_solve::skeleton::Skeleton;
use mocap_solve::solver::{SolvedPose, BONES, FLAG_GAP};

/// A pose of a take on its way to a file: a recorded (`/pose/solved`) or re-solved pose, and each frame of the
/// uniform timeline made from them (the one pose type from take to BVH).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// The sample's sequence number (a frame's: its index).
    pub seq: u64,
    /// The suit's clock, µs: meaningful within a segment only (a frame's: its time from frame 0).
    pub t_us: u64,
    /// When the host received the sample, ns since the UNIX epoch (a take's log time), if known.
    pub host_ns: Option<u64>,
    /// The solver's flags ([`FLAG_GAP`]: the timeline restarts at this pose).
    pub flags: u32,
    pub root: Vec3,
    /// Local rotations of the humanoid's bones.
    pub local: [Quat; BONES],
    /// The suit's foot switches.
    pub feet: u8,
}

impl TimedPose {
    /// A re-solved pose and the host time of its sample (0: unknown).
    pub fn from_solved(p: &SolvedPose, host_ns: u64) -> Self {
        TimedPose {
            seq: p.seq,
            t_us: p.t_us,
            host_ns: Some(host_ns).filter(|&h| h > 0),
            flags: p.flags,
            root: p.root,
            local: p.local,
            feet: p.feet,
        }
    }

    /// A recorded pose and its log time (0: unknown); rotations past the humanoid's are dropped, missing ones
    /// are identity. Recorded poses carry no foot switches.
    pub fn from_record(p: &PoseRecord, log_ns: u64) -> Self {
        let mut local = [Quat::IDENTITY; BONES];
        for (d, s) in local.iter_mut().zip(&p.rotations) {
            *d = *s;
        }
        TimedPose {
            seq: p.seq,
            t_us: p.t_us,
            host_ns: Some(log_ns).filter(|&h| h > 0),
            flags: p.flags,
            root: p.root,
            local,
            feet: 0,
        }
    }

    /// The timeline restarts at this pose ([`FLAG_GAP`]).
    pub fn restart(&self) -> bool {
        self.flags & FLAG_GAP != 0
    }

    /// Frame `index` at `t_us` from frame 0: `a` blended towards `b` by `s` (root lerped, rotations slerped);
    /// the foot switches are `a`'s.
    fn frame(index: usize, t_us: f64, a: &TimedPose, b: &TimedPose, s: f32) -> TimedPose {
        let mut local = [Quat::IDENTITY; BONES];
        for ((d, qa), qb) in local.iter_mut().zip(&a.local).zip(&b.local) {
            *d = qa.slerp(*qb, s).normalize();
        }
        TimedPose {
            seq: index as u64,
            t_us: t_us.round() as u64,
            host_ns: None,
            flags: 0,
            root: a.root.lerp(b.root, s),
            local,
            feet: a.feet,
        }
    }
}

/// Where one frame of the uniform timeline comes from: `a` blended towards `b` by `s` (indices into the poses;
/// `a == b` where a pose is held across a gap). `a` is the latest pose at or before the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSource {
    pub a: usize,
    pub b: usize,
    pub s: f32,
}

/// Most values an export may hold (frames × 3 per bone), so a bad clock fails instead of filling the disk:
/// about 3.4 hours at 240 Hz (a BVH of some 5 GB).
const MAX_VALUES: f64 = 5e8;

/// The take's uniform timeline at `rate_hz` (frame k at k / rate from the first pose; see the module docs),
/// planned from the poses' times alone: where each segment starts and how many frames there are. Built in
/// one pass over the poses ([`PlanBuilder`]), in memory of one entry per segment, so a take of any length
/// can be planned before its frames are written ([`Resampler`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    step_us: f64,
    /// Each segment's first pose on the timeline (µs from frame 0).
    starts: Vec<f64>,
    frames: usize,
}

impl Plan {
    /// Frames on the timeline.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Segments of the take (one more than its restarts).
    pub fn segments(&self) -> usize {
        self.starts.len()
    }
}

/// One segment of a take: its first and last suit times and its earliest host − suit offset (ns).
#[derive(Debug, Clone, Copy)]
struct Segment {
    t_first: u64,
    t_last: u64,
    offset_ns: Option<i128>,
}

/// Builds a [`Plan`] from the poses' times in order (`push`), then `finish` at the sample rate (known once
/// a replay is over). Holds one entry per segment.
#[derive(Default)]
pub struct PlanBuilder {
    segments: Vec<Segment>,
}

impl PlanBuilder {
    pub fn new() -> Self {
        PlanBuilder::default()
    }

    /// The next pose: its suit time, host time and whether the timeline restarts at it.
    pub fn push(&mut self, t_us: u64, host_ns: Option<u64>, restart: bool) {
        let new = match self.segments.last() {
            None => true,
            Some(s) => restart || t_us < s.t_last,
        };
        if new {
            self.segments.push(Segment {
                t_first: t_us,
                t_last: t_us,
                offset_ns: None,
            });
        }
        let s = self.segments.last_mut().expect("a segment");
        s.t_last = t_us;
        if let Some(h) = host_ns {
            let off = h as i128 - t_us as i128 * 1000;
            s.offset_ns = Some(s.offset_ns.map_or(off, |o| o.min(off)));
        }
    }

    /// Places each segment at its host receive time (its earliest host − suit offset, the least delayed
    /// read), snapped to the frame grid, a frame after the previous segment at the earliest.
    pub fn finish(&self, rate_hz: f64) -> anyhow::Result<Plan> {
        anyhow::ensure!(!self.segments.is_empty(), "no poses to export");
        anyhow::ensure!(
            rate_hz > 0.0 && rate_hz.is_finite(),
            "bad sample rate {rate_hz}"
        );
        let step_us = 1e6 / rate_hz;
        // Host time (ns) of frame 0, from the first segment that has host times.
        let mut origin_ns: Option<i128> = None;
        let mut next_frame = 0f64;
        let mut last_at = 0f64;
        let mut starts = Vec::with_capacity(self.segments.len());
        for s in &self.segments {
            let mut frame = next_frame;
            if let Some(h) = s.offset_ns.map(|o| o + s.t_first as i128 * 1000) {
                let origin = *origin_ns.get_or_insert(h - (next_frame * step_us * 1e3) as i128);
                frame = frame.max(((h - origin) as f64 / 1e3 / step_us).round());
            }
            let start_us = frame * step_us;
            starts.push(start_us);
            last_at = start_us + (s.t_last - s.t_first) as f64;
            // The next segment starts a frame after this one's last pose at the earliest (a late host clock,
            // or none).
            next_frame = (last_at / step_us).floor() + 1.0;
            anyhow::ensure!(
                next_frame * BONES as f64 * 3.0 <= MAX_VALUES,
                "take too long to export ({next_frame} frames)"
            );
        }
        Ok(Plan {
            step_us,
            starts,
            frames: (last_at / step_us).round() as usize + 1,
        })
    }
}

/// Turns the poses of a take, pushed in order, into the frames of its [`Plan`] as they go: each frame is
/// interpolated from the poses around it within a segment, and the last pose before a gap is held across it.
/// Holds two poses, whatever the take's length.
pub struct Resampler<'p> {
    plan: &'p Plan,
    seg: usize,
    t_first: u64,
    /// The latest pose, its time on the timeline and its index.
    cur: Option<(TimedPose, f64, usize)>,
    next_frame: usize,
    pushed: usize,
}

impl<'p> Resampler<'p> {
    pub fn new(plan: &'p Plan) -> Self {
        Resampler {
            plan,
            seg: 0,
            t_first: 0,
            cur: None,
            next_frame: 0,
            pushed: 0,
        }
    }

    /// The next pose (the same poses, in the same order, as the plan was built from); the frames before it
    /// go to `out` with their sources.
    pub fn push(
        &mut self,
        p: TimedPose,
        out: &mut dyn FnMut(&TimedPose, FrameSource) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let new = match &self.cur {
            None => true,
            Some((c, _, _)) => p.restart() || p.t_us < c.t_us,
        };
        if new {
            if self.cur.is_some() {
                self.seg += 1;
            }
            self.t_first = p.t_us;
        }
        let start = *self
            .plan
            .starts
            .get(self.seg)
            .ok_or_else(|| anyhow::anyhow!("the poses differ from the plan's"))?;
        let at = start + (p.t_us - self.t_first) as f64;
        let index = self.pushed;
        if let Some((a, at_a, ia)) = &self.cur {
            while self.next_frame < self.plan.frames {
                let t = self.next_frame as f64 * self.plan.step_us;
                if t >= at {
                    break;
                }
                let (f, src) = if new {
                    let src = FrameSource {
                        a: *ia,
                        b: *ia,
                        s: 0.0,
                    };
                    (TimedPose::frame(self.next_frame, t, a, a, 0.0), src)
                } else {
                    let span = at - at_a;
                    let s = if span > 0.0 {
                        ((t - at_a) / span).clamp(0.0, 1.0) as f32
                    } else {
                        0.0
                    };
                    let src = FrameSource {
                        a: *ia,
                        b: index,
                        s,
                    };
                    (TimedPose::frame(self.next_frame, t, a, &p, s), src)
                };
                out(&f, src)?;
                self.next_frame += 1;
            }
        }
        self.cur = Some((p, at, index));
        self.pushed += 1;
        Ok(())
    }

    /// The frames after the last pose (it is held); returns the number of frames written in all.
    pub fn finish(
        mut self,
        out: &mut dyn FnMut(&TimedPose, FrameSource) -> anyhow::Result<()>,
    ) -> anyhow::Result<usize> {
        if let Some((a, _, ia)) = &self.cur {
            while self.next_frame < self.plan.frames {
                let t = self.next_frame as f64 * self.plan.step_us;
                let src = FrameSource {
                    a: *ia,
                    b: *ia,
                    s: 0.0,
                };
                out(&TimedPose::frame(self.next_frame, t, a, a, 0.0), src)?;
                self.next_frame += 1;
            }
        }
        Ok(self.next_frame)
    }
}

/// The plan of poses held in memory.
pub fn plan(poses: &[TimedPose], rate_hz: f64) -> anyhow::Result<Plan> {
    let mut b = PlanBuilder::new();
    for p in poses {
        b.push(p.t_us, p.host_ns, p.restart());
    }
    b.finish(rate_hz)
}

/// The frames of poses held in memory, each with its source, in order, to `out`.
fn each_frame(
    poses: &[TimedPose],
    rate_hz: f64,
    out: &mut dyn FnMut(&TimedPose, FrameSource) -> anyhow::Result<()>,
) -> anyhow::Result<usize> {
    let plan = plan(poses, rate_hz)?;
    let mut r = Resampler::new(&plan);
    for p in poses {
        r.push(*p, out)?;
    }
    r.finish(out)
}

/// The take's uniform timeline at `rate_hz` (see the module docs): the source of each frame.
pub fn timeline(poses: &[TimedPose], rate_hz: f64) -> anyhow::Result<Vec<FrameSource>> {
    let mut out = Vec::new();
    each_frame(poses, rate_hz, &mut |_, src| {
        out.push(src);
        Ok(())
    })?;
    Ok(out)
}

/// Poses resampled onto the take's uniform timeline ([`Plan`], [`Resampler`]), in memory.
pub fn uniform_frames(poses: &[TimedPose], rate_hz: f64) -> anyhow::Result<Vec<TimedPose>> {
    let mut out = Vec::new();
    each_frame(poses, rate_hz, &mut |f, _| {
        out.push(*f);
        Ok(())
    })?;
    Ok(out)
}

/// How the performer's skeleton is written as BVH: every joint (fingers included) depth-first, the root with
/// position and ZXY rotation channels, the others with ZXY rotations.
#[derive(Clone)]
pub struct BvhLayout {
    /// The joints as written (no frames).
    pub header: Bvh,
    /// `position[i]`: where skeleton joint `i` is written.
    position: Vec<usize>,
}

impl BvhLayout {
    pub fn new(skel: &Skeleton, rate_hz: f64) -> anyhow::Result<Self> {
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
            let channels = Channel::for_joint(j.parent.is_none(), rot);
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
        Ok(BvhLayout {
            header: Bvh {
                joints,
                frame_time: 1.0 / rate_hz,
                frames: Vec::new(),
                num_channels: ch,
            },
            position,
        })
    }

    /// Channels per frame.
    pub fn channels(&self) -> usize {
        self.header.num_channels
    }

    /// Each joint's rotation channels: (the pose's bone index, where its three ZXY angles start in a row), in
    /// the skeleton's order, as [`Self::row`] fills them.
    pub fn rotations(&self) -> Vec<(usize, usize)> {
        (0..self.position.len())
            .map(|ji| {
                let j = &self.header.joints[self.position[ji]];
                (ji, j.channel_offset + j.channels.len() - 3)
            })
            .collect()
    }

    /// One frame's channel values into `row` (`prev`: the previous frame's, so angles stay continuous).
    pub fn row(&self, f: &TimedPose, prev: Option<&[f32]>, row: &mut [f32]) {
        let order = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
        row[0] = f.root.x;
        row[1] = f.root.y;
        row[2] = f.root.z;
        for (ji, q) in f.local.iter().enumerate().take(self.position.len()) {
            let j = &self.header.joints[self.position[ji]];
            let o = j.channel_offset + j.channels.len() - 3;
            let p3 = prev.map(|p| [p[o], p[o + 1], p[o + 2]]);
            row[o..o + 3].copy_from_slice(&crate::formats::bvh::quat_to_euler(*q, order, p3));
        }
    }
}

/// Poses held in memory as BVH in memory (for FBX, which is written from a whole [`Bvh`]): the performer
/// skeleton on the take's uniform timeline.
pub fn to_bvh(skel: &Skeleton, poses: &[TimedPose], rate_hz: f64) -> anyhow::Result<Bvh> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    let layout = BvhLayout::new(skel, rate_hz)?;
    let ch = layout.channels();
    let mut bvh = layout.header.clone();
    let mut prev: Option<Vec<f32>> = None;
    let mut row = vec![0f32; ch];
    each_frame(poses, rate_hz, &mut |f, _| {
        layout.row(f, prev.as_deref(), &mut row);
        bvh.frames.extend_from_slice(&row);
        prev.get_or_insert_with(|| vec![0.0; ch])
            .copy_from_slice(&row);
        Ok(())
    })?;
    Ok(bvh)
}

pub use crate::formats::character_bvh::{character_bvh, CharacterBvhInfo};

#[cfg(test)]
mod tests {
    use super::*;
    use mocap_solve::humanoid::{self, Proportions};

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
        for (name, poses, want) in cases {
            let timed: Vec<TimedPose> = poses
                .iter()
                .enumerate()
                .map(|(i, &(t_us, host_ms, restart))| TimedPose {
                    seq: i as u64,
                    t_us,
                    host_ns: host_ms.map(|ms| 1_700_000_000_000_000_000 + ms * 1_000_000),
                    flags: if restart { FLAG_GAP } else { 0 },
                    root: Vec3::ZERO,
                    local: [Quat::IDENTITY; BONES],
                    feet: 0,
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
            seq: 0,
            t_us: 0,
            host_ns: None,
            flags: 0,
            root: Vec3::new(0.1, 0.9, 0.2),
            local,
            feet: 0,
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
