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

mod hand_truth;
mod hands;
pub mod take;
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
    let by_seq: std::collections::HashMap<u64, usize> =
        solved.iter().enumerate().map(|(i, s)| (s.0, i)).collect();
    let mut e = Evaluator::new(layout, from_seq, InMemory(vec![Vec::new(); 2 * BONES]));
    for t in truth {
        let s = by_seq.get(&t.seq).map(|&i| (solved[i].1, &solved[i].2));
        e.push(t, s).expect("in memory");
    }
    e.finish().expect("in memory")
}

/// Where the per-sample errors of an evaluation are kept until their statistics are taken (series `b`: bone
/// `b`'s error, `BONES + b`: its floor): in memory, or set aside on disk for a take of any length.
pub trait ErrorSeries {
    fn push(&mut self, series: usize, v: f32) -> anyhow::Result<()>;
    /// [`Stats::of`] the series' values (exactly: the same mean, p95 and max).
    fn stats(&mut self, series: usize) -> anyhow::Result<Stats>;
}

/// Every series in memory.
struct InMemory(Vec<Vec<f32>>);

impl ErrorSeries for InMemory {
    fn push(&mut self, series: usize, v: f32) -> anyhow::Result<()> {
        self.0[series].push(v);
        Ok(())
    }
    fn stats(&mut self, series: usize) -> anyhow::Result<Stats> {
        Ok(Stats::of(std::mem::take(&mut self.0[series])))
    }
}

/// [`evaluate`] one truth sample at a time (each with its solved pose, if there is one), so a take can be
/// evaluated as it is read.
pub struct Evaluator<'l, S> {
    layout: &'l SuitLayout,
    from_seq: u64,
    skel: Skeleton,
    dirs: Vec<Vec3>,
    series: S,
    tw: [Quat; BONES],
    sw: [Quat; BONES],
    fw: [Quat; BONES],
    prev: Vec<Vec<f32>>,
    roots: RootAcc,
    count: usize,
}

impl<'l, S: ErrorSeries> Evaluator<'l, S> {
    pub fn new(layout: &'l SuitLayout, from_seq: u64, series: S) -> Self {
        let skel = humanoid::skeleton(&Proportions::for_height(1.75));
        let dirs: Vec<Vec3> = (0..BONES)
            .map(|b| humanoid::rest_direction(&skel, b))
            .collect();
        let prev = layout
            .bones
            .iter()
            .map(|b| vec![0.0; b.axes.len()])
            .collect();
        Evaluator {
            layout,
            from_seq,
            skel,
            dirs,
            series,
            tw: [Quat::IDENTITY; BONES],
            sw: [Quat::IDENTITY; BONES],
            fw: [Quat::IDENTITY; BONES],
            prev,
            roots: RootAcc::default(),
            count: 0,
        }
    }

    /// The next truth sample (in the take's order) and the solved pose of its sequence number (root, local
    /// rotations), if any.
    pub fn push(
        &mut self,
        t: &PoseRecord,
        solved: Option<(Vec3, &[Quat; BONES])>,
    ) -> anyhow::Result<()> {
        let local = to_array(&t.rotations);
        self.skel.world_rotations(&local, &mut self.tw);
        floor_chain(
            &self.skel,
            self.layout,
            &self.tw,
            &self.dirs,
            &mut self.prev,
            &mut self.fw,
        );
        if t.seq < self.from_seq {
            return Ok(());
        }
        let Some((root, s)) = solved else {
            return Ok(());
        };
        self.count += 1;
        self.skel.world_rotations(s, &mut self.sw);
        for b in 0..BONES {
            let d = self.dirs[b];
            let (sw, tw, fw) = (self.sw[b], self.tw[b], self.fw[b]);
            self.series
                .push(b, angle_between(sw * d, tw * d).to_degrees())?;
            if has_floor(self.layout, b) {
                self.series
                    .push(BONES + b, angle_between(fw * d, tw * d).to_degrees())?;
            }
        }
        self.roots.push(root, t.root);
        Ok(())
    }

    pub fn finish(mut self) -> anyhow::Result<EvalReport> {
        let mut bones = Vec::with_capacity(BONES);
        for b in 0..BONES {
            bones.push(BoneReport {
                bone: humanoid::BONES[b].to_string(),
                stages: self.layout.stage_count[b],
                error_deg: self.series.stats(b)?,
                floor_deg: if has_floor(self.layout, b) {
                    Some(self.series.stats(BONES + b)?)
                } else {
                    None
                },
            });
        }
        Ok(EvalReport {
            samples: self.count,
            first_seq: self.from_seq,
            bones,
            root: self.roots.report(),
            hands: Vec::new(),
        })
    }
}

/// Whether bone `b`'s floor is reported (bones the suit measures with fewer than three stages; not the root):
/// only those floors' errors are kept.
fn has_floor(layout: &SuitLayout, b: usize) -> bool {
    layout.stage_count[b] < 3 && b != 0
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

/// The root trajectory's figures, accumulated sample by sample (solved, true).
#[derive(Default)]
struct RootAcc {
    /// The first sample's horizontal alignment and the last true position.
    first: Option<(Vec3, Vec3)>,
    last: (Vec3, Vec3),
    sq: f64,
    max: f32,
    dist: f32,
    n: usize,
}

impl RootAcc {
    fn push(&mut self, s: Vec3, t: Vec3) {
        let (align, last_t) = match self.first {
            Some((align, _)) => (align, self.last.1),
            None => {
                let align = Vec3::new(t.x - s.x, 0.0, t.z - s.z);
                self.first = Some((align, t));
                (align, t)
            }
        };
        let e = (s + align - t).length();
        self.sq += (e as f64) * (e as f64);
        self.max = self.max.max(e);
        self.dist += Vec3::new(t.x - last_t.x, 0.0, t.z - last_t.z).length();
        self.last = (s, t);
        self.n += 1;
    }

    fn report(&self) -> RootReport {
        let Some((align, _)) = self.first else {
            return RootReport {
                rms_m: 0.0,
                max_m: 0.0,
                final_m: 0.0,
                distance_m: 0.0,
                rms_pct_of_distance: 0.0,
                max_pct_of_distance: 0.0,
            };
        };
        let (sl, tl) = self.last;
        let dist = self.dist;
        let rms = (self.sq / self.n as f64).sqrt() as f32;
        let pct = |x: f32| if dist > 1e-6 { x / dist * 100.0 } else { 0.0 };
        RootReport {
            rms_m: rms,
            max_m: self.max,
            final_m: (sl + align - tl).length(),
            distance_m: dist,
            rms_pct_of_distance: pct(rms),
            max_pct_of_distance: pct(self.max),
        }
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
