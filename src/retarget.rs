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
//! each foot should be (planted where it touched down while the performer's foot is in contact) and where
//! each hand should reach (the performer's shoulder-to-hand vector scaled by the arm-length ratio). An
//! [`IkStage`] passed to [`Retargeter::step`] gets them and adjusts the pose.

use crate::bonemap::{side_of, BoneMap, Side};
use crate::character::{Character, Trs};
use crate::humanoid::{idx, Proportions, BONES};
use crate::motion::primary_children;
use crate::skeleton::{Skeleton, WorldTransform};
use anyhow::Context;
use glam::{Mat3, Mat4, Quat, Vec3};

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
    /// The transferred knee or elbow position: the bend direction to keep (pole).
    pub pole: Vec3,
    /// Feet: the performer's foot is in contact (the target is the planted position). Hands: false.
    pub contact: bool,
}

/// The goals of one frame: left, right.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IkGoals {
    pub feet: [Option<LimbGoal>; 2],
    pub hands: [Option<LimbGoal>; 2],
}

/// Where an IK solver plugs in: called after the transfer with the frame's goals.
pub trait IkStage {
    fn solve(&mut self, character: &Character, goals: &IkGoals, pose: &mut CharacterPose);
}

/// What drives a character joint.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Driver {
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
    planted: Option<Vec3>,
    prev: Option<Vec3>,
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
    let (mut l, mut r) = (Vec3::ZERO, Vec3::ZERO);
    let (mut nl, mut nr) = (0, 0);
    for j in &c.joints {
        match side_of(&j.name) {
            Side::Left => {
                l += j.bind_position();
                nl += 1;
            }
            Side::Right => {
                r += j.bind_position();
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
        let facing = facing_from_bind(c);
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
        let primary = primary_children(&crate::humanoid::skeleton(&Proportions::for_height(1.75)));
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
                    if let Some(fb) = crate::humanoid::bone_index(&format!("{side}{f}Proximal")) {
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
        if let Some(ik) = ik {
            ik.solve(&self.character, &self.goals, out);
        }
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
        crate::motion::frame_fk(&self.source, &self.src_world, input.root, &mut self.src_fk);
        self.character.forward(
            &out.local,
            Some((out.translated_joint, out.translation)),
            &mut self.fk,
        );
        let m = &self.map.bones;
        let cpos = |fk: &[Mat4], j: usize| fk[j].w_axis.truncate();
        let mut goals = IkGoals::default();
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
            let ankle = self.src_fk[e].position;
            let toe = self.src_fk[t].position;
            let contact = match input.feet {
                Some(bits) => bits & (0b11 << (2 * k)) != 0,
                None => {
                    let low = ankle.y - self.source_rest_y[2 * k] < 0.05
                        || toe.y - self.source_rest_y[2 * k + 1] < 0.03;
                    let speed = self.feet[k]
                        .prev
                        .filter(|_| input.dt > 0.0)
                        .map(|p| Vec3::new(ankle.x - p.x, 0.0, ankle.z - p.z).length() / input.dt)
                        .unwrap_or(0.0);
                    low && speed < 0.5
                }
            };
            self.feet[k].prev = Some(ankle);
            let current = cpos(&self.fk, ej);
            let target = if contact {
                *self.feet[k].planted.get_or_insert(current)
            } else {
                self.feet[k].planted = None;
                current
            };
            goals.feet[k] = Some(LimbGoal {
                joints: [uj, lj, ej],
                target,
                current,
                pole: cpos(&self.fk, lj),
                contact,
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
                pole: cpos(&self.fk, lj),
                contact: false,
            });
        }
        self.goals = goals;
    }
}

/// Retargets a whole humanoid clip (local rotations and roots per frame) onto a character.
pub fn retarget_clip(
    r: &mut Retargeter,
    frames: impl Iterator<Item = (Vec3, [Quat; 55])>,
    dt: f32,
) -> Vec<CharacterPose> {
    let mut out = Vec::new();
    for (root, local) in frames {
        let mut pose = CharacterPose {
            local: Vec::new(),
            translated_joint: 0,
            translation: Vec3::ZERO,
        };
        r.step(
            &RetargetInput {
                root,
                local: &local,
                feet: None,
                dt,
            },
            &mut pose,
            None,
        );
        out.push(pose);
    }
    out
}
