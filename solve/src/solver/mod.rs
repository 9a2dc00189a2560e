//! The suit solver: calibration, per-sample stage composition, limb lengths and root motion.
//!
//! Per sample: each rotary word becomes an angle against its calibrated zero, each bone's stages compose into
//! its local rotation, the pelvis takes the suit's quaternion, and the root follows the planted feet. The first
//! second after START is a T-pose hold unless a stored calibration is given: it yields the encoder zeros and the
//! limb lengths, and its samples are solved once it ends, so a take has poses from its first sample.
//!
//! The per-sample path (`push` after calibration) does not allocate, lock or log.

mod calibration;
mod root;

pub use calibration::Calibration;
pub use root::{body_positions, contact_points, RootSolver};

use crate::humanoid::{self, idx, Proportions};
use crate::layout::SuitLayout;
use crate::skeleton::{wrap_pi, Skeleton};
use crate::stages;
use calibration::proportions_from;
use glam::{Quat, Vec3};
use mocap_drivers::exo1::{Descriptor, Sample, MAX_CHANNELS};

/// Number of humanoid bones.
pub const BONES: usize = 55;

/// Flag on a pose that was interpolated across lost samples.
pub const FLAG_FILLED: u32 = 1;
/// Pose flag: the timeline restarts at this pose (after a reconnect, a suit reboot or a gap too long to fill); the
/// samples between the previous pose and this one are missing, and `/events` says why.
pub const FLAG_GAP: u32 = 2;

/// Solver settings.
#[derive(Debug, Clone)]
pub struct SolverConfig {
    /// Use this calibration instead of a T-pose hold.
    pub calibration: Option<Calibration>,
    /// Length of the T-pose hold used for calibration, seconds.
    pub hold_s: f32,
    /// Body proportions from an operator (limb lengths still come from the suit when it measures them).
    pub proportions: Option<Proportions>,
    /// Longest run of lost samples to fill by interpolation (longer gaps are left to the timeline).
    pub max_fill: u64,
    /// Stored glove calibrations (from `mocapd calibrate` or an earlier take); gloves without one calibrate
    /// from the take's opening poses.
    pub gloves: Vec<crate::gloves::GloveCalibration>,
    /// Whether poses carry the world rotations of every bone (the default) or of the body's first
    /// [`BODY_BONES`] only (the root solver's), the rest left identity: for passes that keep only the local
    /// rotations (the offline commands), which skip the fingers' forward kinematics.
    pub all_world: bool,
}

/// The body's bones (hips to toes) at the head of [`BONES`]: what the root solver needs.
pub const BODY_BONES: usize = 25;

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            calibration: None,
            hold_s: 1.0,
            proportions: None,
            max_fill: 1000,
            gloves: Vec::new(),
            all_world: true,
        }
    }
}

/// One solved sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolvedPose {
    pub seq: u64,
    pub t_us: u64,
    pub flags: u32,
    /// Hips position, metres, world.
    pub root: Vec3,
    /// Rotation of each bone relative to its parent (T-pose frames).
    pub local: [Quat; BONES],
    /// World rotation of each bone.
    pub world: [Quat; BONES],
    /// Foot switches as sent by the suit.
    pub feet: u8,
    /// Each suit channel's calibrated value, by descriptor channel index: a rotary channel's stage angle against
    /// its calibrated zero (radians, -π..π), a linear channel's length (metres); 0 for channels the layout does
    /// not use (see [`Solver::encoder_channels`]). A filled pose holds the previous pose's values.
    pub encoders: [f32; MAX_CHANNELS],
}

impl Default for SolvedPose {
    fn default() -> Self {
        SolvedPose {
            seq: 0,
            t_us: 0,
            flags: 0,
            root: Vec3::ZERO,
            local: [Quat::IDENTITY; BONES],
            world: [Quat::IDENTITY; BONES],
            feet: 0,
            encoders: [0.0; MAX_CHANNELS],
        }
    }
}

/// Counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SolverStats {
    pub samples: u64,
    pub poses: u64,
    pub filled: u64,
    pub unfilled_gaps: u64,
    pub mag_words: u64,
    pub stale_words: u64,
}

#[derive(Debug, Clone, Copy)]
struct Held {
    seq: u64,
    t_us: u64,
    lost: u64,
    sample: Sample,
}

/// Turns samples of one suit into poses.
pub struct Solver {
    layout: SuitLayout,
    encoder_channels: Vec<(usize, String)>,
    cfg: SolverConfig,
    serial: String,
    calibration: Option<Calibration>,
    zeros: [f32; MAX_CHANNELS],
    skeleton: Skeleton,
    held: Vec<Held>,
    hold_start: Option<u64>,
    /// A recalibration asked while calibrated: collect this long (s) of held samples, then re-take the zeros.
    rehold: Option<f32>,
    rate_hz: f32,
    last_word: [u16; MAX_CHANNELS],
    have_word: [bool; MAX_CHANNELS],
    hips: Quat,
    feet: u8,
    root: RootSolver,
    pose: SolvedPose,
    prev: Option<SolvedPose>,
    fill: SolvedPose,
    /// The next pose follows a break in the timeline ([`FLAG_GAP`]).
    gap: bool,
    stats: SolverStats,
}

impl Solver {
    pub fn new(desc: &Descriptor, cfg: SolverConfig) -> Self {
        let layout = SuitLayout::from_descriptor(desc);
        let encoder_channels = crate::layout::encoder_channels(desc, &layout);
        let rate = desc.ident.rate_hz.max(1) as f32;
        let props = cfg
            .proportions
            .unwrap_or_else(|| Proportions::for_height(1.75));
        let mut s = Solver {
            layout,
            encoder_channels,
            serial: desc.ident.serial_str().to_string(),
            calibration: None,
            zeros: [0.0; MAX_CHANNELS],
            skeleton: humanoid::skeleton(&props),
            held: Vec::with_capacity((rate * cfg.hold_s * 2.0) as usize + 16),
            hold_start: None,
            rehold: None,
            rate_hz: rate,
            last_word: [0; MAX_CHANNELS],
            have_word: [false; MAX_CHANNELS],
            hips: Quat::IDENTITY,
            feet: 0,
            root: RootSolver::new(&props),
            pose: SolvedPose::default(),
            prev: None,
            fill: SolvedPose::default(),
            gap: false,
            stats: SolverStats::default(),
            cfg,
        };
        if let Some(c) = s.cfg.calibration.clone() {
            s.apply_calibration(c);
        }
        s
    }

    pub fn layout(&self) -> &SuitLayout {
        &self.layout
    }

    /// The channels whose calibrated values [`SolvedPose::encoders`] carries, as (channel index, name), in
    /// descriptor order (names from [`crate::layout::encoder_channel_name`]).
    pub fn encoder_channels(&self) -> &[(usize, String)] {
        &self.encoder_channels
    }

    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    /// The performer skeleton (valid once calibrated).
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    pub fn stats(&self) -> &SolverStats {
        &self.stats
    }

    pub fn is_calibrated(&self) -> bool {
        self.calibration.is_some()
    }

    /// Feeds one sample (as the driver unwrapped it). Calls `emit` for every pose that becomes known: none while
    /// the hold is still running, the whole hold when it ends, interpolated poses for lost samples, then this one.
    /// Returns true when this sample completed the calibration.
    pub fn push(
        &mut self,
        seq: u64,
        t_us: u64,
        lost: u64,
        sample: &Sample,
        emit: &mut dyn FnMut(&SolvedPose),
    ) -> bool {
        self.stats.samples += 1;
        if self.calibration.is_some() {
            self.solve(seq, t_us, lost, sample, emit);
            return self.rehold.is_some() && self.push_rehold(seq, t_us, lost, sample);
        }
        let start = *self.hold_start.get_or_insert(t_us);
        self.held.push(Held {
            seq,
            t_us,
            lost,
            sample: *sample,
        });
        let done = t_us.saturating_sub(start) as f32 >= self.cfg.hold_s * 1e6
            || self.held.len() == self.held.capacity();
        if !done {
            return false;
        }
        let c = self.calibrate_from_hold();
        self.apply_calibration(c);
        let held = std::mem::take(&mut self.held);
        for h in &held {
            self.solve(h.seq, h.t_us, h.lost, &h.sample, emit);
        }
        true
    }

    /// Re-takes the encoder zeros from the next `hold_s` seconds of samples (the performer holds the T-pose);
    /// poses go on with the current calibration meanwhile, and limb lengths and proportions are kept. Before a
    /// first calibration the T-pose hold is already running and this does nothing. Allocates the hold buffer
    /// here (the control path), never per sample.
    pub fn recalibrate(&mut self, hold_s: f32) {
        if self.calibration.is_none() {
            return;
        }
        let hold_s = hold_s.clamp(0.05, 10.0);
        self.held = Vec::with_capacity((self.rate_hz * hold_s * 2.0) as usize + 16);
        self.hold_start = None;
        self.rehold = Some(hold_s);
    }

    /// Whether a recalibration is collecting samples.
    pub fn is_recalibrating(&self) -> bool {
        self.rehold.is_some()
    }

    fn push_rehold(&mut self, seq: u64, t_us: u64, lost: u64, sample: &Sample) -> bool {
        let Some(hold_s) = self.rehold else {
            return false;
        };
        let start = *self.hold_start.get_or_insert(t_us);
        if self.held.len() < self.held.capacity() {
            self.held.push(Held {
                seq,
                t_us,
                lost,
                sample: *sample,
            });
        }
        let done = t_us.saturating_sub(start) as f32 >= hold_s * 1e6
            || self.held.len() == self.held.capacity();
        if !done {
            return false;
        }
        let fresh = self.calibrate_from_hold();
        let Some(c) = self.calibration.as_mut() else {
            return false;
        };
        c.zeros = fresh.zeros;
        c.samples = fresh.samples;
        c.source = "recalibrated (t-pose)".into();
        for (i, z) in c.zeros.iter().enumerate().take(MAX_CHANNELS) {
            self.zeros[i] = z.unwrap_or(0.0);
        }
        self.held.clear();
        self.rehold = None;
        true
    }

    /// Forgets the clock continuity (after a reconnect or a suit reboot), keeping the calibration.
    pub fn reset_timeline(&mut self) {
        // Only a break after a pose is a gap (a reconnect before the first pose is not).
        self.gap |= self.prev.is_some();
        self.prev = None;
        self.root.reset_contacts();
    }

    fn calibrate_from_hold(&self) -> Calibration {
        let n = self.layout.channels.min(MAX_CHANNELS);
        let mut zeros = vec![None; n];
        for b in &self.layout.bones {
            for (k, &ch) in b.channels.iter().enumerate() {
                let full = (1u32 << b.bits[k]) as f64;
                let (mut s, mut c, mut count) = (0.0f64, 0.0f64, 0usize);
                for h in &self.held {
                    let w = h.sample.words[ch];
                    if w & 0xC000 != 0 {
                        continue;
                    }
                    let a = (w & 0x3FFF) as f64 / full * std::f64::consts::TAU;
                    s += a.sin();
                    c += a.cos();
                    count += 1;
                }
                if count > 0 {
                    let mean =
                        s.atan2(c).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * full;
                    zeros[ch] = Some(mean as f32);
                }
            }
        }
        let mut lengths = std::collections::BTreeMap::new();
        for l in &self.layout.linear {
            let vals: Vec<f32> = self
                .held
                .iter()
                .filter(|h| h.sample.words[l.channel] & 0xC000 == 0)
                .map(|h| l.length(h.sample.words[l.channel] & 0x3FFF))
                .collect();
            if !vals.is_empty() {
                lengths.insert(
                    humanoid::BONES[l.bone].to_string(),
                    vals.iter().sum::<f32>() / vals.len() as f32,
                );
            }
        }
        let proportions = proportions_from(&lengths, self.cfg.proportions);
        Calibration {
            zeros,
            lengths,
            proportions,
            source: "t-pose hold".into(),
            samples: self.held.len(),
            serial: self.serial.clone(),
            gloves: Vec::new(),
        }
    }

    fn apply_calibration(&mut self, c: Calibration) {
        for (i, z) in c.zeros.iter().enumerate().take(MAX_CHANNELS) {
            self.zeros[i] = z.unwrap_or(0.0);
        }
        self.skeleton = humanoid::skeleton(&c.proportions);
        self.root = RootSolver::new(&c.proportions);
        self.calibration = Some(c);
    }

    fn solve(
        &mut self,
        seq: u64,
        t_us: u64,
        lost: u64,
        sample: &Sample,
        emit: &mut dyn FnMut(&SolvedPose),
    ) {
        let n = (sample.n as usize).min(MAX_CHANNELS);
        for i in 0..n {
            let w = sample.words[i];
            if w & 0x8000 != 0 {
                self.stats.stale_words += 1;
                continue;
            }
            if w & 0x4000 != 0 {
                self.stats.mag_words += 1;
                continue;
            }
            self.last_word[i] = w & 0x3FFF;
            self.have_word[i] = true;
        }
        if let Some(q) = sample.quat {
            let q = Quat::from_xyzw(q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32);
            if q.length_squared() > 1.0 {
                self.hips = q.normalize();
            }
        }
        if let Some(f) = sample.feet {
            self.feet = f;
        }
        let pose = &mut self.pose;
        pose.local = [Quat::IDENTITY; BONES];
        pose.local[idx::HIPS] = self.hips;
        let mut angles = [0.0f32; stages::MAX_STAGES];
        for b in &self.layout.bones {
            for (k, &ch) in b.channels.iter().enumerate() {
                let full = (1u32 << b.bits[k]) as f32;
                angles[k] = wrap_pi(
                    (self.last_word[ch] as f32 - self.zeros[ch]) * std::f32::consts::TAU / full,
                );
                pose.encoders[ch] = angles[k];
            }
            pose.local[b.bone] = stages::compose(&b.axes, &angles[..b.axes.len()]);
        }
        for l in &self.layout.linear {
            if l.channel < MAX_CHANNELS {
                pose.encoders[l.channel] = l.length(self.last_word[l.channel]);
            }
        }
        let world = if self.cfg.all_world {
            BONES
        } else {
            BODY_BONES
        };
        self.skeleton
            .world_rotations(&pose.local, &mut pose.world[..world]);
        pose.seq = seq;
        pose.t_us = t_us;
        pose.flags = if std::mem::take(&mut self.gap) {
            FLAG_GAP
        } else {
            0
        };
        pose.feet = self.feet;
        pose.root = self
            .root
            .update(&self.skeleton, &pose.world, self.feet, t_us);
        // Lost samples: fill the gap between the previous pose and this one.
        if lost > 0 {
            if let Some(prev) = self.prev.filter(|_| lost <= self.cfg.max_fill) {
                for k in 1..=lost {
                    let s = k as f32 / (lost + 1) as f32;
                    let f = &mut self.fill;
                    f.seq = prev.seq + k;
                    f.t_us =
                        prev.t_us + ((t_us.saturating_sub(prev.t_us)) as f64 * s as f64) as u64;
                    f.flags = FLAG_FILLED;
                    f.root = prev.root.lerp(self.pose.root, s);
                    for b in 0..BONES {
                        f.local[b] = prev.local[b].slerp(self.pose.local[b], s);
                    }
                    f.feet = prev.feet;
                    f.encoders = prev.encoders;
                    self.skeleton
                        .world_rotations(&f.local, &mut f.world[..world]);
                    self.stats.filled += 1;
                    emit(&self.fill);
                }
            } else {
                self.stats.unfilled_gaps += 1;
                self.pose.flags |= FLAG_GAP;
            }
        }
        self.stats.poses += 1;
        emit(&self.pose);
        self.prev = Some(self.pose);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mocap_drivers::exo1::{default_layout, ChannelKind};

    #[test]
    fn encoders_are_each_channels_calibrated_angle_or_length_by_descriptor_name() {
        let desc = default_layout();
        let n = desc.channels.len();
        let zeros: Vec<Option<f32>> = desc
            .channels
            .iter()
            .map(|c| (c.kind == ChannelKind::Rotary).then_some(1000.0 + c.index as f32))
            .collect();
        let cal = Calibration {
            zeros: zeros.clone(),
            lengths: Default::default(),
            proportions: Proportions::for_height(1.75),
            source: "stored".into(),
            samples: 0,
            serial: desc.ident.serial_str().to_string(),
            gloves: Vec::new(),
        };
        let mut s = Solver::new(
            &desc,
            SolverConfig {
                calibration: Some(cal),
                ..SolverConfig::default()
            },
        );
        let names = s.encoder_channels().to_vec();
        assert_eq!(
            names.len(),
            n,
            "every channel of the default layout is used"
        );
        assert_eq!(names[0], (0, "Spine_0".to_string()));
        assert!(names.iter().any(|(_, n)| n.ends_with("_length")));
        let mut sample = Sample {
            seq: 0,
            t_us: 0,
            flags: 0,
            n: n as u8,
            words: [0; MAX_CHANNELS],
            quat: None,
            feet: None,
        };
        for (i, w) in sample.words.iter_mut().enumerate().take(n) {
            *w = (i as u16 * 997 + 3000) % 16384;
        }
        for c in desc
            .channels
            .iter()
            .filter(|c| c.kind == ChannelKind::Linear)
        {
            sample.words[c.index as usize] %= 4096;
        }
        let mut got = None;
        s.push(0, 0, 0, &sample, &mut |p| got = Some(p.encoders));
        let got = got.expect("a pose");
        for c in &desc.channels {
            let i = c.index as usize;
            let w = sample.words[i] as f64;
            let want = match c.kind {
                ChannelKind::Rotary => {
                    let a = (w - zeros[i].unwrap() as f64) / 16384.0 * std::f64::consts::TAU;
                    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI
                }
                ChannelKind::Linear => {
                    c.range_min as f64 + w / 4095.0 * (c.range_max - c.range_min) as f64
                }
            };
            assert!(
                (got[i] as f64 - want).abs() < 1e-5,
                "channel {i} ({:?}): {} vs {want}",
                c.kind,
                got[i]
            );
        }
    }
}
