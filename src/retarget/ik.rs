//! Inverse kinematics for retargeting: analytic two-bone IK for limbs, and damped least squares with joint
//! limits for longer chains.
//!
//! * [`two_bone`]: knee/elbow limbs in closed form (law of cosines, pole plane, soft reach), world space, f32.
//! * [`Chain`]: a serial chain of revolute and prismatic joints (URDF-shaped), solved by [`Chain::solve`] in
//!   f64 with an adaptive damping and limits as an active set, into a reusable [`IkWorkspace`];
//!   [`Chain::solve_global`] adds seeded random restarts within an iteration budget (goals far from any seed).
//! * [`JointTree`]: forward kinematics of a tree of such joints (a URDF robot or humanoid, Pinocchio's model):
//!   every joint's world placement in one flat pass over precomputed constants.
//! * [`SkeletonIk`]: a root-to-end path of our [`mocap_solve::skeleton::Skeleton`] as such a chain (ball joints as
//!   X-Y-Z Euler stages), solved in place on a [`mocap_solve::skeleton::Pose`].
//!
//! Goals (planted feet, hands with reach scaled to the character) are positions, optionally with the end
//! joint's rotation, in the skeleton's world frame: right-handed, metres, Y up.

mod chain;
mod skeleton_ik;
mod tree;
mod trig;
mod two_bone;

pub use chain::{
    rotation_vector, Chain, ChainJoint, GlobalParams, GlobalResult, Goal, IkParams, IkResult,
    IkWorkspace, Motion,
};
pub use skeleton_ik::{euler_xyz, IkError, SkeletonGoal, SkeletonIk};
pub use tree::{JointTree, TreeJoint};
pub use two_bone::{soft_reach, two_bone, Pole, TwoBone, TwoBoneSolution};

/// `‖log₆(a⁻¹ · b)‖` for two rigid transforms: Pinocchio's CLIK error norm (metres and radians together).
pub fn log6_distance(a: &glam::DAffine3, b: &glam::DAffine3) -> f64 {
    let w = rotation_vector(&(b.matrix3 * a.matrix3.transpose()));
    chain::log6_norm(b.translation - a.translation, w)
}

#[cfg(test)]
mod tests;
