//! Real motion clips as humanoid motion: joint mapping, units, up axis, T-pose frames and hinge alignment.
//!
//! A BVH clip comes with its own names, rest pose, up axis and units. This module finds the clip joint behind
//! each humanoid bone (from the tree's structure plus a few keywords, so CMU, Mixamo-like and Bandai names all
//! work), converts to metres and Y up, turns the clip so it starts facing +Z, and expresses every bone's motion
//! as a world rotation in the T-pose frames of [`mocap_solve::humanoid`]: identity in the T-pose, the bone's direction
//! equal to the clip's. Elbows and knees get frames whose hinge lies on the given hinge axes (a suit strapped on
//! follows the performer's joints).

use crate::formats::bvh::Bvh;
use anyhow::bail;
use glam::{Mat3, Quat, Vec3};
use mocap_solve::humanoid::{self, idx, Proportions, BONES};
use mocap_solve::skeleton::{Skeleton, WorldTransform};

/// Humanoid bone → clip joint.
pub type JointMap = crate::retarget::bonemap::JointMap;

/// Finds the clip joint behind each humanoid body bone (fingers, eyes and jaw are not mapped from BVH clips):
/// the structural mapper of [`crate::retarget::bonemap::map_body`], on the clip's names and tree.
pub fn map_joints(bvh: &Bvh) -> anyhow::Result<JointMap> {
    let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    crate::retarget::bonemap::map_body(&names, &parents, None)
}

/// A clip as humanoid motion, in metres, Y up, starting at the origin facing +Z, floor at y = 0.
#[derive(Debug, Clone)]
pub struct HumanoidMotion {
    pub name: String,
    /// Seconds between frames.
    pub frame_time: f64,
    /// Per frame, per humanoid bone: world rotation in T-pose frames (identity in the T-pose).
    pub world: Vec<[Quat; 55]>,
    /// Per frame: the Hips joint's position.
    pub root: Vec<Vec3>,
    /// The performer skeleton implied by the clip (T-pose offsets in humanoid frames).
    pub skeleton: Skeleton,
    pub proportions: Proportions,
    /// Which humanoid bones the clip drives.
    pub mapped: [bool; 55],
    /// Metres per clip unit and the detected up axis, for the record.
    pub unit_scale: f32,
    pub up_axis: &'static str,
}

impl HumanoidMotion {
    pub fn frames(&self) -> usize {
        self.world.len()
    }

    /// Local rotations (relative to the parent bone) of frame `f`.
    pub fn local(&self, f: usize, out: &mut [Quat; 55]) {
        for (i, j) in self.skeleton.joints().iter().enumerate() {
            out[i] = match j.parent {
                None => self.world[f][i],
                Some(p) => (self.world[f][p].conjugate() * self.world[f][i]).normalize(),
            };
        }
    }
}

/// The hinge axis of each limb, in T-pose frames: (elbow axis, knee axis) for left and right.
#[derive(Debug, Clone, Copy)]
pub struct Hinges {
    pub left_elbow: Vec3,
    pub right_elbow: Vec3,
    pub left_knee: Vec3,
    pub right_knee: Vec3,
}

impl Default for Hinges {
    fn default() -> Self {
        Hinges {
            left_elbow: -Vec3::Y,
            right_elbow: Vec3::Y,
            left_knee: Vec3::X,
            right_knee: Vec3::X,
        }
    }
}

/// Candidate length units and the factor to metres.
pub(crate) const UNITS: [(&str, f32); 5] = [
    ("m", 1.0),
    ("cm", 0.01),
    ("mm", 0.001),
    ("in", 0.0254),
    ("cmu", 0.056_444),
];

/// Converts a clip into humanoid motion.
/// Longest frame time a clip may have, seconds (a BVH's rate is at least 0.1 frames per second).
pub const MAX_FRAME_TIME: f64 = 10.0;

pub fn from_bvh(bvh: &Bvh, name: &str, hinges: Hinges) -> anyhow::Result<HumanoidMotion> {
    let map = map_joints(bvh)?;
    let nf = bvh.num_frames();
    if nf == 0 {
        bail!("clip has no frames");
    }
    if !(bvh.frame_time > 0.0 && bvh.frame_time <= MAX_FRAME_TIME) {
        bail!(
            "Frame Time {:e} s is not a frame time (0 < t <= {MAX_FRAME_TIME} s)",
            bvh.frame_time
        );
    }
    let nj = bvh.joints.len();
    // Forward kinematics of every frame, in clip units and axes.
    let mut poses: Vec<Vec<(Quat, Vec3)>> = Vec::with_capacity(nf);
    let mut buf = Vec::with_capacity(nj);
    for f in 0..nf {
        bvh.world_pose(f, &mut buf);
        poses.push(buf.clone());
    }
    let j = |b: usize| map[b].expect("mapped");
    // Up axis: head minus feet at frame 0.
    let p0 = &poses[0];
    let feet = (p0[j(idx::L_FOOT)].1 + p0[j(idx::R_FOOT)].1) * 0.5;
    let up_clip = p0[j(idx::HEAD)].1 - feet;
    let (up_axis, basis) = {
        let a = up_clip.abs();
        if a.y >= a.x && a.y >= a.z {
            if up_clip.y > 0.0 {
                ("+Y", Quat::IDENTITY)
            } else {
                ("-Y", Quat::from_rotation_x(std::f32::consts::PI))
            }
        } else if a.z >= a.x {
            if up_clip.z > 0.0 {
                ("+Z", Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2))
            } else {
                ("-Z", Quat::from_rotation_x(std::f32::consts::FRAC_PI_2))
            }
        } else if up_clip.x > 0.0 {
            ("+X", Quat::from_rotation_z(std::f32::consts::FRAC_PI_2))
        } else {
            ("-X", Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2))
        }
    };
    // Units: the choice that makes the head joint's height most plausible (about 1.5 m for an adult).
    let head_h = up_clip.length();
    let (_, scale) = UNITS
        .iter()
        .copied()
        .min_by(|a, b| {
            ((head_h * a.1 / 1.5).ln().abs()).total_cmp(&(head_h * b.1 / 1.5).ln().abs())
        })
        .expect("units");
    // Heading: the hips' left axis at frame 0 becomes +X, so the performer faces +Z.
    let left0 = basis * (p0[j(idx::L_UPPER_LEG)].1 - p0[j(idx::R_UPPER_LEG)].1);
    let yaw = (-left0.z).atan2(left0.x);
    let heading = Quat::from_rotation_y(-yaw);
    let world_change = (heading * basis).normalize();
    let to_world = |p: Vec3| world_change * p * scale;

    // Bone tails: the head of the first mapped descendant along the template's primary chain.
    let template = humanoid::skeleton(&Proportions::for_height(1.75));
    let primary = primary_children(&template);
    let tail_joint = |b: usize| -> Option<usize> {
        let mut c = primary[b];
        while let Some(k) = c {
            if let Some(m) = map[k] {
                return Some(m);
            }
            c = primary[k];
        }
        None
    };
    // Clip-local tail vectors (frame 0), in clip units.
    let local_vec = |f: usize, from: usize, to_point: Vec3| {
        poses[f][from].0.conjugate() * (to_point - poses[f][from].1)
    };
    let end_site = |c: usize| {
        bvh.joints[c]
            .end_site
            .map(|e| poses[0][c].1 + poses[0][c].0 * e)
    };

    // Frame offsets C_b (T-pose frame → clip joint frame), parents first.
    let mut c_of: [Quat; 55] = [Quat::IDENTITY; 55];
    let mut has_frame = [false; 55];
    let hinge_for = |b: usize| match b {
        idx::L_UPPER_ARM | idx::L_LOWER_ARM => Some(hinges.left_elbow),
        idx::R_UPPER_ARM | idx::R_LOWER_ARM => Some(hinges.right_elbow),
        idx::L_UPPER_LEG | idx::L_LOWER_LEG => Some(hinges.left_knee),
        idx::R_UPPER_LEG | idx::R_LOWER_LEG => Some(hinges.right_knee),
        _ => None,
    };
    for b in 0..55 {
        let d = humanoid::rest_direction(&template, b);
        let parent_c = template
            .parent(b)
            .map(|p| c_of[p])
            .unwrap_or(Quat::IDENTITY);
        let Some(cj) = map[b] else {
            // Not driven by the clip: it moves with its parent (local identity), in the parent's clip frame.
            c_of[b] = parent_c;
            continue;
        };
        // When the bone's parent is unmapped, its frame is the clip joint's own: relate to the mapped ancestor.
        let parent_c = match template.parent(b) {
            Some(p) if !has_frame[p] => nearest_mapped_frame(&template, &has_frame, &c_of, p),
            _ => parent_c,
        };
        let tail_point = tail_joint(b)
            .map(|t| poses[0][t].1)
            .or_else(|| end_site(cj));
        let u = tail_point
            .map(|t| local_vec(0, cj, t))
            .filter(|v| v.length() > 1e-6)
            .map(|v| v.normalize());
        has_frame[b] = true;
        c_of[b] = match (b, u) {
            (idx::HIPS, Some(u)) => {
                let l = local_vec(0, cj, poses[0][j(idx::L_UPPER_LEG)].1);
                let r = local_vec(0, cj, poses[0][j(idx::R_UPPER_LEG)].1);
                frame_from(Vec3::Y, u, Vec3::X, l - r)
            }
            (_, Some(u)) if hinge_for(b).is_some() => {
                let h = hinge_for(b).unwrap();
                let (upper, lower) = match b {
                    idx::L_UPPER_ARM | idx::L_LOWER_ARM => (idx::L_UPPER_ARM, idx::L_LOWER_ARM),
                    idx::R_UPPER_ARM | idx::R_LOWER_ARM => (idx::R_UPPER_ARM, idx::R_LOWER_ARM),
                    idx::L_UPPER_LEG | idx::L_LOWER_LEG => (idx::L_UPPER_LEG, idx::L_LOWER_LEG),
                    _ => (idx::R_UPPER_LEG, idx::R_LOWER_LEG),
                };
                match estimate_hinge(
                    &poses,
                    j(upper),
                    j(lower),
                    tail_joint(upper),
                    tail_joint(lower),
                ) {
                    Some((h_upper, h_lower)) => {
                        let hb = if b == upper { h_upper } else { h_lower };
                        frame_from(d, u, h, hb)
                    }
                    None => {
                        parent_c
                            * Quat::from_rotation_arc(d, (parent_c.conjugate() * u).normalize())
                    }
                }
            }
            (_, Some(u)) => {
                parent_c * Quat::from_rotation_arc(d, (parent_c.conjugate() * u).normalize())
            }
            (_, None) => parent_c,
        };
    }

    // Floor: the lowest planted foot joints; every frame's world rotations and root.
    let mut world = Vec::with_capacity(nf);
    let mut root = Vec::with_capacity(nf);
    let origin = to_world(p0[j(idx::HIPS)].1);
    for (f, pose) in poses.iter().enumerate() {
        let mut w = [Quat::IDENTITY; 55];
        for b in 0..55 {
            w[b] = match map[b] {
                Some(cj) => {
                    let mut q = (world_change * pose[cj].0 * c_of[b]).normalize();
                    // Unmapped clip joints between this bone and its tail may bend it: follow the real direction.
                    if let Some(t) = tail_joint(b) {
                        let actual = world_change * (poses[f][t].1 - pose[cj].1);
                        if actual.length() > 1e-6 {
                            let d = humanoid::rest_direction(&template, b);
                            q = (Quat::from_rotation_arc((q * d).normalize(), actual.normalize())
                                * q)
                                .normalize();
                        }
                    }
                    q
                }
                None => template.parent(b).map(|p| w[p]).unwrap_or(Quat::IDENTITY),
            };
        }
        world.push(w);
        root.push(to_world(pose[j(idx::HIPS)].1) - Vec3::new(origin.x, 0.0, origin.z));
    }

    // The performer skeleton: T-pose offsets from frame 0, in humanoid frames, in metres.
    let mut skel = template.clone();
    let mut mapped = [false; 55];
    for b in 0..55 {
        mapped[b] = map[b].is_some();
    }
    // Head position of each humanoid bone at frame 0 (world, metres), unmapped ones at their parent's head
    // (or for a missing UpperChest, at the head of the neck).
    let mut head_pos = [Vec3::ZERO; 55];
    for b in 0..55 {
        head_pos[b] = match map[b] {
            Some(cj) => to_world(p0[cj].1),
            None => match template.parent(b) {
                Some(p) if b < 25 => tail_joint(p)
                    .map(|t| to_world(p0[t].1))
                    .unwrap_or(head_pos[p]),
                Some(p) => head_pos[p],
                None => Vec3::ZERO,
            },
        };
    }
    let w0 = &world[0];
    for b in 1..25 {
        let p = template.parent(b).expect("non-root");
        let off = w0[p].conjugate() * (head_pos[b] - head_pos[p]);
        skel.joints_mut()[b].offset = off;
    }
    // Tails: towards the primary child, or from the clip's end sites for leaves, else scaled template.
    for b in 0..25 {
        let d = humanoid::rest_direction(&template, b);
        let len = match (primary[b], map[b]) {
            (Some(c), _) if c < 25 => skel.joints()[c].offset.length(),
            (_, Some(cj)) => end_site(cj)
                .map(|e| (to_world(e) - to_world(p0[cj].1)).length())
                .unwrap_or(0.0),
            _ => 0.0,
        };
        let len = if len > 1e-4 {
            len
        } else {
            template.joints()[b].tail.length()
        };
        skel.joints_mut()[b].tail = d * len;
    }
    let lens: Vec<f32> = skel.joints().iter().map(|j| j.offset.length()).collect();
    let len = |b: usize| lens[b];
    let mut props = Proportions::from_limbs(
        [len(idx::L_LOWER_ARM), len(idx::R_LOWER_ARM)],
        [len(idx::L_HAND), len(idx::R_HAND)],
        [len(idx::L_LOWER_LEG), len(idx::R_LOWER_LEG)],
        [len(idx::L_FOOT), len(idx::R_FOOT)],
    );
    // Fingers from the template, scaled with the forearm.
    let finger_scale = (props.lower_arm[0] + props.lower_arm[1]) / 2.0 / 0.25;
    for b in 25..55 {
        let t = &template.joints()[b];
        let (o, tl) = (t.offset * finger_scale, t.tail * finger_scale);
        skel.joints_mut()[b].offset = o;
        skel.joints_mut()[b].tail = tl;
    }
    // Floor and ankle height from the feet: the 5th percentile of the lowest foot joint.
    let mut lows: Vec<f32> = Vec::with_capacity(nf);
    let mut ankles: Vec<f32> = Vec::with_capacity(nf);
    for pose in &poses {
        let mut lo = f32::INFINITY;
        let mut an = f32::INFINITY;
        for b in [idx::L_FOOT, idx::R_FOOT, idx::L_TOES, idx::R_TOES] {
            if let Some(cj) = map[b] {
                let y = to_world(pose[cj].1).y;
                lo = lo.min(y);
                if b == idx::L_FOOT || b == idx::R_FOOT {
                    an = an.min(y);
                }
            }
        }
        lows.push(lo);
        ankles.push(an);
    }
    let pct = |v: &mut Vec<f32>, p: f32| {
        v.sort_by(f32::total_cmp);
        v[((v.len() - 1) as f32 * p) as usize]
    };
    let ball_height = 0.25 * props.ankle_height;
    let floor = pct(&mut lows, 0.05) - ball_height;
    let ankle_h = (pct(&mut ankles, 0.05) - floor).clamp(0.03, 0.2);
    props.ankle_height = ankle_h;
    let (hl, hr) = (
        skel.joints()[idx::L_UPPER_LEG].offset,
        skel.joints()[idx::R_UPPER_LEG].offset,
    );
    props.hip_width = (hl.x - hr.x).abs().max(0.05);
    props.hip_drop = -(hl.y + hr.y) / 2.0;
    let (fl, fr) = (
        skel.joints()[idx::L_TOES].offset,
        skel.joints()[idx::R_TOES].offset,
    );
    props.foot_forward = ((fl.z + fr.z) / 2.0).max(0.05);
    props.heel_back = 0.35 * props.foot_forward;
    for r in root.iter_mut() {
        r.y -= floor;
    }
    Ok(HumanoidMotion {
        name: name.to_string(),
        frame_time: bvh.frame_time,
        world,
        root,
        skeleton: skel,
        proportions: props,
        mapped,
        unit_scale: scale,
        up_axis,
    })
}

/// The frame of the nearest ancestor that has one (used when a bone's parent is not in the clip).
fn nearest_mapped_frame(s: &Skeleton, has: &[bool; 55], c: &[Quat; 55], mut p: usize) -> Quat {
    loop {
        if has[p] {
            return c[p];
        }
        match s.parent(p) {
            Some(q) => p = q,
            None => return Quat::IDENTITY,
        }
    }
}

/// Each template bone's primary child: the one its tail points at.
pub fn primary_children(s: &Skeleton) -> [Option<usize>; 55] {
    let mut out = [None; 55];
    for (b, slot) in out.iter_mut().enumerate() {
        let tail = s.joints()[b].tail;
        *slot = s
            .children(b)
            .find(|&c| (s.joints()[c].offset - tail).length() < 1e-5);
        if b == idx::HIPS {
            *slot = Some(idx::SPINE);
        }
        if b == idx::L_HAND || b == idx::R_HAND {
            *slot = None;
        }
    }
    out
}

/// The rotation taking humanoid axes (`a` primary, `b` secondary) onto clip-local axes (`u`, `v`).
fn frame_from(a: Vec3, u: Vec3, b: Vec3, v: Vec3) -> Quat {
    let a = a.normalize();
    let b = (b - a * a.dot(b)).normalize();
    let u = u.normalize();
    let v = v - u * u.dot(v);
    let v = if v.length() < 1e-6 {
        u.any_orthonormal_vector()
    } else {
        v.normalize()
    };
    let from = Mat3::from_cols(a, b, a.cross(b));
    let to = Mat3::from_cols(u, v, u.cross(v));
    Quat::from_mat3(&(to * from.transpose())).normalize()
}

/// The flexion axis of a hinge (elbow or knee), in the upper and in the lower segment's clip frames, from how
/// the segments bend over the clip. `None` when the clip barely bends it.
fn estimate_hinge(
    poses: &[Vec<(Quat, Vec3)>],
    upper: usize,
    lower: usize,
    upper_tail: Option<usize>,
    lower_tail: Option<usize>,
) -> Option<(Vec3, Vec3)> {
    let (ut, lt) = (upper_tail?, lower_tail?);
    let mut sum_u = Vec3::ZERO;
    let mut sum_l = Vec3::ZERO;
    for p in poses {
        let du = p[ut].1 - p[upper].1;
        let dl = p[lt].1 - p[lower].1;
        if du.length() < 1e-9 || dl.length() < 1e-9 {
            continue;
        }
        let n = du.normalize().cross(dl.normalize());
        // Weight by the bend (|n| = sin of the angle), in each segment's own frame.
        sum_u += p[upper].0.conjugate() * n;
        sum_l += p[lower].0.conjugate() * n;
    }
    let frames = poses.len().max(1) as f32;
    // Needs on average at least ~5° of bend.
    if sum_u.length() / frames < 0.08 {
        return None;
    }
    Some((sum_u.normalize(), sum_l.normalize()))
}

/// World transforms of a humanoid motion frame on its own skeleton (root at `root`).
pub fn frame_fk(skel: &Skeleton, world: &[Quat; 55], root: Vec3, out: &mut [WorldTransform; 55]) {
    for (b, j) in skel.joints().iter().enumerate() {
        out[b] = match j.parent {
            None => WorldTransform {
                rotation: world[b],
                position: root,
            },
            Some(p) => WorldTransform {
                rotation: world[b],
                position: out[p].position + world[p] * j.offset,
            },
        };
    }
}

/// Index of a bone by name, for callers holding names.
pub fn bone(name: &str) -> Option<usize> {
    BONES.iter().position(|b| *b == name)
}
