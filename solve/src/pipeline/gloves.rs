//! The glove side of the pipeline, shared by live capture and replay: glove samples in, calibration and hand angles out, and the hands joined to the body on the host clock.

use super::RecordedTake;
use crate::gloves::{self, GloveCalibration, SelfCalibrator};
use crate::hand::HandAngles;
use crate::solver::SolvedPose;
use anyhow::Context;
use mocap_drivers::cyberglove::CyberGloveDriver;
use mocap_drivers::fivedt::FiveDtDriver;
use mocap_drivers::glove::MAX_SENSORS;
use mocap_drivers::opengloves::OpenGlovesDriver;
use mocap_drivers::{
    GloveDriver, GloveError, GloveEvent, GloveModel, GloveSample, Hand, ReplayTransport, Transport,
    TransportError,
};
use std::time::Duration;

/// One solved glove sample.
#[derive(Debug, Clone, Copy)]
pub struct HandSolved {
    /// The glove sample's index in its stream.
    pub seq: u64,
    /// Host receive time, ns since UNIX epoch.
    pub rx_ns: u64,
    pub angles: HandAngles,
}

/// The driver for `model` over `transport` (`live`: drain to the newest sample).
pub fn glove_driver<T: Transport + 'static>(
    model: GloveModel,
    transport: T,
    full_scale: u16,
    hand: Option<Hand>,
    live: bool,
) -> Box<dyn GloveDriver> {
    match model {
        GloveModel::FiveDt14 | GloveModel::FiveDt5 => {
            Box::new(FiveDtDriver::new(transport, model, hand, live))
        }
        GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => {
            Box::new(CyberGloveDriver::new(transport, model, live))
        }
        GloveModel::OpenGloves => Box::new(OpenGlovesDriver::new(transport, full_scale, live)),
    }
}

/// Glove samples → calibration → hand angles, for one glove.
///
/// With a stored calibration every sample is solved at once; without one, samples wait (in a buffer sized for
/// the whole opening, allocated up front) until [`SelfCalibrator`] has seen the opening poses, then all of
/// them are solved in order.
pub struct GlovePipeline {
    pub model: GloveModel,
    pub hand: Hand,
    full_scale: u16,
    calibration: Option<GloveCalibration>,
    calibrator: Option<SelfCalibrator>,
    pending: Vec<(u64, u64, [u16; MAX_SENSORS])>,
    latest: Option<HandSolved>,
    /// Samples seen, solved.
    pub samples: u64,
    pub solved: u64,
}

impl GlovePipeline {
    pub fn new(
        model: GloveModel,
        hand: Hand,
        full_scale: u16,
        stored: Option<GloveCalibration>,
        hold_s: f32,
    ) -> Self {
        let calibrator = stored
            .is_none()
            .then(|| SelfCalibrator::new(model, hand, full_scale, hold_s));
        let cap = if stored.is_none() {
            ((hold_s as f64 + gloves::GIVE_UP_S + 1.0) * model.nominal_rate_hz() as f64 * 1.5)
                as usize
        } else {
            0
        };
        GlovePipeline {
            model,
            hand,
            full_scale,
            calibration: stored,
            calibrator,
            pending: Vec::with_capacity(cap),
            latest: None,
            samples: 0,
            solved: 0,
        }
    }

    pub fn calibration(&self) -> Option<&GloveCalibration> {
        self.calibration.as_ref()
    }

    /// The newest solved sample.
    pub fn latest(&self) -> Option<&HandSolved> {
        self.latest.as_ref()
    }

    /// Feeds one sample. Solved samples go to `out`; returns true when this sample completed the calibration.
    pub fn on_sample(
        &mut self,
        rx_ns: u64,
        s: &GloveSample,
        out: &mut dyn FnMut(&HandSolved),
    ) -> bool {
        self.samples += 1;
        if s.model != self.model {
            return false;
        }
        if let Some(cal) = &self.calibration {
            let mut a = HandAngles::default();
            gloves::solve(self.model, cal, s.values(), &mut a);
            let h = HandSolved {
                seq: s.seq,
                rx_ns,
                angles: a,
            };
            self.latest = Some(h);
            self.solved += 1;
            out(&h);
            return false;
        }
        let Some(cal) = self.calibrator.as_mut() else {
            return false;
        };
        if self.pending.len() < self.pending.capacity() {
            let mut v = [0u16; MAX_SENSORS];
            v[..s.n as usize].copy_from_slice(s.values());
            self.pending.push((s.seq, rx_ns, v));
        }
        let found = cal.push(rx_ns as f64 * 1e-9, s.values()).cloned();
        let Some(mut c) = found else { return false };
        c.hand = self.hand.as_str().into();
        let n = self.model.sensors();
        for (seq, rx, v) in std::mem::take(&mut self.pending) {
            let mut a = HandAngles::default();
            gloves::solve(self.model, &c, &v[..n], &mut a);
            let h = HandSolved {
                seq,
                rx_ns: rx,
                angles: a,
            };
            self.latest = Some(h);
            self.solved += 1;
            out(&h);
        }
        self.calibration = Some(c);
        self.calibrator = None;
        let _ = self.full_scale;
        true
    }
}

/// A glove device of a take, as its descriptor describes it.
#[derive(Debug, Clone)]
pub struct GloveDevice {
    pub device: String,
    pub model: GloveModel,
    pub hand: Hand,
    pub full_scale: u16,
    pub serial: Option<String>,
}

/// The glove devices of a take (devices whose driver is a glove model).
pub fn glove_devices(take: &(impl RecordedTake + ?Sized)) -> Vec<GloveDevice> {
    let mut out = Vec::new();
    for d in take.devices() {
        let Ok(model) = d.driver.parse::<GloveModel>() else {
            continue;
        };
        let desc = d.descriptors.last();
        let hand = desc
            .and_then(|v| v.get("hand"))
            .and_then(|v| v.as_str())
            .and_then(|s| s.parse().ok())
            .or_else(|| d.name.strip_prefix("glove-").and_then(|s| s.parse().ok()))
            .unwrap_or(Hand::Right);
        let full_scale = desc
            .and_then(|v| v.get("full_scale"))
            .and_then(|v| v.as_u64())
            .map(|v| v as u16)
            .unwrap_or(model.default_full_scale());
        let serial = desc
            .and_then(|v| v.get("serial"))
            .and_then(|v| v.as_str())
            .map(str::to_owned);
        out.push(GloveDevice {
            device: d.name.clone(),
            model,
            hand,
            full_scale,
            serial,
        });
    }
    out
}

/// One glove re-solved from a take.
#[derive(Debug, Clone)]
pub struct ReplayedGlove {
    pub device: GloveDevice,
    pub calibration: Option<GloveCalibration>,
    pub solved: Vec<HandSolved>,
    /// Samples the driver decoded.
    pub samples: u64,
    /// Bytes the driver skipped as garbage.
    pub garbage: u64,
}

/// Runs one glove's recorded reads through its driver over the replay transport (not live: every sample),
/// handing each sample and its receive time to `on_sample`. Returns the bytes the driver skipped as garbage.
pub fn replay_glove_samples(
    take: &(impl RecordedTake + ?Sized),
    dev: &GloveDevice,
    on_sample: &mut dyn FnMut(u64, &GloveSample),
) -> anyhow::Result<u64> {
    let d = take
        .devices()
        .iter()
        .find(|d| d.name == dev.device)
        .with_context(|| format!("the take has no device {:?}", dev.device))?;
    let mut driver = glove_driver(
        dev.model,
        ReplayTransport::new(d.replay_chunks()),
        dev.full_scale,
        Some(dev.hand),
        false,
    );
    let mut garbage = 0u64;
    loop {
        let r = driver.poll(Duration::from_millis(1), &mut |ev| match ev {
            GloveEvent::Sample {
                sample, rx_time_ns, ..
            } => on_sample(rx_time_ns, sample),
            GloveEvent::Garbage(n) => garbage += n as u64,
            _ => {}
        });
        match r {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => return Ok(garbage),
            Err(e) => return Err(e).with_context(|| format!("replaying glove {}", dev.device)),
        }
    }
}

/// Re-solves one glove of a take through the same driver as live capture, over the replay transport.
pub fn replay_glove(
    take: &(impl RecordedTake + ?Sized),
    dev: &GloveDevice,
    stored: Option<GloveCalibration>,
    hold_s: f32,
) -> anyhow::Result<ReplayedGlove> {
    let mut pipe = GlovePipeline::new(dev.model, dev.hand, dev.full_scale, stored, hold_s);
    let mut solved = Vec::new();
    let mut samples = 0u64;
    let garbage = replay_glove_samples(take, dev, &mut |rx, s| {
        samples += 1;
        pipe.on_sample(rx, s, &mut |h| solved.push(*h));
    })?;
    let mut calibration = pipe.calibration().cloned();
    if let Some(c) = calibration.as_mut() {
        c.serial = dev.serial.clone();
    }
    Ok(ReplayedGlove {
        device: dev.clone(),
        calibration,
        solved,
        samples,
        garbage,
    })
}

/// Puts a hand's angles on a pose's finger bones (local and world rotations).
pub fn apply_hand(
    pose: &mut SolvedPose,
    skel: &crate::skeleton::Skeleton,
    hand: Hand,
    a: &HandAngles,
) {
    a.write_local(hand, &mut pose.local);
    for f in 0..5 {
        for s in 0..3 {
            let b = crate::hand::finger_bone(hand, f, s);
            let p = skel.parent(b).unwrap_or(0);
            pose.world[b] = (pose.world[p] * pose.local[b]).normalize();
        }
    }
}

/// Maps the suit's clock to the host's from the lowest-latency reads: host ns ≈ t_us·1000 + offset.
#[derive(Debug, Clone, Copy, Default)]
pub struct HostClock {
    offset_ns: Option<i64>,
}

impl HostClock {
    /// One sample received at `rx_ns` that the suit stamped `t_us`.
    pub fn observe(&mut self, t_us: u64, rx_ns: u64) {
        let off = rx_ns as i64 - (t_us as i64).saturating_mul(1000);
        self.offset_ns = Some(self.offset_ns.map_or(off, |o| o.min(off)));
    }

    /// Forget the mapping (the suit rebooted with a new clock).
    pub fn reset(&mut self) {
        self.offset_ns = None;
    }

    /// The host time of suit time `t_us`.
    pub fn host_ns(&self, t_us: u64) -> Option<u64> {
        self.offset_ns
            .map(|o| ((t_us as i64).saturating_mul(1000) + o).max(0) as u64)
    }
}

/// Joins re-solved gloves to re-solved body poses: each pose gets the newest hand sample received before it.
pub fn join_hands(
    poses: &mut [SolvedPose],
    clock: &HostClock,
    skel: &crate::skeleton::Skeleton,
    gloves: &[ReplayedGlove],
) {
    for g in gloves {
        if g.solved.is_empty() {
            continue;
        }
        for p in poses.iter_mut() {
            let Some(host) = clock.host_ns(p.t_us) else {
                continue;
            };
            let i = g.solved.partition_point(|h| h.rx_ns <= host);
            if i == 0 {
                continue;
            }
            apply_hand(p, skel, g.device.hand, &g.solved[i - 1].angles);
        }
    }
}
