//! A suit calibration (encoder zeros, limb lengths, proportions, glove calibrations) and the proportions
//! the solver derives from measured limb lengths.

use crate::humanoid::Proportions;
use mocap_drivers::exo1::MAX_CHANNELS;
use serde::{Deserialize, Serialize};

/// The result of a calibration: what the host learned about this performer in this suit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Raw encoder value at the T-pose, per channel (None for linear or unused channels).
    pub zeros: Vec<Option<f32>>,
    /// Limb lengths in metres, by HumanBodyBones name of the measured bone.
    pub lengths: std::collections::BTreeMap<String, f32>,
    /// The body proportions the solver uses.
    pub proportions: Proportions,
    /// "t-pose hold" or "stored".
    pub source: String,
    /// Samples the hold averaged over.
    pub samples: usize,
    /// Serial number of the suit this calibration belongs to.
    pub serial: String,
    /// The data gloves' calibrations (open/fist/spread per sensor), one per glove.
    #[serde(default)]
    pub gloves: Vec<crate::gloves::GloveCalibration>,
}

impl Calibration {
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("calibration serialises")
    }

    pub fn from_json(v: &serde_json::Value) -> anyhow::Result<Self> {
        Ok(serde_json::from_value(v.clone())?)
    }

    /// Checks a stored calibration before use: at most [`MAX_CHANNELS`] zeros, every value finite,
    /// limb lengths and body proportions within 0..10 m (the four limbs above zero), and each
    /// glove's own checks.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.zeros.len() <= MAX_CHANNELS,
            "{} zeros, a suit has at most {MAX_CHANNELS} channels",
            self.zeros.len()
        );
        for (i, z) in self.zeros.iter().enumerate() {
            if let Some(z) = z {
                anyhow::ensure!(
                    z.is_finite() && (0.0..=65535.0).contains(z),
                    "zero of channel {i} is {z}, not a raw encoder value"
                );
            }
        }
        for (bone, l) in &self.lengths {
            anyhow::ensure!(
                l.is_finite() && *l > 0.0 && *l < 10.0,
                "length of {bone:?} is {l} m"
            );
        }
        let p = &self.proportions;
        for (name, v) in [
            ("upper_arm", p.upper_arm),
            ("lower_arm", p.lower_arm),
            ("upper_leg", p.upper_leg),
            ("lower_leg", p.lower_leg),
        ] {
            anyhow::ensure!(
                v.iter().all(|l| l.is_finite() && *l > 0.0 && *l < 10.0),
                "proportions: {name} is {v:?} m"
            );
        }
        for (name, v) in [
            ("hips_to_spine", p.hips_to_spine),
            ("spine", p.spine),
            ("chest", p.chest),
            ("upper_chest", p.upper_chest),
            ("neck", p.neck),
            ("head", p.head),
            ("hip_width", p.hip_width),
            ("hip_drop", p.hip_drop),
            ("shoulder_width", p.shoulder_width),
            ("ankle_height", p.ankle_height),
            ("foot_forward", p.foot_forward),
            ("toe_length", p.toe_length),
            ("heel_back", p.heel_back),
            ("hand", p.hand),
        ] {
            anyhow::ensure!(
                v.is_finite() && v.abs() < 10.0,
                "proportions: {name} is {v} m"
            );
        }
        for g in &self.gloves {
            g.validate()?;
        }
        Ok(())
    }
}

/// Proportions from measured limb lengths (falling back on an operator's or the template's).
pub(super) fn proportions_from(
    lengths: &std::collections::BTreeMap<String, f32>,
    given: Option<Proportions>,
) -> Proportions {
    let base = given.unwrap_or_else(|| Proportions::for_height(1.75));
    let get = |name: &str, dflt: f32| {
        lengths
            .get(name)
            .copied()
            .filter(|l| *l > 0.05)
            .unwrap_or(dflt)
    };
    let pair = |bone: &str, d: [f32; 2]| {
        [
            get(&format!("Left{bone}"), d[0]),
            get(&format!("Right{bone}"), d[1]),
        ]
    };
    let ua = pair("UpperArm", base.upper_arm);
    let la = pair("LowerArm", base.lower_arm);
    let ul = pair("UpperLeg", base.upper_leg);
    let ll = pair("LowerLeg", base.lower_leg);
    match given {
        Some(mut p) => {
            p.upper_arm = ua;
            p.lower_arm = la;
            p.upper_leg = ul;
            p.lower_leg = ll;
            p
        }
        None => Proportions::from_limbs(ua, la, ul, ll),
    }
}
