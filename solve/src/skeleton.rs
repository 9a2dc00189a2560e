//! Articulated skeletons: a joint tree in topological order, joint kinds and limits, and forward kinematics.
//!
//! Joints are stored parents-before-children, so forward kinematics is one loop over the array. A pose gives
//! every joint a local rotation (applied after the joint's rest rotation) and a local translation
//! (added to the rest offset); the joint's kind says which of the two it may use.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// How a joint may move relative to its parent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JointKind {
    /// Six degrees of freedom (a skeleton's root).
    Free,
    /// Any rotation about the joint centre, no translation.
    Ball,
    /// Rotation about one axis (in the parent frame at rest).
    Revolute { axis: Vec3 },
    /// Translation along one axis.
    Prismatic { axis: Vec3 },
    /// Translation in the plane normal to `normal` plus rotation about it.
    Planar { normal: Vec3 },
    /// No motion.
    Fixed,
}

/// Joint limits in radians (rotations, as intrinsic X-Y-Z Euler bounds for ball joints and the angle for
/// revolute ones) or metres (prismatic displacement).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    pub min: Vec3,
    pub max: Vec3,
}

/// One joint of a skeleton.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    pub kind: JointKind,
    /// Rest translation from the parent's joint, in the parent's frame.
    pub offset: Vec3,
    /// Rest rotation relative to the parent.
    pub rest_rotation: Quat,
    pub limits: Option<Limits>,
    /// Where the bone that starts at this joint ends, in this joint's frame (for leaves: the end site).
    pub tail: Vec3,
}

/// A joint tree stored in topological order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    joints: Vec<Joint>,
}

/// Why a joint list is not a valid skeleton.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SkeletonError {
    #[error("joint {index} ({name}) comes before its parent {parent}")]
    NotTopological {
        index: usize,
        name: String,
        parent: usize,
    },
    #[error("skeleton has {0} roots; exactly one is allowed")]
    Roots(usize),
    #[error("duplicate joint name {0}")]
    Duplicate(String),
    #[error("skeleton has no joints")]
    Empty,
}

/// Local joint state of a whole skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// Rotation of each joint relative to its rest rotation.
    pub rotations: Vec<Quat>,
    /// Translation of each joint added to its rest offset (the root's absolute position lives here).
    pub translations: Vec<Vec3>,
}

impl Pose {
    /// The rest pose of a skeleton with `n` joints.
    pub fn rest(n: usize) -> Self {
        Pose {
            rotations: vec![Quat::IDENTITY; n],
            translations: vec![Vec3::ZERO; n],
        }
    }
}

/// A joint's world transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldTransform {
    pub rotation: Quat,
    pub position: Vec3,
}

impl Default for WorldTransform {
    fn default() -> Self {
        WorldTransform {
            rotation: Quat::IDENTITY,
            position: Vec3::ZERO,
        }
    }
}

impl Skeleton {
    /// Checks the order, the single root and unique names.
    pub fn new(joints: Vec<Joint>) -> Result<Self, SkeletonError> {
        if joints.is_empty() {
            return Err(SkeletonError::Empty);
        }
        let roots = joints.iter().filter(|j| j.parent.is_none()).count();
        if roots != 1 || joints[0].parent.is_some() {
            return Err(SkeletonError::Roots(roots));
        }
        let mut names = std::collections::HashSet::new();
        for (i, j) in joints.iter().enumerate() {
            if let Some(p) = j.parent {
                if p >= i {
                    return Err(SkeletonError::NotTopological {
                        index: i,
                        name: j.name.clone(),
                        parent: p,
                    });
                }
            }
            if !names.insert(j.name.as_str()) {
                return Err(SkeletonError::Duplicate(j.name.clone()));
            }
        }
        Ok(Skeleton { joints })
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    pub fn joints_mut(&mut self) -> &mut [Joint] {
        &mut self.joints
    }

    pub fn len(&self) -> usize {
        self.joints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    pub fn parent(&self, i: usize) -> Option<usize> {
        self.joints[i].parent
    }

    /// Children of joint `i`, in order.
    pub fn children(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(move |(_, j)| j.parent == Some(i))
            .map(|(k, _)| k)
    }

    /// Forward kinematics: world transforms of every joint. `out` is resized once and reused.
    pub fn forward(&self, pose: &Pose, out: &mut Vec<WorldTransform>) {
        out.resize(self.joints.len(), WorldTransform::default());
        for (i, j) in self.joints.iter().enumerate() {
            let local_rot = j.rest_rotation * pose.rotations[i];
            let local_pos = j.offset + pose.translations[i];
            out[i] = match j.parent {
                None => WorldTransform {
                    rotation: local_rot,
                    position: local_pos,
                },
                Some(p) => {
                    let pw = out[p];
                    WorldTransform {
                        rotation: (pw.rotation * local_rot).normalize(),
                        position: pw.position + pw.rotation * local_pos,
                    }
                }
            };
        }
    }

    /// World rotations only (no translations), from local rotations: the hot path of the solver. Only the
    /// first `out.len()` joints (parents come before their children, so a prefix is closed).
    pub fn world_rotations(&self, local: &[Quat], out: &mut [Quat]) {
        for (i, j) in self.joints.iter().enumerate().take(out.len()) {
            let l = j.rest_rotation * local[i];
            out[i] = match j.parent {
                None => l,
                Some(p) => (out[p] * l).normalize(),
            };
        }
    }

    /// Projects a pose onto what each joint's kind allows (a revolute joint keeps only the twist about its
    /// axis, a fixed joint nothing, ...) and clamps to limits.
    pub fn constrain(&self, pose: &mut Pose) {
        for (i, j) in self.joints.iter().enumerate() {
            match j.kind {
                JointKind::Free => {}
                JointKind::Ball => pose.translations[i] = Vec3::ZERO,
                JointKind::Fixed => {
                    pose.rotations[i] = Quat::IDENTITY;
                    pose.translations[i] = Vec3::ZERO;
                }
                JointKind::Revolute { axis } => {
                    let a = axis.normalize();
                    let mut angle = twist_angle(pose.rotations[i], a);
                    if let Some(l) = j.limits {
                        angle = angle.clamp(l.min.x, l.max.x);
                    }
                    pose.rotations[i] = Quat::from_axis_angle(a, angle);
                    pose.translations[i] = Vec3::ZERO;
                }
                JointKind::Prismatic { axis } => {
                    let a = axis.normalize();
                    let mut d = pose.translations[i].dot(a);
                    if let Some(l) = j.limits {
                        d = d.clamp(l.min.x, l.max.x);
                    }
                    pose.rotations[i] = Quat::IDENTITY;
                    pose.translations[i] = a * d;
                }
                JointKind::Planar { normal } => {
                    let n = normal.normalize();
                    let t = pose.translations[i];
                    pose.translations[i] = t - n * t.dot(n);
                    pose.rotations[i] = Quat::from_axis_angle(n, twist_angle(pose.rotations[i], n));
                }
            }
        }
    }
}

/// The signed angle of the twist of `q` about unit axis `a` (swing-twist decomposition), in (-π, π].
pub fn twist_angle(q: Quat, a: Vec3) -> f32 {
    let v = Vec3::new(q.x, q.y, q.z);
    let p = a * v.dot(a);
    let angle = 2.0 * p.dot(a).atan2(q.w);
    wrap_pi(angle)
}

/// Wraps an angle into (-π, π].
pub fn wrap_pi(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let mut r = a % t;
    if r > std::f32::consts::PI {
        r -= t;
    } else if r <= -std::f32::consts::PI {
        r += t;
    }
    r
}

/// The angle in radians between two unit vectors, robust near 0 and π.
pub fn angle_between(a: Vec3, b: Vec3) -> f32 {
    a.cross(b).length().atan2(a.dot(b))
}

/// The geodesic angle between two rotations.
pub fn rotation_angle(a: Quat, b: Quat) -> f32 {
    let d = (a.conjugate() * b).normalize();
    2.0 * Vec3::new(d.x, d.y, d.z).length().atan2(d.w.abs())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> Skeleton {
        let j = |name: &str, parent, offset| Joint {
            name: name.into(),
            parent,
            kind: JointKind::Ball,
            offset,
            rest_rotation: Quat::IDENTITY,
            limits: None,
            tail: Vec3::X,
        };
        Skeleton::new(vec![
            Joint {
                kind: JointKind::Free,
                ..j("root", None, Vec3::ZERO)
            },
            j("a", Some(0), Vec3::X),
            j("b", Some(1), Vec3::X),
        ])
        .unwrap()
    }

    #[test]
    fn forward_kinematics_composes_down_the_chain() {
        let s = chain();
        let mut pose = Pose::rest(3);
        pose.rotations[1] = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        pose.translations[0] = Vec3::new(0.0, 1.0, 0.0);
        let mut out = Vec::new();
        s.forward(&pose, &mut out);
        assert!((out[1].position - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
        assert!((out[2].position - Vec3::new(1.0, 2.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn rejects_a_child_before_its_parent() {
        let mut joints = chain().joints().to_vec();
        joints.swap(1, 2);
        joints[1].parent = Some(2);
        joints[2].parent = Some(0);
        assert!(matches!(
            Skeleton::new(joints),
            Err(SkeletonError::NotTopological { .. })
        ));
    }

    #[test]
    fn revolute_keeps_only_its_twist() {
        let mut s = chain();
        s.joints_mut()[1].kind = JointKind::Revolute { axis: Vec3::Z };
        let mut pose = Pose::rest(3);
        pose.rotations[1] = Quat::from_rotation_z(0.5) * Quat::from_rotation_x(0.3);
        s.constrain(&mut pose);
        assert!((twist_angle(pose.rotations[1], Vec3::Z) - 0.5).abs() < 0.05);
        assert!(
            rotation_angle(
                pose.rotations[1],
                Quat::from_rotation_z(twist_angle(pose.rotations[1], Vec3::Z))
            ) < 1e-5
        );
    }
}
