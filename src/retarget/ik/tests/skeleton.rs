//! Skeleton IK on a humanoid (hand goals, planted feet), no allocation after warm-up, and the joint tree against
//! forward kinematics.

use super::*;

/// Rest-pose humanoid, standing, with world transforms.
fn standing() -> (Skeleton, Pose) {
    let s = humanoid();
    let mut pose = Pose::rest(s.len());
    pose.translations[idx::HIPS] = Vec3::new(0.0, 0.95, 0.0);
    (s, pose)
}

#[test]
fn skeleton_ik_reaches_hand_goals_within_joint_limits() {
    let (s, rest) = standing();
    let mut ik = SkeletonIk::new(&s, idx::R_SHOULDER, idx::R_HAND, Vec3::ZERO).unwrap();
    assert_eq!(ik.dof(), 12);
    let mut ws = IkWorkspace::with_dof(ik.dof());
    let params = IkParams::default();
    let mut rng = Rng::new(21);
    let mut world = Vec::new();
    let euler = |e: [f64; 3]| {
        (DQuat::from_rotation_x(e[0]) * DQuat::from_rotation_y(e[1]) * DQuat::from_rotation_z(e[2]))
            .as_quat()
    };
    let (mut ok, mut ok_rest, n) = (0, 0, 200);
    for case in 0..2 * n {
        // A reachable goal: the hand where a random in-limit arm pose puts it. Seeded (tracking) from that
        // pose disturbed by up to 0.1 rad per angle, or (global) from the T-pose.
        let mut truth = rest.clone();
        let mut seed = rest.clone();
        for &j in ik.path() {
            let l = s.joints()[j].limits.unwrap();
            let e = [0, 1, 2].map(|k| rng.range(l.min[k] as f64, l.max[k] as f64));
            truth.rotations[j] = euler(e);
            let d = [0, 1, 2]
                .map(|k| (e[k] + rng.range(-0.1, 0.1)).clamp(l.min[k] as f64, l.max[k] as f64));
            seed.rotations[j] = euler(d);
        }
        s.forward(&truth, &mut world);
        let goal = SkeletonGoal {
            position: world[idx::R_HAND].position,
            rotation: Some(world[idx::R_HAND].rotation),
        };
        let tracking = case < n;
        let mut pose = if tracking { seed } else { rest.clone() };
        let r = ik.solve(&s, &mut pose, &goal, &params, &mut ws);
        s.forward(&pose, &mut world);
        for &j in ik.path() {
            let l = s.joints()[j].limits.unwrap();
            let e = euler_xyz(
                pose.rotations[j].as_dquat(),
                [0, 1, 2].map(|k| (l.min[k] as f64, l.max[k] as f64)),
            );
            for (k, v) in e.iter().enumerate() {
                assert!(
                    *v >= l.min[k] as f64 - 1e-5 && *v <= l.max[k] as f64 + 1e-5,
                    "{} stage {k}: {v}",
                    s.joints()[j].name,
                );
            }
        }
        if r.success {
            if tracking {
                ok += 1;
            } else {
                ok_rest += 1;
            }
            assert!((world[idx::R_HAND].position - goal.position).length() < 2e-4);
        }
        // Joints off the path are untouched.
        assert_eq!(pose.rotations[idx::L_HAND], rest.rotations[idx::L_HAND]);
    }
    assert!(ok as f64 >= 0.99 * n as f64, "tracking {ok}/{n}");
    assert!(
        ok_rest as f64 >= 0.8 * n as f64,
        "from the T-pose {ok_rest}/{n}"
    );
}

#[test]
fn skeleton_ik_plants_a_foot_with_its_sole_point() {
    let (s, mut pose) = standing();
    // A slightly bent knee, as the previous frame of a take leaves it: a Jacobian method cannot bend a knee
    // that is straight and on its limit (the first-order change of reach is zero; two-bone IK handles that).
    pose.rotations[idx::L_UPPER_LEG] = Quat::from_rotation_x(-0.1);
    pose.rotations[idx::L_LOWER_LEG] = Quat::from_rotation_x(0.2);
    pose.rotations[idx::L_FOOT] = Quat::from_rotation_x(-0.1);
    let sole = Vec3::new(0.0, -0.07, 0.05);
    let mut ik = SkeletonIk::new(&s, idx::L_UPPER_LEG, idx::L_FOOT, sole).unwrap();
    let mut ws = IkWorkspace::default();
    let mut world = Vec::new();
    s.forward(&pose, &mut world);
    let planted = world[idx::L_FOOT].position + world[idx::L_FOOT].rotation * sole;
    // The hips drop and shift: the foot must stay where it was, flat.
    pose.translations[idx::HIPS] += Vec3::new(0.05, -0.12, 0.03);
    let goal = SkeletonGoal {
        position: planted,
        rotation: Some(Quat::IDENTITY),
    };
    let r = ik.solve(&s, &mut pose, &goal, &IkParams::default(), &mut ws);
    assert!(r.success, "{r:?}");
    s.forward(&pose, &mut world);
    let p = world[idx::L_FOOT].position + world[idx::L_FOOT].rotation * sole;
    assert!((p - planted).length() < 2e-4);
    assert!(world[idx::L_FOOT].rotation.angle_between(Quat::IDENTITY) < 1e-3);
}

#[test]
fn solves_allocate_nothing_after_warm_up() {
    let chain = arm7();
    let mut rng = Rng::new(17);
    let mut ws = IkWorkspace::default();
    let params = IkParams::default();
    let cases: Vec<(Goal, Vec<f64>)> = (0..50)
        .map(|_| {
            let t = random_q(&chain, &mut rng);
            (pose_goal(&chain, &t), random_q(&chain, &mut rng))
        })
        .collect();
    let mut q = vec![0.0; 7];
    q.copy_from_slice(&cases[0].1);
    chain.solve(&cases[0].0, &mut q, &params, &mut ws);
    let (s, mut pose) = standing();
    let mut ik = SkeletonIk::new(&s, idx::L_SHOULDER, idx::L_HAND, Vec3::ZERO).unwrap();
    let mut sk_ws = IkWorkspace::default();
    let goal = SkeletonGoal {
        position: Vec3::new(0.5, 1.2, 0.3),
        rotation: None,
    };
    ik.solve(&s, &mut pose, &goal, &params, &mut sk_ws);
    chain.solve_global(&cases[0].0, &mut q, &GlobalParams::default(), &mut ws);
    let before = allocations();
    for (goal, seed) in &cases {
        q.copy_from_slice(seed);
        chain.solve(goal, &mut q, &params, &mut ws);
        q.copy_from_slice(seed);
        chain.solve_global(goal, &mut q, &GlobalParams::default(), &mut ws);
    }
    for i in 0..20 {
        let g = SkeletonGoal {
            position: goal.position + Vec3::new(0.0, 0.01 * i as f32, 0.0),
            rotation: None,
        };
        ik.solve(&s, &mut pose, &g, &params, &mut sk_ws);
        let p = Pole::Direction(Vec3::Z);
        std::hint::black_box(two_bone(&TwoBone {
            root: Vec3::ZERO,
            mid: Vec3::X,
            end: Vec3::new(1.0, 1.0, 0.0),
            target: Vec3::new(0.5, 0.5, 0.0),
            pole: p,
            soft: 0.1,
        }));
    }
    assert_eq!(allocations() - before, 0);
}

#[test]
fn skeleton_ik_maps_revolute_prismatic_and_fixed_joints_like_forward_kinematics() {
    use mocap_solve::skeleton::{Joint, JointKind, Limits};
    let lim = |lo: f32, hi: f32| {
        Some(Limits {
            min: Vec3::splat(lo),
            max: Vec3::splat(hi),
        })
    };
    let joint = |name: &str, parent, kind, offset, rest_rotation, limits| Joint {
        name: name.into(),
        parent,
        kind,
        offset,
        rest_rotation,
        limits,
        tail: Vec3::X * 0.1,
    };
    let s = Skeleton::new(vec![
        joint(
            "root",
            None,
            JointKind::Free,
            Vec3::ZERO,
            Quat::IDENTITY,
            None,
        ),
        joint(
            "hinge",
            Some(0),
            JointKind::Revolute { axis: Vec3::Z },
            Vec3::new(0.0, 0.1, 0.0),
            Quat::from_rotation_x(0.2),
            lim(-2.0, 2.0),
        ),
        joint(
            "slide",
            Some(1),
            JointKind::Prismatic {
                axis: Vec3::new(1.0, 0.2, 0.0),
            },
            Vec3::new(0.5, 0.0, 0.0),
            Quat::from_rotation_z(0.3),
            lim(0.0, 0.3),
        ),
        joint(
            "bracket",
            Some(2),
            JointKind::Fixed,
            Vec3::new(0.2, 0.0, 0.05),
            Quat::from_rotation_y(0.2),
            None,
        ),
        joint(
            "wrist",
            Some(3),
            JointKind::Revolute { axis: Vec3::Y },
            Vec3::new(0.3, 0.0, 0.0),
            Quat::IDENTITY,
            lim(-1.5, 1.5),
        ),
    ])
    .unwrap();
    let effector = Vec3::new(0.2, 0.0, 0.0);
    let mut ik = SkeletonIk::new(&s, 1, 4, effector).unwrap();
    assert_eq!(ik.dof(), 3);
    let mut ws = IkWorkspace::default();
    let mut rng = Rng::new(31);
    let mut world = Vec::new();
    let mut root = Pose::rest(s.len());
    root.translations[0] = Vec3::new(0.1, 0.2, 0.3);
    root.rotations[0] = Quat::from_rotation_y(0.4);
    let set = |p: &mut Pose, v: [f64; 3]| {
        p.rotations[1] = Quat::from_axis_angle(Vec3::Z, v[0] as f32);
        p.translations[2] = Vec3::new(1.0, 0.2, 0.0).normalize() * v[1] as f32;
        p.rotations[4] = Quat::from_axis_angle(Vec3::Y, v[2] as f32);
    };
    for _ in 0..200 {
        let truth = [
            rng.range(-2.0, 2.0),
            rng.range(0.0, 0.3),
            rng.range(-1.5, 1.5),
        ];
        let mut target_pose = root.clone();
        set(&mut target_pose, truth);
        s.forward(&target_pose, &mut world);
        let goal = SkeletonGoal {
            position: world[4].position + world[4].rotation * effector,
            rotation: None,
        };
        let mut pose = root.clone();
        let seed = [
            (truth[0] + rng.range(-0.1, 0.1)).clamp(-2.0, 2.0),
            (truth[1] + rng.range(-0.05, 0.05)).clamp(0.0, 0.3),
            (truth[2] + rng.range(-0.1, 0.1)).clamp(-1.5, 1.5),
        ];
        set(&mut pose, seed);
        let r = ik.solve(&s, &mut pose, &goal, &IkParams::default(), &mut ws);
        assert!(r.success, "{r:?}");
        s.forward(&pose, &mut world);
        let p = world[4].position + world[4].rotation * effector;
        assert!(
            (p - goal.position).length() < 2e-4,
            "{}",
            (p - goal.position).length()
        );
        let d = pose.translations[2].length();
        assert!((-1e-6..=0.3 + 1e-6).contains(&d));
        assert_eq!(pose.rotations[2], Quat::IDENTITY);
    }
}

/// `JointTree` places every joint as `Chain` does, for each kind of joint (coordinate axes with and without an
/// origin rotation, a tilted axis, prismatic), and a branch off the middle of the chain as its own chain does.
#[test]
fn joint_tree_matches_chain_forward_kinematics() {
    let mut rng = Rng::new(31);
    let tilted = DVec3::new(0.3, -0.5, 0.8).normalize();
    let table: [(DVec3, Motion, bool); 7] = [
        (DVec3::Z, Motion::Revolute, false),
        (-DVec3::X, Motion::Revolute, true),
        (DVec3::Y, Motion::Revolute, false),
        (tilted, Motion::Revolute, true),
        (DVec3::X, Motion::Prismatic, true),
        (-DVec3::Y, Motion::Revolute, true),
        (tilted, Motion::Prismatic, false),
    ];
    let joints: Vec<ChainJoint> = table
        .iter()
        .map(|&(axis, motion, rotated)| {
            let rot = if rotated {
                DQuat::from_euler(
                    glam::EulerRot::ZYX,
                    rng.range(-3.0, 3.0),
                    rng.range(-1.5, 1.5),
                    rng.range(-3.0, 3.0),
                )
            } else {
                DQuat::IDENTITY
            };
            ChainJoint {
                origin: DAffine3::from_rotation_translation(
                    rot,
                    DVec3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), 0.0),
                ),
                axis,
                motion,
                lower: -3.0,
                upper: 3.0,
            }
        })
        .collect();
    let base = DAffine3::from_translation(DVec3::new(0.1, 1.0, -0.2));
    // Joints 0..7 in a chain, then 7 and 8: copies of joints 5 and 6 hanging off joint 3.
    let mut tree: Vec<TreeJoint> = joints
        .iter()
        .enumerate()
        .map(|(i, j)| TreeJoint {
            parent: i.checked_sub(1),
            origin: j.origin,
            axis: j.axis,
            motion: j.motion,
        })
        .collect();
    tree.push(TreeJoint {
        parent: Some(3),
        ..tree[5]
    });
    tree.push(TreeJoint {
        parent: Some(7),
        ..tree[6]
    });
    let tree = JointTree::new(base, tree);
    let branch: Vec<ChainJoint> = [0, 1, 2, 3, 5, 6].iter().map(|&i| joints[i]).collect();
    let mut out = vec![DAffine3::IDENTITY; tree.dof()];
    for _ in 0..50 {
        let q: Vec<f64> = (0..tree.dof()).map(|_| rng.range(-3.0, 3.0)).collect();
        tree.forward(&q, &mut out);
        for n in 1..=joints.len() {
            let c = Chain::new(base, joints[..n].to_vec(), DAffine3::IDENTITY);
            let e = log6_distance(&c.forward(&q[..n]), &out[n - 1]);
            assert!(e < 1e-12, "joint {}: {e}", n - 1);
        }
        let c = Chain::new(base, branch.clone(), DAffine3::IDENTITY);
        let qb = [q[0], q[1], q[2], q[3], q[7], q[8]];
        assert!(
            log6_distance(&c.forward(&qb), &out[8]) < 1e-12,
            "the branch"
        );
    }
}
