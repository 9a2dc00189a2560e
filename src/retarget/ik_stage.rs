//! The retargeting IK stage: the frame's goals met on the character's [`Rig`], within its joint limits.
//!
//! Per frame: the transferred pose is projected onto the rig's limits (keeping bone directions where the
//! limits allow), then each limb with a goal is solved, legs first:
//! 1. analytic two-bone IK ([`crate::retarget::ik::two_bone`]) on upper/middle/end (hip-knee-ankle,
//!    shoulder-elbow-wrist), the pole at the transferred knee or elbow so the limb bends the way the performer's
//!    does, with soft reach near full extension (no knee pop);
//! 2. the upper and middle joints are clamped into their limits; if that moves the end off the goal by more
//!    than the tolerance, damped least squares with limits ([`crate::retarget::ik::SkeletonIk`]) refines from the
//!    analytic solution over the longer chain: hip to ankle (all three knee axes, the template's tight
//!    side-bend and twist limits included), or clavicle to wrist for arms when the character has a clavicle;
//! 3. the end joint keeps its world rotation from the transfer (a planted foot keeps its tilt, a hand its
//!    orientation), clamped into its own limits;
//! 4. a planted foot must have its planted point (heel or ball, [`super::Anchor`]) on its anchor: if the
//!    ankle's limits or the reach left it off by more than the tolerance, DLS over hip and knee (all six axes,
//!    within their limits) with that point as the effector, the foot held as it is, puts it there; if the
//!    leg's limits still hold it off, the foot turns about the ankle (within its limits) onto the anchor and
//!    the leg follows, a few rounds, so the point stays put instead of sliding and snapping back.
//!
//! Before the legs, the hips come down when a planted foot would be out of reach (past the start of the soft
//! band): by just enough for the farther foot, at once, and back up over [`IkSettings::hip_release_s`], so a
//! performer whose planted foot drifts away does not drag the character's foot along (hand goals, relative
//! to the shoulders, come down with them).
//!
//! Joints between the limb's joints (twist bones, unmapped helpers) keep their local rotations. Nothing is
//! allocated per frame after construction.

use super::rig::Rig;
use super::{CharacterPose, IkGoals, IkStage, Retargeter};
use crate::formats::character::Character;
use crate::retarget::ik::{
    soft_reach, two_bone, IkParams, IkWorkspace, Pole, SkeletonGoal, SkeletonIk, TwoBone,
};
use glam::{Quat, Vec3};
use mocap_solve::humanoid::idx;
use mocap_solve::skeleton::{Pose, WorldTransform};
use serde::Serialize;

/// How the IK stage solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSettings {
    /// Soft reach: the fraction of a limb's full reach over which it eases into extension (see
    /// [`crate::retarget::ik::TwoBone::soft`]).
    pub soft: f32,
    /// Reach tolerance relative to the limb's length: an end farther than this from its goal after the
    /// limits are applied gets the DLS refinement.
    pub tolerance: f32,
    /// Most DLS iterations per limb and frame.
    pub max_iterations: u32,
    /// Which goals to meet.
    pub feet: bool,
    pub hands: bool,
    /// Lower the hips when a planted foot is out of reach; how long they take to come back up (seconds).
    pub hip_drop: bool,
    pub hip_release_s: f32,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            soft: 0.005,
            tolerance: 1e-4,
            max_iterations: 60,
            feet: true,
            hands: true,
            hip_drop: true,
            hip_release_s: 0.25,
        }
    }
}

/// What the stage did, summed over frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct IkStats {
    pub frames: u64,
    /// Analytic two-bone solves.
    pub two_bone: u64,
    /// DLS refinements (limits moved the analytic solution off the goal), and those that ended short of it.
    pub dls: u64,
    pub dls_short: u64,
    /// Joints the limit projection of the transferred pose clamped.
    pub clamped_joints: u64,
    /// Frames with the hips lowered for a planted foot's reach, and the most they came down (character units).
    pub hip_drop_frames: u64,
    pub max_hip_drop: f32,
}

#[derive(Debug, Clone)]
struct Limb {
    upper: usize,
    mid: usize,
    end: usize,
    /// Upper plus lower segment length (character units).
    length: f32,
    /// Where the middle joint points, in the upper joint's rig frame (knees forward, elbows back): the pole
    /// when the limb is nearly straight.
    front: Vec3,
    /// From the limb's root (the clavicle for arms when mapped) to the end joint's parent, the end joint as
    /// the effector point.
    dls: Option<SkeletonIk>,
    /// Feet: the heel and ball points (rig joint, offset in its frame), and DLS from the hip to the end
    /// joint's parent with a planted point as the effector.
    points: [Option<(usize, Vec3)>; 2],
    pivot_dls: Option<SkeletonIk>,
}

/// The IK stage for one character (built from its [`Retargeter`]).
#[derive(Debug, Clone)]
pub struct CharacterIk {
    rig: Rig,
    facing_inv: Quat,
    settings: IkSettings,
    stats: IkStats,
    legs: [Option<Limb>; 2],
    arms: [Option<Limb>; 2],
    pose: Pose,
    world: Vec<WorldTransform>,
    scratch: Vec<Quat>,
    ws: IkWorkspace,
    /// The hips' current drop (character units).
    drop: f32,
}

impl CharacterIk {
    pub fn new(r: &Retargeter) -> Self {
        Self::with_settings(r, IkSettings::default())
    }

    pub fn with_settings(r: &Retargeter, settings: IkSettings) -> Self {
        let rig = r.rig().clone();
        let map = &r.map().bones;
        let skel = rig.skeleton();
        let below = |j: usize, anc: usize| {
            let mut a = skel.parent(j);
            while let Some(p) = a {
                if p == anc {
                    return true;
                }
                a = skel.parent(p);
            }
            false
        };
        let mut rest = Vec::new();
        skel.forward(&Pose::rest(skel.len()), &mut rest);
        let limb =
            |u: usize, l: usize, e: usize, top: Option<usize>, front: Vec3| -> Option<Limb> {
                let (upper, mid, end) = (map[u]?, map[l]?, map[e]?);
                if !(below(mid, upper) && below(end, mid)) {
                    return None;
                }
                let length = (rest[mid].position - rest[upper].position).length()
                    + (rest[end].position - rest[mid].position).length();
                let root = map[top.unwrap_or(u)]
                    .filter(|&t| below(upper, t))
                    .unwrap_or(upper);
                let end_parent = skel.parent(end)?;
                let dls = SkeletonIk::new(skel, root, end_parent, skel.joints()[end].offset).ok();
                Some(Limb {
                    upper,
                    mid,
                    end,
                    length,
                    front,
                    dls,
                    points: [None, None],
                    pivot_dls: SkeletonIk::new(skel, upper, end_parent, Vec3::ZERO).ok(),
                })
            };
        let mut legs = [
            limb(
                idx::L_UPPER_LEG,
                idx::L_LOWER_LEG,
                idx::L_FOOT,
                None,
                Vec3::Z,
            ),
            limb(
                idx::R_UPPER_LEG,
                idx::R_LOWER_LEG,
                idx::R_FOOT,
                None,
                Vec3::Z,
            ),
        ];
        for (k, leg) in legs.iter_mut().enumerate() {
            let (Some(leg), Some(fp)) = (leg.as_mut(), r.foot_points(k)) else {
                continue;
            };
            for (slot, p) in leg.points.iter_mut().zip([fp.heel, fp.ball]) {
                if p.joint == leg.end || below(p.joint, leg.end) {
                    *slot = Some((p.joint, rig.point_offset(p.joint, p.offset)));
                }
            }
        }
        let arms = [
            limb(
                idx::L_UPPER_ARM,
                idx::L_LOWER_ARM,
                idx::L_HAND,
                Some(idx::L_SHOULDER),
                -Vec3::Z,
            ),
            limb(
                idx::R_UPPER_ARM,
                idx::R_LOWER_ARM,
                idx::R_HAND,
                Some(idx::R_SHOULDER),
                -Vec3::Z,
            ),
        ];
        let dof = legs
            .iter()
            .chain(&arms)
            .flatten()
            .flat_map(|l| l.dls.iter().chain(&l.pivot_dls).map(|d| d.dof()))
            .max()
            .unwrap_or(0);
        let n = rig.len();
        CharacterIk {
            facing_inv: r.facing().conjugate(),
            settings,
            stats: IkStats::default(),
            legs,
            arms,
            pose: Pose::rest(n),
            world: Vec::with_capacity(n),
            scratch: Vec::with_capacity(n),
            ws: IkWorkspace::with_dof(dof),
            drop: 0.0,
            rig,
        }
    }

    pub fn settings(&self) -> &IkSettings {
        &self.settings
    }

    pub fn stats(&self) -> &IkStats {
        &self.stats
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Meets one limb's goal (rig frame) in `pose`; `world` is its forward kinematics, before and after.
    /// `pivot`: a foot's planted point (heel 0, ball 1) and where it must be (rig frame).
    #[allow(clippy::too_many_arguments)]
    fn reach(
        rig: &Rig,
        limb: &mut Limb,
        target: Vec3,
        pivot: Option<(usize, Vec3)>,
        settings: &IkSettings,
        pose: &mut Pose,
        world: &mut Vec<WorldTransform>,
        ws: &mut IkWorkspace,
        stats: &mut IkStats,
    ) {
        let keep = world[limb.end].rotation;
        let point = pivot.and_then(|(k, at)| limb.points[k].map(|p| (p, at)));
        let refine_end = point.is_none();
        Self::reach_once(
            rig,
            limb.upper,
            limb.mid,
            limb.end,
            limb.length,
            limb.front,
            &mut limb.dls,
            refine_end,
            target,
            keep,
            settings,
            pose,
            world,
            ws,
            stats,
        );
        let (Some(((joint, offset), at)), Some(dls)) = (point, limb.pivot_dls.as_mut()) else {
            return;
        };
        let skel = rig.skeleton();
        let tol = settings.tolerance * limb.length;
        let here = world[joint].position + world[joint].rotation * offset;
        if (here - at).length() <= tol {
            return;
        }
        // The point in the frame of the end joint's parent (the knee, usually), the foot held as it is.
        let Some(base) = skel.parent(limb.end) else {
            return;
        };
        dls.set_effector(world[base].rotation.conjugate() * (here - world[base].position));
        dls_to(dls, rig, at, tol, settings, pose, world, ws, stats);
        // Still off (the leg's limits hold the ankle away): the foot turns about the ankle, within its own
        // limits, to keep the planted point on its anchor rather than sliding it, and the leg follows for what
        // the foot's limits left; a few rounds.
        for _ in 0..3 {
            let ankle = world[limb.end].position;
            let here = world[joint].position + world[joint].rotation * offset;
            let (from, to) = (here - ankle, at - ankle);
            if (here - at).length() <= tol || from.length() < 1e-6 || to.length() < 1e-6 {
                break;
            }
            let turn = Quat::from_rotation_arc(from.normalize(), to.normalize());
            let rot = (turn * world[limb.end].rotation).normalize();
            pose.rotations[limb.end] = (world[base].rotation.conjugate() * rot).normalize();
            rig.clamp_joint(pose, limb.end);
            skel.forward(pose, world);
            let here = world[joint].position + world[joint].rotation * offset;
            if (here - at).length() <= tol {
                break;
            }
            dls.set_effector(world[base].rotation.conjugate() * (here - world[base].position));
            dls_to(dls, rig, at, tol, settings, pose, world, ws, stats);
        }
    }

    /// Two-bone to `target`, limits, DLS refinement of the end if the limits moved it (`refine_end`), and
    /// the end's world rotation `keep`.
    #[allow(clippy::too_many_arguments)]
    fn reach_once(
        rig: &Rig,
        u: usize,
        m: usize,
        e: usize,
        length: f32,
        front: Vec3,
        dls: &mut Option<SkeletonIk>,
        refine_end: bool,
        target: Vec3,
        keep: Quat,
        settings: &IkSettings,
        pose: &mut Pose,
        world: &mut Vec<WorldTransform>,
        ws: &mut IkWorkspace,
        stats: &mut IkStats,
    ) {
        let skel = rig.skeleton();
        // The pole: the transferred knee or elbow while the limb is bent; nearly straight, where the upper
        // bone says the joint points (a straight limb's own bend plane is undefined and could flip).
        let (a, b, c) = (world[u].position, world[m].position, world[e].position);
        let axis = (c - a).normalize_or_zero();
        let off = (b - a) - axis * (b - a).dot(axis);
        let pole = if off.length() > 0.05 * length {
            Pole::Point(b)
        } else {
            Pole::Direction(world[u].rotation * front)
        };
        let sol = two_bone(&TwoBone {
            root: a,
            mid: b,
            end: c,
            target,
            pole,
            soft: settings.soft,
        });
        sol.apply(skel, world, u, m, pose);
        stats.two_bone += 1;
        let clamped = rig.clamp_joint(pose, u) | rig.clamp_joint(pose, m);
        skel.forward(pose, world);
        let tol = settings.tolerance * length;
        if refine_end && clamped && (world[e].position - target).length() > tol {
            if let Some(dls) = dls.as_mut() {
                // The goal softened as the two-bone softens it, so the refinement does not pop the knee.
                let root = world[u].position;
                let l1 = (world[m].position - root).length();
                let l2 = (world[e].position - world[m].position).length();
                let d = target - root;
                let dist = d.length();
                let goal = if dist > 1e-9 {
                    root + d / dist * soft_reach(dist, l1, l2, settings.soft)
                } else {
                    target
                };
                dls_to(dls, rig, goal, tol, settings, pose, world, ws, stats);
            }
        }
        // The end keeps its world rotation, within its own limits.
        if let Some(p) = skel.parent(e) {
            pose.rotations[e] = (world[p].rotation.conjugate() * keep).normalize();
            rig.clamp_joint(pose, e);
        }
        skel.forward(pose, world);
    }
}

/// Damped least squares moving `dls`'s effector to `goal` (position only) within `tol`, counted in `stats`;
/// `world` is refreshed from the new pose.
#[allow(clippy::too_many_arguments)]
fn dls_to(
    dls: &mut SkeletonIk,
    rig: &Rig,
    goal: Vec3,
    tol: f32,
    settings: &IkSettings,
    pose: &mut Pose,
    world: &mut Vec<WorldTransform>,
    ws: &mut IkWorkspace,
    stats: &mut IkStats,
) {
    let skel = rig.skeleton();
    let params = IkParams {
        tolerance: tol as f64,
        max_iterations: settings.max_iterations,
        ..IkParams::default()
    };
    let r = dls.solve(
        skel,
        pose,
        &SkeletonGoal {
            position: goal,
            rotation: None,
        },
        &params,
        ws,
    );
    stats.dls += 1;
    if !r.success {
        stats.dls_short += 1;
    }
    skel.forward(pose, world);
}

impl IkStage for CharacterIk {
    fn solve(&mut self, _character: &Character, goals: &IkGoals, pose: &mut CharacterPose) {
        let CharacterIk {
            rig,
            facing_inv,
            settings,
            stats,
            legs,
            arms,
            pose: rp,
            world,
            scratch,
            ws,
            drop,
        } = self;
        stats.frames += 1;
        rig.to_rig(&pose.local, (pose.translated_joint, pose.translation), rp);
        stats.clamped_joints += rig.project(rp, scratch) as u64;
        rig.skeleton().forward(rp, world);
        // The hips' drop: what the farther planted foot needs to be in reach, eased back up.
        let mut need = 0.0f32;
        if settings.feet && settings.hip_drop {
            for (g, limb) in goals.feet.iter().zip(legs.iter()) {
                let (Some(g), Some(limb)) = (g, limb) else {
                    continue;
                };
                if g.anchor.is_none() {
                    continue;
                }
                let d = *facing_inv * g.target - world[limb.upper].position;
                let reach = limb.length * (1.0 - settings.soft);
                let flat = d.x * d.x + d.z * d.z;
                if d.length() > reach && flat < reach * reach {
                    need = need.max((-d.y) - (reach * reach - flat).sqrt());
                }
            }
        }
        let back = if settings.hip_release_s > 0.0 {
            (goals.dt / settings.hip_release_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        *drop = if need >= *drop {
            need
        } else {
            *drop + (need - *drop) * back
        };
        if *drop > 1e-6 {
            stats.hip_drop_frames += 1;
            stats.max_hip_drop = stats.max_hip_drop.max(*drop);
            let t = rig.translated();
            let parent = rig
                .skeleton()
                .parent(t)
                .map(|p| world[p].rotation)
                .unwrap_or(Quat::IDENTITY);
            rp.translations[t] -= parent.conjugate() * (Vec3::Y * *drop);
            rig.skeleton().forward(rp, world);
        }
        let lowered = Vec3::Y * *drop;
        let jobs = [
            (settings.feet, &goals.feet, legs, false),
            (settings.hands, &goals.hands, arms, true),
        ];
        for (on, limb_goals, limbs, hands) in jobs {
            if !on {
                continue;
            }
            for (g, limb) in limb_goals.iter().zip(limbs.iter_mut()) {
                let (Some(g), Some(limb)) = (g, limb.as_mut()) else {
                    continue;
                };
                let mut target = *facing_inv * g.target;
                if hands {
                    // Hands: the scaled reach from the shoulder where it is now (limits, lowered hips).
                    target = world[limb.upper].position + *facing_inv * (g.target - g.upper);
                } else if g.anchor.is_none() {
                    // Swing feet move with the body.
                    target -= lowered;
                }
                let pivot = g
                    .anchor
                    .map(|a| (a.pivot as usize, *facing_inv * a.position));
                Self::reach(rig, limb, target, pivot, settings, rp, world, ws, stats);
            }
        }
        rig.from_rig(rp, &mut pose.local, &mut pose.translation);
    }
}
