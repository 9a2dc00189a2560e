//! The device side of the glove sensor model, for the synthesizer and the tests: per sensor an open value, a
//! signed gain, curvature, crosstalk from the next joint and noise ([`SensorPhysics`]).

use super::*;

/// The device side of the sensor model, for the synthesizer: per sensor an open value, a signed gain, a
/// curvature (up to ±10 % of the fist's reading for 5DT fibres, ±6 % CyberGlove, ±8 % OpenGloves) and crosstalk
/// from the next joint (up to 8 % for 5DT, 5 % CyberGlove), so a two-point calibration is good but not exact.
#[derive(Debug, Clone)]
pub struct SensorPhysics {
    pub open: Vec<f32>,
    pub gain: Vec<f32>,
    /// Relative curvature: the response is gain·(x + curvature·x²/x_fist).
    pub curvature: Vec<f32>,
    /// Fraction of the next joint's flexion a flexion sensor also picks up.
    pub crosstalk: Vec<f32>,
    /// Noise, counts (standard deviation).
    pub noise: f32,
    pub scale: SensorScale,
}

impl SensorPhysics {
    /// Random but plausible sensors for a glove of `model`.
    pub fn random(model: GloveModel, full_scale: u16, rng: &mut crate::rng::Rng) -> SensorPhysics {
        let q = quantities(model);
        let sc = scale(model, full_scale);
        let span = (sc.max - sc.min) as f32;
        let mut p = SensorPhysics {
            open: Vec::new(),
            gain: Vec::new(),
            curvature: Vec::new(),
            crosstalk: Vec::new(),
            noise: match model {
                GloveModel::FiveDt14 | GloveModel::FiveDt5 => 2.0,
                GloveModel::CyberGlove22 | GloveModel::CyberGlove18 if full_scale <= 254 => 0.4,
                GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => 4.0,
                GloveModel::OpenGloves => 0.002 * full_scale as f32,
            },
            scale: sc,
        };
        for qi in q {
            let spread_of = if model == GloveModel::OpenGloves {
                0.1
            } else {
                0.25
            };
            let mag = nominal_gain(model, full_scale, qi)
                * (1.0 - spread_of + 2.0 * spread_of * rng.uniform() as f32);
            let inverted = rng.uniform() < 0.25 && model != GloveModel::OpenGloves;
            let gain = if inverted { -mag } else { mag };
            // Leave room for the whole range of motion on the side the sensor moves to.
            let reach = mag * 2.2;
            let (lo, hi) = if qi.is_spread() {
                (
                    sc.min as f32 + reach * 0.5 + 0.05 * span,
                    sc.max as f32 - reach * 0.5 - 0.05 * span,
                )
            } else if inverted {
                (
                    sc.min as f32 + reach + 0.02 * span,
                    sc.max as f32 - 0.05 * span,
                )
            } else {
                (
                    sc.min as f32 + 0.05 * span,
                    sc.max as f32 - reach - 0.02 * span,
                )
            };
            let open = if model == GloveModel::OpenGloves && !qi.is_spread() {
                sc.min as f32 + (0.02 + 0.05 * rng.uniform() as f32) * span
            } else if model == GloveModel::OpenGloves {
                (sc.min as f32 + sc.max as f32) / 2.0 + (rng.uniform() as f32 - 0.5) * 0.04 * span
            } else {
                lo + (hi - lo).max(0.0) * rng.uniform() as f32
            };
            p.open.push(open);
            p.gain.push(gain);
            // Fibre-optic bend sensors (5DT) are the least linear and pick up most from the next joint; resistive
            // bend sensors (CyberGlove) sit on one joint; a tendon on a potentiometer (OpenGloves) is curved but
            // sees only its own finger.
            let (curv, xtalk) = match model {
                GloveModel::FiveDt14 | GloveModel::FiveDt5 => (0.20, 0.08),
                GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => (0.12, 0.05),
                GloveModel::OpenGloves => (0.16, 0.0),
            };
            p.curvature.push((rng.uniform() as f32 - 0.5) * curv);
            p.crosstalk.push(if qi.is_flexion() {
                xtalk * rng.uniform() as f32
            } else {
                0.0
            });
        }
        p
    }

    /// The raw counts the glove reports for hand `a`.
    pub fn raw(
        &self,
        model: GloveModel,
        a: &HandAngles,
        rng: &mut crate::rng::Rng,
        out: &mut [u16],
    ) {
        let q = quantities(model);
        let flat = HandAngles::flat();
        let fist = HandAngles::fist();
        for (i, qi) in q.iter().enumerate() {
            let x = qi.measure(a) - qi.measure(&flat);
            let xf = (qi.measure(&fist) - qi.measure(&flat)).abs().max(0.3);
            let mut y = x + self.curvature[i] * x * x.abs() / xf;
            if let Flex(f, s) = *qi {
                if s < 2 {
                    y += self.crosstalk[i] * a.flex[f as usize][s as usize + 1];
                }
            }
            let v = self.open[i] + self.gain[i] * y + rng.gauss() as f32 * self.noise;
            out[i] = v
                .round()
                .clamp(self.scale.min as f32, self.scale.max as f32) as u16;
        }
    }
}
