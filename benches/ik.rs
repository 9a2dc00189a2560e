//! Side-by-side IK benchmark: our two-bone and DLS solvers against the `k` crate's `JacobianIkSolver` and
//! Pinocchio 4.1's C++ CLIK-DLS, on the same chains and the same targets, in one process.
//!
//! Run with `cargo bench --bench ik`. Pinocchio runs as a subprocess, the `clik_pin` binary built by
//! `sh benches/peers/setup_and_run.sh` (in this repository; looked for in `$PEERS/pinbench/clik_pin`, `$PEERS`
//! defaulting to `/tmp/mocap-peers`). When it is missing the bench installs it first with
//! `sh benches/peers/setup_and_run.sh --install-only` (PyPI and Debian packages under `$PEERS`, about 5 minutes
//! the first time; `IK_NO_INSTALL=1` skips that); if that fails it says so and runs ours and k's only.
//!
//! Chains (from example-robot-data 6.0.0, BSD-3 / BSD-2; constants copied from the URDFs below and checked
//! against them through `k`'s URDF loader whenever the peers are installed):
//! * `panda`: panda.urdf, `panda_link0` to the `panda_hand` frame, 7 revolute joints;
//! * `human arm`: human.urdf, `middle_pelvis` to `right_hand` (lumbar Z X, thoracic Z X Y, clavicle X,
//!   shoulder Z X Y, elbow Z Y, wrist Z X), 13 revolute joints;
//! * `arm limb`: the same human's right shoulder (Z X Y) and elbow flexion (Z), tip at the wrist: the 2-link
//!   limb for two-bone IK, position goals only (4 DoF: ours and k solve it iteratively too).
//!
//! Workload (identical for every solver): the protocol of pinbench's `clik.cpp`, reproduced bit for bit.
//! Configurations come from Pinocchio's `randomConfiguration` (glibc `rand()` from its default seed:
//! `lo + (hi − lo)·rand()/RAND_MAX` per joint, panda's two finger joints included since Pinocchio draws them),
//! the noise from `std::mt19937(1)` through libstdc++'s `normal_distribution(0, 0.05)` (Marsaglia polar, two
//! 32-bit draws per `generate_canonical`). Both generators are replicated here, so the panda targets are the
//! ones `clik_pin` solves: first 2000 tracking cases at tol 1e-4, then 2000 at 1e-5, then 500 global at 1e-4
//! and 500 at 1e-5, one random stream through all four.
//! * tracking: seed q₀ = q, target = FK(clamp(q + N(0, 0.05))) — the mocap case, seed = previous q;
//! * global (TRAC-IK protocol): seed = mid-limits, target = FK(q).
//!
//! The global runs are solved twice by ours: once with one local solve (`global`, like the peers), once with
//! [`Chain::solve_global`] (`global+rs`: seeded random restarts within an iteration budget, the same seed and
//! targets; the peers' figures beside it are the same runs').
//!
//! Targets are full poses (position and rotation) except for the limb. Success means
//! `‖log₆(FK(q)⁻¹ · target)‖ < tol`, Pinocchio's criterion, checked here on every returned q (ours and k's)
//! with one FK; k is configured with tol/√2 on distance and on angle (so that it may meet the joint norm) and
//! 200 iterations, Pinocchio's cap, like ours. Times are means over all cases, failures included, seed
//! setting included; the two-bone time excludes the FK that produces its input positions.
//!
//! The replicated streams were checked against a throwaway C++ printer linked to Pinocchio, running
//! clik.cpp's generator: the first, second and last case of each of the four runs agree to 1e-16
//! (`IK_BENCH_DUMP=1` prints ours in that form).
//!
//! The machine's speed drifts, so each pass runs ours, then Pinocchio, then k, and ratios are taken within a
//! pass; three passes (`IK_PASSES=n`), then the median ratios. Our runs are repeated to span at least 20 ms,
//! like one of the peers' runs; `IK_OURS_ONLY=1` skips the peers (for tuning).
//!
//! Pinocchio's `clik_pin` covers the panda only, so the human arm and the limb rows compare ours with k.

#![forbid(unsafe_code)]

use glam::{DAffine3, DQuat, DVec3, EulerRot, Vec3};
use k::nalgebra as na;
use mocapd::retarget::ik::{
    log6_distance, two_bone, Chain, ChainJoint, GlobalParams, Goal, IkParams, IkWorkspace, Motion,
    Pole, TwoBone,
};
use std::hint::black_box;
use std::process::Command;
use std::time::Instant;

#[path = "common/glibc_rand.rs"]
mod glibc_rand;
use glibc_rand::GlibcRand;

const PASSES: usize = 3;
/// Our runs are repeated until they span this long (the peers' runs take tens of milliseconds each).
const MIN_WINDOW_S: f64 = 0.02;

// ---------------------------------------------------------------------------------------------------------
// The peers' random streams.

/// `std::mt19937`.
struct Mt19937 {
    s: [u32; 624],
    i: usize,
}

impl Mt19937 {
    fn new(seed: u32) -> Self {
        let mut s = [0u32; 624];
        s[0] = seed;
        for i in 1..624 {
            s[i] = 1812433253u32
                .wrapping_mul(s[i - 1] ^ (s[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Mt19937 { s, i: 624 }
    }
    fn next(&mut self) -> u32 {
        if self.i >= 624 {
            for k in 0..624 {
                let y = (self.s[k] & 0x8000_0000) | (self.s[(k + 1) % 624] & 0x7fff_ffff);
                let mut v = self.s[(k + 397) % 624] ^ (y >> 1);
                if y & 1 != 0 {
                    v ^= 0x9908_b0df;
                }
                self.s[k] = v;
            }
            self.i = 0;
        }
        let mut y = self.s[self.i];
        self.i += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }
    /// libstdc++ `generate_canonical<double, 53>`.
    fn canonical(&mut self) -> f64 {
        let two32 = 4294967296.0f64;
        let mut sum = self.next() as f64;
        sum += self.next() as f64 * two32;
        let r = sum / (two32 * two32);
        if r >= 1.0 {
            1.0 - f64::EPSILON / 2.0
        } else {
            r
        }
    }
}

/// libstdc++ `normal_distribution<double>` (Marsaglia polar method, the second value saved).
struct Normal {
    saved: Option<f64>,
    mean: f64,
    sd: f64,
}

impl Normal {
    fn sample(&mut self, g: &mut Mt19937) -> f64 {
        let v = match self.saved.take() {
            Some(v) => v,
            None => loop {
                let x = 2.0 * g.canonical() - 1.0;
                let y = 2.0 * g.canonical() - 1.0;
                let r2 = x * x + y * y;
                if r2 > 1.0 || r2 == 0.0 {
                    continue;
                }
                let m = (-2.0 * r2.ln() / r2).sqrt();
                self.saved = Some(x * m);
                break y * m;
            },
        };
        v * self.sd + self.mean
    }
}

// ---------------------------------------------------------------------------------------------------------
// Chains.

/// One URDF joint: origin (xyz, rpy), axis, limits.
#[derive(Clone, Copy)]
struct UrdfJoint {
    name: &'static str,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: [f64; 3],
    lower: f64,
    upper: f64,
}

const fn rj(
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

const H: f64 = std::f64::consts::FRAC_PI_2;
const Z: [f64; 3] = [0.0; 3];

/// panda.urdf, panda_joint1..7.
const PANDA: [UrdfJoint; 7] = [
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
fn panda_tip() -> DAffine3 {
    DAffine3::from_translation(DVec3::new(0.0, 0.0, 0.107))
        * DAffine3::from_rotation_z(-std::f64::consts::FRAC_PI_4)
}
/// The finger joints Pinocchio's panda model also draws (prismatic, [0, 0.04]); they do not move the hand.
const PANDA_FINGERS: [(f64, f64); 2] = [(0.0, 0.04), (0.0, 0.04)];

/// human.urdf, middle_pelvis to right_hand. The limits are the URDF's own rounded literals (3.14159 is not π
/// there), kept verbatim so that every solver clamps to the same bounds as Pinocchio.
#[allow(clippy::approx_constant)]
const HUMAN_ARM: [UrdfJoint; 13] = [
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
fn limb_joints() -> [UrdfJoint; 4] {
    let mut j = [HUMAN_ARM[6], HUMAN_ARM[7], HUMAN_ARM[8], HUMAN_ARM[9]];
    j[0].xyz = Z;
    j
}
const LIMB_TIP: [f64; 3] = [0.0, -0.287, 0.0];

fn rpy(r: [f64; 3]) -> DQuat {
    // URDF: R = Rz(yaw) · Ry(pitch) · Rx(roll).
    DQuat::from_euler(EulerRot::ZYX, r[2], r[1], r[0])
}

fn our_chain(joints: &[UrdfJoint], tip: DAffine3) -> Chain {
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

fn k_chain(joints: &[UrdfJoint], tip: DAffine3) -> k::SerialChain<f64> {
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

fn iso_to_affine(t: &na::Isometry3<f64>) -> DAffine3 {
    let q = t.rotation.quaternion();
    DAffine3::from_rotation_translation(
        DQuat::from_xyzw(q.i, q.j, q.k, q.w),
        DVec3::new(t.translation.x, t.translation.y, t.translation.z),
    )
}

fn affine_to_iso(t: &DAffine3) -> na::Isometry3<f64> {
    let q = DQuat::from_mat3(&t.matrix3).normalize();
    na::Isometry3::from_parts(
        na::Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        na::UnitQuaternion::from_quaternion(na::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// With the peers installed: our constants against the URDF as `k` loads it (max tip error over 64 configs).
fn check_against_urdf(urdf: &str, end: &str, ours: &Chain, rng: &mut GlibcRand) -> Option<f64> {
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

// ---------------------------------------------------------------------------------------------------------
// Workloads.

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Protocol {
    Tracking,
    Global,
}

#[derive(Clone)]
struct Case {
    seed: Vec<f64>,
    /// The configuration the target came from (its elbow is the two-bone pole).
    source: Vec<f64>,
    target: DAffine3,
}

#[derive(Clone)]
struct Workload {
    chain: &'static str,
    protocol: Protocol,
    tol: f64,
    position_only: bool,
    /// Ours solves with [`Chain::solve_global`] (random restarts) instead of one local solve; the peers as in
    /// the plain workload.
    restarts: bool,
    cases: Vec<Case>,
}

impl Workload {
    fn label(&self) -> String {
        let p = format!("{:?}", self.protocol).to_lowercase();
        if self.restarts {
            p + "+rs"
        } else {
            p
        }
    }
}

/// clik.cpp's four runs in order, on `chain` plus `extra` joints that Pinocchio's model also draws.
fn pinbench_workloads(
    name: &'static str,
    chain: &Chain,
    extra: &[(f64, f64)],
    position_only: bool,
) -> Vec<Workload> {
    let mut rand = GlibcRand::new();
    let mut mt = Mt19937::new(1);
    let mut nd = Normal {
        saved: None,
        mean: 0.0,
        sd: 0.05,
    };
    let limits: Vec<(f64, f64)> = chain
        .joints()
        .iter()
        .map(|j| (j.lower, j.upper))
        .chain(extra.iter().copied())
        .collect();
    let n = chain.dof();
    let mut out = Vec::new();
    for protocol in [Protocol::Tracking, Protocol::Global] {
        for tol in [1e-4, 1e-5] {
            let count = if protocol == Protocol::Tracking {
                2000
            } else {
                500
            };
            let mut cases = Vec::with_capacity(count);
            for _ in 0..count {
                let qs: Vec<f64> = limits
                    .iter()
                    .map(|&(lo, hi)| rand.uniform(lo, hi))
                    .collect();
                let (seed, source) = match protocol {
                    Protocol::Tracking => {
                        let qt: Vec<f64> = qs
                            .iter()
                            .zip(&limits)
                            .map(|(v, &(lo, hi))| hi.min(lo.max(v + nd.sample(&mut mt))))
                            .collect();
                        (qs[..n].to_vec(), qt[..n].to_vec())
                    }
                    Protocol::Global => (
                        limits[..n].iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect(),
                        qs[..n].to_vec(),
                    ),
                };
                let target = chain.forward(&source);
                cases.push(Case {
                    seed,
                    source,
                    target,
                });
            }
            out.push(Workload {
                chain: name,
                protocol,
                tol,
                position_only,
                restarts: false,
                cases,
            });
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------------------
// Runners.

#[derive(Clone, Copy, Debug, Default)]
struct Stats {
    success: f64,
    us: f64,
    iters: f64,
    /// Returned joint values outside their limits (ours and k only).
    violations: usize,
}

fn success_of(chain: &Chain, w: &Workload, qs: &[Vec<f64>]) -> (usize, usize) {
    let mut ok = 0;
    let mut violations = 0;
    for (c, q) in w.cases.iter().zip(qs) {
        let tip = chain.forward(q);
        let e = if w.position_only {
            (tip.translation - c.target.translation).length()
        } else {
            log6_distance(&tip, &c.target)
        };
        ok += (e < w.tol) as usize;
        violations += q
            .iter()
            .zip(chain.joints())
            .filter(|(v, j)| **v < j.lower || **v > j.upper)
            .count();
    }
    (ok, violations)
}

fn goal_of(w: &Workload, c: &Case) -> Goal {
    Goal {
        position: c.target.translation,
        rotation: (!w.position_only).then_some(c.target.matrix3),
    }
}

/// Our global solve's settings: each attempt's cap and the budget over all attempts (FK evaluations);
/// `IK_GLOBAL_LOCAL` and `IK_GLOBAL_BUDGET` override them (for tuning).
fn global_params(tol: f64) -> GlobalParams {
    let env = |k: &str, d: u32| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let d = GlobalParams::default();
    GlobalParams {
        local: IkParams {
            tolerance: tol,
            max_iterations: env("IK_GLOBAL_LOCAL", d.local.max_iterations),
            ..d.local
        },
        max_iterations: env("IK_GLOBAL_BUDGET", d.max_iterations),
        ..d
    }
}

fn run_ours(chain: &Chain, w: &Workload, ws: &mut IkWorkspace, out: &mut [Vec<f64>]) -> Stats {
    let params = IkParams {
        tolerance: w.tol,
        max_iterations: 200,
        ..IkParams::default()
    };
    let global = global_params(w.tol);
    let goals: Vec<Goal> = w.cases.iter().map(|c| goal_of(w, c)).collect();
    let mut iters = 0u64;
    let (mut runs, mut elapsed) = (0u32, 0.0f64);
    // Repeat the whole workload until the measurement spans MIN_WINDOW_S, as long as a peer's run.
    while runs == 0 || elapsed < MIN_WINDOW_S {
        iters = 0;
        let t = Instant::now();
        for ((c, g), q) in w.cases.iter().zip(&goals).zip(out.iter_mut()) {
            q.copy_from_slice(&c.seed);
            let r = if w.restarts {
                chain.solve_global(g, q, &global, ws).result
            } else {
                chain.solve(g, q, &params, ws)
            };
            iters += r.iterations as u64;
        }
        elapsed += t.elapsed().as_secs_f64();
        runs += 1;
    }
    let us = elapsed * 1e6 / (runs as f64 * w.cases.len() as f64);
    let (ok, violations) = success_of(chain, w, out);
    Stats {
        success: ok as f64 / w.cases.len() as f64,
        us,
        iters: iters as f64 / w.cases.len() as f64,
        violations,
    }
}

fn run_k(chain: &Chain, arm: &k::SerialChain<f64>, w: &Workload, out: &mut [Vec<f64>]) -> Stats {
    let tol = w.tol / std::f64::consts::SQRT_2;
    let solver = k::JacobianIkSolver::new(tol, tol, 1.0, 200);
    let constraints = k::Constraints {
        rotation_x: !w.position_only,
        rotation_y: !w.position_only,
        rotation_z: !w.position_only,
        ..k::Constraints::default()
    };
    let targets: Vec<na::Isometry3<f64>> =
        w.cases.iter().map(|c| affine_to_iso(&c.target)).collect();
    use k::InverseKinematicsSolver;
    let t = Instant::now();
    for ((c, target), q) in w.cases.iter().zip(&targets).zip(out.iter_mut()) {
        arm.set_joint_positions_clamped(&c.seed);
        let _ = black_box(solver.solve_with_constraints(arm, target, &constraints));
        q.copy_from_slice(&arm.joint_positions());
    }
    let us = t.elapsed().as_secs_f64() * 1e6 / w.cases.len() as f64;
    let (ok, violations) = success_of(chain, w, out);
    Stats {
        success: ok as f64 / w.cases.len() as f64,
        us,
        iters: f64::NAN,
        violations,
    }
}

/// Two-bone on the limb: root at the shoulder, pole = the source configuration's elbow.
fn run_two_bone(chain: &Chain, w: &Workload) -> Stats {
    let elbow_chain = Chain::new(
        DAffine3::IDENTITY,
        chain.joints()[..3].to_vec(),
        DAffine3::from_translation(DVec3::from(limb_joints()[3].xyz)),
    );
    let problems: Vec<TwoBone> = w
        .cases
        .iter()
        .map(|c| {
            let v = |p: DVec3| Vec3::new(p.x as f32, p.y as f32, p.z as f32);
            TwoBone {
                root: Vec3::ZERO,
                mid: v(elbow_chain.forward(&c.seed[..3]).translation),
                end: v(chain.forward(&c.seed).translation),
                target: v(c.target.translation),
                pole: Pole::Point(v(elbow_chain.forward(&c.source[..3]).translation)),
                soft: 0.0,
            }
        })
        .collect();
    let mut ends = vec![Vec3::ZERO; problems.len()];
    let (mut runs, mut elapsed) = (0u32, 0.0f64);
    while runs == 0 || elapsed < MIN_WINDOW_S {
        let t = Instant::now();
        for (p, e) in problems.iter().zip(ends.iter_mut()) {
            *e = two_bone(black_box(p)).end;
        }
        elapsed += t.elapsed().as_secs_f64();
        runs += 1;
    }
    let us = elapsed * 1e6 / (runs as f64 * problems.len() as f64);
    let ok = ends
        .iter()
        .zip(&w.cases)
        .filter(|(e, c)| (e.as_dvec3() - c.target.translation).length() < w.tol)
        .count();
    Stats {
        success: ok as f64 / w.cases.len() as f64,
        us,
        iters: 0.0,
        violations: 0,
    }
}

/// Runs `clik_pin` and parses its lines: (protocol, tol) → stats.
fn run_pinocchio(bin: &str) -> Result<Vec<(Protocol, f64, Stats)>, String> {
    let out = Command::new(bin)
        .output()
        .map_err(|e| format!("{bin}: {e}"))?;
    if !out.status.success() {
        return Err(format!("{bin} exited with {}", out.status));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut rows = Vec::new();
    for line in text.lines() {
        // "pinocchio C++ CLIK-DLS panda tracking tol 1e-04: success 1976/2000 (98.8%), mean iters 5.5, mean 12.6 us/solve ..."
        let protocol = if line.contains(" tracking ") {
            Protocol::Tracking
        } else if line.contains(" global") {
            Protocol::Global
        } else {
            continue;
        };
        let after = |key: &str| line.split(key).nth(1).map(str::trim_start);
        let num = |s: Option<&str>, stop: &[char]| -> Option<f64> {
            s?.split(|c: char| stop.contains(&c) || c.is_whitespace())
                .next()?
                .parse()
                .ok()
        };
        let tol = num(after(" tol "), &[':']).ok_or("no tol")?;
        let frac = after("success ")
            .and_then(|s| s.split_whitespace().next())
            .ok_or("no success")?;
        let (a, b) = frac.split_once('/').ok_or("bad success")?;
        let success = a.parse::<f64>().map_err(|e| e.to_string())?
            / b.parse::<f64>().map_err(|e| e.to_string())?;
        let iters = num(after("mean iters "), &[',']).ok_or("no iters")?;
        let us = num(line.rsplit("mean ").next(), &[' ']).ok_or("no time")?;
        rows.push((
            protocol,
            tol,
            Stats {
                success,
                us,
                iters,
                violations: 0,
            },
        ));
    }
    if rows.len() != 4 {
        return Err(format!(
            "{bin}: expected 4 result lines, got {}:\n{text}",
            rows.len()
        ));
    }
    Ok(rows)
}

/// One workload's figures in one pass.
#[derive(Clone, Copy)]
struct Row {
    ours: Stats,
    two_bone: Option<Stats>,
    pinocchio: Option<Stats>,
    k: Option<Stats>,
}

fn cell(s: &Stats) -> String {
    format!("{:6.2}% {:9.3} µs", 100.0 * s.success, s.us)
}

fn main() {
    let peers = std::env::var("PEERS").unwrap_or_else(|_| "/tmp/mocap-peers".into());
    let clik = format!("{peers}/pinbench/clik_pin");
    let setup = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/peers/setup_and_run.sh"
    );
    let want_peers = std::env::var_os("IK_OURS_ONLY").is_none();
    if want_peers
        && !std::path::Path::new(&clik).exists()
        && std::env::var_os("IK_NO_INSTALL").is_none()
    {
        println!("Pinocchio peer not installed ({clik} missing): installing it with `sh {setup} --install-only` (about 5 minutes; PEERS={peers})");
        match std::process::Command::new("sh")
            .arg(setup)
            .arg("--install-only")
            .env("PEERS", &peers)
            .status()
        {
            Ok(st) if st.success() => {}
            Ok(st) => println!("installing the Pinocchio peer failed ({st})"),
            Err(e) => println!("installing the Pinocchio peer failed: {e}"),
        }
    }
    let have_pin = std::path::Path::new(&clik).exists();
    if !have_pin && want_peers {
        println!("Pinocchio peer not installed ({clik} missing): install it with `sh {setup}` (about 5 minutes; PEERS={peers}); running ours and k's only");
    }

    let panda = our_chain(&PANDA, panda_tip());
    let human = our_chain(&HUMAN_ARM, DAffine3::IDENTITY);
    let limb = our_chain(
        &limb_joints(),
        DAffine3::from_translation(DVec3::from(LIMB_TIP)),
    );
    let k_panda = k_chain(&PANDA, panda_tip());
    let k_human = k_chain(&HUMAN_ARM, DAffine3::IDENTITY);
    let k_limb = k_chain(
        &limb_joints(),
        DAffine3::from_translation(DVec3::from(LIMB_TIP)),
    );

    let robots = format!("{peers}/pin/cmeel.prefix/share/example-robot-data/robots");
    let mut rng = GlibcRand::new();
    for (urdf, end, chain) in [
        (
            format!("{robots}/panda_description/urdf/panda.urdf"),
            "panda_hand_joint",
            &panda,
        ),
        (
            format!("{robots}/human_description/robots/human.urdf"),
            "right_wrist_X",
            &human,
        ),
    ] {
        if let Some(e) = check_against_urdf(&urdf, end, chain, &mut rng) {
            println!("chain constants vs {urdf} (k's URDF loader): max tip log6 error {e:.1e}");
            assert!(e < 1e-9, "bench chain constants disagree with {urdf}");
        }
    }

    let mut workloads = pinbench_workloads("panda", &panda, &PANDA_FINGERS, false);
    if std::env::var_os("IK_BENCH_DUMP").is_some() {
        // The first, second and last case of each panda run, printed like a C++ printer over clik.cpp's
        // generator would, to compare the replicated random streams.
        for w in &workloads[..4] {
            let n = w.cases.len();
            for i in [0, 1, n - 1] {
                let c = &w.cases[i];
                let f = |v: &[f64]| v.iter().map(|x| format!(" {x:.17e}")).collect::<String>();
                let p = c.target.translation;
                println!(
                    "{:?} {:e} {i} q0{} qt{} p{}",
                    w.protocol,
                    w.tol,
                    f(&c.seed),
                    f(&c.source),
                    f(&[p.x, p.y, p.z])
                );
            }
        }
        return;
    }
    workloads.extend(pinbench_workloads("human arm", &human, &[], false));
    // The global runs again with our random restarts (Chain::solve_global), beside the same peers' figures.
    let with_restarts: Vec<Workload> = workloads
        .iter()
        .filter(|w| w.protocol == Protocol::Global)
        .map(|w| Workload {
            restarts: true,
            ..w.clone()
        })
        .collect();
    workloads.extend(with_restarts);
    workloads.extend(
        pinbench_workloads("arm limb", &limb, &[], true)
            .into_iter()
            .filter(|w| w.tol == 1e-4),
    );
    let chain_of = |name: &str| match name {
        "panda" => (&panda, &k_panda),
        "human arm" => (&human, &k_human),
        _ => (&limb, &k_limb),
    };

    let mut ws = IkWorkspace::with_dof(13);
    println!(
        "{:<5} {:<10} {:<9} {:<6} | {:<22} | {:<22} | {:<22} | {:<22} | {:>8} {:>8} {:>8} | ours iters, limit violations ours/k",
        "pass", "chain", "protocol", "tol", "ours (DLS)", "ours (two-bone)", "Pinocchio CLIK-DLS", "k JacobianIkSolver", "ours/pin", "ours/k", "2bone/k"
    );
    let passes = std::env::var("IK_PASSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(PASSES);
    // Per workload: (ours/pin, ours/k, two-bone/k) of each pass.
    let mut ratios: Vec<Vec<[f64; 3]>> = vec![Vec::new(); workloads.len()];
    let mut last: Vec<Row> = Vec::new();
    for pass in 1..=passes {
        last.clear();
        let ours: Vec<Stats> = workloads
            .iter()
            .map(|w| {
                let (c, _) = chain_of(w.chain);
                let mut out = vec![vec![0.0; c.dof()]; w.cases.len()];
                run_ours(c, w, &mut ws, &mut out)
            })
            .collect();
        let two: Vec<Option<Stats>> = workloads
            .iter()
            .map(|w| (w.chain == "arm limb").then(|| run_two_bone(&limb, w)))
            .collect();
        let ours_only = std::env::var_os("IK_OURS_ONLY").is_some();
        let pin = if have_pin && !ours_only {
            match run_pinocchio(&clik) {
                Ok(rows) => Some(rows),
                Err(e) => {
                    println!("Pinocchio peer failed: {e}");
                    None
                }
            }
        } else {
            None
        };
        let ks: Vec<Stats> = workloads
            .iter()
            .filter(|_| !ours_only)
            .map(|w| {
                let (c, arm) = chain_of(w.chain);
                let mut out = vec![vec![0.0; c.dof()]; w.cases.len()];
                run_k(c, arm, w, &mut out)
            })
            .collect();
        for (i, w) in workloads.iter().enumerate() {
            let p = pin.as_ref().and_then(|rows| {
                (w.chain == "panda")
                    .then(|| {
                        rows.iter().find(|(pr, tol, _)| {
                            *pr == w.protocol && (tol / w.tol - 1.0).abs() < 1e-6
                        })
                    })
                    .flatten()
                    .map(|r| r.2)
            });
            let na = || format!("{:<22}", "-");
            let k = ks.get(i).copied();
            ratios[i].push([
                p.map(|p| ours[i].us / p.us).unwrap_or(f64::NAN),
                k.map(|k| ours[i].us / k.us).unwrap_or(f64::NAN),
                two[i].zip(k).map(|(t, k)| t.us / k.us).unwrap_or(f64::NAN),
            ]);
            last.push(Row {
                ours: ours[i],
                two_bone: two[i],
                pinocchio: p,
                k,
            });
            println!(
                "{:<5} {:<10} {:<9} {:<6.0e} | {:<22} | {} | {} | {:<22} | {:>8} {:>8.3} {:>8} | {:.1}, {}/{}",
                pass,
                w.chain,
                w.label(),
                w.tol,
                cell(&ours[i]),
                two[i].map(|t| format!("{:<22}", cell(&t))).unwrap_or_else(na),
                p.map(|p| format!("{:<22}", cell(&p))).unwrap_or_else(na),
                ks.get(i).map(cell).unwrap_or_default(),
                p.map(|p| format!("{:.3}", ours[i].us / p.us)).unwrap_or_else(|| "-".into()),
                ks.get(i).map(|k| ours[i].us / k.us).unwrap_or(f64::NAN),
                two[i].zip(ks.get(i)).map(|(t, k)| format!("{:.4}", t.us / k.us)).unwrap_or_else(|| "-".into()),
                ours[i].iters,
                ours[i].violations,
                ks.get(i).map(|k| k.violations).unwrap_or_default(),
            );
        }
    }
    println!("\nsummary: success (identical in every pass) and the median over passes of the same-pass time ratios");
    for (i, w) in workloads.iter().enumerate() {
        let med = |k: usize| {
            let mut v: Vec<f64> = ratios[i]
                .iter()
                .map(|r| r[k])
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2)
                .map(|x| format!("{x:.3}"))
                .unwrap_or_else(|| "-".into())
        };
        let pct = |s: Option<Stats>| {
            s.map(|s| format!("{:.2}%", 100.0 * s.success))
                .unwrap_or_else(|| "-".into())
        };
        let Row {
            ours: o,
            two_bone: t,
            pinocchio: p,
            k,
        } = last[i];
        println!(
            "{:<10} {:<9} {:<6.0e} | success ours {:>7} two-bone {:>7} Pinocchio {:>7} k {:>7} | ours/Pinocchio {:>6}  ours/k {:>6}  two-bone/k {:>6}",
            w.chain,
            w.label(),
            w.tol,
            pct(Some(o)),
            pct(t),
            pct(p),
            pct(k),
            med(0),
            med(1),
            med(2),
        );
    }
}
