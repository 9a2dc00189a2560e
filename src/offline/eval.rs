//! Accuracy of solved poses against the motion a stream came from.
//!
//! Per bone: the angle between the solved and the true bone direction (head to tail), as mean, p95 and max over
//! the clip's samples. For bones the suit measures with fewer than three stages (or not at all), also the floor:
//! the error of the exact best-fit stage angles, composed down the chain exactly as a suit would, which no
//! solver can beat. Root: the solved Hips trajectory against the true one, after aligning their horizontal
//! start, as RMS, max and final error and as a share of the distance travelled.

use crate::recording::PoseRecord;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{self, Proportions};
use mocap_solve::layout::SuitLayout;
use mocap_solve::skeleton::{angle_between, Skeleton};
use mocap_solve::solver::BONES;
use mocap_solve::stages;
use serde::Serialize;

mod hands;
pub use hands::{evaluate_hands, hand_text, FingerReport, HandReport, QuantityReport};

pub use mocap_solve::stats::Stats;

#[derive(Debug, Clone, Serialize)]
pub struct BoneReport {
    pub bone: String,
    /// Stages the suit measures this bone with.
    pub stages: usize,
    pub error_deg: Stats,
    /// The best any solver could do with these stages (bones with fewer than 3).
    pub floor_deg: Option<Stats>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RootReport {
    pub rms_m: f32,
    pub max_m: f32,
    pub final_m: f32,
    pub distance_m: f32,
    /// RMS error as a percentage of the distance travelled.
    pub rms_pct_of_distance: f32,
    pub max_pct_of_distance: f32,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub samples: usize,
    pub first_seq: u64,
    pub bones: Vec<BoneReport>,
    pub root: RootReport,
    /// The gloves, when the take has them (see [`evaluate_hands`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hands: Vec<HandReport>,
}

/// Compares solved poses with the truth, over the truth samples from `from_seq` on.
pub fn evaluate(
    solved: &[(u64, Vec3, [Quat; BONES])],
    truth: &[PoseRecord],
    layout: &SuitLayout,
    from_seq: u64,
) -> EvalReport {
    let skel = humanoid::skeleton(&Proportions::for_height(1.75));
    let dirs: Vec<Vec3> = (0..BONES)
        .map(|b| humanoid::rest_direction(&skel, b))
        .collect();
    let by_seq: std::collections::HashMap<u64, usize> =
        solved.iter().enumerate().map(|(i, s)| (s.0, i)).collect();
    let mut errs: Vec<Vec<f32>> = vec![Vec::new(); BONES];
    let mut floors: Vec<Vec<f32>> = vec![Vec::new(); BONES];
    let mut tw = [Quat::IDENTITY; BONES];
    let mut sw = [Quat::IDENTITY; BONES];
    let mut fw = [Quat::IDENTITY; BONES];
    let mut prev: Vec<Vec<f32>> = layout
        .bones
        .iter()
        .map(|b| vec![0.0; b.axes.len()])
        .collect();
    let mut roots: Vec<(Vec3, Vec3)> = Vec::new();
    let mut count = 0;
    for t in truth {
        let local = to_array(&t.rotations);
        skel.world_rotations(&local, &mut tw);
        floor_chain(&skel, layout, &tw, &dirs, &mut prev, &mut fw);
        if t.seq < from_seq {
            continue;
        }
        let Some(&i) = by_seq.get(&t.seq) else {
            continue;
        };
        count += 1;
        let s = &solved[i];
        skel.world_rotations(&s.2, &mut sw);
        for b in 0..BONES {
            let d = dirs[b];
            errs[b].push(angle_between(sw[b] * d, tw[b] * d).to_degrees());
            floors[b].push(angle_between(fw[b] * d, tw[b] * d).to_degrees());
        }
        roots.push((s.1, t.root));
    }
    let bones = (0..BONES)
        .map(|b| BoneReport {
            bone: humanoid::BONES[b].to_string(),
            stages: layout.stage_count[b],
            error_deg: Stats::of(std::mem::take(&mut errs[b])),
            floor_deg: (layout.stage_count[b] < 3 && b != 0)
                .then(|| Stats::of(std::mem::take(&mut floors[b]))),
        })
        .collect();
    EvalReport {
        samples: count,
        first_seq: from_seq,
        bones,
        root: root_report(&roots),
        hands: Vec::new(),
    }
}

fn to_array(v: &[Quat]) -> [Quat; BONES] {
    let mut a = [Quat::IDENTITY; BONES];
    for (d, s) in a.iter_mut().zip(v) {
        *d = *s;
    }
    a
}

/// World rotations a suit with exact best-fit stage angles would give (the floor), parents first.
fn floor_chain(
    skel: &Skeleton,
    layout: &SuitLayout,
    truth_world: &[Quat; BONES],
    dirs: &[Vec3],
    prev: &mut [Vec<f32>],
    out: &mut [Quat; BONES],
) {
    let mut angles = [0.0f32; stages::MAX_STAGES];
    for b in 0..BONES {
        let parent = skel.parent(b).map(|p| out[p]);
        out[b] = match parent {
            None => truth_world[b],
            Some(pw) => match layout.bones.iter().position(|x| x.bone == b) {
                Some(bi) => {
                    let bs = &layout.bones[bi];
                    let n = bs.axes.len();
                    let target = (pw.conjugate() * truth_world[b]).normalize();
                    stages::fit(&bs.axes, dirs[b], target, &prev[bi], &mut angles[..n]);
                    prev[bi].copy_from_slice(&angles[..n]);
                    (pw * stages::compose(&bs.axes, &angles[..n])).normalize()
                }
                None => pw,
            },
        };
    }
}

fn root_report(roots: &[(Vec3, Vec3)]) -> RootReport {
    if roots.is_empty() {
        return RootReport {
            rms_m: 0.0,
            max_m: 0.0,
            final_m: 0.0,
            distance_m: 0.0,
            rms_pct_of_distance: 0.0,
            max_pct_of_distance: 0.0,
        };
    }
    let (s0, t0) = roots[0];
    let align = Vec3::new(t0.x - s0.x, 0.0, t0.z - s0.z);
    let mut sq = 0.0f64;
    let mut max = 0.0f32;
    let mut dist = 0.0f32;
    let mut last_t = t0;
    for (s, t) in roots {
        let e = (*s + align - *t).length();
        sq += (e as f64) * (e as f64);
        max = max.max(e);
        dist += Vec3::new(t.x - last_t.x, 0.0, t.z - last_t.z).length();
        last_t = *t;
    }
    let (sl, tl) = roots[roots.len() - 1];
    let rms = (sq / roots.len() as f64).sqrt() as f32;
    let pct = |x: f32| if dist > 1e-6 { x / dist * 100.0 } else { 0.0 };
    RootReport {
        rms_m: rms,
        max_m: max,
        final_m: (sl + align - tl).length(),
        distance_m: dist,
        rms_pct_of_distance: pct(rms),
        max_pct_of_distance: pct(max),
    }
}

impl EvalReport {
    /// A human-readable table.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "{} samples from seq {}", self.samples, self.first_seq);
        let _ = writeln!(
            s,
            "{:<24} {:>6} {:>8} {:>8} {:>8} {:>10} {:>10}",
            "bone", "stages", "mean°", "p95°", "max°", "floor mean", "floor p95"
        );
        for b in &self.bones {
            if b.bone.contains("Proximal")
                || b.bone.contains("Intermediate")
                || b.bone.contains("Distal")
                || b.bone.ends_with("Eye")
                || b.bone == "Jaw"
            {
                continue;
            }
            let (fm, fp) = b
                .floor_deg
                .map(|f| (format!("{:.3}", f.mean), format!("{:.3}", f.p95)))
                .unwrap_or(("-".into(), "-".into()));
            let _ = writeln!(
                s,
                "{:<24} {:>6} {:>8.3} {:>8.3} {:>8.3} {:>10} {:>10}",
                b.bone, b.stages, b.error_deg.mean, b.error_deg.p95, b.error_deg.max, fm, fp
            );
        }
        let r = &self.root;
        let _ = writeln!(
            s,
            "root: rms {:.3} m, max {:.3} m, final {:.3} m over {:.2} m travelled (rms {:.2}%, max {:.2}% of distance)",
            r.rms_m, r.max_m, r.final_m, r.distance_m, r.rms_pct_of_distance, r.max_pct_of_distance
        );
        for h in &self.hands {
            s.push_str(&hand_text(h));
        }
        s
    }
}
