//! Rotation composition, Euler round trips in every order (gimbal lock included), continuity, and set_local_rotation.

use super::*;
use crate::support::Rng;
use glam::{Mat3, Quat, Vec3};
use mocapd::formats::bvh::{euler_to_quat, quat_to_euler, Bvh, Channel};

#[test]
fn rotation_composition_matches_hand_calculation() {
    let text = "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\
                End Site\n\t{\n\t\tOFFSET 0 1 0\n\t}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n30 20 10\n";
    let b = Bvh::parse(text).unwrap();
    let q = b.local_rotation(0, 0);
    let (z, x, y) = (30f32.to_radians(), 20f32.to_radians(), 10f32.to_radians());
    // Column-major constructors: each argument is a column.
    let rz = Mat3::from_cols(
        Vec3::new(z.cos(), z.sin(), 0.0),
        Vec3::new(-z.sin(), z.cos(), 0.0),
        Vec3::Z,
    );
    let rx = Mat3::from_cols(
        Vec3::X,
        Vec3::new(0.0, x.cos(), x.sin()),
        Vec3::new(0.0, -x.sin(), x.cos()),
    );
    let ry = Mat3::from_cols(
        Vec3::new(y.cos(), 0.0, -y.sin()),
        Vec3::Y,
        Vec3::new(y.sin(), 0.0, y.cos()),
    );
    let expected = rz * rx * ry;
    let got = Mat3::from_quat(q);
    for c in 0..3 {
        assert!(
            (got.col(c) - expected.col(c)).abs().max_element() < 1e-6,
            "{got:?} vs {expected:?}"
        );
    }
    // Not the reverse order.
    let reversed = ry * rx * rz;
    assert!((got.col(0) - reversed.col(0)).abs().max_element() > 1e-2);
    // euler_to_quat agrees, and decomposition recovers the angles.
    let order = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    assert!(quat_diff(euler_to_quat([30.0, 20.0, 10.0], order), q) < 1e-6);
    let e = quat_to_euler(q, order, None);
    for (a, b) in e.iter().zip([30.0, 20.0, 10.0]) {
        assert!((a - b).abs() < 1e-4, "{e:?}");
    }
    // FK: the End Site direction follows R.
    let mut pose = Vec::new();
    b.world_pose(0, &mut pose);
    assert_eq!(pose[0].1, Vec3::ZERO);
    let tip = pose[0].0 * b.joints[0].end_site.unwrap();
    assert!((tip - expected * Vec3::Y).length() < 1e-6);
}

#[test]
fn euler_round_trips_for_all_orders_including_gimbal_lock() {
    let mut rng = Rng::new(7);
    for order in ORDERS {
        let mut cases: Vec<[f32; 3]> = Vec::new();
        for mid in [
            89.9f32, -89.9, 90.0, -90.0, 89.999, -89.999, 0.0, 45.0, -135.0, 180.0,
        ] {
            for _ in 0..20 {
                cases.push([
                    rng.range(-180.0, 180.0) as f32,
                    mid,
                    rng.range(-180.0, 180.0) as f32,
                ]);
            }
        }
        for _ in 0..500 {
            cases.push([
                rng.range(-360.0, 360.0) as f32,
                rng.range(-360.0, 360.0) as f32,
                rng.range(-360.0, 360.0) as f32,
            ]);
        }
        for angles in cases {
            let q = euler_to_quat(angles, order);
            let e = quat_to_euler(q, order, None);
            assert!(e[1].abs() <= 90.0 + 1e-3, "{order:?} {angles:?} -> {e:?}");
            for v in e {
                assert!(v.is_finite() && v.abs() <= 180.0 + 1e-3);
            }
            let q2 = euler_to_quat(e, order);
            assert!(
                quat_diff(q, q2) < 1e-5,
                "{order:?} {angles:?} -> {e:?}: {q} vs {q2}"
            );
            // With an arbitrary `prev` the result still reproduces q, and lies near prev.
            let prev = [
                rng.range(-400.0, 400.0) as f32,
                rng.range(-400.0, 400.0) as f32,
                rng.range(-400.0, 400.0) as f32,
            ];
            let e = quat_to_euler(q, order, Some(prev));
            assert!(
                quat_diff(q, euler_to_quat(e, order)) < 1e-5,
                "{order:?} {angles:?} prev {prev:?}"
            );
            // Each angle is within 180 of prev (otherwise a 360 shift would be nearer), except the
            // held angle at gimbal lock, which equals prev.
            for (a, p) in e.iter().zip(prev) {
                assert!(
                    (a - p).abs() <= 180.0 + 1e-2,
                    "{order:?} {e:?} prev {prev:?}"
                );
            }
            // When prev is the exact answer, it is returned.
            let back = quat_to_euler(q, order, Some(angles));
            // (Within 0.01° of lock an f32 quaternion no longer separates the outer angles.)
            if ((angles[1].abs() % 180.0) - 90.0).abs() > 0.01 {
                let q3 = euler_to_quat(back, order);
                assert!(quat_diff(q, q3) < 1e-5);
                for (a, b) in back.iter().zip(angles) {
                    assert!((a - b).abs() < 0.05, "{order:?} {angles:?} -> {back:?}");
                }
            }
        }
        // Random quaternions, not built from Euler angles.
        for _ in 0..500 {
            let q = Quat::from_xyzw(
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
            )
            .normalize();
            let e = quat_to_euler(q, order, None);
            assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
        }
        // Exactly at gimbal lock, the held angle keeps prev's value.
        let q = euler_to_quat([10.0, 90.0, 20.0], order);
        let e = quat_to_euler(q, order, Some([0.0, 90.0, 25.0]));
        assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
        assert!((e[1] - 90.0).abs() < 0.1, "{e:?}");
    }
}

#[test]
fn euler_sequences_are_continuous() {
    for order in ORDERS {
        // A smooth path that spins about a tilted axis and passes through (and over) gimbal lock.
        let mut prev: Option<[f32; 3]> = None;
        let axis = Vec3::new(0.3, 0.8, -0.5).normalize();
        for step in 0..=1440 {
            let t = step as f32 / 1440.0;
            let mid = 120.0 * (t * std::f32::consts::TAU).sin(); // sweeps through ±90
            let q = Quat::from_axis_angle(axis, t * 4.0 * std::f32::consts::PI)
                * euler_to_quat([0.0, mid, 0.0], order)
                * Quat::from_rotation_z(t * 3.0);
            let e = quat_to_euler(q, order, prev);
            assert!(
                quat_diff(q, euler_to_quat(e, order)) < 1e-5,
                "{order:?} step {step}"
            );
            if let Some(p) = prev {
                for n in 0..3 {
                    assert!(
                        (e[n] - p[n]).abs() < 180.0,
                        "{order:?} step {step}: {p:?} -> {e:?}"
                    );
                }
            }
            prev = Some(e);
        }
        // Middle angle sweeping straight through ±90 with the others fixed: no flip at all.
        let mut prev = None;
        for step in 0..=360 {
            let mid = -180.0 + step as f32;
            let q = euler_to_quat([40.0, mid, -70.0], order);
            let e = quat_to_euler(q, order, prev);
            assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
            if let Some(p) = prev {
                for n in 0..3 {
                    assert!((e[n] - p[n]).abs() < 5.0, "{order:?} {mid}: {p:?} -> {e:?}");
                }
            }
            prev = Some(e);
        }
    }
}

#[test]
fn set_local_rotation_round_trips_and_stays_continuous() {
    let mut b = load("cmu_max_131_01_mj_walk.bvh");
    let n = b.num_frames();
    for j in 0..b.joints.len() {
        for f in [0, n / 2, n - 1] {
            let q = b.local_rotation(f, j);
            let before = b.frame(f).to_vec();
            let prev = if f > 0 {
                Some(b.frame(f - 1).to_vec())
            } else {
                None
            };
            b.set_local_rotation(f, j, q, prev.as_deref());
            assert!(quat_diff(b.local_rotation(f, j), q) < 1e-5);
            // Positions untouched, and for real mocap the angles come back as they were.
            let jt = &b.joints[j];
            for (k, c) in jt.channels.iter().enumerate() {
                let (x, y) = (
                    before[jt.channel_offset + k],
                    b.frame(f)[jt.channel_offset + k],
                );
                if c.is_position() {
                    assert_eq!(x, y);
                } else if f > 0 {
                    assert!((x - y).abs() < 0.01, "joint {} {c:?}: {x} vs {y}", jt.name);
                }
            }
        }
    }
    // Rotating a 6-channel joint whose rotations follow its positions (the six-channel hop, built in code).
    let (_, mut b, _, _) = six_channel("cmu_max_131_03_mj_hop.bvh", 4);
    let head = b.joints.iter().position(|j| j.name == "Head").unwrap();
    let q = Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.0);
    let prev = [0.0f32, 0.0, 0.0];
    let before = b.frame(3).to_vec();
    b.set_local_rotation(3, head, q, Some(&prev));
    assert!(quat_diff(b.local_rotation(3, head), q) < 1e-5);
    let o = b.joints[head].channel_offset;
    assert_eq!(
        b.frame(3)[o..o + 3],
        before[o..o + 3],
        "positions untouched"
    );

    // One rotation channel: the twist is kept.
    let text =
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 4 Xposition Yposition Zposition Yrotation\n\
                End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0\n";
    let mut b = Bvh::parse(text).unwrap();
    b.set_local_rotation(0, 0, Quat::from_rotation_y(1.0), None);
    assert!((b.frame(0)[3] - 1f32.to_degrees()).abs() < 1e-3);
    b.set_local_rotation(0, 0, Quat::from_rotation_y(-3.0), Some(&[170.0]));
    assert!(
        (b.frame(0)[3] - (360.0 - 3f32.to_degrees())).abs() < 1e-3,
        "{}",
        b.frame(0)[3]
    );
}

/// The decomposition as it was before `quat_to_euler` skipped solving a branch that clearly loses: both
/// branches solved, the one nearest to `prev` kept. The output must stay bit for bit the same.
fn quat_to_euler_both_branches(q: Quat, order: [Channel; 3], prev: Option<[f32; 3]>) -> [f32; 3] {
    use glam::{DMat3, DQuat};
    let axes = order.map(|c| c.axis());
    let [i, j, k] = axes;
    let s = if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 };
    let dq = q.as_dquat();
    let l = dq.length();
    let dq = if l.is_finite() && l > 1e-12 {
        dq / l
    } else {
        DQuat::IDENTITY
    };
    let m = DMat3::from_quat(dq);
    let el = |m: &DMat3, r: usize, c: usize| m.col(c)[r];
    let axis_mat = |a: usize, rad: f64| match a {
        0 => DMat3::from_rotation_x(rad),
        1 => DMat3::from_rotation_y(rad),
        _ => DMat3::from_rotation_z(rad),
    };
    let prev = prev.map(|p| p.map(|v| v as f64));
    let (rii, rij) = (el(&m, i, i), el(&m, i, j));
    let cb = rii.hypot(rij);
    let candidates: Vec<f64> = if cb < 1e-6 {
        vec![prev.map_or(0.0, |p| p[2]).to_radians()]
    } else {
        let c = (-s * rij).atan2(rii);
        vec![c, c + std::f64::consts::PI]
    };
    let mut best: Option<([f64; 3], f64)> = None;
    for c in candidates {
        let n = m * axis_mat(k, c).transpose();
        let a = (s * el(&n, k, j)).atan2(el(&n, j, j));
        let b = (s * el(&n, i, k)).atan2(el(&n, i, i));
        let mut e = [a.to_degrees(), b.to_degrees(), c.to_degrees()];
        let cost = match prev {
            Some(p) => {
                for n in 0..3 {
                    e[n] += ((p[n] - e[n]) / 360.0).round() * 360.0;
                }
                (0..3).map(|n| (e[n] - p[n]).powi(2)).sum::<f64>()
            }
            None => {
                for v in &mut e {
                    let mut a = *v % 360.0;
                    if a > 180.0 {
                        a -= 360.0;
                    } else if a <= -180.0 {
                        a += 360.0;
                    }
                    *v = a;
                }
                if e[1].abs() <= 90.0 + 1e-9 {
                    0.0
                } else {
                    1.0
                }
            }
        };
        if best.as_ref().is_none_or(|(_, bc)| cost < *bc) {
            best = Some((e, cost));
        }
    }
    let e = best.map(|(e, _)| e).unwrap_or([0.0; 3]);
    [e[0] as f32, e[1] as f32, e[2] as f32]
}

#[test]
fn quat_to_euler_is_bit_for_bit_the_two_branch_decomposition() {
    use Channel::*;
    let orders = [
        [Zrotation, Xrotation, Yrotation],
        [Xrotation, Yrotation, Zrotation],
        [Yrotation, Zrotation, Xrotation],
        [Zrotation, Yrotation, Xrotation],
        [Xrotation, Zrotation, Yrotation],
        [Yrotation, Xrotation, Zrotation],
    ];
    let mut rng = Rng::new(13);
    let mut checked = 0;
    for order in orders {
        let mut prev: Option<[f32; 3]> = None;
        for n in 0..40_000 {
            // A random walk (continuous, as a take's frames are), jumps, gimbal lock, and a `prev` from the
            // other branch or half a turn away, where the two branches cost about the same.
            let angles = [
                rng.range(-200.0, 200.0) as f32,
                match n % 7 {
                    0 => 90.0,
                    1 => -90.0 + rng.range(-1e-4, 1e-4) as f32,
                    _ => rng.range(-120.0, 120.0) as f32,
                },
                rng.range(-200.0, 200.0) as f32,
            ];
            let q = euler_to_quat(angles, order);
            let p = match n % 5 {
                0 => None,
                1 => Some([
                    angles[0] + 180.0,
                    180.0 - angles[1] + rng.range(-1.0, 1.0) as f32,
                    angles[2] + 180.0,
                ]),
                2 => Some([
                    rng.range(-720.0, 720.0) as f32,
                    rng.range(-720.0, 720.0) as f32,
                    rng.range(-720.0, 720.0) as f32,
                ]),
                3 => Some([angles[0] + 90.0, 90.0 - angles[1], angles[2] + 90.0]),
                _ => prev,
            };
            let want = quat_to_euler_both_branches(q, order, p);
            let got = quat_to_euler(q, order, p);
            assert_eq!(
                want.map(f32::to_bits),
                got.map(f32::to_bits),
                "{order:?} {angles:?} prev {p:?}: {want:?} vs {got:?}"
            );
            prev = Some(got);
            checked += 1;
        }
    }
    assert_eq!(checked, 6 * 40_000);
}
