//! Retargeting the performer's motion onto a character: rest-pose alignment, rotation transfer in the world
//! frame, root translation scaled by hip height, spines and necks spread over other joint counts, and the
//! foot and hand goals an IK stage needs.
//!
//! The performer's rest is the humanoid T-pose, where every bone frame is world-aligned (Y up, metres, facing
//! +Z, left +X). The character's T-pose is built from its bind pose (or a user-supplied retarget pose): each
//! mapped bone is turned by the smallest rotation (no added twist) that takes its bind direction to the
//! performer's T-pose direction of the same bone, so an A-pose lands on the T-pose. Per frame, each mapped
//! joint's world rotation is the performer bone's world rotation applied to the joint's T-pose world rotation,
//! expressed in the character's facing frame; joints no bone drives keep their pose relative to their parent.
//! Output rotations are the character's own local rotations (what its glTF nodes or BVH joints take).
//!
//! IK hook: after the transfer, [`Retargeter::goals`] holds, in the character's world frame and units, where
//! each foot should be and where each hand should reach (the performer's shoulder-to-hand vector scaled by
//! the arm-length ratio). While the performer's foot is in contact (the suit's heel/toe switches, or its heel
//! and ball points low and slow, as the suit decides) one point of the character's foot is planted
//! ([`Anchor`]): its heel while the performer's heel is down, its ball (the toes joint) while only the ball
//! is. Each character foot has these two points ([`FootPoints`]: the performer's heel scaled onto the foot,
//! the toes joint or, without one, the performer's ball scaled). A planted point keeps the horizontal position
//! it had when it planted (where the last output pose put it when the foot rolls from heel to ball) at the
//! character's own standing height of that point: the heel on the floor, the ball at its T-pose height. The
//! ankle's goal is where the transferred foot orientation puts it for that. An [`IkStage`] passed to
//! [`Retargeter::step`] gets the goals and adjusts the pose: [`CharacterIk`] (two-bone limbs, DLS under the
//! joint limits of the [`Rig`]).
//!
//! Quality: [`QualityMeter`] measures foot skate, contact height, end-effector error and joint-limit
//! violations of the character and of the performer side by side; [`LiveRetarget`] retargets a live capture.

pub mod bonemap;
pub mod character;
pub mod ik;
mod ik_stage;
pub mod motion;
mod quality;
mod rig;

pub use crate::sinks::retarget::{LiveRetarget, LiveRetargetOptions}; // transitional path, removed at integration
pub use ik_stage::{CharacterIk, IkSettings, IkStats};
pub use quality::{metres_per_unit, MotionQuality, QualityMeter, QualityReport};
pub use rig::{
    clamp_to_limits, limit_excess, LimitOrigin, LimitsInfo, Rig, Violations, LIMIT_TOLERANCE,
};

use crate::retarget::bonemap::{side_of, BoneMap, Side};
use crate::retarget::character::{Character, Trs};
use crate::retarget::motion::primary_children;
use anyhow::Context;
use glam::{Mat3, Mat4, Quat, Vec3};
use mocap_solve::humanoid::{idx, Proportions, BONES};
use mocap_solve::skeleton::{Skeleton, WorldTransform};

/// One frame of the performer: what `SolvedPose` carries and `HumanoidMotion::local` gives.
#[derive(Debug, Clone, Copy)]
pub struct RetargetInput<'a> {
    /// Hips position, metres, performer world (floor at y = 0).
    pub root: Vec3,
    /// Local rotation of each humanoid bone relative to its parent, T-pose frames.
    pub local: &'a [Quat; 55],
    /// Foot switches as the suit sends them (bit0/1 left heel/toe, bit2/3 right), when known; otherwise
    /// contact is detected from the performer's foot height and speed.
    pub feet: Option<u8>,
    /// Seconds since the previous frame.
    pub dt: f32,
}

/// One frame of the character.
#[derive(Debug, Clone, PartialEq)]
pub struct CharacterPose {
    /// Local rotation of every character joint (the node's `rotation`, relative to its parent).
    pub local: Vec<Quat>,
    /// The joint that carries the root motion (the character's hips).
    pub translated_joint: usize,
    /// That joint's local translation (the node's `translation`), character units, parent frame.
    pub translation: Vec3,
}

/// A limb goal for the IK stage, in the character's world frame and units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimbGoal {
    /// Character joints of the limb: upper (hip / shoulder), middle (knee / elbow), end (ankle / wrist).
    pub joints: [usize; 3],
    /// Where the end joint should be.
    pub target: Vec3,
    /// Where the transferred pose puts it.
    pub current: Vec3,
    /// Where the transferred pose puts the upper joint (hands: the target is this plus the scaled reach).
    pub upper: Vec3,
    /// The transferred knee or elbow position: the bend direction to keep (pole).
    pub pole: Vec3,
    /// Feet: the performer's foot is down (switches or detection). Hands: false.
    pub contact: bool,
    /// Feet planted (in contact and still, see [`PlantSettings`]): the point of the foot that stays put;
    /// the target is then the ankle position that puts it there.
    pub anchor: Option<Anchor>,
}

/// Which point of a foot in contact is planted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pivot {
    /// The heel is down (heel strike, flat foot): the heel stays.
    Heel,
    /// Only the ball is down (heel off): the ball stays, the heel lifts about it.
    Ball,
}

/// A point of a character's foot: a joint and an offset in that joint's node frame (the frame its world
/// matrix maps from), with its height when the character stands (world y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootPoint {
    pub joint: usize,
    pub offset: Vec3,
    pub standing_y: f32,
}

impl FootPoint {
    /// Where the point is, given the joint's world matrix.
    pub fn at(&self, world: &Mat4) -> Vec3 {
        world.transform_point3(self.offset)
    }
}

/// The contact points of a character's foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootPoints {
    /// Below and behind the ankle: the performer's heel point, scaled.
    pub heel: FootPoint,
    /// The toes joint (the ball of the foot), or the performer's ball scaled onto the foot without one.
    pub ball: FootPoint,
}

impl FootPoints {
    pub fn get(&self, p: Pivot) -> &FootPoint {
        match p {
            Pivot::Heel => &self.heel,
            Pivot::Ball => &self.ball,
        }
    }
}

/// A planted point of a foot: which one, and where it must be (character world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    pub pivot: Pivot,
    pub point: FootPoint,
    pub position: Vec3,
}

/// The goals of one frame: left, right.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IkGoals {
    pub feet: [Option<LimbGoal>; 2],
    pub hands: [Option<LimbGoal>; 2],
    /// Seconds since the previous frame (for stages that smooth over time).
    pub dt: f32,
}

/// Where an IK solver plugs in: called after the transfer with the frame's goals.
pub trait IkStage {
    fn solve(&mut self, character: &Character, goals: &IkGoals, pose: &mut CharacterPose);
}

/// What drives a character joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Driver {
    /// A humanoid bone's world rotation.
    Bone(usize),
    /// A point along a chain (index into `chains`, parameter 0..1).
    Chain(usize, f32),
    /// Nothing: keeps its T-pose rotation relative to its parent.
    Ride,
}

/// Knots of a humanoid chain: (parameter, bone).
#[derive(Debug, Clone)]
struct ChainKnots {
    knots: Vec<(f32, usize)>,
}

#[derive(Debug, Clone, Copy, Default)]
struct FootState {
    /// The pivot planted and its horizontal position (character world).
    planted: Option<(Pivot, Vec3)>,
    /// Heel and ball switch states of contact detection (with hysteresis), and the points' last positions.
    heel: bool,
    ball: bool,
    prev_heel: Option<Vec3>,
    prev_ball: Option<Vec3>,
    /// Where the foot's heel and ball points and its ankle ended up in the last output pose (after IK).
    last: [Option<Vec3>; 2],
    last_ankle: Option<Vec3>,
    /// The performer's heel and ball points' horizontal speeds, smoothed (m/s).
    speed: [f32; 2],
    /// After a release: the ankle's offset from the transfer at the release, and the time since.
    release: Option<(Vec3, f32)>,
}

/// When a foot in contact is planted (speed planting, as Unreal's retargeter does it): the performer's
/// foot is down (switches or detection) and its carrying point (heel or ball) is slower than `plant_speed`;
/// a planted foot is released when that point moves faster than `release_speed` (the performer slides,
/// pivots or lifts it), and its goal then eases back onto the transferred foot over `blend_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantSettings {
    /// Performer speeds, m/s, horizontal, smoothed over `smoothing_s`.
    pub plant_speed: f32,
    pub release_speed: f32,
    pub smoothing_s: f32,
    pub blend_s: f32,
}

impl Default for PlantSettings {
    fn default() -> Self {
        PlantSettings {
            plant_speed: 0.15,
            release_speed: 0.3,
            smoothing_s: 0.04,
            blend_s: 0.2,
        }
    }
}

/// Retargets performer frames onto one character.
pub struct Retargeter {
    character: Character,
    map: BoneMap,
    source: Skeleton,
    facing: Quat,
    /// Per character joint: T-pose world rotation.
    t_world: Vec<Quat>,
    /// Per character joint: T-pose rotation relative to the parent's T-pose world rotation.
    t_rel: Vec<Quat>,
    driver: Vec<Driver>,
    chains: Vec<ChainKnots>,
    hips: usize,
    scale: f32,
    ground: Vec3,
    arm_ratio: [f32; 2],
    source_rest_y: [f32; 4],
    /// Each foot's contact points.
    foot_points: [Option<FootPoints>; 2],
    /// The performer's heel point (Foot frame) and ball point (Toes frame), for contact detection.
    heel_point: Vec3,
    ball_point: Vec3,
    rig: Rig,
    plant: PlantSettings,
    feet: [FootState; 2],
    goals: IkGoals,
    // Scratch, sized once.
    src_world: [Quat; 55],
    src_fk: [WorldTransform; 55],
    world_rot: Vec<Quat>,
    fk: Vec<Mat4>,
}

/// The character's facing: the rotation from humanoid axes (left +X, up +Y, forward +Z) to its world, from
/// which side its named joints are on (up is +Y); snapped to the nearest axis when within 10°.
pub fn facing_from_bind(c: &Character) -> Quat {
    let sides = c
        .joints
        .iter()
        .map(|j| (side_of(&j.name), j.bind_position()));
    facing_between(sides)
}

/// The character's facing from its mapped limbs (left bones against right ones), or from the joint names
/// when no limb is mapped on both sides.
pub fn facing_from_map(c: &Character, bones: &crate::retarget::bonemap::JointMap) -> Quat {
    let side = |b: usize| match b {
        9..=12 | 17..=20 | 25..=39 => Side::Left,
        13..=16 | 21..=24 | 40..=54 => Side::Right,
        _ => Side::None,
    };
    let mapped: Vec<(Side, Vec3)> = (0..55)
        .filter_map(|b| bones[b].map(|j| (side(b), c.joints[j].bind_position())))
        .collect();
    let both =
        mapped.iter().any(|m| m.0 == Side::Left) && mapped.iter().any(|m| m.0 == Side::Right);
    if both {
        facing_between(mapped.into_iter())
    } else {
        facing_from_bind(c)
    }
}

fn facing_between(sides: impl Iterator<Item = (Side, Vec3)>) -> Quat {
    let (mut l, mut r) = (Vec3::ZERO, Vec3::ZERO);
    let (mut nl, mut nr) = (0, 0);
    for (s, p) in sides {
        match s {
            Side::Left => {
                l += p;
                nl += 1;
            }
            Side::Right => {
                r += p;
                nr += 1;
            }
            Side::None => {}
        }
    }
    if nl == 0 || nr == 0 {
        return Quat::IDENTITY;
    }
    let left = l / nl as f32 - r / nr as f32;
    let left = Vec3::new(left.x, 0.0, left.z);
    if left.length() < 1e-9 {
        return Quat::IDENTITY;
    }
    let mut left = left.normalize();
    let yaw = (-left.z).atan2(left.x);
    let snapped = (yaw / std::f32::consts::FRAC_PI_2).round() * std::f32::consts::FRAC_PI_2;
    if (yaw - snapped).abs() < 10f32.to_radians() {
        left = Vec3::new(snapped.cos(), 0.0, -snapped.sin());
    }
    let fwd = left.cross(Vec3::Y).normalize();
    Quat::from_mat3(&Mat3::from_cols(left, Vec3::Y, fwd)).normalize()
}

/// The rotation taking unit axes (`a` primary, `b` secondary) onto (`u`, `v`).
fn frame_rotation(a: Vec3, b: Vec3, u: Vec3, v: Vec3) -> Quat {
    let ortho = |p: Vec3, s: Vec3| {
        let p = p.normalize();
        let s = s - p * p.dot(s);
        let s = if s.length() < 1e-6 {
            p.any_orthonormal_vector()
        } else {
            s.normalize()
        };
        Mat3::from_cols(p, s, p.cross(s))
    };
    Quat::from_mat3(&(ortho(u, v) * ortho(a, b).transpose())).normalize()
}

fn rotation_arc(from: Vec3, to: Vec3) -> Quat {
    let (f, t) = (from.normalize(), to.normalize());
    if f.dot(t) > 1.0 - 1e-7 {
        Quat::IDENTITY
    } else {
        Quat::from_rotation_arc(f, t)
    }
}

impl Retargeter {
    /// Prepares retargeting from a performer skeleton (humanoid, T-pose rest) onto a character.
    pub fn new(source: &Skeleton, character: &Character, map: &BoneMap) -> anyhow::Result<Self> {
        anyhow::ensure!(
            source.len() == 55 && source.joints().iter().zip(BONES).all(|(j, b)| j.name == b),
            "the source skeleton is not the humanoid template"
        );
        let c = character;
        let n = c.len();
        let hips = map.bones[idx::HIPS].context("no hips joint mapped")?;
        let facing = map.facing;
        // Source T-pose heads (hips at the origin).
        let mut head = [Vec3::ZERO; 55];
        for (b, j) in source.joints().iter().enumerate() {
            head[b] = j.parent.map(|p| head[p] + j.offset).unwrap_or(Vec3::ZERO);
        }
        // The character's retarget pose before alignment: bind pose with the user's rotations.
        let mut local: Vec<Trs> = c.joints.iter().map(|j| j.bind_local).collect();
        for &(j, q) in &map.pose.rotations {
            local[j].rotation = q;
        }
        let mut world: Vec<Mat4> = Vec::with_capacity(n);
        for (i, j) in c.joints.iter().enumerate() {
            let p = j.parent.map(|p| world[p]).unwrap_or(c.root_transform);
            world.push(p * local[i].matrix());
        }
        let pos = |j: usize| world[j].w_axis.truncate();
        let rot = |j: usize| Trs::from_matrix(&world[j]).rotation;
        let is_below = |j: usize, anc: usize| {
            let mut a = c.joints[j].parent;
            while let Some(p) = a {
                if p == anc {
                    return true;
                }
                a = c.joints[p].parent;
            }
            false
        };
        // Drivers.
        let mut driver = vec![Driver::Ride; n];
        for b in 0..55 {
            if let Some(j) = map.bones[b] {
                driver[j] = Driver::Bone(b);
            }
        }
        // Which child continues each bone: structure only, from the template (a clip's skeleton has tails
        // along the T-pose directions, not at its children).
        let primary = primary_children(&mocap_solve::humanoid::skeleton(&Proportions::for_height(
            1.75,
        )));
        let mut chains = Vec::new();
        // For each chain: the direction of the whole chain in the source T-pose and its end joint.
        let mut chain_dir: Vec<(Vec3, Option<usize>)> = Vec::new();
        for ch in &map.chains {
            let bone_len = |b: usize| -> f32 {
                primary[b]
                    .map(|k| source.joints()[k].offset.length())
                    .unwrap_or(0.1)
            };
            let total: f32 = ch.bones.iter().map(|&b| bone_len(b)).sum();
            let mut acc = 0.0;
            let mut knots = Vec::new();
            for &b in &ch.bones {
                let l = bone_len(b);
                knots.push(((acc + l / 2.0) / total.max(1e-9), b));
                acc += l;
            }
            let top = *ch.bones.last().expect("chain bone");
            let next_bone = if top == idx::NECK {
                idx::HEAD
            } else {
                idx::NECK
            };
            let dir = head[next_bone] - head[ch.bones[0]];
            let end = ch.joints.last().and_then(|&last| {
                [idx::NECK, idx::HEAD]
                    .iter()
                    .filter_map(|&b| map.bones[b])
                    .find(|&j| is_below(j, last))
                    .or_else(|| c.children(last).next())
            });
            let mut lens = Vec::new();
            for (k, &j) in ch.joints.iter().enumerate() {
                let next = ch.joints.get(k + 1).copied().or(end);
                lens.push(next.map(|nj| (pos(nj) - pos(j)).length()).unwrap_or(0.0));
            }
            let ctotal: f32 = lens.iter().sum::<f32>().max(1e-9);
            let mut acc = 0.0;
            for (k, &j) in ch.joints.iter().enumerate() {
                let s = if ctotal > 1e-8 {
                    (acc + lens[k] / 2.0) / ctotal
                } else {
                    (k as f32 + 0.5) / ch.joints.len() as f32
                };
                acc += lens[k];
                driver[j] = Driver::Chain(chains.len(), s);
            }
            chains.push(ChainKnots { knots });
            chain_dir.push((dir, end));
        }
        // T-pose world rotations, parents first.
        let tail_bone = |b: usize, j: usize| -> Option<usize> {
            let mut candidates: Vec<usize> = Vec::new();
            let mut k = primary[b];
            while let Some(kb) = k {
                candidates.push(kb);
                k = primary[kb];
            }
            if b == idx::L_HAND || b == idx::R_HAND {
                let side = if b == idx::L_HAND { "Left" } else { "Right" };
                for f in ["Middle", "Index", "Ring", "Little"] {
                    if let Some(fb) =
                        mocap_solve::humanoid::bone_index(&format!("{side}{f}Proximal"))
                    {
                        candidates.push(fb);
                    }
                }
            }
            candidates
                .into_iter()
                .find(|&kb| map.bones[kb].is_some_and(|kj| is_below(kj, j)))
        };
        let mut t_world = vec![Quat::IDENTITY; n];
        let root_rot = Trs::from_matrix(&c.root_transform).rotation;
        let auto = !map.pose.bind_is_t_pose;
        for j in 0..n {
            let parent_t = c.joints[j].parent.map(|p| t_world[p]).unwrap_or(root_rot);
            let bind = rot(j);
            let ride = (parent_t
                * c.joints[j]
                    .parent
                    .map(|p| rot(p).conjugate())
                    .unwrap_or(root_rot.conjugate())
                * bind)
                .normalize();
            t_world[j] = match driver[j] {
                _ if !auto => bind,
                Driver::Bone(idx::HIPS) => {
                    let up_end = [idx::NECK, idx::HEAD]
                        .iter()
                        .filter_map(|&b| map.bones[b].map(|cj| (b, cj)))
                        .next()
                        .or_else(|| {
                            chain_dir
                                .first()
                                .and_then(|(_, e)| e.map(|e| (idx::NECK, e)))
                        });
                    let legs = (map.bones[idx::L_UPPER_LEG], map.bones[idx::R_UPPER_LEG]);
                    match (up_end, legs) {
                        (Some((ub, uj)), (Some(l), Some(r))) => {
                            let a = frame_rotation(
                                pos(uj) - pos(j),
                                pos(l) - pos(r),
                                facing * (head[ub] - head[idx::HIPS]),
                                facing * (head[idx::L_UPPER_LEG] - head[idx::R_UPPER_LEG]),
                            );
                            (a * bind).normalize()
                        }
                        _ => (facing * bind).normalize(),
                    }
                }
                Driver::Bone(b) => {
                    let pair = tail_bone(b, j)
                        .map(|kb| {
                            let kj = map.bones[kb].expect("mapped");
                            (pos(kj) - pos(j), head[kb] - head[b])
                        })
                        .or_else(|| {
                            c.joints[j]
                                .tail
                                .map(|t| (world[j].transform_vector3(t), source.joints()[b].tail))
                        });
                    match pair {
                        Some((vc, vs)) if vc.length() > 1e-9 && vs.length() > 1e-9 => {
                            (rotation_arc(vc, facing * vs) * bind).normalize()
                        }
                        _ => ride,
                    }
                }
                Driver::Chain(k, _) => {
                    let (dir, end) = chain_dir[k];
                    let ch = &map.chains[k];
                    let at = ch.joints.iter().position(|&x| x == j).expect("in chain");
                    let next = ch.joints.get(at + 1).copied().or(end);
                    match next {
                        Some(nj) if (pos(nj) - pos(j)).length() > 1e-9 => {
                            (rotation_arc(pos(nj) - pos(j), facing * dir) * bind).normalize()
                        }
                        _ => ride,
                    }
                }
                Driver::Ride => ride,
            };
        }
        let t_rel: Vec<Quat> = (0..n)
            .map(|j| {
                let p = c.joints[j].parent.map(|p| t_world[p]).unwrap_or(root_rot);
                (p.conjugate() * t_world[j]).normalize()
            })
            .collect();
        // Root scale: the leg height (hips above the ankles, T-pose) ratio. Heights map so that an ankle at
        // standing height on the performer's floor is at standing height on the character's: the source's
        // ankle height comes from its toes offset (the template puts the ball 0.75 ankle heights below the
        // ankle); the character stands on y = 0 when no foot joint is below it, else it is scaled alike.
        let mut tpose = Vec::with_capacity(n);
        for (i, j) in c.joints.iter().enumerate() {
            let p = j.parent.map(|p| tpose[p]).unwrap_or(c.root_transform);
            let mut t = j.rest;
            t.rotation = t_rel[i];
            tpose.push(p * t.matrix());
        }
        let tpos = |j: usize| facing.inverse() * tpose[j].w_axis.truncate();
        let src_leg = -(head[idx::L_FOOT].y + head[idx::R_FOOT].y) / 2.0;
        let toes_drop =
            -(source.joints()[idx::L_TOES].offset.y + source.joints()[idx::R_TOES].offset.y) / 2.0;
        let src_ankle = if toes_drop > 1e-4 {
            toes_drop / 0.75
        } else {
            0.075 * src_leg / 0.85
        };
        let feet = (map.bones[idx::L_FOOT], map.bones[idx::R_FOOT]);
        let (scale, chr_ankle) = match feet {
            (Some(l), Some(r)) if src_leg > 1e-6 => {
                let ankle = (tpos(l).y + tpos(r).y) / 2.0;
                let leg = tpos(hips).y - ankle;
                let lowest = [idx::L_FOOT, idx::R_FOOT, idx::L_TOES, idx::R_TOES]
                    .iter()
                    .filter_map(|&b| map.bones[b])
                    .map(|j| tpos(j).y)
                    .fold(f32::INFINITY, f32::min);
                let s = if leg > 1e-6 { leg / src_leg } else { 1.0 };
                let a = if lowest > -0.02 * leg {
                    ankle
                } else {
                    src_ankle * s
                };
                (s, a)
            }
            _ => {
                // No legs: scale by overall size (hips to head) when possible, else 1.
                let s = match map.bones[idx::HEAD] {
                    Some(hj) if head[idx::HEAD].y > 1e-6 => {
                        (tpos(hj) - tpos(hips)).length() / head[idx::HEAD].y
                    }
                    _ => 1.0,
                };
                (s, src_ankle * s)
            }
        };
        let hp = tpos(hips);
        let ground = facing * Vec3::new(hp.x, chr_ankle - scale * src_ankle, hp.z);
        // Foot points: the ankles stand at `chr_ankle` on average; the heel is the performer's heel point
        // scaled (so it stands on the floor), the ball the toes joint at its T-pose height above the ankle.
        let mut foot_points = [None; 2];
        if let (Some(l), Some(r)) = feet {
            let mean = (tpos(l).y + tpos(r).y) / 2.0;
            let heel_src = Vec3::new(0.0, -src_ankle, -src_ankle * (0.05 / 0.075));
            for (k, (f, t)) in [(l, idx::L_TOES), (r, idx::R_TOES)].into_iter().enumerate() {
                let ankle_y = chr_ankle + tpos(f).y - mean;
                let node = |j: usize, world_offset: Vec3| {
                    tpose[j].inverse().transform_vector3(facing * world_offset)
                };
                let heel = FootPoint {
                    joint: f,
                    offset: node(f, heel_src * scale),
                    standing_y: ankle_y + heel_src.y * scale,
                };
                let ball = match map.bones[t] {
                    Some(tj) => FootPoint {
                        joint: tj,
                        offset: Vec3::ZERO,
                        standing_y: ankle_y + tpos(tj).y - tpos(f).y,
                    },
                    None => {
                        let o = source.joints()[t].offset * scale;
                        FootPoint {
                            joint: f,
                            offset: node(f, o),
                            standing_y: ankle_y + o.y,
                        }
                    }
                };
                foot_points[k] = Some(FootPoints { heel, ball });
            }
        }
        // Arm lengths (shoulder joint to wrist, T-pose).
        let mut arm_ratio = [scale; 2];
        for (k, (u, h)) in [
            (idx::L_UPPER_ARM, idx::L_HAND),
            (idx::R_UPPER_ARM, idx::R_HAND),
        ]
        .into_iter()
        .enumerate()
        {
            if let (Some(uj), Some(hj)) = (map.bones[u], map.bones[h]) {
                let lc = (tpos(hj) - tpos(uj)).length();
                let ls = (head[h] - head[u]).length();
                if lc > 1e-9 && ls > 1e-9 {
                    arm_ratio[k] = lc / ls;
                }
            }
        }
        // Standing heights of the performer's ankles and toes above its floor (contact detection).
        let source_rest_y = [
            (idx::L_FOOT, idx::L_FOOT),
            (idx::L_TOES, idx::L_FOOT),
            (idx::R_FOOT, idx::R_FOOT),
            (idx::R_TOES, idx::R_FOOT),
        ]
        .map(|(b, ankle)| src_ankle + head[b].y - head[ankle].y);
        // The template's heel and ball points (`humanoid::contact_points`), sized by the ankle height.
        let heel_point = Vec3::new(0.0, -src_ankle, -src_ankle * (0.05 / 0.075));
        let ball_point = Vec3::new(0.0, -0.25 * src_ankle, 0.0);
        let rig = Rig::new(c, map, facing, &t_world, &tpose, &driver, source);
        Ok(Retargeter {
            character: c.clone(),
            map: map.clone(),
            source: source.clone(),
            facing,
            t_world,
            t_rel,
            driver,
            chains,
            hips,
            scale,
            ground,
            arm_ratio,
            source_rest_y,
            foot_points,
            heel_point,
            ball_point,
            rig,
            plant: PlantSettings::default(),
            feet: [FootState::default(); 2],
            goals: IkGoals::default(),
            src_world: [Quat::IDENTITY; 55],
            src_fk: [WorldTransform::default(); 55],
            world_rot: vec![Quat::IDENTITY; n],
            fk: Vec::with_capacity(n),
        })
    }

    pub fn character(&self) -> &Character {
        &self.character
    }

    pub fn map(&self) -> &BoneMap {
        &self.map
    }

    /// Character units per performer metre (the hip-height ratio).
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// Rotation from humanoid axes to the character's world.
    pub fn facing(&self) -> Quat {
        self.facing
    }

    /// The character's T-pose as local rotations (what it looks like with the performer standing in T-pose).
    pub fn t_pose(&self) -> CharacterPose {
        CharacterPose {
            local: self.t_rel.clone(),
            translated_joint: self.map.root_motion,
            translation: self.character.joints[self.map.root_motion].rest.translation,
        }
    }

    /// The goals computed by the last [`Retargeter::step`].
    pub fn goals(&self) -> &IkGoals {
        &self.goals
    }

    /// The character as a humanoid-axes skeleton with its joint limits.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The performer skeleton retargeted from.
    pub fn source(&self) -> &Skeleton {
        &self.source
    }

    /// Foot `k`'s contact points on the character (0 left, 1 right).
    pub fn foot_points(&self, k: usize) -> Option<&FootPoints> {
        self.foot_points[k].as_ref()
    }

    /// The performer's heel point (in its Foot frame) and the standing height of its toes joint (metres
    /// above the floor, foot `k`); its heel stands on the floor (y = 0).
    pub fn source_foot(&self, k: usize) -> (Vec3, f32) {
        (self.heel_point, self.source_rest_y[2 * k + 1])
    }

    /// When feet plant and release.
    pub fn plant_settings(&self) -> &PlantSettings {
        &self.plant
    }

    pub fn set_plant_settings(&mut self, p: PlantSettings) {
        self.plant = p;
    }

    /// Forgets contact state (planted feet), e.g. between takes.
    pub fn reset(&mut self) {
        self.feet = [FootState::default(); 2];
    }

    /// Retargets one frame into `out`, computes the IK goals, then runs `ik` (if any) on the pose.
    pub fn step(
        &mut self,
        input: &RetargetInput<'_>,
        out: &mut CharacterPose,
        ik: Option<&mut dyn IkStage>,
    ) {
        self.transfer(input, out);
        self.compute_goals(input, out);
        let solved = match ik {
            Some(ik) => {
                ik.solve(&self.character, &self.goals, out);
                true
            }
            None => false,
        };
        self.note_output(out, solved);
    }

    fn transfer(&mut self, input: &RetargetInput<'_>, out: &mut CharacterPose) {
        let n = self.character.len();
        self.source
            .world_rotations(&input.local[..], &mut self.src_world);
        let f = self.facing;
        let fi = f.conjugate();
        let root_rot = Trs::from_matrix(&self.character.root_transform).rotation;
        out.local.resize(n, Quat::IDENTITY);
        for j in 0..n {
            let parent = self.character.joints[j].parent;
            let parent_w = parent.map(|p| self.world_rot[p]).unwrap_or(root_rot);
            let w = match self.driver[j] {
                Driver::Bone(b) => f * self.src_world[b] * fi * self.t_world[j],
                Driver::Chain(k, s) => f * self.sample(k, s) * fi * self.t_world[j],
                Driver::Ride => parent_w * self.t_rel[j],
            }
            .normalize();
            self.world_rot[j] = w;
            out.local[j] = (parent_w.conjugate() * w).normalize();
        }
        // Root: the hips' world position, reached by translating the root-motion joint (the hips, or the
        // joint above the hips and the legs) under its posed ancestors.
        let want = self.ground + f * (input.root * self.scale);
        let t = self.map.root_motion;
        let rest_t = self.character.joints[t].rest.translation;
        self.character
            .forward(&out.local, Some((t, rest_t)), &mut self.fk);
        let parent_m = match self.character.joints[t].parent {
            None => self.character.root_transform,
            Some(p) => self.fk[p],
        };
        let delta = want - self.fk[self.hips].w_axis.truncate();
        out.translated_joint = t;
        out.translation = rest_t + parent_m.inverse().transform_vector3(delta);
    }

    /// The performer's world rotation at parameter `s` along chain `k` (slerp between bone knots).
    fn sample(&self, k: usize, s: f32) -> Quat {
        let knots = &self.chains[k].knots;
        let q = |b: usize| self.src_world[b];
        if s <= knots[0].0 {
            return q(knots[0].1);
        }
        for w in knots.windows(2) {
            let ((s0, b0), (s1, b1)) = (w[0], w[1]);
            if s <= s1 {
                let t = ((s - s0) / (s1 - s0).max(1e-9)).clamp(0.0, 1.0);
                return q(b0).slerp(q(b1), t).normalize();
            }
        }
        q(knots[knots.len() - 1].1)
    }

    fn compute_goals(&mut self, input: &RetargetInput<'_>, out: &CharacterPose) {
        crate::retarget::motion::frame_fk(
            &self.source,
            &self.src_world,
            input.root,
            &mut self.src_fk,
        );
        self.character.forward(
            &out.local,
            Some((out.translated_joint, out.translation)),
            &mut self.fk,
        );
        let m = &self.map.bones;
        let cpos = |fk: &[Mat4], j: usize| fk[j].w_axis.truncate();
        let mut goals = IkGoals {
            dt: input.dt,
            ..IkGoals::default()
        };
        for (k, (u, l, e, t)) in [
            (idx::L_UPPER_LEG, idx::L_LOWER_LEG, idx::L_FOOT, idx::L_TOES),
            (idx::R_UPPER_LEG, idx::R_LOWER_LEG, idx::R_FOOT, idx::R_TOES),
        ]
        .into_iter()
        .enumerate()
        {
            let (Some(uj), Some(lj), Some(ej)) = (m[u], m[l], m[e]) else {
                continue;
            };
            let src = &self.src_fk;
            let heel_at = src[e].position + src[e].rotation * self.heel_point;
            let ball_at = src[t].position + src[t].rotation * self.ball_point;
            let st = &mut self.feet[k];
            let (heel, ball) = match input.feet {
                Some(bits) => (bits & (1 << (2 * k)) != 0, bits & (2 << (2 * k)) != 0),
                None => {
                    // As the suit's switches close: a point below 3 cm slower than 0.5 m/s; open above 5 cm
                    // or faster than 0.9 m/s.
                    let switch = |on: bool, p: Vec3, prev: Option<Vec3>| {
                        let speed = prev
                            .filter(|_| input.dt > 0.0)
                            .map(|q| Vec3::new(p.x - q.x, 0.0, p.z - q.z).length() / input.dt)
                            .unwrap_or(0.0);
                        if on {
                            p.y < 0.05 && speed < 0.9
                        } else {
                            p.y < 0.03 && speed < 0.5
                        }
                    };
                    (
                        switch(st.heel, heel_at, st.prev_heel),
                        switch(st.ball, ball_at, st.prev_ball),
                    )
                }
            };
            st.heel = heel;
            st.ball = ball;
            let alpha = if self.plant.smoothing_s > 0.0 {
                (input.dt / self.plant.smoothing_s).clamp(0.0, 1.0)
            } else {
                1.0
            };
            for (i, (p, prev)) in [(heel_at, st.prev_heel), (ball_at, st.prev_ball)]
                .into_iter()
                .enumerate()
            {
                let v = match prev {
                    Some(q) if input.dt > 0.0 => {
                        Vec3::new(p.x - q.x, 0.0, p.z - q.z).length() / input.dt
                    }
                    _ => 0.0,
                };
                st.speed[i] += (v - st.speed[i]) * alpha;
            }
            st.prev_heel = Some(heel_at);
            st.prev_ball = Some(ball_at);
            let current = cpos(&self.fk, ej);
            let contact = heel || ball;
            let points = self.foot_points[k];
            // Both down: the lower of the performer's two points carries the foot (the heel from heel strike
            // through the flat foot, the ball once the heel rises), switching with 5 mm of hysteresis.
            let pivot = match (points, heel, ball) {
                (None, ..) | (_, false, false) => None,
                (_, true, false) => Some(Pivot::Heel),
                (_, false, true) => Some(Pivot::Ball),
                (_, true, true) => {
                    let rise = heel_at.y - ball_at.y;
                    Some(match st.planted {
                        Some((Pivot::Ball, _)) if rise > -0.005 => Pivot::Ball,
                        Some((Pivot::Heel, _)) if rise < 0.005 => Pivot::Heel,
                        _ if rise > 0.0 => Pivot::Ball,
                        _ => Pivot::Heel,
                    })
                }
            };
            // Speed planting: a carrying point the performer moves does not plant, or releases.
            let limit = if st.planted.is_some() {
                self.plant.release_speed
            } else {
                self.plant.plant_speed
            };
            let pivot = pivot.filter(|&p| st.speed[p as usize] < limit);
            let (target, anchor) = match (pivot, points) {
                (Some(pivot), Some(points)) => {
                    st.release = None;
                    let point = *points.get(pivot);
                    let here = point.at(&self.fk[point.joint]);
                    // A new plant keeps the point where it is: where the last output pose put it (the foot
                    // touches down slowly, rolls from heel to ball, or comes out of a release blend).
                    let planted = match st.planted {
                        Some((p, at)) if p == pivot => at,
                        _ => {
                            let at = st.last[pivot as usize].unwrap_or(here);
                            st.planted = Some((pivot, at));
                            at
                        }
                    };
                    let position = Vec3::new(planted.x, point.standing_y, planted.z);
                    (
                        // The ankle where the planted point needs it, the foot turned as transferred.
                        position - (here - current),
                        Some(Anchor {
                            pivot,
                            point,
                            position,
                        }),
                    )
                }
                _ => {
                    if st.planted.take().is_some() {
                        st.release = st.last_ankle.map(|a| (a - current, 0.0));
                    }
                    // Just released: ease from where the plant left the ankle onto the transfer.
                    let target = match st.release.as_mut() {
                        Some((offset, t)) if *t < self.plant.blend_s => {
                            *t += input.dt;
                            let w = (*t / self.plant.blend_s).clamp(0.0, 1.0);
                            let ease = 1.0 - w * w * (3.0 - 2.0 * w);
                            current + *offset * ease
                        }
                        _ => {
                            st.release = None;
                            current
                        }
                    };
                    (target, None)
                }
            };
            goals.feet[k] = Some(LimbGoal {
                joints: [uj, lj, ej],
                target,
                current,
                upper: cpos(&self.fk, uj),
                pole: cpos(&self.fk, lj),
                contact,
                anchor,
            });
        }
        for (k, (u, l, h)) in [
            (idx::L_UPPER_ARM, idx::L_LOWER_ARM, idx::L_HAND),
            (idx::R_UPPER_ARM, idx::R_LOWER_ARM, idx::R_HAND),
        ]
        .into_iter()
        .enumerate()
        {
            let (Some(uj), Some(lj), Some(hj)) = (m[u], m[l], m[h]) else {
                continue;
            };
            let reach = self.src_fk[h].position - self.src_fk[u].position;
            goals.hands[k] = Some(LimbGoal {
                joints: [uj, lj, hj],
                target: cpos(&self.fk, uj) + self.facing * (reach * self.arm_ratio[k]),
                current: cpos(&self.fk, hj),
                upper: cpos(&self.fk, uj),
                pole: cpos(&self.fk, lj),
                contact: false,
                anchor: None,
            });
        }
        self.goals = goals;
    }

    /// Remembers where the output pose put the feet (the next plant starts there).
    fn note_output(&mut self, out: &CharacterPose, solved: bool) {
        if solved {
            self.character.forward(
                &out.local,
                Some((out.translated_joint, out.translation)),
                &mut self.fk,
            );
        }
        for k in 0..2 {
            if let Some(p) = self.foot_points[k] {
                self.feet[k].last = [
                    Some(p.heel.at(&self.fk[p.heel.joint])),
                    Some(p.ball.at(&self.fk[p.ball.joint])),
                ];
            }
            if let Some(g) = self.goals.feet[k] {
                self.feet[k].last_ankle = Some(self.fk[g.joints[2]].w_axis.truncate());
            }
        }
    }
}

/// Retargets a humanoid clip onto a character frame by frame: each frame's root, local rotations and the
/// suit's foot switches (if it reported any), `dt` seconds apart, through `ik` if given (e.g. a
/// [`CharacterIk`] built for `r`), measured by `meter` if given; each pose goes to `out` as it is made.
/// The one retarget loop for clips (the CLI's, the tests').
pub fn retarget_clip(
    r: &mut Retargeter,
    frames: impl IntoIterator<Item = (Vec3, [Quat; 55], Option<u8>)>,
    dt: f32,
    mut ik: Option<&mut dyn IkStage>,
    mut meter: Option<&mut QualityMeter>,
    mut out: impl FnMut(CharacterPose),
) {
    for (root, local, feet) in frames {
        let mut pose = CharacterPose {
            local: Vec::new(),
            translated_joint: 0,
            translation: Vec3::ZERO,
        };
        let input = RetargetInput {
            root,
            local: &local,
            feet,
            dt,
        };
        r.step(
            &input,
            &mut pose,
            match ik.as_mut() {
                Some(s) => Some(&mut **s),
                None => None,
            },
        );
        if let Some(m) = meter.as_mut() {
            m.push(r, &input, &pose);
        }
        out(pose);
    }
}

/// Checks that `out` names a character take format (.glb, .gltf, .bvh or .fbx); returns the extension.
pub fn check_output(out: &std::path::Path) -> anyhow::Result<String> {
    crate::formats::outfile::check(out, crate::formats::outfile::CHARACTER_EXPORT, "the export")
        .map(str::to_owned)
}

/// Writes character poses (uniform timeline, `frame_time` seconds apart) as the character's glTF with the
/// animation added (.glb, .gltf), as BVH on its skeleton (.bvh) or as FBX (.fbx), by the extension of `out`.
pub fn write_character_take(
    c: &Character,
    poses: &[CharacterPose],
    frame_time: f64,
    name: &str,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let format = check_output(out)?;
    if format == "fbx" {
        let (bvh, _) = crate::export::character_bvh(c, poses, frame_time)?;
        let (opts, unbound) = crate::formats::fbx::FbxOptions::character_with_meshes(c, &bvh)?;
        if !unbound.is_empty() {
            eprintln!(
                "{}: skin weights on joints outside the exported skeleton left out: {}",
                out.display(),
                unbound.join(", ")
            );
        }
        crate::formats::fbx::write(&bvh, &opts, name, out)?;
    } else if format == "bvh" {
        let (bvh, info) = crate::export::character_bvh(c, poses, frame_time)?;
        std::fs::write(out, bvh.write()).with_context(|| format!("writing {}", out.display()))?;
        if !info.dropped.is_empty() {
            eprintln!(
                "{}: joints above the hips left out of the BVH: {}",
                out.display(),
                info.dropped.join(", ")
            );
        }
    } else {
        crate::formats::gltf_export::write(c, poses, frame_time, name, out)?;
    }
    Ok(())
}
