//! The character as a skeleton in humanoid axes (the "rig"), with the joint limits of the humanoid template
//! mapped through the bone map: what the IK stage solves on and what the limit metrics check.
//!
//! Every character joint becomes a rig joint (same index). A rig joint's world rotation is the character
//! joint's world rotation relative to its T-pose, seen in humanoid axes (`G = F⁻¹ · W · T⁻¹ · F`, with `F` the
//! character's facing and `T` the joint's T-pose world rotation), so in the T-pose every rig rotation is the
//! identity and a bone driven by a humanoid bone has exactly that bone's world rotation. Rig offsets are the
//! T-pose bone vectors in humanoid axes, in character units, so rig positions are the character's world
//! positions turned by `F⁻¹`. Converting a pose either way is one conjugation per joint
//! (`rig_local = A_parent⁻¹ · local · A`, `A = T⁻¹ · F`): no forward kinematics.
//!
//! Limits are intrinsic X-Y-Z Euler bounds on the rig's local rotations, the template's conventions:
//! * a joint driven by one humanoid bone whose humanoid parent drives the joint's nearest driven ancestor
//!   takes that bone's anatomical limits as they are ([`LimitOrigin::Template`]);
//! * a joint whose humanoid parent is missing (unfilled bones between) or is spread over a chain, and every
//!   joint of a spine/neck chain, takes the sum of the limits of the humanoid bones it stands for
//!   ([`LimitOrigin::Summed`]): a looser box, as the joint does the work of several bones;
//! * joints no bone drives keep their pose relative to their parent (rig local = identity, fixed), and the
//!   root-motion joint and bones without template limits (hips, eyes, jaw) have none ([`LimitOrigin::None`]).

use super::Driver;
use crate::formats::character::Character;
use crate::retarget::bonemap::BoneMap;
use crate::retarget::ik::euler_xyz;
use glam::{DQuat, Mat4, Quat, Vec3};
use mocap_solve::humanoid::BONES;
use mocap_solve::skeleton::{Joint, JointKind, Limits, Pose, Skeleton};
use serde::Serialize;

/// Numerical slack of limit checks and projections (radians).
pub const LIMIT_TOLERANCE: f32 = 1e-3;

/// Where a rig joint's limits come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitOrigin {
    /// The humanoid bone's anatomical limits, one to one.
    Template,
    /// The sum of several humanoid bones' limits (chains, unfilled bones in between).
    Summed,
    /// No limits.
    None,
}

/// How the character's limits were obtained, for reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LimitsInfo {
    /// Character joints with a template bone's limits (joint name, bone name).
    pub template: Vec<(String, String)>,
    /// Character joints with summed limits (joint name, the bones summed).
    pub summed: Vec<(String, Vec<String>)>,
    /// Driven joints without limits.
    pub unlimited: Vec<String>,
}

impl LimitsInfo {
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "joint limits: the humanoid template's anatomical limits through the bone map: {} joints one to one, {} summed over the bones they stand for, {} driven joints without limits",
            self.template.len(),
            self.summed.len(),
            self.unlimited.len()
        );
        if !self.summed.is_empty() {
            let list: Vec<String> = self
                .summed
                .iter()
                .map(|(j, b)| format!("{j} = {}", b.join("+")))
                .collect();
            s += &format!(" ({})", list.join(", "));
        }
        s
    }
}

/// A limit check's outcome over some joints.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Violations {
    /// Joints outside their limits (beyond [`LIMIT_TOLERANCE`]).
    pub count: usize,
    /// Joints checked.
    pub checked: usize,
    /// The largest excess (radians) and the joint it was on.
    pub worst: f32,
    pub worst_joint: Option<usize>,
}

/// The character in humanoid axes (see the module doc).
#[derive(Debug, Clone)]
pub struct Rig {
    skeleton: Skeleton,
    /// Per joint `A = T⁻¹ · F`, and the parent's (the root's parent: the scene above it).
    a: Vec<Quat>,
    a_parent: Vec<Quat>,
    /// Uniform world scale of each joint's parent, and of the joint.
    s_parent: Vec<f32>,
    s_self: Vec<f32>,
    rest_translation: Vec<Vec3>,
    origin: Vec<LimitOrigin>,
    /// The joint carrying root motion.
    translated: usize,
    info: LimitsInfo,
}

fn add_limits(a: Option<Limits>, b: Limits) -> Limits {
    let pi = Vec3::splat(std::f32::consts::PI);
    match a {
        None => b,
        Some(a) => Limits {
            min: (a.min + b.min).max(-pi),
            max: (a.max + b.max).min(pi),
        },
    }
}

pub(crate) fn limit_box(l: &Limits) -> [(f64, f64); 3] {
    [0, 1, 2].map(|k| (l.min[k] as f64, l.max[k] as f64))
}

/// The X-Y-Z Euler angles of `q` that fit the box best: [`euler_xyz`]'s, and at gimbal lock (the middle
/// angle at ±90°, where only `a ± c` is defined) the split of the outer two that fits their bounds.
fn box_euler(q: Quat, b: [(f64, f64); 3]) -> [f64; 3] {
    let mut e = euler_xyz(q.as_dquat(), b);
    if e[1].cos().abs() < 1e-3 {
        // Rx(a)·Ry(±π/2)·Rz(c) = Rx(a ± c)·Ry(±π/2): keep a ± c, move c into range.
        let sgn = if e[1] > 0.0 { 1.0 } else { -1.0 };
        let sum = e[0] + sgn * e[2];
        // a = sum − sgn·c must stay in [a_lo, a_hi].
        let (c_lo, c_hi) = if sgn > 0.0 {
            (b[2].0.max(sum - b[0].1), b[2].1.min(sum - b[0].0))
        } else {
            (b[2].0.max(b[0].0 - sum), b[2].1.min(b[0].1 - sum))
        };
        if c_lo <= c_hi {
            let c = e[2].clamp(c_lo, c_hi);
            e = [sum - sgn * c, e[1], c];
        }
    }
    e
}

/// How far (radians) a local rotation is outside a limit box; 0 inside.
pub fn limit_excess(q: Quat, l: &Limits) -> f32 {
    let b = limit_box(l);
    let e = box_euler(q, b);
    e.iter()
        .zip(b)
        .map(|(v, (lo, hi))| ((lo - v).max(0.0) + (v - hi).max(0.0)) as f32)
        .fold(0.0, f32::max)
}

/// The rotation nearest (per Euler angle) to `q` inside the limit box.
pub fn clamp_to_limits(q: Quat, l: &Limits) -> Quat {
    let b = limit_box(l);
    let e = box_euler(q, b);
    let c = [0, 1, 2].map(|k| e[k].clamp(b[k].0, b[k].1));
    if c == e {
        return q;
    }
    (DQuat::from_rotation_x(c[0]) * DQuat::from_rotation_y(c[1]) * DQuat::from_rotation_z(c[2]))
        .normalize()
        .as_quat()
}

impl Rig {
    /// Builds the rig from the retargeter's T-pose: `t_world` the T-pose world rotations, `tpose` the T-pose
    /// world matrices, `driver` what drives each joint, `source` the humanoid skeleton whose limits apply.
    pub(crate) fn new(
        c: &Character,
        map: &BoneMap,
        facing: Quat,
        t_world: &[Quat],
        tpose: &[Mat4],
        driver: &[Driver],
        source: &Skeleton,
    ) -> Rig {
        let n = c.len();
        let fi = facing.conjugate();
        let root_rot = crate::formats::character::Trs::from_matrix(&c.root_transform).rotation;
        let a: Vec<Quat> = (0..n)
            .map(|i| (t_world[i].conjugate() * facing).normalize())
            .collect();
        let a_parent: Vec<Quat> = (0..n)
            .map(|i| match c.joints[i].parent {
                Some(p) => a[p],
                None => (root_rot.conjugate() * facing).normalize(),
            })
            .collect();
        let scale = |m: &Mat4| m.x_axis.truncate().length();
        let s_parent: Vec<f32> = (0..n)
            .map(|i| match c.joints[i].parent {
                Some(p) => scale(&tpose[p]),
                None => scale(&c.root_transform),
            })
            .collect();
        // Which humanoid bones a driven joint stands for, and its limits.
        let bone_of = |j: usize| match driver[j] {
            Driver::Bone(b) => Some(b),
            _ => None,
        };
        let driven_ancestor = |j: usize| {
            let mut a = c.joints[j].parent;
            while let Some(p) = a {
                if driver[p] != Driver::Ride {
                    return Some(p);
                }
                a = c.joints[p].parent;
            }
            None
        };
        let in_chain = |b: usize| map.chains.iter().position(|ch| ch.bones.contains(&b));
        let mut limits: Vec<Option<Limits>> = vec![None; n];
        let mut origin = vec![LimitOrigin::None; n];
        let mut info = LimitsInfo::default();
        let lim = |b: usize| source.joints()[b].limits;
        for j in 0..n {
            if j == map.root_motion {
                continue;
            }
            let mut bones: Vec<usize> = Vec::new();
            let mut ok = true;
            match driver[j] {
                Driver::Ride => continue,
                Driver::Chain(k, _) => bones.extend(&map.chains[k].bones),
                Driver::Bone(b) => {
                    bones.push(b);
                    let reference = driven_ancestor(j);
                    let mut pb = source.joints()[b].parent;
                    while let Some(p) = pb {
                        if map.bones[p].is_some() {
                            // The reference joint must be the one this bone drives.
                            ok = reference.and_then(bone_of) == Some(p);
                            break;
                        }
                        if in_chain(p).is_some() {
                            // Spread over a chain: the chain joint above lags this bone by up to one bone.
                            bones.push(p);
                            ok = reference.is_some_and(|r| {
                                matches!(driver[r], Driver::Chain(k, _) if map.chains[k].bones.contains(&p))
                            });
                            break;
                        }
                        bones.push(p);
                        pb = source.joints()[p].parent;
                    }
                }
            }
            let mut l: Option<Limits> = None;
            for &b in &bones {
                match lim(b) {
                    Some(x) => l = Some(add_limits(l, x)),
                    None => ok = false,
                }
            }
            let name = c.joints[j].name.clone();
            match l {
                Some(l) if ok => {
                    limits[j] = Some(l);
                    if bones.len() == 1 {
                        origin[j] = LimitOrigin::Template;
                        info.template.push((name, BONES[bones[0]].to_string()));
                    } else {
                        origin[j] = LimitOrigin::Summed;
                        info.summed
                            .push((name, bones.iter().map(|&b| BONES[b].to_string()).collect()));
                    }
                }
                _ => info.unlimited.push(name),
            }
        }
        let joints: Vec<Joint> = (0..n)
            .map(|i| {
                let cj = &c.joints[i];
                let offset = match cj.parent {
                    Some(_) => s_parent[i] * (a_parent[i].conjugate() * cj.rest.translation),
                    None => fi * c.root_transform.transform_point3(cj.rest.translation),
                };
                let kind = if cj.parent.is_none() || i == map.root_motion {
                    JointKind::Free
                } else if driver[i] == Driver::Ride {
                    JointKind::Fixed
                } else {
                    JointKind::Ball
                };
                Joint {
                    name: cj.name.clone(),
                    parent: cj.parent,
                    kind,
                    offset,
                    rest_rotation: Quat::IDENTITY,
                    limits: limits[i],
                    tail: Vec3::ZERO,
                }
            })
            .collect();
        let skeleton = Skeleton::new(joints).expect("a character is a valid joint tree");
        Rig {
            skeleton,
            a,
            a_parent,
            s_parent,
            s_self: tpose.iter().map(scale).collect(),
            rest_translation: c.joints.iter().map(|j| j.rest.translation).collect(),
            origin,
            translated: map.root_motion,
            info,
        }
    }

    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    pub fn len(&self) -> usize {
        self.skeleton.len()
    }

    pub fn is_empty(&self) -> bool {
        self.skeleton.is_empty()
    }

    /// The joint carrying root motion.
    pub fn translated(&self) -> usize {
        self.translated
    }

    /// Joint `j`'s limits, if any.
    pub fn limits(&self, j: usize) -> Option<Limits> {
        self.skeleton.joints()[j].limits
    }

    pub fn origin(&self, j: usize) -> LimitOrigin {
        self.origin[j]
    }

    /// How the limits were obtained.
    pub fn limits_info(&self) -> &LimitsInfo {
        &self.info
    }

    /// A character pose as a rig pose (`out` is resized once and reused).
    pub fn to_rig(&self, local: &[Quat], translated: (usize, Vec3), out: &mut Pose) {
        let n = self.len();
        out.rotations.resize(n, Quat::IDENTITY);
        out.translations.resize(n, Vec3::ZERO);
        for (i, (r, l)) in out.rotations.iter_mut().zip(local).enumerate() {
            *r = (self.a_parent[i].conjugate() * *l * self.a[i]).normalize();
        }
        out.translations.fill(Vec3::ZERO);
        let (t, v) = translated;
        out.translations[t] =
            self.s_parent[t] * (self.a_parent[t].conjugate() * (v - self.rest_translation[t]));
    }

    /// A rig pose back into character local rotations and the translated joint's translation.
    pub fn from_rig(&self, rig: &Pose, local: &mut [Quat], translation: &mut Vec3) {
        for (i, l) in local.iter_mut().enumerate().take(self.len()) {
            *l = (self.a_parent[i] * rig.rotations[i] * self.a[i].conjugate()).normalize();
        }
        let t = self.translated;
        *translation = self.rest_translation[t]
            + self.a_parent[t] * rig.translations[t] / self.s_parent[t].max(1e-12);
    }

    /// A point given in character joint `j`'s node frame (what its world matrix maps from), in the rig joint's
    /// frame.
    pub fn point_offset(&self, j: usize, node_offset: Vec3) -> Vec3 {
        self.s_self[j] * (self.a[j].conjugate() * node_offset)
    }

    /// Joints of a rig pose outside their limits.
    pub fn violations(&self, rig: &Pose) -> Violations {
        let mut v = Violations::default();
        for (j, joint) in self.skeleton.joints().iter().enumerate() {
            let Some(l) = joint.limits else { continue };
            v.checked += 1;
            let e = limit_excess(rig.rotations[j], &l);
            if e > LIMIT_TOLERANCE {
                v.count += 1;
            }
            if e > v.worst {
                v.worst = e;
                v.worst_joint = Some(j);
            }
        }
        v
    }

    /// Projects a rig pose onto the limits, parents first, keeping each driven joint's world rotation where
    /// its limits allow (a clamped parent does not drag its children's directions along). `world` is scratch.
    /// Returns how many joints were clamped.
    pub fn project(&self, rig: &mut Pose, world: &mut Vec<Quat>) -> usize {
        let joints = self.skeleton.joints();
        world.resize(joints.len(), Quat::IDENTITY);
        // Wanted world rotations, then the projected ones replace them parents first.
        self.skeleton.world_rotations(&rig.rotations, world);
        let mut clamped = 0;
        for (j, joint) in joints.iter().enumerate() {
            let Some(p) = joint.parent else { continue };
            if joint.kind == JointKind::Fixed {
                world[j] = (world[p] * rig.rotations[j]).normalize();
                continue;
            }
            let mut local = (world[p].conjugate() * world[j]).normalize();
            if let Some(l) = joint.limits {
                let c = clamp_to_limits(local, &l);
                if c != local {
                    clamped += 1;
                    local = c;
                }
            }
            rig.rotations[j] = local;
            world[j] = (world[p] * local).normalize();
        }
        clamped
    }

    /// Clamps one joint's local rotation into its limits; true if it changed.
    pub fn clamp_joint(&self, rig: &mut Pose, j: usize) -> bool {
        let Some(l) = self.skeleton.joints()[j].limits else {
            return false;
        };
        let c = clamp_to_limits(rig.rotations[j], &l);
        let changed = c != rig.rotations[j];
        rig.rotations[j] = c;
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::retarget::Retargeter;
    use mocap_solve::humanoid::{self, idx, Proportions};
    use mocap_solve::skeleton::rotation_angle;

    fn lim(lo: [f32; 3], hi: [f32; 3]) -> Limits {
        Limits {
            min: Vec3::from(lo.map(f32::to_radians)),
            max: Vec3::from(hi.map(f32::to_radians)),
        }
    }

    #[test]
    fn limits_see_through_gimbal_lock() {
        // An elbow bent 90°: only a − c is defined, and (−22°, −90°, −5.1°) is (−16.9°, −90°, 0°).
        let elbow = lim([-90., -160., -5.], [90., 10., 5.]);
        let d = |x: f32| x.to_radians();
        let q = Quat::from_rotation_x(d(-22.0))
            * Quat::from_rotation_y(d(-89.9967))
            * Quat::from_rotation_z(d(-5.1));
        assert!(limit_excess(q, &elbow) < 1e-4);
        assert!(rotation_angle(clamp_to_limits(q, &elbow), q) < 1e-4);
        // A knee bent backwards is 20° outside, and clamps onto the straight knee.
        let knee = lim([0., -10., -5.], [160., 10., 5.]);
        let back = Quat::from_rotation_x(d(-20.0));
        assert!((limit_excess(back, &knee) - d(20.0)).abs() < 1e-5);
        assert!(rotation_angle(clamp_to_limits(back, &knee), Quat::IDENTITY) < 1e-5);
    }

    #[test]
    fn rig_poses_convert_both_ways_and_the_t_pose_is_the_identity() {
        let s = humanoid::skeleton(&Proportions::for_height(1.75));
        let c = Character::from_skeleton(&s);
        let map = BoneMap::new(&c, None).unwrap();
        let r = Retargeter::new(&s, &c, &map).unwrap();
        let rig = r.rig();
        let t = r.t_pose();
        let mut p = Pose::rest(rig.len());
        rig.to_rig(&t.local, (t.translated_joint, t.translation), &mut p);
        assert!(p
            .rotations
            .iter()
            .all(|q| rotation_angle(*q, Quat::IDENTITY) < 1e-5));
        assert!(p.translations.iter().all(|v| v.length() < 1e-6));
        assert_eq!(rig.violations(&p).count, 0);
        // Anatomical limits one to one on the performer's own skeleton.
        assert_eq!(rig.origin(idx::L_LOWER_LEG), LimitOrigin::Template);
        assert_eq!(
            rig.limits(idx::L_LOWER_LEG),
            s.joints()[idx::L_LOWER_LEG].limits
        );
        let mut local = t.local.clone();
        for (i, q) in local.iter_mut().enumerate() {
            *q =
                (*q * Quat::from_euler(glam::EulerRot::XYZ, 0.1 * i as f32, -0.2, 0.3)).normalize();
        }
        let moved = Vec3::new(0.3, 0.9, -0.2);
        rig.to_rig(&local, (t.translated_joint, moved), &mut p);
        let mut back = vec![Quat::IDENTITY; local.len()];
        let mut tr = Vec3::ZERO;
        rig.from_rig(&p, &mut back, &mut tr);
        for (a, b) in local.iter().zip(&back) {
            assert!(rotation_angle(*a, *b) < 1e-5);
        }
        assert!((tr - moved).length() < 1e-5);
        // Positions: the rig's forward kinematics is the character's, turned by the facing.
        let mut fk = Vec::new();
        c.forward(&local, Some((t.translated_joint, moved)), &mut fk);
        let mut world = Vec::new();
        rig.skeleton().forward(&p, &mut world);
        for (m, w) in fk.iter().zip(&world) {
            let want = r.facing().conjugate() * m.w_axis.truncate();
            assert!(
                (want - w.position).length() < 1e-5,
                "{want} vs {}",
                w.position
            );
        }
    }
}
