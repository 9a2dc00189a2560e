//! The humanoid template: Unity HumanBodyBones names in the T-pose and frame conventions of EXO-1.
//!
//! Right-handed, metres, Y up, the performer faces +Z, their left is +X. In the T-pose (standing, arms straight
//! out sideways, palms down) every bone's frame is aligned with the world, so every rest rotation is identity
//! and every offset is a world vector.

use crate::skeleton::{Joint, JointKind, Limits, Skeleton};
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// The 55 HumanBodyBones in an order where parents come before children.
pub const BONES: [&str; 55] = [
    "Hips",
    "Spine",
    "Chest",
    "UpperChest",
    "Neck",
    "Head",
    "LeftEye",
    "RightEye",
    "Jaw",
    "LeftShoulder",
    "LeftUpperArm",
    "LeftLowerArm",
    "LeftHand",
    "RightShoulder",
    "RightUpperArm",
    "RightLowerArm",
    "RightHand",
    "LeftUpperLeg",
    "LeftLowerLeg",
    "LeftFoot",
    "LeftToes",
    "RightUpperLeg",
    "RightLowerLeg",
    "RightFoot",
    "RightToes",
    "LeftThumbProximal",
    "LeftThumbIntermediate",
    "LeftThumbDistal",
    "LeftIndexProximal",
    "LeftIndexIntermediate",
    "LeftIndexDistal",
    "LeftMiddleProximal",
    "LeftMiddleIntermediate",
    "LeftMiddleDistal",
    "LeftRingProximal",
    "LeftRingIntermediate",
    "LeftRingDistal",
    "LeftLittleProximal",
    "LeftLittleIntermediate",
    "LeftLittleDistal",
    "RightThumbProximal",
    "RightThumbIntermediate",
    "RightThumbDistal",
    "RightIndexProximal",
    "RightIndexIntermediate",
    "RightIndexDistal",
    "RightMiddleProximal",
    "RightMiddleIntermediate",
    "RightMiddleDistal",
    "RightRingProximal",
    "RightRingIntermediate",
    "RightRingDistal",
    "RightLittleProximal",
    "RightLittleIntermediate",
    "RightLittleDistal",
];

/// Index of a HumanBodyBones name in [`BONES`].
pub fn bone_index(name: &str) -> Option<usize> {
    BONES.iter().position(|b| *b == name)
}

/// Named bone indices used throughout the solver.
pub mod idx {
    pub const HIPS: usize = 0;
    pub const SPINE: usize = 1;
    pub const CHEST: usize = 2;
    pub const UPPER_CHEST: usize = 3;
    pub const NECK: usize = 4;
    pub const HEAD: usize = 5;
    pub const L_SHOULDER: usize = 9;
    pub const L_UPPER_ARM: usize = 10;
    pub const L_LOWER_ARM: usize = 11;
    pub const L_HAND: usize = 12;
    pub const R_SHOULDER: usize = 13;
    pub const R_UPPER_ARM: usize = 14;
    pub const R_LOWER_ARM: usize = 15;
    pub const R_HAND: usize = 16;
    pub const L_UPPER_LEG: usize = 17;
    pub const L_LOWER_LEG: usize = 18;
    pub const L_FOOT: usize = 19;
    pub const L_TOES: usize = 20;
    pub const R_UPPER_LEG: usize = 21;
    pub const R_LOWER_LEG: usize = 22;
    pub const R_FOOT: usize = 23;
    pub const R_TOES: usize = 24;
}

/// Body measurements that shape the performer skeleton. Lengths in metres. The suit measures the eight limb
/// lengths; the rest come from an operator's tape measure or from proportions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportions {
    pub upper_arm: [f32; 2],
    pub lower_arm: [f32; 2],
    pub upper_leg: [f32; 2],
    pub lower_leg: [f32; 2],
    /// Hips joint to spine base, spine segments, neck, head.
    pub hips_to_spine: f32,
    pub spine: f32,
    pub chest: f32,
    pub upper_chest: f32,
    pub neck: f32,
    pub head: f32,
    /// Distance between the two hip joints.
    pub hip_width: f32,
    /// Hips joint height above the hip joints.
    pub hip_drop: f32,
    /// Distance between the two shoulder (upper arm) joints.
    pub shoulder_width: f32,
    pub ankle_height: f32,
    /// Ankle to the ball of the foot (horizontal) and ball to toe tip.
    pub foot_forward: f32,
    pub toe_length: f32,
    /// Heel behind the ankle.
    pub heel_back: f32,
    pub hand: f32,
}

impl Proportions {
    /// Average adult proportions for a body height.
    pub fn for_height(h: f32) -> Self {
        let s = h / 1.75;
        Proportions {
            upper_arm: [0.29 * s; 2],
            lower_arm: [0.25 * s; 2],
            upper_leg: [0.43 * s; 2],
            lower_leg: [0.42 * s; 2],
            hips_to_spine: 0.09 * s,
            spine: 0.12 * s,
            chest: 0.12 * s,
            upper_chest: 0.13 * s,
            neck: 0.10 * s,
            head: 0.22 * s,
            hip_width: 0.18 * s,
            hip_drop: 0.07 * s,
            shoulder_width: 0.36 * s,
            ankle_height: 0.075 * s,
            foot_forward: 0.14 * s,
            toe_length: 0.06 * s,
            heel_back: 0.05 * s,
            hand: 0.18 * s,
        }
    }

    /// Proportions whose limbs are the measured ones and whose other segments scale with the legs.
    pub fn from_limbs(
        upper_arm: [f32; 2],
        lower_arm: [f32; 2],
        upper_leg: [f32; 2],
        lower_leg: [f32; 2],
    ) -> Self {
        let template = Proportions::for_height(1.75);
        let leg = (upper_leg[0] + upper_leg[1] + lower_leg[0] + lower_leg[1]) / 2.0;
        let tleg = template.upper_leg[0] + template.lower_leg[0];
        let mut p = Proportions::for_height(1.75 * leg / tleg);
        p.upper_arm = upper_arm;
        p.lower_arm = lower_arm;
        p.upper_leg = upper_leg;
        p.lower_leg = lower_leg;
        p
    }

    /// Body height implied by the proportions (standing, T-pose).
    pub fn height(&self) -> f32 {
        let leg =
            (self.upper_leg[0] + self.upper_leg[1] + self.lower_leg[0] + self.lower_leg[1]) / 2.0;
        self.ankle_height
            + leg
            + self.hip_drop
            + self.hips_to_spine
            + self.spine
            + self.chest
            + self.upper_chest
            + self.neck
            + self.head
    }
}

/// Heel and ball-of-foot contact points, in the Foot and Toes frames (T-pose, world-aligned).
pub fn contact_points(p: &Proportions) -> (Vec3, Vec3) {
    let heel = Vec3::new(0.0, -p.ankle_height, -p.heel_back);
    let ball = Vec3::new(0.0, -0.25 * p.ankle_height, 0.0);
    (heel, ball)
}

/// The humanoid skeleton in T-pose for the given proportions. The Hips joint sits at the origin of its
/// parent space; place the performer with the root translation.
pub fn skeleton(p: &Proportions) -> Skeleton {
    let deg = |d: f32| d.to_radians();
    let mut joints: Vec<Joint> = Vec::with_capacity(BONES.len());
    let add = |name: &str,
               parent: Option<&str>,
               offset: Vec3,
               tail: Vec3,
               kind: JointKind,
               limits: Option<Limits>,
               joints: &mut Vec<Joint>| {
        let parent = parent.map(|n| {
            joints
                .iter()
                .position(|j| j.name == n)
                .expect("parent defined first")
        });
        joints.push(Joint {
            name: name.into(),
            parent,
            kind,
            offset,
            rest_rotation: Quat::IDENTITY,
            limits,
            tail,
        });
    };
    let ball = JointKind::Ball;
    let lim = |lo: [f32; 3], hi: [f32; 3]| {
        Some(Limits {
            min: Vec3::from(lo.map(deg)),
            max: Vec3::from(hi.map(deg)),
        })
    };
    add(
        "Hips",
        None,
        Vec3::ZERO,
        Vec3::Y * p.hips_to_spine,
        JointKind::Free,
        None,
        &mut joints,
    );
    add(
        "Spine",
        Some("Hips"),
        Vec3::Y * p.hips_to_spine,
        Vec3::Y * p.spine,
        ball,
        lim([-60., -45., -45.], [90., 45., 45.]),
        &mut joints,
    );
    add(
        "Chest",
        Some("Spine"),
        Vec3::Y * p.spine,
        Vec3::Y * p.chest,
        ball,
        lim([-30., -30., -30.], [45., 30., 30.]),
        &mut joints,
    );
    add(
        "UpperChest",
        Some("Chest"),
        Vec3::Y * p.chest,
        Vec3::Y * p.upper_chest,
        ball,
        lim([-30., -30., -30.], [45., 30., 30.]),
        &mut joints,
    );
    add(
        "Neck",
        Some("UpperChest"),
        Vec3::Y * p.upper_chest,
        Vec3::Y * p.neck,
        ball,
        lim([-60., -70., -50.], [70., 70., 50.]),
        &mut joints,
    );
    add(
        "Head",
        Some("Neck"),
        Vec3::Y * p.neck,
        Vec3::Y * p.head,
        ball,
        lim([-50., -60., -40.], [50., 60., 40.]),
        &mut joints,
    );
    let eye = Vec3::new(0.03, 0.07, 0.08) * (p.head / 0.22);
    add(
        "LeftEye",
        Some("Head"),
        eye,
        Vec3::Z * 0.02,
        ball,
        None,
        &mut joints,
    );
    add(
        "RightEye",
        Some("Head"),
        eye * Vec3::new(-1.0, 1.0, 1.0),
        Vec3::Z * 0.02,
        ball,
        None,
        &mut joints,
    );
    add(
        "Jaw",
        Some("Head"),
        Vec3::new(0.0, 0.02, 0.03),
        Vec3::new(0.0, -0.04, 0.06),
        ball,
        None,
        &mut joints,
    );
    let clav = (p.shoulder_width / 2.0 - 0.02).max(0.02);
    for (side, sx) in [("Left", 1.0f32), ("Right", -1.0f32)] {
        let k = if side == "Left" { 0 } else { 1 };
        let x = Vec3::X * sx;
        let n = |b: &str| format!("{side}{b}");
        add(
            &n("Shoulder"),
            Some("UpperChest"),
            Vec3::new(0.02 * sx, 0.75 * p.upper_chest, 0.0),
            x * clav,
            ball,
            lim([-15., -30., -15.], [15., 30., 40.]),
            &mut joints,
        );
        add(
            &n("UpperArm"),
            Some(&n("Shoulder")),
            x * clav,
            x * p.upper_arm[k],
            ball,
            lim([-180., -180., -180.], [180., 180., 180.]),
            &mut joints,
        );
        add(
            &n("LowerArm"),
            Some(&n("UpperArm")),
            x * p.upper_arm[k],
            x * p.lower_arm[k],
            ball,
            lim([-90., -160., -5.], [90., 10., 5.]),
            &mut joints,
        );
        add(
            &n("Hand"),
            Some(&n("LowerArm")),
            x * p.lower_arm[k],
            x * p.hand,
            ball,
            lim([-5., -40., -80.], [5., 40., 80.]),
            &mut joints,
        );
    }
    for (side, sx) in [("Left", 1.0f32), ("Right", -1.0f32)] {
        let k = if side == "Left" { 0 } else { 1 };
        let n = |b: &str| format!("{side}{b}");
        let hip = Vec3::new(sx * p.hip_width / 2.0, -p.hip_drop, 0.0);
        add(
            &n("UpperLeg"),
            Some("Hips"),
            hip,
            -Vec3::Y * p.upper_leg[k],
            ball,
            lim([-120., -60., -50.], [30., 60., 50.]),
            &mut joints,
        );
        add(
            &n("LowerLeg"),
            Some(&n("UpperLeg")),
            -Vec3::Y * p.upper_leg[k],
            -Vec3::Y * p.lower_leg[k],
            ball,
            lim([0., -10., -5.], [160., 10., 5.]),
            &mut joints,
        );
        let to_ball = Vec3::new(0.0, -0.75 * p.ankle_height, p.foot_forward);
        add(
            &n("Foot"),
            Some(&n("LowerLeg")),
            -Vec3::Y * p.lower_leg[k],
            to_ball,
            ball,
            lim([-50., -30., -35.], [30., 30., 35.]),
            &mut joints,
        );
        add(
            &n("Toes"),
            Some(&n("Foot")),
            to_ball,
            Vec3::Z * p.toe_length,
            ball,
            lim([-60., -5., -5.], [40., 5., 5.]),
            &mut joints,
        );
    }
    // Fingers: in the T-pose palm down, fingers straight out along the arm, thumb forward and out.
    let h = p.hand / 0.18;
    let fingers: [(&str, Vec3, [f32; 3]); 5] = [
        (
            "Thumb",
            Vec3::new(0.025, -0.012, 0.025),
            [0.035, 0.032, 0.028],
        ),
        ("Index", Vec3::new(0.085, 0.0, 0.025), [0.045, 0.026, 0.022]),
        ("Middle", Vec3::new(0.09, 0.0, 0.005), [0.048, 0.030, 0.024]),
        ("Ring", Vec3::new(0.085, 0.0, -0.015), [0.044, 0.028, 0.023]),
        (
            "Little",
            Vec3::new(0.075, 0.0, -0.033),
            [0.036, 0.021, 0.020],
        ),
    ];
    for (side, sx) in [("Left", 1.0f32), ("Right", -1.0f32)] {
        let m = Vec3::new(sx, 1.0, 1.0);
        for (finger, base, lens) in fingers {
            let dir = if finger == "Thumb" {
                Vec3::new(0.6, 0.0, 0.8) * m
            } else {
                Vec3::X * m
            };
            let names =
                ["Proximal", "Intermediate", "Distal"].map(|s| format!("{side}{finger}{s}"));
            let hand = format!("{side}Hand");
            add(
                &names[0],
                Some(&hand),
                base * m * h,
                dir * lens[0] * h,
                ball,
                lim([-20., -30., -90.], [20., 30., 10.]),
                &mut joints,
            );
            add(
                &names[1],
                Some(&names[0]),
                dir * lens[0] * h,
                dir * lens[1] * h,
                ball,
                lim([-5., -5., -110.], [5., 5., 5.]),
                &mut joints,
            );
            add(
                &names[2],
                Some(&names[1]),
                dir * lens[1] * h,
                dir * lens[2] * h,
                ball,
                lim([-5., -5., -90.], [5., 5., 10.]),
                &mut joints,
            );
        }
    }
    // The right side's flexion limits mirror the left's; keep the same numbers but mirror the sign about X.
    for j in joints.iter_mut() {
        if j.name.starts_with("Right") {
            if let Some(l) = j.limits.as_mut() {
                let (lo, hi) = (l.min, l.max);
                l.min = Vec3::new(lo.x, -hi.y, -hi.z);
                l.max = Vec3::new(hi.x, -lo.y, -lo.z);
            }
        }
    }
    debug_assert_eq!(joints.len(), BONES.len());
    let s = Skeleton::new(joints).expect("template is topological");
    debug_assert!(s.joints().iter().zip(BONES).all(|(j, b)| j.name == b));
    s
}

/// A bone's T-pose direction (head to tail), unit length.
pub fn rest_direction(s: &Skeleton, bone: usize) -> Vec3 {
    s.joints()[bone].tail.normalize_or(Vec3::Y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_is_in_humanbodybones_order() {
        let s = skeleton(&Proportions::for_height(1.75));
        assert_eq!(s.len(), 55);
        for (i, b) in BONES.iter().enumerate() {
            assert_eq!(s.joints()[i].name, *b);
        }
        let p = Proportions::for_height(1.75);
        assert!((p.height() - 1.75).abs() < 0.1, "height {}", p.height());
    }

    #[test]
    fn t_pose_arms_point_sideways_and_legs_down() {
        let s = skeleton(&Proportions::for_height(1.75));
        assert!(rest_direction(&s, idx::L_UPPER_ARM).abs_diff_eq(Vec3::X, 1e-6));
        assert!(rest_direction(&s, idx::R_LOWER_ARM).abs_diff_eq(-Vec3::X, 1e-6));
        assert!(rest_direction(&s, idx::L_UPPER_LEG).abs_diff_eq(-Vec3::Y, 1e-6));
        assert!(rest_direction(&s, idx::SPINE).abs_diff_eq(Vec3::Y, 1e-6));
    }
}
