//! The runners: ours (DLS and two-bone), k's `JacobianIkSolver` and Pinocchio's `clik_pin` subprocess on one workload.

use super::*;
use glam::{DAffine3, DVec3, Vec3};
use k::nalgebra as na;
use mocapd::retarget::ik::{
    log6_distance, two_bone, Chain, GlobalParams, Goal, IkParams, IkWorkspace, Pole, TwoBone,
};
use std::hint::black_box;
use std::process::Command;
use std::time::Instant;

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Stats {
    pub(super) success: f64,
    pub(super) us: f64,
    pub(super) iters: f64,
    /// Returned joint values outside their limits (ours and k only).
    pub(super) violations: usize,
}

pub(super) fn success_of(chain: &Chain, w: &Workload, qs: &[Vec<f64>]) -> (usize, usize) {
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

pub(super) fn goal_of(w: &Workload, c: &Case) -> Goal {
    Goal {
        position: c.target.translation,
        rotation: (!w.position_only).then_some(c.target.matrix3),
    }
}

/// Our global solve's settings: each attempt's cap and the budget over all attempts (FK evaluations);
/// `IK_GLOBAL_LOCAL` and `IK_GLOBAL_BUDGET` override them (for tuning).
pub(super) fn global_params(tol: f64) -> GlobalParams {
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

pub(super) fn run_ours(
    chain: &Chain,
    w: &Workload,
    ws: &mut IkWorkspace,
    out: &mut [Vec<f64>],
) -> Stats {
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

pub(super) fn run_k(
    chain: &Chain,
    arm: &k::SerialChain<f64>,
    w: &Workload,
    out: &mut [Vec<f64>],
) -> Stats {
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
pub(super) fn run_two_bone(chain: &Chain, w: &Workload) -> Stats {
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
pub(super) fn run_pinocchio(bin: &str) -> Result<Vec<(Protocol, f64, Stats)>, String> {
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
