//! Synthesized data gloves: the bytes a glove would send while its wearer performed a Leap Motion hand clip, after the calibration opening.
//!
//! The hand's timeline follows the suit's: open, flat hands during the T-pose hold, then (arms still in the
//! T-pose) a fist, a spread hand and back to flat, then the clip, which plays back and forth for as long as the
//! body clip lasts. Each sample's joint angles go through a randomly drawn but plausible sensor model
//! ([`SensorPhysics`]: per-sensor offset, gain, inversion, curvature, crosstalk, noise) into raw counts, and the
//! counts into the model's wire format, stamped with the host receive time on the suit's clock.

use super::Rng;
use crate::formats::leap::HandClip;
use glam::{Quat, Vec3};
use mocap_drivers::glove::MAX_SENSORS;
use mocap_drivers::{GloveModel, Hand};
use mocap_solve::gloves::SensorPhysics;
use mocap_solve::hand::HandAngles;

/// How to synthesize gloves.
#[derive(Debug, Clone)]
pub struct GloveSynth {
    pub model: GloveModel,
    /// Hand clips; a glove is synthesized for each hand that has one.
    pub left: Option<HandClip>,
    pub right: Option<HandClip>,
    /// Full scale of an OpenGloves board (1023 AVR, 4095 ESP32).
    pub full_scale: u16,
    /// Moving between calibration poses, seconds.
    pub move_s: f32,
    /// Holding the fist, seconds (at least 1).
    pub fist_s: f32,
    /// Holding the spread hand, seconds.
    pub spread_s: f32,
}

impl GloveSynth {
    pub fn new(model: GloveModel) -> Self {
        GloveSynth {
            model,
            left: None,
            right: None,
            full_scale: 4095,
            move_s: 0.35,
            fist_s: 1.3,
            spread_s: 1.1,
        }
    }

    /// Seconds the calibration poses add after the T-pose hold (arms stay in the T-pose).
    pub fn calibration_s(&self) -> f32 {
        3.0 * self.move_s + self.fist_s + self.spread_s
    }

    /// The wire's full scale for this model.
    pub fn wire_full_scale(&self) -> u16 {
        match self.model {
            GloveModel::FiveDt14 | GloveModel::FiveDt5 => 4095,
            GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => 254,
            GloveModel::OpenGloves => self.full_scale,
        }
    }
}

/// Which part of the take a glove sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// T-pose hold and calibration poses.
    Calibration,
    /// Settling into the clip.
    Settle,
    /// The clip itself: what accuracy is measured on.
    Clip,
}

impl Phase {
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Calibration => "calibration",
            Phase::Settle => "settle",
            Phase::Clip => "clip",
        }
    }
}

/// The ground truth of one glove sample.
#[derive(Debug, Clone, Copy)]
pub struct HandTruth {
    /// Index of the sample in the glove's stream (the driver's `seq`).
    pub seq: u64,
    pub rx_ns: u64,
    pub phase: Phase,
    pub angles: HandAngles,
}

/// One synthesized glove.
#[derive(Debug, Clone)]
pub struct GloveStream {
    /// Device name in the take: `glove-left` or `glove-right`.
    pub device: String,
    pub hand: Hand,
    pub model: GloveModel,
    pub clip: String,
    pub full_scale: u16,
    pub rate_hz: f32,
    pub serial: String,
    /// Device → host reads with receive times.
    pub chunks: Vec<(u64, Vec<u8>)>,
    pub truth: Vec<HandTruth>,
    pub physics: SensorPhysics,
}

/// Timeline of the hand opening, seconds from the first suit sample.
pub struct HandTimeline {
    pub hold_s: f64,
    pub move_s: f64,
    pub fist_s: f64,
    pub spread_s: f64,
    /// When the body starts settling into the clip (end of the calibration poses).
    pub settle_from: f64,
    /// When the clip starts.
    pub clip_from: f64,
}

fn smooth(x: f64) -> f32 {
    let x = x.clamp(0.0, 1.0) as f32;
    x * x * (3.0 - 2.0 * x)
}

impl HandTimeline {
    /// The hand at time `t`.
    pub fn at(&self, clip: &HandClip, t: f64) -> (HandAngles, Phase) {
        let (flat, fist, spread) = (HandAngles::flat(), HandAngles::fist(), HandAngles::spread());
        let m = self.move_s.max(1e-3);
        let t1 = self.hold_s;
        let t2 = t1 + m;
        let t3 = t2 + self.fist_s;
        let t4 = t3 + m;
        let t5 = t4 + self.spread_s;
        if t < t1 {
            (flat, Phase::Calibration)
        } else if t < t2 {
            (flat.lerp(&fist, smooth((t - t1) / m)), Phase::Calibration)
        } else if t < t3 {
            (fist, Phase::Calibration)
        } else if t < t4 {
            (fist.lerp(&spread, smooth((t - t3) / m)), Phase::Calibration)
        } else if t < t5 {
            (spread, Phase::Calibration)
        } else if t < self.settle_from {
            (spread.lerp(&flat, smooth((t - t5) / m)), Phase::Calibration)
        } else if t < self.clip_from {
            let s = smooth((t - self.settle_from) / (self.clip_from - self.settle_from).max(1e-3));
            (flat.lerp(&clip.at(0.0), s), Phase::Settle)
        } else {
            (clip.at_ping_pong(t - self.clip_from), Phase::Clip)
        }
    }
}

/// Wrist pitch and yaw of a hand bone's local rotation (relative to the lower arm), as a CyberGlove reads them.
pub fn wrist_angles(hand: Hand, local: Quat) -> [f32; 2] {
    let q = match hand {
        Hand::Left => local,
        Hand::Right => mocap_solve::hand::mirror_x(local),
    };
    let d = q * Vec3::X;
    let pitch = mocap_solve::hand::hinge_angle(-Vec3::Z, Vec3::X, d);
    let yaw = d.z.atan2(d.x);
    [pitch, yaw]
}

/// Host-side latency of a glove's reads: USB polling or the serial line, ns.
fn latency_ns(model: GloveModel, rng: &mut Rng) -> u64 {
    let (base, jitter) = match model {
        // Full-speed interrupt endpoint polled every few ms.
        GloveModel::FiveDt14 | GloveModel::FiveDt5 => (1_000_000.0, 4_000_000.0),
        // A record at 115200 baud takes ~2 ms on the wire, then the UART bridge's latency timer.
        _ => (2_500_000.0, 1_000_000.0),
    };
    (base + rng.uniform() * jitter) as u64
}

/// Synthesizes one glove on the suit's timeline. `host_at(t)` maps seconds from the first suit sample to the
/// host clock (ns); `wrist(t)` gives the hand bone's local rotation at `t`; the stream lasts `duration` seconds.
#[allow(clippy::too_many_arguments)]
pub fn synthesize_glove(
    gs: &GloveSynth,
    hand: Hand,
    clip: &HandClip,
    timeline: &HandTimeline,
    duration: f64,
    host_at: &dyn Fn(f64) -> u64,
    wrist: &dyn Fn(f64) -> Quat,
    rng: &mut Rng,
) -> anyhow::Result<GloveStream> {
    let model = gs.model;
    let fs = gs.wire_full_scale();
    let physics = SensorPhysics::random(model, fs, rng);
    let rate = model.nominal_rate_hz() as f64;
    // The glove's own crystal runs a little off nominal.
    let period = 1.0 / (rate * (1.0 + (rng.uniform() - 0.5) * 2e-4));
    let phase0 = rng.uniform() * period;
    let serial = match model {
        GloveModel::FiveDt14 | GloveModel::FiveDt5 => format!(
            "DG{}U{}{:08}",
            if model == GloveModel::FiveDt14 {
                "14"
            } else {
                "05"
            },
            if hand == Hand::Left { "L" } else { "R" },
            rng.next_u64() % 100_000_000
        ),
        _ => format!("{}-{:06}", model.as_str(), rng.next_u64() % 1_000_000),
    };
    let n = model.sensors();
    let mut raw = [0u16; MAX_SENSORS];
    let mut chunks = Vec::new();
    let mut truth = Vec::new();
    let mut buf = [0u8; 256];
    let mut k = 0u64;
    loop {
        let t = phase0 + k as f64 * period;
        if t > duration {
            break;
        }
        let (mut angles, phase) = timeline.at(clip, t);
        angles.wrist = wrist_angles(hand, wrist(t));
        physics.raw(model, &angles, rng, &mut raw[..n]);
        let rx = host_at(t) + latency_ns(model, rng);
        let len = encode(model, fs, &raw[..n], &serial, &mut buf);
        chunks.push((rx, buf[..len].to_vec()));
        truth.push(HandTruth {
            seq: k,
            rx_ns: rx,
            phase,
            angles,
        });
        k += 1;
    }
    // Reads arrive in order even when latency jitter would swap two.
    let mut last = 0;
    for (i, c) in chunks.iter_mut().enumerate() {
        c.0 = c.0.max(last + 1);
        last = c.0;
        truth[i].rx_ns = c.0;
    }
    Ok(GloveStream {
        device: format!("glove-{}", hand.as_str()),
        hand,
        model,
        clip: clip.name.clone(),
        full_scale: fs,
        rate_hz: rate as f32,
        serial,
        chunks,
        truth,
        physics,
    })
}

/// One sample in the model's wire format.
fn encode(
    model: GloveModel,
    full_scale: u16,
    raw: &[u16],
    serial: &str,
    out: &mut [u8; 256],
) -> usize {
    match model {
        GloveModel::FiveDt14 | GloveModel::FiveDt5 => {
            let mut r = [0u8; mocap_drivers::fivedt::REPORT_LEN];
            mocap_drivers::fivedt::encode_report(model, raw, serial, &mut r);
            out[..r.len()].copy_from_slice(&r);
            r.len()
        }
        GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => {
            use mocap_drivers::cyberglove::{encode_record, RecordFormat};
            let f = RecordFormat::cyberglove(model);
            encode_record(&f, b'S', raw, 0, None, out)
        }
        GloveModel::OpenGloves => {
            let mut curl = [0u16; 5];
            let mut splay = [0u16; 5];
            curl.copy_from_slice(&raw[..5]);
            splay.copy_from_slice(&raw[5..10]);
            let half = full_scale / 2;
            // The firmware derives its analog trigger from the index curl.
            let trigger = if curl[1] > half {
                (curl[1] - half).saturating_mul(2).min(full_scale)
            } else {
                0
            };
            mocap_drivers::opengloves::encode_line(
                &curl,
                Some(&splay),
                [half, half],
                trigger,
                0,
                out,
            )
        }
    }
}
