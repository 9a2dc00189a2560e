//! Analytic two-bone IK for limbs (thigh–shin, upper arm–forearm): law of cosines, a pole for the knee or
//! elbow plane, and soft reach near full extension.
//!
//! Everything is in world space (the frame of [`mocap_solve::skeleton::Skeleton::forward`]), f32, metres. The result
//! is two world-space rotation deltas: the root joint's new world rotation is `root_delta · old`, the mid
//! joint's is `mid_delta · old` (`mid_delta` includes the motion the root gives it). The upper bone keeps its
//! twist relative to the bend plane, so a hinge that bent in the old plane bends in the new one.

use glam::{Mat3, Quat, Vec3};
use mocap_solve::skeleton::{Pose, Skeleton, WorldTransform};

/// Where the knee or elbow should point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pole {
    /// A world direction; the mid joint bends toward it, across the root–target line.
    Direction(Vec3),
    /// A world point the mid joint bends toward (for instance the source performer's knee, scaled).
    Point(Vec3),
}

/// A two-bone problem: current world positions of the limb's joints, the goal and the bend settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoBone {
    pub root: Vec3,
    pub mid: Vec3,
    pub end: Vec3,
    pub target: Vec3,
    pub pole: Pole,
    /// Soft reach: the fraction of the full reach (upper + lower length) over which the limb eases into
    /// extension, in [0, 1). 0 is a hard clamp (exact up to full extension); with `s > 0`, targets closer than
    /// `(1 − s)` of the full reach are still met exactly and farther ones are approached smoothly, never
    /// quite straightening the limb (no knee pop).
    pub soft: f32,
}

/// The solution of a [`TwoBone`] problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoBoneSolution {
    /// Pre-multiplies the root joint's world rotation (rotation about the root joint).
    pub root_delta: Quat,
    /// Pre-multiplies the mid joint's world rotation (about the mid joint, root motion included).
    pub mid_delta: Quat,
    /// New world positions of the mid and end joints.
    pub mid: Vec3,
    pub end: Vec3,
    /// The end lands on the target (within 1e-5 of the limb's length, or 1e-6 m).
    pub reached: bool,
}

/// Below this a length counts as zero (metres).
const EPS: f32 = 1e-7;

/// The component of `v` normal to unit `axis`, normalised, if it is long enough to define a direction.
fn normal_part(v: Vec3, axis: Vec3, scale: f32) -> Option<Vec3> {
    let p = v - axis * v.dot(axis);
    (p.length() > 1e-5 * scale.max(EPS)).then(|| p.normalize())
}

/// The shortest rotation taking unit `from` to unit `to`, exact for small angles too (glam's
/// `from_rotation_arc` rounds angles under about 7e-4 rad to none in f32); a half turn goes about `half_axis`.
fn arc(from: Vec3, to: Vec3, half_axis: Vec3) -> Quat {
    let c = from.cross(to);
    let w = 1.0 + from.dot(to);
    if w < 1e-6 {
        return Quat::from_axis_angle(half_axis, std::f32::consts::PI);
    }
    Quat::from_xyzw(c.x, c.y, c.z, w).normalize()
}

/// The distance the limb actually reaches for a target at `dist`, limbs `l1`, `l2`.
pub fn soft_reach(dist: f32, l1: f32, l2: f32, soft: f32) -> f32 {
    let full = l1 + l2;
    let soft = soft.clamp(0.0, 0.999);
    let start = full * (1.0 - soft);
    let band = full - start;
    let d = if soft > 0.0 && dist > start {
        start + band * (1.0 - (-(dist - start) / band).exp())
    } else {
        dist
    };
    d.clamp((l1 - l2).abs(), full)
}

/// Solves a two-bone limb. Never returns NaN: a zero-length bone aims the other one, a target on the root
/// keeps the current limb direction, and a pole along the root–target line falls back to the current bend.
pub fn two_bone(p: &TwoBone) -> TwoBoneSolution {
    let (a, b, c) = (p.root, p.mid, p.end);
    let l1 = (b - a).length();
    let l2 = (c - b).length();
    let full = l1 + l2;
    let finish = |root_delta: Quat, mid_delta: Quat| {
        let root_delta = root_delta.normalize();
        let mid_delta = mid_delta.normalize();
        let mid = a + root_delta * (b - a);
        let end = mid + mid_delta * (c - b);
        let reached = (end - p.target).length() <= (1e-5 * full).max(1e-6);
        TwoBoneSolution {
            root_delta,
            mid_delta,
            mid,
            end,
            reached,
        }
    };
    if full.is_nan() || full <= EPS || !p.target.is_finite() {
        return finish(Quat::IDENTITY, Quat::IDENTITY);
    }
    let d = p.target - a;
    let dist = d.length();
    if l1 <= EPS || l2 <= EPS {
        // One bone: aim it.
        let from = (c - a).normalize_or_zero();
        let to = d.normalize_or_zero();
        let q = if from == Vec3::ZERO || to == Vec3::ZERO {
            Quat::IDENTITY
        } else {
            arc(from, to, from.any_orthonormal_vector())
        };
        return finish(q, q);
    }
    let u = (b - a) / l1;
    let w = (c - b) / l2;
    let dir = if dist > 1e-6 * full {
        d / dist
    } else {
        (c - a).normalize_or(u)
    };
    let pole = match p.pole {
        Pole::Direction(v) => v,
        Pole::Point(x) => x - a,
    };
    let bend = normal_part(pole, dir, full)
        .or_else(|| normal_part(b - a, dir, full))
        .unwrap_or_else(|| dir.any_orthonormal_vector());
    let reach = soft_reach(dist, l1, l2, p.soft).max(EPS);
    // Law of cosines in f64: near full extension √(1 − cos²) would lose half the digits of an f32.
    let (l1d, l2d, rd) = (l1 as f64, l2 as f64, reach as f64);
    let cos_a = ((l1d * l1d + rd * rd - l2d * l2d) / (2.0 * l1d * rd)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let (cos_a, sin_a) = (cos_a as f32, sin_a as f32);
    let u_new = (cos_a * dir + sin_a * bend).normalize();
    let w_new = ((reach * dir - l1 * u_new) / l2).normalize_or(u_new);
    let n_new = bend.cross(dir).normalize();
    // The old bend plane's normal, with the same orientation convention (bend × direction).
    let n_old = {
        let n = u.cross(w);
        if n.length() > 1e-4 {
            n.normalize()
        } else {
            let b_old = normal_part(pole, u, full)
                .or_else(|| normal_part(bend, u, full))
                .unwrap_or_else(|| u.any_orthonormal_vector());
            b_old.cross(u).normalize()
        }
    };
    let frame = |x: Vec3, n: Vec3| Mat3::from_cols(x, n, x.cross(n));
    let root_delta = Quat::from_mat3(&(frame(u_new, n_new) * frame(u, n_old).transpose()));
    // The lower bone turns in the new plane, about its normal: the shortest arc unless it is a half turn,
    // whose shortest-arc axis is arbitrary.
    let v = root_delta * w;
    let bend_q = if v.dot(w_new) > -0.99 {
        arc(v, w_new, n_new)
    } else {
        let beta = n_new.dot(v.cross(w_new)).atan2(v.dot(w_new));
        let bent = Quat::from_axis_angle(n_new, beta);
        // A limb that was nearly straight has its old plane only approximately; remove the tiny residual.
        arc(bent * v, w_new, n_new) * bent
    };
    let mid_delta = bend_q * root_delta;
    finish(root_delta, mid_delta)
}

impl TwoBoneSolution {
    /// Writes the solution into `pose` as local rotations of `root` and `mid`. `world` is the forward
    /// kinematics of `pose` before the solve; `mid` must descend from `root`, and any joints between them keep
    /// their local rotations. The end joint keeps its local rotation too (its world rotation follows
    /// `mid_delta`); set it afterwards to plant a foot's orientation.
    pub fn apply(
        &self,
        skeleton: &Skeleton,
        world: &[WorldTransform],
        root: usize,
        mid: usize,
        pose: &mut Pose,
    ) {
        let joints = skeleton.joints();
        let parent_rot = |i: usize| {
            joints[i]
                .parent
                .map(|p| world[p].rotation)
                .unwrap_or(Quat::IDENTITY)
        };
        let local = |i: usize, parent: Quat, world_rot: Quat| {
            (joints[i].rest_rotation.conjugate() * parent.conjugate() * world_rot).normalize()
        };
        pose.rotations[root] = local(
            root,
            parent_rot(root),
            self.root_delta * world[root].rotation,
        );
        pose.rotations[mid] = local(
            mid,
            self.root_delta * parent_rot(mid),
            self.mid_delta * world[mid].rotation,
        );
    }
}
