//! Glove sensors to finger joint angles: what each model's sensors measure, calibration (stored, or from a take's opening poses) and the per-sample hand solve.
//!
//! Every sensor of a model measures one [`Quantity`] of the hand (a joint's flexion, the mean flexion over a
//! finger's joints, the spread between two fingers, ...) through an unknown offset and gain: ranges are a small,
//! device- and performer-specific part of full scale, and sensors can be inverted. A [`GloveCalibration`] holds
//! each sensor's raw value in the open, flat hand and its signed gain (counts per radian), learnt from the fist
//! (flexion sensors) and the spread hand (spread sensors; a nominal gain when the take has no spread pose).
//! [`solve`] inverts the sensors and fills what the glove does not measure from anatomical coupling (DIP from
//! PIP, a whole-finger curl split in the proportions of the reference fist).
//!
//! A take without a stored calibration calibrates itself ([`SelfCalibrator`]): the suit's T-pose hold with open,
//! flat hands gives the open values, the next steady pose far from open is the fist, and a steady pose after it
//! with the fingers straight but spread is the spread hand.

use crate::hand::{HandAngles, MIDDLE, THUMB};
use mocap_drivers::glove::MAX_SENSORS;
use mocap_drivers::{GloveModel, Hand};
use serde::{Deserialize, Serialize};

mod physics;
mod self_calibration;
pub use physics::SensorPhysics;
pub use self_calibration::{
    deviation, SelfCalibrator, Sensors, ANALYSE_EVERY_S, FIST_DEVIATION, GIVE_UP_S,
    SPREAD_DEVIATION, SPREAD_MAX_FLEXION, STEADY_S, STEADY_TOLERANCE,
};

/// What one sensor measures, in radians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Flexion of one joint (finger, segment).
    Flex(u8, u8),
    /// Mean flexion over a finger's segments `from..=to` (a bend sensor or tendon spanning several joints).
    Curl { finger: u8, from: u8, to: u8 },
    /// Abduction of finger `a` minus abduction of finger `b` (a sensor between two fingers).
    Spread(u8, u8),
    /// Abduction of one finger relative to the hand's long axis.
    Abd(u8),
    /// Palm arch.
    Arch,
    /// Wrist pitch (0) or yaw (1).
    Wrist(u8),
}

use Quantity::*;

const fn curl(finger: u8, from: u8, to: u8) -> Quantity {
    Curl { finger, from, to }
}

const FIVEDT14: [Quantity; 14] = [
    Flex(0, 1),
    Flex(0, 2),
    Spread(0, 1),
    Flex(1, 0),
    Flex(1, 1),
    Spread(1, 2),
    Flex(2, 0),
    Flex(2, 1),
    Spread(2, 3),
    Flex(3, 0),
    Flex(3, 1),
    Spread(3, 4),
    Flex(4, 0),
    Flex(4, 1),
];
const FIVEDT5: [Quantity; 5] = [
    curl(0, 1, 2),
    curl(1, 0, 1),
    curl(2, 0, 1),
    curl(3, 0, 1),
    curl(4, 0, 1),
];
const CYBERGLOVE22: [Quantity; 22] = [
    Flex(0, 0),
    Flex(0, 1),
    Flex(0, 2),
    Spread(0, 1),
    Flex(1, 0),
    Flex(1, 1),
    Flex(1, 2),
    Flex(2, 0),
    Flex(2, 1),
    Flex(2, 2),
    Spread(1, 2),
    Flex(3, 0),
    Flex(3, 1),
    Flex(3, 2),
    Spread(2, 3),
    Flex(4, 0),
    Flex(4, 1),
    Flex(4, 2),
    Spread(3, 4),
    Arch,
    Wrist(0),
    Wrist(1),
];
const CYBERGLOVE18: [Quantity; 18] = [
    Flex(0, 0),
    Flex(0, 1),
    Flex(0, 2),
    Spread(0, 1),
    Flex(1, 0),
    Flex(1, 1),
    Flex(2, 0),
    Flex(2, 1),
    Spread(1, 2),
    Flex(3, 0),
    Flex(3, 1),
    Spread(2, 3),
    Flex(4, 0),
    Flex(4, 1),
    Spread(3, 4),
    Arch,
    Wrist(0),
    Wrist(1),
];
const OPENGLOVES: [Quantity; 10] = [
    curl(0, 0, 2),
    curl(1, 0, 2),
    curl(2, 0, 2),
    curl(3, 0, 2),
    curl(4, 0, 2),
    Abd(0),
    Abd(1),
    Abd(2),
    Abd(3),
    Abd(4),
];

/// What each sensor of `model` measures, in the driver's sensor order.
pub fn quantities(model: GloveModel) -> &'static [Quantity] {
    match model {
        GloveModel::FiveDt14 => &FIVEDT14,
        GloveModel::FiveDt5 => &FIVEDT5,
        GloveModel::CyberGlove22 => &CYBERGLOVE22,
        GloveModel::CyberGlove18 => &CYBERGLOVE18,
        GloveModel::OpenGloves => &OPENGLOVES,
    }
}

impl Quantity {
    /// The value of this quantity on a hand, radians.
    pub fn measure(&self, a: &HandAngles) -> f32 {
        match *self {
            Flex(f, s) => a.flex[f as usize][s as usize],
            Curl { finger, from, to } => {
                let f = &a.flex[finger as usize][from as usize..=to as usize];
                f.iter().sum::<f32>() / f.len() as f32
            }
            Spread(x, y) => a.abd[x as usize] - a.abd[y as usize],
            Abd(f) => a.abd[f as usize],
            Arch => a.arch,
            Wrist(k) => a.wrist[k as usize],
        }
    }

    /// True for quantities that measure finger flexion (the accuracy target is about these).
    pub fn is_flexion(&self) -> bool {
        matches!(self, Flex(..) | Curl { .. })
    }

    /// True for quantities calibrated from the spread pose.
    pub fn is_spread(&self) -> bool {
        matches!(self, Spread(..) | Abd(_))
    }

    /// The finger this quantity belongs to (the first one for spreads), if any.
    pub fn finger(&self) -> Option<usize> {
        match *self {
            Flex(f, _) | Curl { finger: f, .. } | Spread(f, _) | Abd(f) => Some(f as usize),
            Arch | Wrist(_) => None,
        }
    }

    /// A short label such as `Index PIP`, `Ring curl (MCP-DIP)` or `Index-Middle spread`.
    pub fn label(&self) -> String {
        use crate::hand::{FINGERS, JOINTS};
        match *self {
            Flex(f, s) => format!("{} {}", FINGERS[f as usize], JOINTS[f as usize][s as usize]),
            Curl { finger, from, to } => format!(
                "{} curl ({}-{})",
                FINGERS[finger as usize],
                JOINTS[finger as usize][from as usize],
                JOINTS[finger as usize][to as usize]
            ),
            Spread(x, y) => format!("{}-{} spread", FINGERS[x as usize], FINGERS[y as usize]),
            Abd(f) => format!("{} splay", FINGERS[f as usize]),
            Arch => "palm arch".into(),
            Wrist(0) => "wrist pitch".into(),
            Wrist(_) => "wrist yaw".into(),
        }
    }
}

/// Raw-count properties of a model's sensors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorScale {
    /// Smallest and largest count the wire can carry.
    pub min: u16,
    pub max: u16,
    /// Typical magnitude of the gain, counts per radian (the nominal gain for sensors no pose calibrates).
    pub counts_per_rad: f32,
}

/// Typical raw ranges: 5DT fibres use ~800-1300 of 4095 counts over a fist (~1.6 rad of mean bend), CyberGlove
/// 8-bit sensors ~100-150 of 254, OpenGloves' firmware maps its own min/max to nearly the full scale.
pub fn scale(model: GloveModel, full_scale: u16) -> SensorScale {
    match model {
        GloveModel::FiveDt14 | GloveModel::FiveDt5 => SensorScale {
            min: 0,
            max: 4095,
            counts_per_rad: 650.0,
        },
        GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => {
            if full_scale > 254 {
                SensorScale {
                    min: 1,
                    max: 4094,
                    counts_per_rad: 1200.0,
                }
            } else {
                SensorScale {
                    min: 1,
                    max: 254,
                    counts_per_rad: 75.0,
                }
            }
        }
        GloveModel::OpenGloves => SensorScale {
            min: 0,
            max: full_scale.max(1),
            counts_per_rad: full_scale.max(1) as f32 / 1.45,
        },
    }
}

/// The typical gain of one sensor, counts per radian: what a sensor reads per radian when no pose tells.
pub fn nominal_gain(model: GloveModel, full_scale: u16, q: &Quantity) -> f32 {
    let sc = scale(model, full_scale);
    if model != GloveModel::OpenGloves {
        return sc.counts_per_rad;
    }
    let span = (sc.max - sc.min) as f32;
    if q.is_flexion() {
        // The firmware maps its own running min/max onto the full scale: a fist reads about 80 % of it.
        let x_fist = (q.measure(&HandAngles::fist()) - q.measure(&HandAngles::flat()))
            .abs()
            .max(0.3);
        span * 0.80 / x_fist
    } else {
        // Splay: ±90° over about ±50 % of the scale around its middle.
        span * 0.5 / std::f32::consts::FRAC_PI_2
    }
}

/// One glove's calibration: per sensor, the raw value with the hand open and flat and the signed gain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GloveCalibration {
    /// Model name (`5dt14`, ...).
    pub model: String,
    /// `left` or `right`.
    pub hand: String,
    /// Raw value per sensor with the hand open and flat, fingers together.
    pub open: Vec<f32>,
    /// Raw value per sensor in the fist, when one was seen.
    pub fist: Option<Vec<f32>>,
    /// Raw value per sensor with the fingers spread, when one was seen.
    pub spread: Option<Vec<f32>>,
    /// Counts per radian per sensor, signed (negative for inverted sensors).
    pub gain: Vec<f32>,
    /// How each gain was found: `fist`, `spread` or `nominal`.
    pub gain_source: Vec<String>,
    /// `opening poses`, `guided` or `stored`.
    pub source: String,
    /// Device serial number, when known.
    pub serial: Option<String>,
    /// Warnings worth showing an operator (dead sensors, a missing pose).
    pub warnings: Vec<String>,
}

impl GloveCalibration {
    /// Checks a stored calibration before use: at most [`MAX_SENSORS`] sensors, finite raw values,
    /// and gains a sensor can have (finite, 10⁻³ to 10⁹ counts per radian either way).
    pub fn validate(&self) -> anyhow::Result<()> {
        let n = self.open.len();
        anyhow::ensure!(
            n <= MAX_SENSORS && self.gain.len() <= MAX_SENSORS,
            "{} {} glove: {n} sensors, a glove has at most {MAX_SENSORS}",
            self.hand,
            self.model
        );
        let values = self
            .open
            .iter()
            .chain(self.fist.iter().flatten())
            .chain(self.spread.iter().flatten());
        for v in values {
            anyhow::ensure!(
                v.is_finite() && v.abs() <= 1e6,
                "{} {} glove: raw value {v} is out of range",
                self.hand,
                self.model
            );
        }
        for g in &self.gain {
            anyhow::ensure!(
                g.is_finite() && (1e-3..=1e9).contains(&g.abs()),
                "{} {} glove: gain {g} counts per radian is out of range",
                self.hand,
                self.model
            );
        }
        Ok(())
    }

    /// Builds a calibration from mean raw values in the reference poses.
    pub fn from_poses(
        model: GloveModel,
        hand: Hand,
        full_scale: u16,
        open: &[f32],
        fist: Option<&[f32]>,
        spread: Option<&[f32]>,
    ) -> GloveCalibration {
        let q = quantities(model);
        let sc = scale(model, full_scale);
        let (flat, fist_a, spread_a) =
            (HandAngles::flat(), HandAngles::fist(), HandAngles::spread());
        // A sensor that moves less than this between poses is not telling us its gain.
        let min_span = 0.02 * (sc.max - sc.min) as f32;
        let mut gain = Vec::with_capacity(q.len());
        let mut gain_source = Vec::with_capacity(q.len());
        let mut warnings = Vec::new();
        for (i, qi) in q.iter().enumerate() {
            let pick = if qi.is_spread() {
                spread.map(|s| (s[i], qi.measure(&spread_a) - qi.measure(&flat), "spread"))
            } else if qi.is_flexion() {
                fist.map(|f| (f[i], qi.measure(&fist_a) - qi.measure(&flat), "fist"))
            } else {
                None
            };
            let mut g = None;
            if let Some((raw, dq, src)) = pick {
                let span = raw - open[i];
                if dq.abs() > 1e-3 && span.abs() >= min_span {
                    g = Some((span / dq, src));
                } else if dq.abs() > 1e-3 {
                    warnings.push(format!(
                        "{}: moved only {:.0} counts between open and {src}; using the nominal gain",
                        qi.label(),
                        span.abs()
                    ));
                }
            }
            let (g, src) = g.unwrap_or((nominal_gain(model, full_scale, qi), "nominal"));
            gain.push(g);
            gain_source.push(src.to_string());
        }
        if fist.is_none() {
            warnings.push("no fist seen: flexion gains are nominal".into());
        }
        GloveCalibration {
            model: model.as_str().into(),
            hand: hand.as_str().into(),
            open: open.to_vec(),
            fist: fist.map(<[f32]>::to_vec),
            spread: spread.map(<[f32]>::to_vec),
            gain,
            gain_source,
            source: "opening poses".into(),
            serial: None,
            warnings,
        }
    }

    /// The model this calibration is for.
    pub fn glove_model(&self) -> Option<GloveModel> {
        self.model.parse().ok()
    }

    /// The hand this calibration is for.
    pub fn hand_side(&self) -> Option<Hand> {
        self.hand.parse().ok()
    }
}

/// Coupling of unmeasured joints, from the reference fist: DIP follows PIP, the thumb's CMC follows its MCP.
fn coupled(a: &mut HandAngles, measured: &[[bool; 3]; 5]) {
    let fist = HandAngles::fist();
    for (f, sensed) in measured.iter().enumerate() {
        for s in 0..3 {
            if sensed[s] {
                continue;
            }
            // Follow the nearest measured joint of the same finger, in the fist's proportions.
            let near = [s.wrapping_sub(1), s + 1, s.wrapping_sub(2), s + 2]
                .into_iter()
                .find(|&k| k < 3 && sensed[k]);
            if let Some(k) = near {
                let ratio = fist.flex[f][s] / fist.flex[f][k];
                a.flex[f][s] = a.flex[f][k] * ratio;
            }
        }
    }
}

/// Which joints' flexion a model measures directly (a joint covered by a curl counts as measured by its curl).
pub fn measured_joints(model: GloveModel) -> [[bool; 3]; 5] {
    let mut m = [[false; 3]; 5];
    for q in quantities(model) {
        match *q {
            Flex(f, s) => m[f as usize][s as usize] = true,
            Curl { finger, from, to } => {
                for s in from..=to {
                    m[finger as usize][s as usize] = true;
                }
            }
            _ => {}
        }
    }
    m
}

/// Raw values → hand angles with a calibration. Allocation-free.
pub fn solve(model: GloveModel, cal: &GloveCalibration, raw: &[u16], out: &mut HandAngles) {
    let q = quantities(model);
    let n = q
        .len()
        .min(raw.len())
        .min(cal.open.len())
        .min(cal.gain.len());
    let fist = HandAngles::fist();
    let flat = HandAngles::flat();
    let mut a = HandAngles::default();
    let mut spreads = [f32::NAN; 5];
    let mut abd = [f32::NAN; 5];
    let mut only_curls = [[false; 3]; 5];
    for i in 0..n {
        let v = (raw[i] as f32 - cal.open[i]) / cal.gain[i] + q[i].measure(&flat);
        match q[i] {
            Flex(f, s) => a.flex[f as usize][s as usize] = v,
            Curl { finger, from, to } => {
                let f = finger as usize;
                let fist_mean = q[i].measure(&fist);
                let c = if fist_mean.abs() > 1e-6 {
                    v / fist_mean
                } else {
                    0.0
                };
                for s in 0..3 {
                    a.flex[f][s] = c * fist.flex[f][s];
                }
                for s in from..=to {
                    only_curls[f][s as usize] = true;
                }
            }
            Spread(x, _) => spreads[x as usize] = v,
            Abd(f) => abd[f as usize] = v,
            Arch => a.arch = v,
            Wrist(k) => a.wrist[k as usize] = v,
        }
    }
    // Unmeasured joints of per-joint gloves follow their neighbours; curls already set all three.
    let mut measured = measured_joints(model);
    for f in 0..5 {
        if only_curls[f].iter().any(|x| *x) {
            measured[f] = [true; 3];
        }
    }
    coupled(&mut a, &measured);
    // Abduction: absolute where the glove measures it, otherwise chained from the spreads, anchored on the
    // middle finger (whose own abduction no glove senses).
    for (out, v) in a.abd.iter_mut().zip(abd) {
        if !v.is_nan() {
            *out = v;
        }
    }
    if spreads.iter().any(|s| !s.is_nan()) {
        let s = |k: usize| if spreads[k].is_nan() { 0.0 } else { spreads[k] };
        a.abd[MIDDLE] = 0.0;
        a.abd[1] = a.abd[MIDDLE] + s(1);
        a.abd[3] = a.abd[MIDDLE] - s(2);
        a.abd[4] = a.abd[3] - s(3);
        a.abd[THUMB] = a.abd[1] + s(0);
    }
    a.clamp();
    *out = a;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn every_model_has_one_quantity_per_sensor() {
        for m in GloveModel::ALL {
            assert_eq!(quantities(m).len(), m.sensors(), "{m}");
        }
    }

    #[test]
    fn noise_free_linear_sensors_solve_exactly_after_calibration() {
        let mut rng = Rng::new(3);
        for m in GloveModel::ALL {
            let fs = if m == GloveModel::OpenGloves {
                4095
            } else {
                254
            };
            let mut ph = SensorPhysics::random(m, fs, &mut rng);
            ph.noise = 0.0;
            ph.curvature.iter_mut().for_each(|c| *c = 0.0);
            ph.crosstalk.iter_mut().for_each(|c| *c = 0.0);
            let mut raw = [0u16; MAX_SENSORS];
            let n = m.sensors();
            let mut pose = |a: &HandAngles| -> Vec<f32> {
                ph.raw(m, a, &mut rng, &mut raw);
                raw[..n].iter().map(|v| *v as f32).collect()
            };
            let open = pose(&HandAngles::flat());
            let fist = pose(&HandAngles::fist());
            let spread = pose(&HandAngles::spread());
            let cal =
                GloveCalibration::from_poses(m, Hand::Left, fs, &open, Some(&fist), Some(&spread));
            let target = HandAngles::fist().lerp(&HandAngles::flat(), 0.5);
            ph.raw(m, &target, &mut rng, &mut raw);
            let mut out = HandAngles::default();
            solve(m, &cal, &raw[..n], &mut out);
            for qi in quantities(m).iter().filter(|q| q.is_flexion()) {
                let err = (qi.measure(&out) - qi.measure(&target)).to_degrees().abs();
                // Quantisation only (an 8-bit CyberGlove count is about 0.8°).
                assert!(err < 1.0, "{m} {}: {err}°", qi.label());
            }
        }
    }
}
