//! The serial chain: damped least squares on tracking and position goals, the global solve, log6, Euler round trips.

use super::*;

#[test]
fn dls_converges_on_tracking_targets_within_limits() {
    let chain = arm7();
    let mut rng = Rng::new(5);
    let mut ws = IkWorkspace::default();
    let params = IkParams::default();
    let (mut ok, n) = (0, 500);
    for _ in 0..n {
        let seed = random_q(&chain, &mut rng);
        let mut target_q: Vec<f64> = seed.iter().map(|v| v + rng.range(-0.1, 0.1)).collect();
        chain.clamp(&mut target_q);
        let goal = pose_goal(&chain, &target_q);
        let mut q = seed.clone();
        let r = chain.solve(&goal, &mut q, &params, &mut ws);
        for (v, j) in q.iter().zip(chain.joints()) {
            assert!(
                *v >= j.lower && *v <= j.upper,
                "{v} outside [{}, {}]",
                j.lower,
                j.upper
            );
        }
        if r.success {
            ok += 1;
            let tip = chain.forward(&q);
            let e = log6_distance(
                &tip,
                &DAffine3::from_mat3_translation(goal.rotation.unwrap(), goal.position),
            );
            assert!(e < params.tolerance, "reported success with error {e}");
            assert!((e - r.error).abs() < 1e-9);
        }
    }
    assert!(ok as f64 >= 0.98 * n as f64, "{ok}/{n}");
}

/// Global solves from one seed (mid-limits, TRAC-IK's protocol) to random reachable full-pose targets: the rate of
/// success each setting must reach, every result within the limits, each success a true one, the same result
/// from the same inputs, and an unreachable goal ending within the budget with its best iterate.
#[test]
fn global_solve_reaches_random_targets_from_one_seed_within_limits() {
    // (tolerance, per-attempt cap, budget, least success over 300 targets)
    let table: [(f64, u32, u32, f64); 4] = [
        (1e-4, 20, 2000, 0.995),
        (1e-5, 20, 2000, 0.995),
        (1e-5, 50, 5000, 0.995),
        // One attempt only: the local solve from the seed alone, which the restarts improve on.
        (1e-5, 200, 201, 0.0),
    ];
    let chain = arm7();
    let mut ws = IkWorkspace::default();
    let mid: Vec<f64> = chain
        .joints()
        .iter()
        .map(|j| 0.5 * (j.lower + j.upper))
        .collect();
    let mut single = 0.0;
    for (tol, cap, budget, least) in table {
        let params = GlobalParams {
            local: IkParams {
                tolerance: tol,
                max_iterations: cap,
                ..IkParams::default()
            },
            max_iterations: budget,
            seed: 42,
        };
        let mut rng = Rng::new(23);
        let (mut ok, n) = (0, 300);
        for _ in 0..n {
            let goal = pose_goal(&chain, &random_q(&chain, &mut rng));
            let mut q = mid.clone();
            let r = chain.solve_global(&goal, &mut q, &params, &mut ws);
            assert!(
                r.result.iterations <= budget + r.attempts,
                "{tol} {cap}: over budget"
            );
            for (v, j) in q.iter().zip(chain.joints()) {
                assert!(
                    *v >= j.lower && *v <= j.upper,
                    "{v} outside [{}, {}]",
                    j.lower,
                    j.upper
                );
            }
            let tip = chain.forward(&q);
            let e = log6_distance(
                &tip,
                &DAffine3::from_mat3_translation(goal.rotation.unwrap(), goal.position),
            );
            // A success reports the log6 error of the q returned; a failure the world error norm (no smaller).
            assert_eq!(r.result.success, e < tol, "{e}");
            if r.result.success {
                assert!(
                    (e - r.result.error).abs() < 1e-9,
                    "the returned q has the reported error"
                );
            }
            ok += usize::from(r.result.success);
            let mut again = mid.clone();
            let r2 = chain.solve_global(&goal, &mut again, &params, &mut ws);
            assert_eq!((r2, &again), (r, &q), "deterministic");
        }
        let rate = ok as f64 / n as f64;
        if budget == cap + 1 {
            single = rate;
        }
        assert!(
            rate >= least,
            "tol {tol}, cap {cap}, budget {budget}: {ok}/{n}"
        );
    }
    assert!(
        single < 0.99,
        "the single attempt is too easy to show the restarts: {single}"
    );
    // Unreachable: 2 m away. The whole budget goes, and q is the closest iterate found.
    let far = Goal {
        position: DVec3::new(2.0, 0.0, 0.0),
        rotation: None,
    };
    let mut q = mid.clone();
    let params = GlobalParams::default();
    let r = chain.solve_global(&far, &mut q, &params, &mut ws);
    assert!(!r.result.success && r.attempts > 1);
    assert!(r.result.iterations >= params.max_iterations);
    let d = (chain.forward(&q).translation - far.position).length();
    assert!(
        (d - r.result.error).abs() < 1e-9,
        "{d} vs {}",
        r.result.error
    );
}

#[test]
fn dls_position_goals_converge_and_unreachable_goals_fail_cleanly() {
    let chain = arm7();
    let mut rng = Rng::new(9);
    let mut ws = IkWorkspace::default();
    let params = IkParams {
        tolerance: 1e-5,
        ..IkParams::default()
    };
    let mut ok = 0;
    for _ in 0..300 {
        let target_q = random_q(&chain, &mut rng);
        let goal = Goal {
            position: chain.forward(&target_q).translation,
            rotation: None,
        };
        let mut q = random_q(&chain, &mut rng);
        let r = chain.solve(&goal, &mut q, &params, &mut ws);
        if r.success {
            ok += 1;
            assert!((chain.forward(&q).translation - goal.position).length() < 1e-5);
        }
    }
    assert!(ok >= 270, "{ok}/300");
    let far = Goal {
        position: DVec3::new(5.0, 0.0, 0.0),
        rotation: None,
    };
    let mut q = vec![0.0; 7];
    let r = chain.solve(&far, &mut q, &params, &mut ws);
    assert!(!r.success && r.error.is_finite() && r.error > 3.0);
    assert!(q.iter().all(|v| v.is_finite()));
}

#[test]
fn log6_distance_is_translation_or_angle_alone() {
    let a =
        DAffine3::from_rotation_translation(DQuat::from_rotation_y(0.3), DVec3::new(1.0, 2.0, 3.0));
    let b = a * DAffine3::from_translation(DVec3::new(0.0, 0.5, 0.0));
    assert!((log6_distance(&a, &b) - 0.5).abs() < 1e-12);
    let c = a * DAffine3::from_rotation_x(0.25);
    assert!((log6_distance(&a, &c) - 0.25).abs() < 1e-12);
    assert!(log6_distance(&a, &a) < 1e-12);
    let m = DMat3::from_rotation_z(3.0);
    assert!((rotation_vector(&m) - DVec3::new(0.0, 0.0, 3.0)).length() < 1e-9);
}

#[test]
fn euler_xyz_round_trips() {
    let mut rng = Rng::new(13);
    let free = [(f64::NEG_INFINITY, f64::INFINITY); 3];
    for _ in 0..1000 {
        let q = DQuat::from_rotation_x(rng.range(-3.0, 3.0))
            * DQuat::from_rotation_y(rng.range(-1.5, 1.5))
            * DQuat::from_rotation_z(rng.range(-3.0, 3.0));
        let [a, b, c] = euler_xyz(q, free);
        let r = DQuat::from_rotation_x(a) * DQuat::from_rotation_y(b) * DQuat::from_rotation_z(c);
        assert!(r.dot(q).abs() > 1.0 - 1e-12);
    }
    // The branch inside the limits wins: (π−b) form chosen when b is bounded away from the principal one.
    let q = DQuat::from_rotation_x(0.2) * DQuat::from_rotation_y(2.0) * DQuat::from_rotation_z(0.1);
    let lim = [(-0.5, 0.5), (1.6, 2.5), (-0.5, 0.5)];
    let [a, b, c] = euler_xyz(q, lim);
    assert!((a - 0.2).abs() < 1e-9 && (b - 2.0).abs() < 1e-9 && (c - 0.1).abs() < 1e-9);
}
