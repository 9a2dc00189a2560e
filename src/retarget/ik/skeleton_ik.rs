//! Damped-least-squares IK on a path of a [`Skeleton`]: the joints from a root joint down to an end joint
//! become a [`Chain`], the solve runs in f64, and the result is written back into the [`Pose`].
//!
//! Degrees of freedom: a ball joint is three revolute stages about its local X, Y, Z (the intrinsic X-Y-Z
//! Euler angles the skeleton's limits bound), a revolute joint one angle, a prismatic joint one displacement.
//! Free and planar joints on the path are held at their current pose, fixed joints are fixed.

use super::chain::{Chain, ChainJoint, Goal, IkParams, IkResult, IkWorkspace, Motion};
use glam::{DAffine3, DMat3, DQuat, Quat, Vec3};
use mocap_solve::skeleton::{twist_angle, JointKind, Pose, Skeleton};

/// What one chain variable is in the skeleton.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Var {
    /// Stage `k` (0 = X, 1 = Y, 2 = Z) of ball joint `joint`.
    Euler {
        joint: usize,
        k: usize,
    },
    Angle {
        joint: usize,
        axis: Vec3,
    },
    Slide {
        joint: usize,
        axis: Vec3,
    },
}

/// Why a path cannot be solved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IkError {
    #[error("joint {end} does not descend from joint {root}")]
    NotAncestor { root: usize, end: usize },
    #[error("joint index {0} is out of range")]
    OutOfRange(usize),
    #[error("the path from joint {root} to joint {end} has no degree of freedom")]
    NoFreedom { root: usize, end: usize },
}

/// An end-effector goal in the skeleton's world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkeletonGoal {
    /// Where the effector point (the end joint's frame origin plus the effector offset) should be (metres).
    pub position: Vec3,
    /// The end joint's world rotation, or `None` for a position-only goal.
    pub rotation: Option<Quat>,
}

/// A solvable path of a skeleton, built once and reused (solving does not allocate).
#[derive(Debug, Clone)]
pub struct SkeletonIk {
    /// Skeleton joints from the root of the path to its end.
    path: Vec<usize>,
    /// Ancestors of the path's root, from the skeleton root down.
    above: Vec<usize>,
    /// For each path joint, the index of its first chain variable (or of the next joint's, if it has none).
    first_var: Vec<usize>,
    vars: Vec<Var>,
    chain: Chain,
    q: Vec<f64>,
    effector: Vec3,
}

fn affine(rotation: Quat, translation: Vec3) -> DAffine3 {
    DAffine3::from_rotation_translation(rotation.as_dquat(), translation.as_dvec3())
}

fn limit(l: Option<mocap_solve::skeleton::Limits>, k: usize) -> (f64, f64) {
    match l {
        Some(l) => (l.min[k] as f64, l.max[k] as f64),
        None => (f64::NEG_INFINITY, f64::INFINITY),
    }
}

/// Intrinsic X-Y-Z Euler angles of `q` (`q = Rx(a) · Ry(b) · Rz(c)`): of the two solutions, the one that
/// violates `limits` least.
pub fn euler_xyz(q: DQuat, limits: [(f64, f64); 3]) -> [f64; 3] {
    let m = DMat3::from_quat(q.normalize());
    let s = m.z_axis.x.clamp(-1.0, 1.0);
    let b = s.asin();
    let (a, c) = if s.abs() > 1.0 - 1e-12 {
        // Gimbal lock: only a ± c is defined; put it all on a.
        (m.y_axis.z.atan2(m.y_axis.y), 0.0)
    } else {
        (
            (-m.z_axis.y).atan2(m.z_axis.z),
            (-m.y_axis.x).atan2(m.x_axis.x),
        )
    };
    let wrap = |x: f64| {
        let t = std::f64::consts::TAU;
        let r = x.rem_euclid(t);
        if r > std::f64::consts::PI {
            r - t
        } else {
            r
        }
    };
    let pi = std::f64::consts::PI;
    let first = [a, b, c];
    let second = [wrap(a + pi), wrap(pi - b), wrap(c + pi)];
    let violation = |x: &[f64; 3]| -> f64 {
        x.iter()
            .zip(limits)
            .map(|(v, (lo, hi))| (lo - v).max(0.0) + (v - hi).max(0.0))
            .sum()
    };
    if violation(&second) < violation(&first) {
        second
    } else {
        first
    }
}

impl SkeletonIk {
    /// The path from `root` down to `end` (inclusive; `root` may equal `end`). `effector` is the point the goal
    /// moves, in the end joint's frame (zero for the joint itself; the foot's sole or a finger tip otherwise).
    pub fn new(
        skeleton: &Skeleton,
        root: usize,
        end: usize,
        effector: Vec3,
    ) -> Result<Self, IkError> {
        let n = skeleton.len();
        for i in [root, end] {
            if i >= n {
                return Err(IkError::OutOfRange(i));
            }
        }
        let mut path = vec![end];
        while *path.last().expect("non-empty") != root {
            match skeleton.parent(*path.last().expect("non-empty")) {
                Some(p) => path.push(p),
                None => return Err(IkError::NotAncestor { root, end }),
            }
        }
        path.reverse();
        let mut above = Vec::new();
        let mut j = skeleton.parent(root);
        while let Some(p) = j {
            above.push(p);
            j = skeleton.parent(p);
        }
        above.reverse();
        let mut vars = Vec::new();
        let mut first_var = Vec::with_capacity(path.len());
        let mut joints = Vec::new();
        for &i in &path {
            first_var.push(vars.len());
            let joint = &skeleton.joints()[i];
            let mut push = |var: Var, axis: Vec3, motion, (lower, upper): (f64, f64)| {
                vars.push(var);
                joints.push(ChainJoint {
                    origin: DAffine3::IDENTITY,
                    axis: axis.as_dvec3(),
                    motion,
                    lower,
                    upper,
                });
            };
            match joint.kind {
                JointKind::Ball => {
                    for (k, axis) in [Vec3::X, Vec3::Y, Vec3::Z].into_iter().enumerate() {
                        push(
                            Var::Euler { joint: i, k },
                            axis,
                            Motion::Revolute,
                            limit(joint.limits, k),
                        );
                    }
                }
                JointKind::Revolute { axis } => {
                    let axis = axis.normalize();
                    push(
                        Var::Angle { joint: i, axis },
                        axis,
                        Motion::Revolute,
                        limit(joint.limits, 0),
                    );
                }
                JointKind::Prismatic { axis } => {
                    let axis = axis.normalize();
                    push(
                        Var::Slide { joint: i, axis },
                        axis,
                        Motion::Prismatic,
                        limit(joint.limits, 0),
                    );
                }
                JointKind::Free | JointKind::Planar { .. } | JointKind::Fixed => {}
            }
        }
        if vars.is_empty() {
            return Err(IkError::NoFreedom { root, end });
        }
        let q = vec![0.0; vars.len()];
        Ok(SkeletonIk {
            path,
            above,
            first_var,
            vars,
            chain: Chain::new(DAffine3::IDENTITY, joints, DAffine3::IDENTITY),
            q,
            effector,
        })
    }

    /// Moves the effector point (in the end joint's frame) for the next solves.
    pub fn set_effector(&mut self, effector: Vec3) {
        self.effector = effector;
    }

    /// Number of degrees of freedom solved.
    pub fn dof(&self) -> usize {
        self.vars.len()
    }

    /// Skeleton joints of the path, from its root to its end.
    pub fn path(&self) -> &[usize] {
        &self.path
    }

    /// The chain as solved for the pose last passed to [`SkeletonIk::solve`].
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Moves the path's end effector toward `goal` by changing the local rotations (and prismatic
    /// translations) of the path's joints in `pose`, seeded from `pose` itself, within the joints' limits.
    /// Other joints are untouched. Like any Jacobian method it cannot bend a straight limb whose hinge sits on
    /// its limit (the reach does not change to first order): use [`crate::retarget::ik::two_bone`] for knees and
    /// elbows, or seed from the previous frame.
    pub fn solve(
        &mut self,
        skeleton: &Skeleton,
        pose: &mut Pose,
        goal: &SkeletonGoal,
        params: &IkParams,
        ws: &mut IkWorkspace,
    ) -> IkResult {
        self.load(skeleton, pose);
        let goal = Goal {
            position: goal.position.as_dvec3(),
            rotation: goal.rotation.map(|r| DMat3::from_quat(r.as_dquat())),
        };
        let mut q = std::mem::take(&mut self.q);
        let result = self.chain.solve(&goal, &mut q, params, ws);
        self.q = q;
        self.store(pose);
        result
    }

    /// Sets the chain's base, origins and tip from the skeleton and the pose, and the seed from the pose.
    fn load(&mut self, skeleton: &Skeleton, pose: &Pose) {
        let joints = skeleton.joints();
        let local = |i: usize| {
            let j = &joints[i];
            affine(
                j.rest_rotation * pose.rotations[i],
                j.offset + pose.translations[i],
            )
        };
        let mut base = DAffine3::IDENTITY;
        for &i in &self.above {
            base *= local(i);
        }
        self.chain.set_base(base);
        // Transform waiting to be folded into the next variable's origin.
        let mut pending = DAffine3::IDENTITY;
        for (p, &i) in self.path.iter().enumerate() {
            let j = &joints[i];
            let v = self.first_var[p];
            match j.kind {
                JointKind::Ball => {
                    let origin = pending * affine(j.rest_rotation, j.offset);
                    self.chain.set_origin(v, origin);
                    pending = DAffine3::IDENTITY;
                    let lim = [0, 1, 2].map(|k| {
                        let cj = &self.chain.joints()[v + k];
                        (cj.lower, cj.upper)
                    });
                    let e = euler_xyz(pose.rotations[i].as_dquat(), lim);
                    self.q[v..v + 3].copy_from_slice(&e);
                }
                JointKind::Revolute { axis } => {
                    self.chain
                        .set_origin(v, pending * affine(j.rest_rotation, j.offset));
                    pending = DAffine3::IDENTITY;
                    self.q[v] = twist_angle(pose.rotations[i], axis.normalize()) as f64;
                }
                JointKind::Prismatic { axis } => {
                    self.chain
                        .set_origin(v, pending * affine(Quat::IDENTITY, j.offset));
                    pending = affine(j.rest_rotation, Vec3::ZERO);
                    self.q[v] = pose.translations[i].dot(axis.normalize()) as f64;
                }
                JointKind::Fixed => pending *= affine(j.rest_rotation, j.offset),
                JointKind::Free | JointKind::Planar { .. } => pending *= local(i),
            }
        }
        self.chain
            .set_tip(pending * affine(Quat::IDENTITY, self.effector));
    }

    /// Writes the chain's values back into the pose.
    fn store(&self, pose: &mut Pose) {
        let mut k = 0;
        while k < self.vars.len() {
            match self.vars[k] {
                Var::Euler { joint, .. } => {
                    let [a, b, c] = [self.q[k], self.q[k + 1], self.q[k + 2]];
                    let r = DQuat::from_rotation_x(a)
                        * DQuat::from_rotation_y(b)
                        * DQuat::from_rotation_z(c);
                    pose.rotations[joint] = r.normalize().as_quat();
                    k += 3;
                }
                Var::Angle { joint, axis } => {
                    pose.rotations[joint] = Quat::from_axis_angle(axis, self.q[k] as f32);
                    k += 1;
                }
                Var::Slide { joint, axis } => {
                    pose.rotations[joint] = Quat::IDENTITY;
                    pose.translations[joint] = axis * self.q[k] as f32;
                    k += 1;
                }
            }
        }
    }
}
