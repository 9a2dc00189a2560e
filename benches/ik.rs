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

use glam::{DAffine3, DVec3};
use mocapd::retarget::ik::IkWorkspace;

#[path = "common/glibc_rand.rs"]
mod glibc_rand;
use glibc_rand::GlibcRand;

#[path = "ik/streams.rs"]
mod streams;
use streams::*;
#[path = "ik/chains.rs"]
mod chains;
use chains::*;
#[path = "ik/workloads.rs"]
mod workloads;
use workloads::*;
#[path = "ik/runners.rs"]
mod runners;
use runners::*;

const PASSES: usize = 3;
/// Our runs are repeated until they span this long (the peers' runs take tens of milliseconds each).
const MIN_WINDOW_S: f64 = 0.02;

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
