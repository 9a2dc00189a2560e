//! Unit tests of the IK module: two-bone reach, pole plane, clamping, soft reach, degenerate inputs; DLS
//! convergence, limits and allocation-free solves.

use super::*;
use glam::{DAffine3, DMat3, DQuat, DVec3, Quat, Vec3};
use mocap_solve::humanoid::{self, idx, Proportions};
use mocap_solve::rng::Rng;
use mocap_solve::skeleton::{Pose, Skeleton};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts allocations per thread, so tests running in parallel do not see each other's.
struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCS.with(|c| c.get())
}

/// Random directions, on the seeded rng of the model crate.
trait UnitDraw {
    fn unit(&mut self) -> Vec3;
}

impl UnitDraw for Rng {
    fn unit(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(
                self.range(-1.0, 1.0) as f32,
                self.range(-1.0, 1.0) as f32,
                self.range(-1.0, 1.0) as f32,
            );
            if v.length() > 0.1 && v.length() < 1.0 {
                return v.normalize();
            }
        }
    }
}

fn limb(rng: &mut Rng) -> (Vec3, Vec3, Vec3) {
    let root = Vec3::new(0.1, 0.9, -0.2);
    let l1 = rng.range(0.2, 0.5) as f32;
    let l2 = rng.range(0.2, 0.5) as f32;
    let mid = root + rng.unit() * l1;
    let end = mid + rng.unit() * l2;
    (root, mid, end)
}

fn apply_to_limb(s: &TwoBoneSolution, p: &TwoBone) -> (Vec3, Vec3) {
    let mid = p.root + s.root_delta * (p.mid - p.root);
    (mid, mid + s.mid_delta * (p.end - p.mid))
}

#[test]
fn two_bone_reaches_reachable_targets_in_the_pole_plane() {
    let mut rng = Rng::new(7);
    for _ in 0..2000 {
        let (root, mid, end) = limb(&mut rng);
        let (l1, l2) = ((mid - root).length(), (end - mid).length());
        let dist = rng.range((l1 - l2).abs() as f64 + 1e-3, (l1 + l2) as f64 - 1e-3) as f32;
        let target = root + rng.unit() * dist;
        let pole = rng.unit();
        let p = TwoBone {
            root,
            mid,
            end,
            target,
            pole: Pole::Direction(pole),
            soft: 0.0,
        };
        let s = two_bone(&p);
        let (m, e) = apply_to_limb(&s, &p);
        assert!(
            (e - target).length() < 1e-5,
            "miss {} {p:?} {s:?}",
            (e - target).length()
        );
        assert!(s.reached);
        assert!((s.end - e).length() < 1e-6 && (s.mid - m).length() < 1e-6);
        // Bones keep their lengths.
        assert!(((m - root).length() - l1).abs() < 1e-5);
        assert!(((e - m).length() - l2).abs() < 1e-5);
        // The mid joint lies in the plane of the root-target line and the pole, on the pole's side.
        let dir = (target - root).normalize();
        let pole_perp = pole - dir * pole.dot(dir);
        if pole_perp.length() > 1e-2 {
            let normal = dir.cross(pole_perp).normalize();
            assert!((m - root).dot(normal).abs() < 1e-5);
            assert!((m - root).dot(pole_perp) >= -1e-6);
        }
    }
}

#[test]
fn two_bone_pole_point_matches_the_source_knee() {
    // Solving toward a pose's own end with its own mid as the pole point gives that pose back.
    let mut rng = Rng::new(11);
    for _ in 0..500 {
        let (root, mid, end) = limb(&mut rng);
        let (src_root, src_mid, src_end) = limb(&mut rng);
        // Same bone lengths as the solved limb.
        let (l1, l2) = ((mid - root).length(), (end - mid).length());
        let m_src = root + (src_mid - src_root).normalize() * l1;
        let e_src = m_src + (src_end - src_mid).normalize() * l2;
        let s = two_bone(&TwoBone {
            root,
            mid,
            end,
            target: e_src,
            pole: Pole::Point(m_src),
            soft: 0.0,
        });
        if (e_src - root).length() > 1e-2
            && (src_end - src_mid)
                .normalize()
                .dot((src_mid - src_root).normalize())
                < 0.999
        {
            assert!(
                (s.mid - m_src).length() < 2e-4,
                "{}",
                (s.mid - m_src).length()
            );
        }
    }
}

#[test]
fn two_bone_clamps_unreachable_targets() {
    let mut rng = Rng::new(3);
    for _ in 0..500 {
        let (root, mid, end) = limb(&mut rng);
        let (l1, l2) = ((mid - root).length(), (end - mid).length());
        let dir = rng.unit();
        // Too far: the limb straightens toward the target.
        let far = root + dir * (l1 + l2) * 1.5;
        let p = TwoBone {
            root,
            mid,
            end,
            target: far,
            pole: Pole::Direction(rng.unit()),
            soft: 0.0,
        };
        let s = two_bone(&p);
        assert!(!s.reached);
        assert!((s.end - (root + dir * (l1 + l2))).length() < 1e-5);
        // Too close (inside the folded reach): the limb folds as far as it can, toward the target.
        if (l1 - l2).abs() > 0.05 {
            let near = root + dir * (l1 - l2).abs() * 0.5;
            let s = two_bone(&TwoBone { target: near, ..p });
            assert!(((s.end - root).length() - (l1 - l2).abs()).abs() < 1e-4);
            assert!((s.end - root).normalize().dot(dir) > 0.9999);
        }
    }
}

#[test]
fn soft_reach_is_continuous_and_exact_before_it_starts() {
    let (l1, l2, soft) = (0.45f32, 0.4f32, 0.1f32);
    let full = l1 + l2;
    let mut prev = soft_reach(0.0, l1, l2, soft);
    let n = 20000;
    for i in 1..=n {
        let d = 1.5 * full * i as f32 / n as f32;
        let r = soft_reach(d, l1, l2, soft);
        let step = 1.5 * full / n as f32;
        assert!(r >= prev - 1e-7, "monotonic");
        assert!(r - prev <= step * 1.0001 + 1e-7, "1-Lipschitz at {d}");
        assert!(r < full);
        if d <= full * (1.0 - soft) && d >= (l1 - l2).abs() {
            assert!((r - d).abs() < 1e-6);
        }
        prev = r;
    }
    // The solved end moves continuously as the target crosses the softening start and full extension.
    let root = Vec3::ZERO;
    let (mid, end) = (Vec3::new(0.3, -0.3, 0.1), Vec3::new(0.2, -0.7, 0.2));
    let (l1, l2) = ((mid - root).length(), (end - mid).length());
    let dir = Vec3::new(0.2, -1.0, 0.1).normalize();
    let mut last: Option<Vec3> = None;
    for i in 0..=4000 {
        let d = (l1 + l2) * (0.8 + 0.4 * i as f32 / 4000.0);
        let s = two_bone(&TwoBone {
            root,
            mid,
            end,
            target: dir * d,
            pole: Pole::Direction(Vec3::Z),
            soft: 0.15,
        });
        if let Some(l) = last {
            assert!((s.end - l).length() < 1e-3 * (l1 + l2), "jump at {d}");
        }
        last = Some(s.end);
    }
}

#[test]
fn two_bone_never_returns_nan() {
    let finite = |s: &TwoBoneSolution| {
        s.root_delta.is_finite()
            && s.mid_delta.is_finite()
            && s.mid.is_finite()
            && s.end.is_finite()
    };
    let z = Vec3::ZERO;
    let cases = [
        // Zero-length bones.
        (z, z, z, Vec3::X, Pole::Direction(Vec3::Y)),
        (z, z, Vec3::X, Vec3::Y, Pole::Direction(Vec3::Y)),
        (z, Vec3::X, Vec3::X, Vec3::Y, Pole::Direction(Vec3::Y)),
        // Target at the root.
        (
            z,
            Vec3::X,
            Vec3::new(1.0, 1.0, 0.0),
            z,
            Pole::Direction(Vec3::Z),
        ),
        // Straight limb, pole along it, target along it.
        (
            z,
            Vec3::X,
            2.0 * Vec3::X,
            1.5 * Vec3::X,
            Pole::Direction(Vec3::X),
        ),
        (z, Vec3::X, 2.0 * Vec3::X, 1.5 * Vec3::X, Pole::Point(z)),
        (
            z,
            Vec3::X,
            2.0 * Vec3::X,
            -1.5 * Vec3::X,
            Pole::Direction(z),
        ),
        // Folded limb.
        (z, Vec3::X, z, Vec3::Y, Pole::Direction(Vec3::Y)),
        // Non-finite target.
        (
            z,
            Vec3::X,
            2.0 * Vec3::X,
            Vec3::splat(f32::NAN),
            Pole::Direction(Vec3::Y),
        ),
    ];
    for (root, mid, end, target, pole) in cases {
        for soft in [0.0, 0.2] {
            let s = two_bone(&TwoBone {
                root,
                mid,
                end,
                target,
                pole,
                soft,
            });
            assert!(finite(&s), "{root} {mid} {end} {target} {pole:?}: {s:?}");
        }
    }
    // Straight limb with a collinear pole still reaches a reachable target.
    let s = two_bone(&TwoBone {
        root: z,
        mid: Vec3::X,
        end: 2.0 * Vec3::X,
        target: 1.5 * Vec3::X,
        pole: Pole::Direction(Vec3::X),
        soft: 0.0,
    });
    assert!(s.reached, "{s:?}");
}

fn humanoid() -> Skeleton {
    humanoid::skeleton(&Proportions::for_height(1.75))
}

#[test]
fn two_bone_applied_to_a_humanoid_leg_plants_the_foot() {
    let s = humanoid();
    let mut pose = Pose::rest(s.len());
    pose.translations[idx::HIPS] = Vec3::new(0.0, 0.95, 0.0);
    let mut world = Vec::new();
    s.forward(&pose, &mut world);
    let (hip, knee, ankle) = (idx::R_UPPER_LEG, idx::R_LOWER_LEG, idx::R_FOOT);
    let target = world[ankle].position + Vec3::new(0.05, 0.25, 0.15);
    let sol = two_bone(&TwoBone {
        root: world[hip].position,
        mid: world[knee].position,
        end: world[ankle].position,
        target,
        pole: Pole::Direction(Vec3::Z),
        soft: 0.0,
    });
    sol.apply(&s, &world, hip, knee, &mut pose);
    let mut after = Vec::new();
    s.forward(&pose, &mut after);
    assert!((after[ankle].position - target).length() < 1e-5);
    // The knee went forward (+Z), toward the pole.
    assert!(after[knee].position.z > world[knee].position.z + 0.05);
    // The knee's new world rotation is the delta applied to its old one.
    assert!(
        after[knee]
            .rotation
            .dot(sol.mid_delta * world[knee].rotation)
            .abs()
            > 1.0 - 1e-6
    );
}

/// A made-up 7-DoF arm with offsets and twisted axes, all joints limited.
fn arm7() -> Chain {
    let j = |rpy: [f64; 3], xyz: [f64; 3], axis: DVec3, lower: f64, upper: f64| ChainJoint {
        origin: DAffine3::from_rotation_translation(
            DQuat::from_euler(glam::EulerRot::ZYX, rpy[2], rpy[1], rpy[0]),
            DVec3::from(xyz),
        ),
        axis,
        motion: Motion::Revolute,
        lower,
        upper,
    };
    let h = std::f64::consts::FRAC_PI_2;
    Chain::new(
        DAffine3::IDENTITY,
        vec![
            j([0.0, 0.0, 0.0], [0.0, 0.0, 0.3], DVec3::Z, -2.9, 2.9),
            j([-h, 0.0, 0.0], [0.0, 0.0, 0.0], DVec3::Z, -1.7, 1.7),
            j([h, 0.0, 0.0], [0.0, -0.3, 0.0], DVec3::Z, -2.9, 2.9),
            j([h, 0.0, 0.0], [0.08, 0.0, 0.0], DVec3::Z, -3.0, -0.07),
            j([-h, 0.0, 0.0], [-0.08, 0.38, 0.0], DVec3::Z, -2.9, 2.9),
            j([h, 0.0, 0.0], [0.0, 0.0, 0.0], DVec3::Z, -0.02, 3.7),
            j([h, 0.0, 0.0], [0.09, 0.0, 0.0], DVec3::Z, -2.9, 2.9),
        ],
        DAffine3::from_translation(DVec3::new(0.0, 0.0, 0.2)),
    )
}

fn random_q(chain: &Chain, rng: &mut Rng) -> Vec<f64> {
    chain
        .joints()
        .iter()
        .map(|j| rng.range(j.lower, j.upper))
        .collect()
}

fn pose_goal(chain: &Chain, q: &[f64]) -> Goal {
    let t = chain.forward(q);
    Goal {
        position: t.translation,
        rotation: Some(t.matrix3),
    }
}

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
