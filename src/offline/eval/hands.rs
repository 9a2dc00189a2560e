//! Accuracy of the hand solve: per glove, per finger and per sensed quantity, against the angles the glove stream came from.
//!
//! Compared per glove sample (solved from that sample vs. the truth at that sample), over the clip only (after
//! the calibration poses). "Measured flexion" is what the glove model senses: each flexion sensor's quantity
//! (a joint's flexion, or the mean flexion over the joints a whole-finger sensor spans). Joints a glove does not
//! sense are filled by coupling; their errors are reported too, as "all joints", but are not what the glove
//! measures.

use super::{ErrorSeries, InMemory, Stats};
use mocap_drivers::GloveModel;
use mocap_solve::gloves::{measured_joints, quantities, GloveCalibration};
use mocap_solve::hand::{HandAngles, FINGERS, JOINTS};
use mocap_solve::pipeline::{GloveDevice, ReplayedGlove};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

#[derive(Debug, Clone, Serialize)]
pub struct QuantityReport {
    pub quantity: String,
    pub flexion: bool,
    pub error_deg: Stats,
}

#[derive(Debug, Clone, Serialize)]
pub struct FingerReport {
    pub finger: String,
    /// Errors of the flexion quantities this glove senses on this finger.
    pub measured_flexion_deg: Stats,
    /// Errors of every joint's flexion, sensed or coupled.
    pub all_joints_deg: Stats,
    /// Joints sensed directly or through a whole-finger sensor.
    pub sensed_joints: Vec<String>,
    /// Abduction error (where the model senses spread).
    pub abduction_deg: Option<Stats>,
}

#[derive(Debug, Clone, Serialize)]
pub struct HandReport {
    pub device: String,
    pub hand: String,
    pub model: String,
    pub samples: usize,
    pub calibration: String,
    /// All flexion quantities of all fingers pooled.
    pub measured_flexion_deg: Stats,
    pub fingers: Vec<FingerReport>,
    pub quantities: Vec<QuantityReport>,
}

/// Compares re-solved gloves with the take's `/hand/truth` records (clip phase only).
pub fn evaluate_hands(truth: &[serde_json::Value], gloves: &[ReplayedGlove]) -> Vec<HandReport> {
    let mut out = Vec::new();
    for g in gloves {
        let mut by_seq: HashMap<u64, HandAngles> = HashMap::new();
        for t in truth {
            if let Some((seq, a)) = clip_truth(t, &g.device.device) {
                by_seq.insert(seq, a);
            }
        }
        let n = HandEval::<InMemory>::series(g.device.model);
        let mut e = HandEval::new(g.device.model, InMemory(vec![Vec::new(); n]));
        for s in &g.solved {
            if let Some(t) = by_seq.get(&s.seq) {
                e.push(&s.angles, t).expect("in memory");
            }
        }
        out.push(
            e.finish(&g.device, g.calibration.as_ref())
                .expect("in memory"),
        );
    }
    out
}

/// A `/hand/truth` record of `device` in the clip phase: its glove sample's sequence number and angles.
pub(super) fn clip_truth(t: &serde_json::Value, device: &str) -> Option<(u64, HandAngles)> {
    if t.get("device").and_then(|v| v.as_str()) != Some(device)
        || t.get("phase").and_then(|v| v.as_str()) != Some("clip")
    {
        return None;
    }
    let seq = t.get("seq").and_then(|v| v.as_u64())?;
    let a = HandAngles::deserialize(t.get("angles")?).ok()?;
    Some((seq, a))
}

/// One glove's errors gathered sample by sample, each in its series until the report takes their statistics
/// (in memory, or on disk for a take of any length). Series: each of the model's quantities, then per finger
/// its joints' flexion, its abduction and its measured flexion, then the measured flexion pooled.
pub(super) struct HandEval<S> {
    model: GloveModel,
    series: S,
    samples: usize,
}

impl<S: ErrorSeries> HandEval<S> {
    /// How many series a glove of `model` needs.
    pub(super) fn series(model: GloveModel) -> usize {
        quantities(model).len() + 16
    }

    pub(super) fn new(model: GloveModel, series: S) -> Self {
        HandEval {
            model,
            series,
            samples: 0,
        }
    }

    /// One solved sample beside its truth.
    pub(super) fn push(&mut self, solved: &HandAngles, t: &HandAngles) -> anyhow::Result<()> {
        let q = quantities(self.model);
        let n = q.len();
        self.samples += 1;
        for (i, qi) in q.iter().enumerate() {
            let e = (qi.measure(solved) - qi.measure(t)).to_degrees().abs();
            self.series.push(i, e)?;
            if qi.is_flexion() {
                if let Some(f) = qi.finger() {
                    self.series.push(n + 10 + f, e)?;
                }
                self.series.push(n + 15, e)?;
            }
        }
        for f in 0..5 {
            for k in 0..3 {
                let e = (solved.flex[f][k] - t.flex[f][k]).to_degrees().abs();
                self.series.push(n + f, e)?;
            }
            self.series
                .push(n + 5 + f, (solved.abd[f] - t.abd[f]).to_degrees().abs())?;
        }
        Ok(())
    }

    /// The glove's report (`calibration`: the glove's at the end of the take).
    pub(super) fn finish(
        mut self,
        device: &GloveDevice,
        calibration: Option<&GloveCalibration>,
    ) -> anyhow::Result<HandReport> {
        let model = self.model;
        let q = quantities(model);
        let n = q.len();
        let sensed = measured_joints(model);
        let senses_spread = q.iter().any(|x| x.is_spread());
        let mut fingers = Vec::with_capacity(5);
        for f in 0..5 {
            fingers.push(FingerReport {
                finger: FINGERS[f].into(),
                measured_flexion_deg: self.series.stats(n + 10 + f)?,
                all_joints_deg: self.series.stats(n + f)?,
                sensed_joints: (0..3)
                    .filter(|&k| sensed[f][k])
                    .map(|k| JOINTS[f][k].to_string())
                    .collect(),
                abduction_deg: if senses_spread {
                    Some(self.series.stats(n + 5 + f)?)
                } else {
                    None
                },
            });
        }
        let mut quantity_reports = Vec::with_capacity(n);
        for (i, x) in q.iter().enumerate() {
            quantity_reports.push(QuantityReport {
                quantity: x.label(),
                flexion: x.is_flexion(),
                error_deg: self.series.stats(i)?,
            });
        }
        Ok(HandReport {
            device: device.device.clone(),
            hand: device.hand.as_str().into(),
            model: model.as_str().into(),
            samples: self.samples,
            calibration: calibration
                .map(|c| c.source.clone())
                .unwrap_or_else(|| "none".into()),
            measured_flexion_deg: self.series.stats(n + 15)?,
            fingers,
            quantities: quantity_reports,
        })
    }
}

/// The per-finger table of one hand.
pub fn hand_text(h: &HandReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} ({}, {}): {} samples, calibration: {}; measured flexion mean {:.2}°, p95 {:.2}°, max {:.2}°",
        h.device,
        h.hand,
        h.model,
        h.samples,
        h.calibration,
        h.measured_flexion_deg.mean,
        h.measured_flexion_deg.p95,
        h.measured_flexion_deg.max
    );
    let _ = writeln!(
        s,
        "  {:<8} {:>9} {:>9} {:>9}   {:>13} {:>9}  sensed",
        "finger", "flex mean", "flex p95", "flex max", "all-joint mean", "abd mean"
    );
    for f in &h.fingers {
        let _ = writeln!(
            s,
            "  {:<8} {:>9.2} {:>9.2} {:>9.2}   {:>13.2} {:>9}  {}",
            f.finger,
            f.measured_flexion_deg.mean,
            f.measured_flexion_deg.p95,
            f.measured_flexion_deg.max,
            f.all_joints_deg.mean,
            f.abduction_deg
                .map(|a| format!("{:.2}", a.mean))
                .unwrap_or_else(|| "-".into()),
            f.sensed_joints.join("/")
        );
    }
    s
}
