//! Forward kinematics of a tree of revolute and prismatic joints (URDF-shaped, the model Pinocchio's
//! `forwardKinematics` walks): every joint's world placement for joint values `q`, in f64.
//!
//! Joints are stored flat in topological order (a parent before its children), each with its motion reduced at
//! construction to the cheapest form: a revolute joint about ±X, ±Y or ±Z with no origin rotation (most of a
//! humanoid's) mixes two columns of its parent's rotation; one with an origin rotation first takes that constant
//! product; any other axis uses `origin.rotation · R(axis, θ) = p + c cos θ + s sin θ` with the three matrices
//! precomputed. [`JointTree::forward`] is one pass over them into a caller-owned slice: no allocation, no branch
//! beyond the joint's kind, `sin` and `cos` from one polynomial evaluation, for a chunk of joints at a time before
//! the pass (two angles per SSE2 instruction).

use super::trig::sin_cos_many;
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

/// How a joint's rotation is applied (chosen once, at construction). Small, so the per-joint loop reads little:
/// the constant matrices are in [`JointTree::mats`], at index `m`.
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// Revolute about a coordinate axis (0, 1, 2 = X, Y, Z; `sign` −1 for a negative axis), after the origin's
    /// rotation `mats[m]` (`NONE` when it is the identity).
    Basis { axis: u8, sign: f64, m: u32 },
    /// Revolute about any axis: `origin.rotation · R(axis, θ) = p + c cos θ + s sin θ`, `mats[m..m + 3]` = p, c, s.
    General { m: u32 },
    /// Prismatic: origin rotation `mats[m]`, axis in the parent's frame.
    Prismatic { m: u32, axis: DVec3 },
}

/// No origin rotation.
const NONE: u32 = u32::MAX;

/// Joints whose `sin` and `cos` are computed together, ahead of the pass (on the stack: 1 KiB).
const CHUNK: usize = 64;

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
    mats: Vec<DMat3>,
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
        let mut mats = Vec::new();
        let kind = joints.iter().map(|j| kind_of(j, &mut mats)).collect();
        JointTree {
            base,
            joints,
            parent,
            trans,
            kind,
            mats,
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
        assert!(
            q.len() == n && out.len() == n,
            "one value and one output per joint"
        );
        // The previous joint's placement stays in registers: in a limb the parent is the joint just computed.
        let mut prev = self.base;
        let (mut sin, mut cos) = ([0.0; CHUNK], [0.0; CHUNK]);
        for i in 0..n {
            let at = i % CHUNK;
            if at == 0 {
                let m = CHUNK.min(n - i);
                sin_cos_many(&q[i..i + m], &mut sin[..m], &mut cos[..m]);
            }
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
                Kind::Basis { axis, sign, m } => {
                    let r = if m == NONE {
                        pr
                    } else {
                        pr * self.mats[m as usize]
                    };
                    // sin(−θ) = −sin θ.
                    let (s, c) = (sign * sin[at], cos[at]);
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
                Kind::General { m } => {
                    let [p, c, s] = &self.mats[m as usize..m as usize + 3] else {
                        unreachable!("three matrices per general joint")
                    };
                    let (sn, cs) = (sin[at], cos[at]);
                    DAffine3 {
                        matrix3: pr * (*p + *c * cs + *s * sn),
                        translation: t,
                    }
                }
                Kind::Prismatic { m, axis } => DAffine3 {
                    matrix3: pr * self.mats[m as usize],
                    translation: t + pr * (axis * v),
                },
            };
            out[i] = prev;
        }
    }
}

fn kind_of(j: &TreeJoint, mats: &mut Vec<DMat3>) -> Kind {
    let a = j.axis.normalize();
    let ro = j.origin.matrix3;
    let mut push = |ms: &[DMat3]| {
        mats.extend_from_slice(ms);
        (mats.len() - ms.len()) as u32
    };
    if j.motion == Motion::Prismatic {
        return Kind::Prismatic {
            m: push(&[ro]),
            axis: ro * a,
        };
    }
    let identity = (ro - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-15);
    for (k, e) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
        for sign in [1.0, -1.0] {
            if (a - e * sign).length() < 1e-15 {
                return Kind::Basis {
                    axis: k as u8,
                    sign,
                    m: if identity { NONE } else { push(&[ro]) },
                };
            }
        }
    }
    Kind::General {
        m: push(&super::chain::revolute_terms(ro, a)),
    }
}
