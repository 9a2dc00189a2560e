//! The workloads: pinbench's `clik.cpp` protocol (tracking and global cases) reproduced.

use super::*;
use glam::DAffine3;
use mocapd::retarget::ik::Chain;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Protocol {
    Tracking,
    Global,
}

#[derive(Clone)]
pub(super) struct Case {
    pub(super) seed: Vec<f64>,
    /// The configuration the target came from (its elbow is the two-bone pole).
    pub(super) source: Vec<f64>,
    pub(super) target: DAffine3,
}

#[derive(Clone)]
pub(super) struct Workload {
    pub(super) chain: &'static str,
    pub(super) protocol: Protocol,
    pub(super) tol: f64,
    pub(super) position_only: bool,
    /// Ours solves with [`Chain::solve_global`] (random restarts) instead of one local solve; the peers as in
    /// the plain workload.
    pub(super) restarts: bool,
    pub(super) cases: Vec<Case>,
}

impl Workload {
    pub(super) fn label(&self) -> String {
        let p = format!("{:?}", self.protocol).to_lowercase();
        if self.restarts {
            p + "+rs"
        } else {
            p
        }
    }
}

/// clik.cpp's four runs in order, on `chain` plus `extra` joints that Pinocchio's model also draws.
pub(super) fn pinbench_workloads(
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
