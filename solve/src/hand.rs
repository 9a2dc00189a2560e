//! The hand: finger joint angles, their axes on the humanoid's finger bones, anatomical limits and the reference hand poses.
//!
//! Angles are anatomical, in radians: **flexion** positive toward the palm, **abduction** positive toward the
//! thumb side (radial). Each finger has a proximal joint with flexion and abduction (MCP; for the thumb the CMC
//! joint, whose "flexion" is the roll across the palm that CyberGloves call thumb roll), and two hinge joints
//! (PIP and DIP; for the thumb MCP and IP).
//!
//! Frames follow `exo1.md`: in the T-pose the left hand's fingers point along +X, the palm faces −Y and the
//! thumb side is +Z. Finger axes are given for the left hand in that frame ("left-canonical"); the right hand is
//! its mirror image through the YZ plane, so one set of angles means the same hand shape on either side.

use crate::humanoid::BONES;
use glam::{Quat, Vec3};
use mocap_drivers::Hand;
use serde::{Deserialize, Serialize};

/// Finger names, thumb to little.
pub const FINGERS: [&str; 5] = ["Thumb", "Index", "Middle", "Ring", "Little"];
/// Joint names per finger segment (proximal, intermediate, distal joints), for reports.
pub const JOINTS: [[&str; 3]; 5] = [
    ["CMC", "MCP", "IP"],
    ["MCP", "PIP", "DIP"],
    ["MCP", "PIP", "DIP"],
    ["MCP", "PIP", "DIP"],
    ["MCP", "PIP", "DIP"],
];
/// Index of the thumb in [`FINGERS`].
pub const THUMB: usize = 0;
/// Index of the middle finger (the abduction reference) in [`FINGERS`].
pub const MIDDLE: usize = 2;

/// First finger bone of each hand in [`BONES`].
const FIRST_FINGER_BONE: [usize; 2] = [25, 40];

/// Index in [`BONES`] of a finger segment's bone (segment 0 = Proximal, 1 = Intermediate, 2 = Distal).
pub fn finger_bone(hand: Hand, finger: usize, segment: usize) -> usize {
    let side = match hand {
        Hand::Left => 0,
        Hand::Right => 1,
    };
    FIRST_FINGER_BONE[side] + finger * 3 + segment
}

/// The thumb's T-pose direction in the left-canonical frame (forward and out, as in the humanoid template).
pub const THUMB_REST_DIR: Vec3 = Vec3::new(0.6, 0.0, 0.8);

/// Flexion axis of a finger's joints in the left-canonical frame (rotating the finger toward −Y, the palm).
pub fn flexion_axis(finger: usize) -> Vec3 {
    if finger == THUMB {
        // THUMB_REST_DIR × (−Y): turns the thumb's rest direction toward the palm.
        Vec3::new(0.8, 0.0, -0.6)
    } else {
        -Vec3::Z
    }
}

/// Abduction axis (the palm normal, toward the back of the hand): positive turns +X toward +Z (radial).
pub const ABDUCTION_AXIS: Vec3 = Vec3::NEG_Y;
/// Axis of the palm arch (cupping of the ring and little fingers about the hand's long axis).
pub const ARCH_AXIS: Vec3 = Vec3::X;

/// Joint angles of one hand, radians (see the module docs for signs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HandAngles {
    /// Flexion of each finger's proximal, intermediate and distal joint.
    pub flex: [[f32; 3]; 5],
    /// Abduction of each finger's proximal joint, radial positive, relative to the hand's long axis.
    pub abd: [f32; 5],
    /// Palm arch (cupping), positive brings the little finger's side toward the palm.
    pub arch: f32,
    /// Wrist pitch (flexion toward the palm) and yaw (radial), as a CyberGlove measures them. Reported, not
    /// applied: the suit measures the wrist.
    pub wrist: [f32; 2],
}

/// Anatomical limits, radians: (min, max) for flexion per segment and for abduction, per finger.
pub struct HandLimits {
    pub flex: [[(f32, f32); 3]; 5],
    pub abd: [(f32, f32); 5],
}

fn deg(d: f32) -> f32 {
    d.to_radians()
}

/// The anatomical range of motion the hand solve clamps to (hyperextension allowed where real joints allow it).
pub fn limits() -> HandLimits {
    let finger = [
        (deg(-30.0), deg(100.0)),
        (deg(-5.0), deg(120.0)),
        (deg(-20.0), deg(90.0)),
    ];
    HandLimits {
        flex: [
            [
                (deg(-20.0), deg(60.0)),
                (deg(-10.0), deg(80.0)),
                (deg(-20.0), deg(90.0)),
            ],
            finger,
            finger,
            finger,
            finger,
        ],
        abd: [
            (deg(-60.0), deg(80.0)),
            (deg(-15.0), deg(35.0)),
            (deg(-20.0), deg(20.0)),
            (deg(-35.0), deg(15.0)),
            (deg(-50.0), deg(15.0)),
        ],
    }
}

impl HandAngles {
    /// The open, flat hand with the fingers together: every angle zero (the T-pose hand).
    pub fn flat() -> Self {
        HandAngles::default()
    }

    /// The reference fist an operator is asked for during calibration.
    pub fn fist() -> Self {
        let mut a = HandAngles::default();
        a.flex[THUMB] = [deg(35.0), deg(50.0), deg(35.0)];
        a.abd[THUMB] = deg(-5.0);
        for (f, mcp) in [(1, 85.0), (2, 88.0), (3, 90.0), (4, 92.0)] {
            a.flex[f] = [deg(mcp), deg(100.0), deg(65.0)];
        }
        a
    }

    /// The reference spread hand: flat, fingers and thumb spread as wide as they go.
    pub fn spread() -> Self {
        HandAngles {
            abd: [deg(45.0), deg(15.0), deg(0.0), deg(-12.0), deg(-28.0)],
            ..HandAngles::default()
        }
    }

    /// Clamps every angle to [`limits`].
    pub fn clamp(&mut self) {
        let l = limits();
        for f in 0..5 {
            for s in 0..3 {
                self.flex[f][s] = self.flex[f][s].clamp(l.flex[f][s].0, l.flex[f][s].1);
            }
            self.abd[f] = self.abd[f].clamp(l.abd[f].0, l.abd[f].1);
        }
    }

    /// Linear blend (per angle) from `self` to `other`.
    pub fn lerp(&self, other: &HandAngles, s: f32) -> HandAngles {
        let mut out = *self;
        for f in 0..5 {
            for k in 0..3 {
                out.flex[f][k] += (other.flex[f][k] - self.flex[f][k]) * s;
            }
            out.abd[f] += (other.abd[f] - self.abd[f]) * s;
        }
        out.arch += (other.arch - self.arch) * s;
        for k in 0..2 {
            out.wrist[k] += (other.wrist[k] - self.wrist[k]) * s;
        }
        out
    }

    /// Local rotations of one finger's three bones in the left-canonical frame.
    pub fn finger_local_canonical(&self, finger: usize) -> [Quat; 3] {
        let ax = flexion_axis(finger);
        let mut prox = Quat::from_axis_angle(ABDUCTION_AXIS, self.abd[finger])
            * Quat::from_axis_angle(ax, self.flex[finger][0]);
        let arch = match finger {
            4 => self.arch,
            3 => 0.5 * self.arch,
            _ => 0.0,
        };
        if arch != 0.0 {
            prox = Quat::from_axis_angle(ARCH_AXIS, -arch) * prox;
        }
        [
            prox.normalize(),
            Quat::from_axis_angle(ax, self.flex[finger][1]),
            Quat::from_axis_angle(ax, self.flex[finger][2]),
        ]
    }

    /// Writes the finger bones' local rotations of `hand` into a humanoid pose (`local` has [`BONES`] entries).
    pub fn write_local(&self, hand: Hand, local: &mut [Quat]) {
        debug_assert_eq!(local.len(), BONES.len());
        for f in 0..5 {
            let q = self.finger_local_canonical(f);
            for (s, q) in q.iter().enumerate() {
                local[finger_bone(hand, f, s)] = match hand {
                    Hand::Left => *q,
                    Hand::Right => mirror_x(*q),
                };
            }
        }
    }

    /// Reads hand angles back from a humanoid pose's finger bones (the inverse of [`HandAngles::write_local`]
    /// for poses it wrote; twist about a bone's own axis is ignored). Wrist angles are left at zero.
    pub fn from_local(hand: Hand, local: &[Quat]) -> HandAngles {
        let mut a = HandAngles::default();
        for f in 0..5 {
            let q = |s: usize| {
                let q = local[finger_bone(hand, f, s)];
                match hand {
                    Hand::Left => q,
                    Hand::Right => mirror_x(q),
                }
            };
            let rest = rest_dir(f);
            let ax = flexion_axis(f);
            let (abd, flex0) = proximal_angles(f, q(0) * rest);
            a.abd[f] = abd;
            a.flex[f][0] = flex0;
            for s in 1..3 {
                a.flex[f][s] = hinge_angle(ax, rest, q(s) * rest);
            }
        }
        a
    }
}

/// A finger's T-pose direction in the left-canonical frame.
pub fn rest_dir(finger: usize) -> Vec3 {
    if finger == THUMB {
        THUMB_REST_DIR
    } else {
        Vec3::X
    }
}

/// Abduction and flexion of a proximal joint whose bone points along `dir` (left-canonical, in the hand's
/// frame): the inverse of `R(ABDUCTION_AXIS, abd) · R(flexion_axis, flex) · rest_dir`.
pub fn proximal_angles(finger: usize, dir: Vec3) -> (f32, f32) {
    let d = dir.normalize_or(rest_dir(finger));
    let flex = (-d.y).clamp(-1.0, 1.0).asin();
    let rest = rest_dir(finger);
    // Rotation about −Y by φ takes the horizontal heading atan2(z, x) to atan2(z, x) + φ.
    let heading = d.z.atan2(d.x);
    let rest_heading = rest.z.atan2(rest.x);
    let abd = crate::skeleton::wrap_pi(heading - rest_heading);
    (abd, flex)
}

/// The signed angle of a hinge about `axis` that turns `rest` toward `dir` (both in the joint's parent frame),
/// ignoring any component of `dir` along the axis.
pub fn hinge_angle(axis: Vec3, rest: Vec3, dir: Vec3) -> f32 {
    let toward = axis.cross(rest);
    dir.dot(toward).atan2(dir.dot(rest))
}

/// Mirror image of a rotation through the YZ plane (left hand ↔ right hand).
pub fn mirror_x(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_angles() -> HandAngles {
        let mut a = HandAngles::fist().lerp(&HandAngles::spread(), 0.4);
        a.flex[1][0] = deg(-12.0);
        a.abd[3] = deg(-7.0);
        a
    }

    #[test]
    fn local_rotations_round_trip_on_both_hands() {
        let a = sample_angles();
        for hand in [Hand::Left, Hand::Right] {
            let mut local = [Quat::IDENTITY; 55];
            a.write_local(hand, &mut local);
            let b = HandAngles::from_local(hand, &local);
            for f in 0..5 {
                assert!((a.abd[f] - b.abd[f]).abs() < 1e-4, "{hand} {f} abd");
                for s in 0..3 {
                    assert!((a.flex[f][s] - b.flex[f][s]).abs() < 1e-4, "{hand} {f} {s}");
                }
            }
        }
    }

    #[test]
    fn flexion_curls_toward_the_palm_and_abduction_toward_the_thumb() {
        let mut a = HandAngles::default();
        a.flex[1][0] = deg(90.0);
        a.abd[4] = deg(-20.0);
        for (hand, out) in [(Hand::Left, 1.0f32), (Hand::Right, -1.0)] {
            let mut local = [Quat::IDENTITY; 55];
            a.write_local(hand, &mut local);
            // Index proximal flexed 90°: points down (palm faces −Y in the T-pose).
            let d = local[finger_bone(hand, 1, 0)] * (Vec3::X * out);
            assert!(d.abs_diff_eq(-Vec3::Y, 1e-5), "{hand}: {d}");
            // Little finger abducted ulnar: turns toward −Z (away from the thumb).
            let d = local[finger_bone(hand, 4, 0)] * (Vec3::X * out);
            assert!(d.z < -0.3, "{hand}: {d}");
        }
    }

    #[test]
    fn finger_bones_are_the_humanoid_ones() {
        assert_eq!(BONES[finger_bone(Hand::Left, 0, 0)], "LeftThumbProximal");
        assert_eq!(BONES[finger_bone(Hand::Right, 4, 2)], "RightLittleDistal");
        assert_eq!(
            BONES[finger_bone(Hand::Right, 2, 1)],
            "RightMiddleIntermediate"
        );
    }
}
