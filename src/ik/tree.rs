//! Forward kinematics of a tree of revolute and prismatic joints (URDF-shaped, the model Pinocchio's
//! `forwardKinematics` walks): every joint's world placement for joint values `q`, in f64.
//!
//! Joints are stored flat in topological order (a parent before its children), each with its motion reduced at
//! construction to the cheapest form: a revolute joint about ±X, ±Y or ±Z with no origin rotation (most of a
//! humanoid's) mixes two columns of its parent's rotation; one with an origin rotation first takes that constant
//! product; any other axis uses `origin.rotation · R(axis, θ) = p + c cos θ + s sin θ` with the three matrices
//! precomputed. [`JointTree::forward`] is one pass over them into a caller-owned slice: no allocation, no branch
//! beyond the joint's kind, `sin` and `cos` from one polynomial evaluation.

use super::trig::sin_cos;
use super::Motion;
use glam::{DAffine3, DMat3, DVec3};

/// One joint of a [`JointTree`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TreeJoint {
    /// The parent joint (an earlier index), or `None` for a joint on the tree's base.
    pub parent: Option<usize>,
    /// Fixed transform from the parent joint's frame (or the base) to this joint's frame at zero.
    pub origin: DAffine3,
    /// Unit axis in this joint's frame.
    pub axis: DVec3,
    pub motion: Motion,
}

/// How a joint's rotation is applied (chosen once, at construction).
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// Revolute about a coordinate axis (0, 1, 2 = X, Y, Z; `sign` −1 for a negative axis); `rot` is the origin's
    /// rotation, `None` when it is the identity.
    Basis {
        axis: u8,
        sign: f64,
        rot: Option<DMat3>,
    },
    /// Revolute about any axis: `origin.rotation · R(axis, θ) = p + c cos θ + s sin θ`.
    General { p: DMat3, c: DMat3, s: DMat3 },
    /// Prismatic: origin rotation, axis in the parent's frame.
    Prismatic { rot: DMat3, axis: DVec3 },
}

/// A tree of joints with precomputed forward-kinematics constants.
#[derive(Debug, Clone)]
pub struct JointTree {
    base: DAffine3,
    joints: Vec<TreeJoint>,
    /// Per joint: the parent's index into the output (`usize::MAX` = the base), the origin translation (`None`
    /// when zero), the kind.
    parent: Vec<usize>,
    trans: Vec<Option<DVec3>>,
    kind: Vec<Kind>,
}

impl JointTree {
    /// A tree from its base frame (in the world) and its joints, parents first. Panics if a parent does not
    /// come before its child (a modelling error, not data).
    pub fn new(base: DAffine3, joints: Vec<TreeJoint>) -> Self {
        for (i, j) in joints.iter().enumerate() {
            assert!(
                j.parent.is_none_or(|p| p < i),
                "joint {i}: its parent must come before it"
            );
        }
        let parent = joints
            .iter()
            .map(|j| j.parent.unwrap_or(usize::MAX))
            .collect();
        let trans = joints
            .iter()
            .map(|j| Some(j.origin.translation).filter(|t| *t != DVec3::ZERO))
            .collect();
        let kind = joints.iter().map(kind_of).collect();
        JointTree {
            base,
            joints,
            parent,
            trans,
            kind,
        }
    }

    /// Number of joints (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn joints(&self) -> &[TreeJoint] {
        &self.joints
    }

    /// World placement of every joint's frame (after its motion) for joint values `q`, into `out`
    /// (`q.len() == out.len() == dof()`).
    pub fn forward(&self, q: &[f64], out: &mut [DAffine3]) {
        let n = self.joints.len();
        assert!(q.len() == n && out.len() == n, "one value and one output per joint");
        // The previous joint's placement stays in registers: in a limb the parent is the joint just computed.
        let mut prev = self.base;
        for i in 0..n {
            let parent = self.parent[i];
            let p = if parent == i.wrapping_sub(1) {
                prev
            } else if parent == usize::MAX {
                self.base
            } else {
                out[parent]
            };
            let (pr, pt) = (p.matrix3, p.translation);
            // Joints stacked at one point (a hip's Z, X, Y) have no offset.
            let t = match self.trans[i] {
                Some(o) => pt + pr * o,
                None => pt,
            };
            let v = q[i];
            prev = match self.kind[i] {
                Kind::Basis { axis, sign, rot } => {
                    let r = match rot {
                        Some(o) => pr * o,
                        None => pr,
                    };
                    let (s, c) = sin_cos(sign * v);
                    let (x, y, z) = (r.x_axis, r.y_axis, r.z_axis);
                    let m = match axis {
                        0 => DMat3::from_cols(x, y * c + z * s, z * c - y * s),
                        1 => DMat3::from_cols(x * c - z * s, y, x * s + z * c),
                        _ => DMat3::from_cols(x * c + y * s, y * c - x * s, z),
                    };
                    DAffine3 {
                        matrix3: m,
                        translation: t,
                    }
                }
                Kind::General { p, c, s } => {
                    let (sn, cs) = sin_cos(v);
                    DAffine3 {
                        matrix3: pr * (p + c * cs + s * sn),
                        translation: t,
                    }
                }
                Kind::Prismatic { rot, axis } => DAffine3 {
                    matrix3: pr * rot,
                    translation: t + pr * (axis * v),
                },
            };
            out[i] = prev;
        }
    }
}

fn kind_of(j: &TreeJoint) -> Kind {
    let a = j.axis.normalize();
    let ro = j.origin.matrix3;
    if j.motion == Motion::Prismatic {
        return Kind::Prismatic {
            rot: ro,
            axis: ro * a,
        };
    }
    let identity = (ro - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-15);
    let rot = (!identity).then_some(ro);
    for (k, e) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
        for sign in [1.0, -1.0] {
            if (a - e * sign).length() < 1e-15 {
                return Kind::Basis {
                    axis: k as u8,
                    sign,
                    rot,
                };
            }
        }
    }
    let ra = ro * a;
    let p = DMat3::from_cols(ra * a.x, ra * a.y, ra * a.z);
    let skew = DMat3::from_cols(
        DVec3::new(0.0, a.z, -a.y),
        DVec3::new(-a.z, 0.0, a.x),
        DVec3::new(a.y, -a.x, 0.0),
    );
    Kind::General {
        p,
        c: ro - p,
        s: ro * skew,
    }
}
