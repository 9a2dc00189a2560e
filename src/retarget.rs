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

mod align;
pub mod bonemap;
// The character lives in formats/ (the glTF and FBX writers take it); its pose is the retarget's output.
pub use crate::formats::character::CharacterPose;
mod goals;
pub mod ik;
mod ik_stage;
pub mod motion;
mod quality;
mod rig;

pub use align::{facing_from_bind, facing_from_map};
pub use ik_stage::{CharacterIk, IkSettings, IkStats};
pub use quality::{metres_per_unit, MakeSamples, MotionQuality, QualityMeter, QualityReport};
pub use rig::{
    clamp_to_limits, limit_excess, LimitOrigin, LimitsInfo, Rig, Violations, LIMIT_TOLERANCE,
};

use crate::formats::character::{Character, Trs};
use crate::retarget::bonemap::{side_of, BoneMap, Side};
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

impl Retargeter {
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
        let stage = ik.as_mut().map(|s| &mut **s as &mut dyn IkStage);
        let m = meter.as_deref_mut();
        out(retarget_frame(r, root, &local, feet, dt, stage, m));
    }
}

/// One frame of [`retarget_clip`] (for a clip whose frames come one at a time, e.g. streamed from a take).
pub fn retarget_frame<'s>(
    r: &mut Retargeter,
    root: Vec3,
    local: &[Quat; 55],
    feet: Option<u8>,
    dt: f32,
    ik: Option<&mut (dyn IkStage + 's)>,
    meter: Option<&mut QualityMeter>,
) -> CharacterPose {
    let mut pose = CharacterPose {
        local: Vec::new(),
        translated_joint: 0,
        translation: Vec3::ZERO,
    };
    let input = RetargetInput {
        root,
        local,
        feet,
        dt,
    };
    r.step(&input, &mut pose, ik.map(|s| s as &mut dyn IkStage));
    if let Some(m) = meter {
        m.push(r, &input, &pose);
    }
    pose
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
        let (bvh, _) = crate::formats::character_bvh::character_bvh(c, poses, frame_time)?;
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
        let (bvh, info) = crate::formats::character_bvh::character_bvh(c, poses, frame_time)?;
        crate::formats::outfile::write(out, bvh.write().as_bytes())?;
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

#[cfg(test)]
mod tests {
    /// The streamed character FBX (`replay --character C --export OUT.fbx`) and this whole-take writer agree.
    #[test]
    fn a_character_streamed_is_the_whole_take_to_the_byte() {
        use crate::formats::character::{Character, CharacterPose};
        let c = Character::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/characters/CesiumMan.glb"
        )))
        .unwrap();
        let hips = (0..c.len())
            .find(|&j| c.children(j).count() > 1)
            .unwrap_or(0);
        let poses: Vec<CharacterPose> = (0..40)
            .map(|f| {
                let a = f as f32 * 0.05;
                CharacterPose {
                    local: c
                        .joints
                        .iter()
                        .enumerate()
                        .map(|(j, jt)| {
                            jt.rest.rotation * glam::Quat::from_rotation_x(a * (j % 3) as f32 * 0.3)
                        })
                        .collect(),
                    translated_joint: hips,
                    translation: glam::Vec3::new(0.01 * f as f32, 1.0, 0.0),
                }
            })
            .collect();
        let d = std::env::temp_dir().join(format!("mocapd-fbx-character-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (whole, streamed) = (d.join("whole.fbx"), d.join("streamed.fbx"));
        crate::retarget::write_character_take(&c, &poses, 1.0 / 60.0, "walk", &whole).unwrap();
        let mut s = crate::formats::fbx::CharacterFbxStream::create(
            &streamed,
            poses.len(),
            1.0 / 60.0,
            "walk",
        )
        .unwrap();
        for p in &poses {
            s.push(&c, p).unwrap();
        }
        assert!(
            s.push(&c, &poses[0]).is_err(),
            "a pose past the announced count"
        );
        let info = s.finish().unwrap();
        let (w, st) = (
            std::fs::read(&whole).unwrap(),
            std::fs::read(&streamed).unwrap(),
        );
        let _ = std::fs::remove_dir_all(&d);
        assert!(w.len() > 1000);
        assert!(
            w == st,
            "streamed character FBX differs from the whole take's"
        );
        assert!(info
            .unbound
            .iter()
            .all(|n| c.joints.iter().any(|j| &j.name == n)));
    }
}
