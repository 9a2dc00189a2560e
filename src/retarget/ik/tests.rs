//! Unit tests of the IK module: two-bone reach, pole plane, clamping, soft reach and degenerate inputs here,
//! with the fixtures (a counting allocator, random draws, a 7-joint arm); the chain and skeleton IK in tests/.

use super::*;
use glam::{DAffine3, DMat3, DQuat, DVec3, Quat, Vec3};
use mocap_solve::humanoid::{self, idx, Proportions};
use mocap_solve::rng::Rng;
use mocap_solve::skeleton::{Pose, Skeleton};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

mod chain;
mod skeleton;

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
