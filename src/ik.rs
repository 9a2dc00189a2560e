//! Inverse kinematics for retargeting: analytic two-bone IK for limbs.
//!
//! * [`two_bone`]: knee/elbow limbs in closed form (law of cosines, pole plane, soft reach), world space, f32.
//!
//! Goals (planted feet, hands with reach scaled to the character) are positions in the skeleton's world
//! frame: right-handed, metres, Y up.

mod two_bone;

pub use two_bone::{soft_reach, two_bone, Pole, TwoBone, TwoBoneSolution};

#[cfg(test)]
mod tests;
