//! Accuracy of the hand solve: per glove, per finger and per sensed quantity, against the angles the glove stream came from.
//!
//! Compared per glove sample (solved from that sample vs. the truth at that sample), over the clip only (after
//! the calibration poses). "Measured flexion" is what the glove model senses: each flexion sensor's quantity
//! (a joint's flexion, or the mean flexion over the joints a whole-finger sensor spans). Joints a glove does not
//! sense are filled by coupling; their errors are reported too, as "all joints", but are not what the glove
//! measures.

use super::Stats;
use mocap_solve::gloves::{measured_joints, quantities};
use mocap_solve::hand::{HandAngles, FINGERS, JOINTS};
use mocap_solve::pipeline::ReplayedGlove;
use serde::Serialize;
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
        let model = g.device.model;
        let mut by_seq: HashMap<u64, HandAngles> = HashMap::new();
        for t in truth {
            if t.get("device").and_then(|v| v.as_str()) != Some(g.device.device.as_str()) {
                continue;
            }
            if t.get("phase").and_then(|v| v.as_str()) != Some("clip") {
                continue;
            }
            let (Some(seq), Some(a)) = (
                t.get("seq").and_then(|v| v.as_u64()),
                t.get("angles")
                    .and_then(|v| serde_json::from_value::<HandAngles>(v.clone()).ok()),
            ) else {
                continue;
            };
            by_seq.insert(seq, a);
        }
        let q = quantities(model);
        let mut qerr: Vec<Vec<f32>> = vec![Vec::new(); q.len()];
        let mut joint_err: Vec<Vec<f32>> = vec![Vec::new(); 5];
        let mut abd_err: Vec<Vec<f32>> = vec![Vec::new(); 5];
        let mut samples = 0;
        for s in &g.solved {
            let Some(t) = by_seq.get(&s.seq) else {
                continue;
            };
            samples += 1;
            for (i, qi) in q.iter().enumerate() {
                qerr[i].push((qi.measure(&s.angles) - qi.measure(t)).to_degrees().abs());
            }
            for f in 0..5 {
                for k in 0..3 {
                    joint_err[f].push((s.angles.flex[f][k] - t.flex[f][k]).to_degrees().abs());
                }
                abd_err[f].push((s.angles.abd[f] - t.abd[f]).to_degrees().abs());
            }
        }
        let sensed = measured_joints(model);
        let senses_spread = q.iter().any(|x| x.is_spread());
        let fingers = (0..5)
            .map(|f| {
                let v: Vec<f32> = q
                    .iter()
                    .enumerate()
                    .filter(|(_, x)| x.is_flexion() && x.finger() == Some(f))
                    .flat_map(|(i, _)| qerr[i].iter().copied())
                    .collect();
                FingerReport {
                    finger: FINGERS[f].into(),
                    measured_flexion_deg: Stats::of(v),
                    all_joints_deg: Stats::of(joint_err[f].clone()),
                    sensed_joints: (0..3)
                        .filter(|&k| sensed[f][k])
                        .map(|k| JOINTS[f][k].to_string())
                        .collect(),
                    abduction_deg: senses_spread.then(|| Stats::of(abd_err[f].clone())),
                }
            })
            .collect();
        let pooled: Vec<f32> = q
            .iter()
            .enumerate()
            .filter(|(_, x)| x.is_flexion())
            .flat_map(|(i, _)| qerr[i].iter().copied())
            .collect();
        out.push(HandReport {
            device: g.device.device.clone(),
            hand: g.device.hand.as_str().into(),
            model: model.as_str().into(),
            samples,
            calibration: g
                .calibration
                .as_ref()
                .map(|c| c.source.clone())
                .unwrap_or_else(|| "none".into()),
            measured_flexion_deg: Stats::of(pooled),
            fingers,
            quantities: q
                .iter()
                .enumerate()
                .map(|(i, x)| QuantityReport {
                    quantity: x.label(),
                    flexion: x.is_flexion(),
                    error_deg: Stats::of(std::mem::take(&mut qerr[i])),
                })
                .collect(),
        });
    }
    out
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
