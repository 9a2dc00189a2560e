//! The chains: the panda's and the human's URDF joints, ours and k's built from them, checked against the URDFs.

use super::*;
use glam::{DAffine3, DQuat, DVec3, EulerRot};
use k::nalgebra as na;
use mocapd::retarget::ik::{log6_distance, Chain, ChainJoint, Motion};

/// One URDF joint: origin (xyz, rpy), axis, limits.
#[derive(Clone, Copy)]
pub(super) struct UrdfJoint {
    pub(super) name: &'static str,
    pub(super) xyz: [f64; 3],
    pub(super) rpy: [f64; 3],
    pub(super) axis: [f64; 3],
    pub(super) lower: f64,
    pub(super) upper: f64,
}

pub(super) const fn rj(
    name: &'static str,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: [f64; 3],
    lower: f64,
    upper: f64,
) -> UrdfJoint {
    UrdfJoint {
        name,
        xyz,
        rpy,
        axis,
        lower,
        upper,
    }
}

pub(super) const H: f64 = std::f64::consts::FRAC_PI_2;
pub(super) const Z: [f64; 3] = [0.0; 3];

/// panda.urdf, panda_joint1..7.
pub(super) const PANDA: [UrdfJoint; 7] = [
    rj(
        "panda_joint1",
        [0.0, 0.0, 0.333],
        Z,
        [0.0, 0.0, 1.0],
        -2.8973,
        2.8973,
    ),
    rj(
        "panda_joint2",
        Z,
        [-H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -1.7628,
        1.7628,
    ),
    rj(
        "panda_joint3",
        [0.0, -0.316, 0.0],
        [H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -2.8973,
        2.8973,
    ),
    rj(
        "panda_joint4",
        [0.0825, 0.0, 0.0],
        [H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -3.0718,
        -0.0698,
    ),
    rj(
        "panda_joint5",
        [-0.0825, 0.384, 0.0],
        [-H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -2.8973,
        2.8973,
    ),
    rj(
        "panda_joint6",
        Z,
        [H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -0.0175,
        3.7525,
    ),
    rj(
        "panda_joint7",
        [0.088, 0.0, 0.0],
        [H, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        -2.8973,
        2.8973,
    ),
];
/// panda_link7 to panda_hand: panda_joint8 (z 0.107) then panda_hand_joint (yaw −π/4).
pub(super) fn panda_tip() -> DAffine3 {
    DAffine3::from_translation(DVec3::new(0.0, 0.0, 0.107))
        * DAffine3::from_rotation_z(-std::f64::consts::FRAC_PI_4)
}
/// The finger joints Pinocchio's panda model also draws (prismatic, [0, 0.04]); they do not move the hand.
pub(super) const PANDA_FINGERS: [(f64, f64); 2] = [(0.0, 0.04), (0.0, 0.04)];

/// human.urdf, middle_pelvis to right_hand. The limits are the URDF's own rounded literals (3.14159 is not π
/// there), kept verbatim so that every solver clamps to the same bounds as Pinocchio.
#[allow(clippy::approx_constant)]
pub(super) const HUMAN_ARM: [UrdfJoint; 13] = [
    rj(
        "middle_lumbar_Z",
        Z,
        Z,
        [0.0, 0.0, -1.0],
        -0.785398,
        3.14159,
    ),
    rj(
        "middle_lumbar_X",
        Z,
        Z,
        [1.0, 0.0, 0.0],
        -0.785398,
        0.785398,
    ),
    rj(
        "middle_thoracic_Z",
        [0.0, 0.223, 0.0],
        Z,
        [0.0, 0.0, -1.0],
        -0.392699,
        1.0472,
    ),
    rj("middle_thoracic_X", Z, Z, [1.0, 0.0, 0.0], -1.0472, 1.0472),
    rj("middle_thoracic_Y", Z, Z, [0.0, 1.0, 0.0], -1.0472, 1.0472),
    rj(
        "right_clavicle_joint_X",
        [0.0, 0.176, 0.0],
        Z,
        [-1.0, 0.0, 0.0],
        -0.349066,
        1.0472,
    ),
    rj(
        "right_shoulder_Z",
        [0.008, -0.075, 0.21],
        Z,
        [0.0, 0.0, 1.0],
        -3.14159,
        3.14159,
    ),
    rj("right_shoulder_X", Z, Z, [-1.0, 0.0, 0.0], -1.0472, 3.14159),
    rj("right_shoulder_Y", Z, Z, [0.0, 1.0, 0.0], -1.5708, 3.14159),
    rj(
        "right_elbow_Z",
        [0.0, -0.276, 0.0],
        Z,
        [0.0, 0.0, 1.0],
        0.0,
        2.617991667,
    ),
    rj("right_elbow_Y", Z, Z, [0.0, 1.0, 0.0], -0.349066, 3.14159),
    rj(
        "right_wrist_Z",
        [0.0, -0.287, 0.0],
        Z,
        [0.0, 0.0, 1.0],
        -1.5708,
        1.5708,
    ),
    rj("right_wrist_X", Z, Z, [-1.0, 0.0, 0.0], -0.785398, 0.785398),
];

/// The right shoulder and elbow flexion, base at the shoulder; tip at the wrist (right_wrist_Z's origin).
pub(super) fn limb_joints() -> [UrdfJoint; 4] {
    let mut j = [HUMAN_ARM[6], HUMAN_ARM[7], HUMAN_ARM[8], HUMAN_ARM[9]];
    j[0].xyz = Z;
    j
}
pub(super) const LIMB_TIP: [f64; 3] = [0.0, -0.287, 0.0];

pub(super) fn rpy(r: [f64; 3]) -> DQuat {
    // URDF: R = Rz(yaw) · Ry(pitch) · Rx(roll).
    DQuat::from_euler(EulerRot::ZYX, r[2], r[1], r[0])
}

pub(super) fn our_chain(joints: &[UrdfJoint], tip: DAffine3) -> Chain {
    Chain::new(
        DAffine3::IDENTITY,
        joints
            .iter()
            .map(|j| ChainJoint {
                origin: DAffine3::from_rotation_translation(rpy(j.rpy), DVec3::from(j.xyz)),
                axis: DVec3::from(j.axis),
                motion: Motion::Revolute,
                lower: j.lower,
                upper: j.upper,
            })
            .collect(),
        tip,
    )
}

pub(super) fn k_chain(joints: &[UrdfJoint], tip: DAffine3) -> k::SerialChain<f64> {
    let mut nodes: Vec<k::Node<f64>> = joints
        .iter()
        .map(|j| {
            let q = rpy(j.rpy);
            k::NodeBuilder::new()
                .name(j.name)
                .translation(na::Translation3::new(j.xyz[0], j.xyz[1], j.xyz[2]))
                .rotation(na::UnitQuaternion::from_quaternion(na::Quaternion::new(
                    q.w, q.x, q.y, q.z,
                )))
                .joint_type(k::JointType::Rotational {
                    axis: na::Unit::new_normalize(na::Vector3::new(
                        j.axis[0], j.axis[1], j.axis[2],
                    )),
                })
                .limits(Some(k::joint::Range::new(j.lower, j.upper)))
                .into_node()
        })
        .collect();
    let (r, t) = (DQuat::from_mat3(&tip.matrix3), tip.translation);
    nodes.push(
        k::NodeBuilder::new()
            .name("tip")
            .translation(na::Translation3::new(t.x, t.y, t.z))
            .rotation(na::UnitQuaternion::from_quaternion(na::Quaternion::new(
                r.w, r.x, r.y, r.z,
            )))
            .joint_type(k::JointType::Fixed)
            .into_node(),
    );
    for w in nodes.windows(2) {
        w[1].set_parent(&w[0]);
    }
    k::SerialChain::new_unchecked(k::Chain::from_root(nodes[0].clone()))
}

pub(super) fn iso_to_affine(t: &na::Isometry3<f64>) -> DAffine3 {
    let q = t.rotation.quaternion();
    DAffine3::from_rotation_translation(
        DQuat::from_xyzw(q.i, q.j, q.k, q.w),
        DVec3::new(t.translation.x, t.translation.y, t.translation.z),
    )
}

pub(super) fn affine_to_iso(t: &DAffine3) -> na::Isometry3<f64> {
    let q = DQuat::from_mat3(&t.matrix3).normalize();
    na::Isometry3::from_parts(
        na::Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        na::UnitQuaternion::from_quaternion(na::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// With the peers installed: our constants against the URDF as `k` loads it (max tip error over 64 configs).
pub(super) fn check_against_urdf(
    urdf: &str,
    end: &str,
    ours: &Chain,
    rng: &mut GlibcRand,
) -> Option<f64> {
    let chain = k::Chain::<f64>::from_urdf_file(urdf).ok()?;
    let arm = k::SerialChain::from_end(chain.find(end)?);
    if arm.dof() != ours.dof() {
        return Some(f64::INFINITY);
    }
    let mut worst = 0.0f64;
    for _ in 0..64 {
        let q: Vec<f64> = ours
            .joints()
            .iter()
            .map(|j| rng.uniform(j.lower, j.upper))
            .collect();
        arm.set_joint_positions_unchecked(&q);
        let tk = iso_to_affine(&arm.end_transform());
        worst = worst.max(log6_distance(&tk, &ours.forward(&q)));
    }
    Some(worst)
}
