//! The suit pipeline shared by live capture and replay: driver events in, calibration and poses out.
//!
//! Live capture feeds it from an `ExoDriver` over a serial port, replay from the same driver over the replay
//! transport; everything after the transport is this one piece of code, so a take replays into the poses it
//! was captured with.

use crate::solver::{Calibration, SolvedPose, Solver, SolverConfig};
use anyhow::Context;
use mocap_drivers::exo1::{Descriptor, DriverConfig, DriverEvent, ExoDriver};
use mocap_drivers::{ReplayChunk, ReplayTransport, TransportError};
use std::time::Duration;

mod gloves;
mod recorded;
pub use gloves::{
    apply_hand, glove_devices, glove_driver, join_hands, replay_glove, replay_glove_samples,
    GloveDevice, GlovePipeline, HandSolved, HostClock, ReplayedGlove,
};
pub use recorded::{DeviceTake, RecordedTake};

/// What the pipeline reports, besides poses.
#[derive(Debug)]
pub enum Note<'a> {
    Descriptor(&'a Descriptor),
    Calibrated(&'a Calibration),
    Rebooted,
}

/// Driver events → solver.
pub struct SuitPipeline {
    cfg: SolverConfig,
    solver: Option<Solver>,
    descriptor: Option<Descriptor>,
    /// Calibration kept across reconnects and reboots of the same suit.
    kept: Option<Calibration>,
}

impl SuitPipeline {
    pub fn new(cfg: SolverConfig) -> Self {
        SuitPipeline {
            kept: cfg.calibration.clone(),
            cfg,
            solver: None,
            descriptor: None,
        }
    }

    pub fn solver(&self) -> Option<&Solver> {
        self.solver.as_ref()
    }

    pub fn descriptor(&self) -> Option<&Descriptor> {
        self.descriptor.as_ref()
    }

    /// Re-takes the suit's zeros from the next `hold_s` seconds (see [`Solver::recalibrate`]); false without a
    /// calibrated suit.
    pub fn recalibrate(&mut self, hold_s: f32) -> bool {
        match self.solver.as_mut() {
            Some(s) if s.is_calibrated() => {
                s.recalibrate(hold_s);
                true
            }
            _ => false,
        }
    }

    /// Handles one driver event; poses go to `pose`, other news to `note` (replay's entry; live capture calls
    /// [`SuitPipeline::on_descriptor`], [`SuitPipeline::on_sample`] and [`SuitPipeline::new_timeline`] from its
    /// own match).
    pub fn on_event(
        &mut self,
        ev: &DriverEvent<'_>,
        pose: &mut dyn FnMut(&SolvedPose),
        note: &mut dyn FnMut(Note<'_>),
    ) {
        match ev {
            DriverEvent::Descriptor(d) => {
                self.on_descriptor(d);
                note(Note::Descriptor(d));
            }
            DriverEvent::Sample {
                sample,
                seq,
                t_us,
                lost,
            } => {
                if let Some(c) = self.on_sample(*seq, *t_us, *lost, sample, pose) {
                    note(Note::Calibrated(c));
                }
            }
            DriverEvent::Rebooted => {
                self.new_timeline();
                note(Note::Rebooted);
            }
            _ => {}
        }
    }

    /// A (new or repeated) descriptor: a new solver unless it is the one already in use.
    pub fn on_descriptor(&mut self, d: &Descriptor) {
        if self.descriptor.as_ref() == Some(d) {
            return;
        }
        let mut cfg = self.cfg.clone();
        // A stored or earlier calibration applies only to the same suit with the same layout.
        cfg.calibration = self
            .kept
            .clone()
            .filter(|c| c.serial == d.ident.serial_str() && c.zeros.len() == d.channels.len());
        self.solver = Some(Solver::new(d, cfg));
        self.descriptor = Some(d.clone());
    }

    /// One sample; its poses go to `pose`. Returns the calibration when this sample completed one.
    pub fn on_sample(
        &mut self,
        seq: u64,
        t_us: u64,
        lost: u64,
        sample: &mocap_drivers::exo1::Sample,
        pose: &mut dyn FnMut(&SolvedPose),
    ) -> Option<&Calibration> {
        let s = self.solver.as_mut()?;
        if !s.push(seq, t_us, lost, sample, pose) {
            return None;
        }
        let c = s.calibration()?;
        self.kept = Some(c.clone());
        Some(c)
    }

    /// A new suit clock (a reboot, a new connection): keeps the calibration, forgets the timeline.
    pub fn new_timeline(&mut self) {
        if let Some(s) = self.solver.as_mut() {
            s.reset_timeline();
        }
    }
}

/// The result of re-solving a take.
pub struct Replayed {
    pub poses: Vec<SolvedPose>,
    /// Host time of each pose (ns since the UNIX epoch, from the receive times of the suit's samples, as live
    /// capture stamps it in a take), at the same index as in `poses`.
    pub host_ns: Vec<u64>,
    pub descriptor: Option<Descriptor>,
    pub calibration: Option<Calibration>,
    pub skeleton: Option<crate::skeleton::Skeleton>,
    pub driver: mocap_drivers::DriverStats,
    /// The suit's clock on the host's (from the receive times of its samples).
    pub clock: HostClock,
    /// The take's gloves, re-solved and joined to `poses` (see [`replay_take`]).
    pub gloves: Vec<ReplayedGlove>,
}

/// Re-solves a take from its recorded raw bytes through the replay transport, with the live decoder and solver.
pub fn replay(
    take: &(impl RecordedTake + ?Sized),
    device: &str,
    cfg: SolverConfig,
    progress: impl FnMut(usize, usize),
) -> anyhow::Result<Replayed> {
    let dev = take
        .devices()
        .iter()
        .find(|d| d.name == device)
        .with_context(|| format!("the take has no device {device:?}"))?;
    replay_chunks(dev.replay_chunks(), cfg, progress)
}

/// Re-solves recorded device reads (see [`replay`]).
pub fn replay_chunks(
    chunks: Vec<ReplayChunk>,
    cfg: SolverConfig,
    mut progress: impl FnMut(usize, usize),
) -> anyhow::Result<Replayed> {
    let total = chunks.len();
    let mut driver = ExoDriver::new(ReplayTransport::new(chunks), DriverConfig::default());
    let mut pipe = SuitPipeline::new(cfg);
    let mut poses = Vec::new();
    let mut host_ns = Vec::new();
    let mut reads = 0usize;
    let mut clock = HostClock::default();
    let mut last_rx = 0u64;
    loop {
        let r = driver.poll(Duration::from_millis(1), &mut |ev| {
            match ev {
                DriverEvent::Raw { rx_time_ns, .. } => {
                    reads += 1;
                    last_rx = rx_time_ns;
                }
                DriverEvent::Sample { t_us, .. } => clock.observe(t_us, last_rx),
                DriverEvent::Rebooted => clock.reset(),
                _ => {}
            }
            let mut on_pose = |p: &SolvedPose| {
                poses.push(*p);
                host_ns.push(clock.host_ns(p.t_us).unwrap_or(last_rx));
            };
            pipe.on_event(&ev, &mut on_pose, &mut |_| {});
        });
        if reads % 4096 == 0 {
            progress(reads, total);
        }
        match r {
            Ok(()) => {}
            Err(mocap_drivers::exo1::DriverError::Transport(TransportError::Disconnected)) => break,
            Err(e) => return Err(e).context("replaying the take"),
        }
    }
    progress(total, total);
    let stats = *driver.stats();
    Ok(Replayed {
        poses,
        host_ns,
        descriptor: pipe.descriptor().cloned(),
        calibration: pipe.solver().and_then(|s| s.calibration().cloned()),
        skeleton: pipe.solver().map(|s| s.skeleton().clone()),
        driver: stats,
        clock,
        gloves: Vec::new(),
    })
}

/// Re-solves a whole take: the suit, then every glove through its own driver, joined on the host clock. A stored
/// calibration's glove entries are used for the gloves they name (by hand and model); the others calibrate
/// from the take's opening poses. The gloves' calibrations are added to the result's calibration.
pub fn replay_take(
    take: &(impl RecordedTake + ?Sized),
    cfg: SolverConfig,
    progress: impl FnMut(usize, usize),
) -> anyhow::Result<Replayed> {
    let hold_s = cfg.hold_s;
    let stored: Vec<crate::gloves::GloveCalibration> = cfg.gloves.clone();
    let mut r = replay(take, "exo", cfg, progress)?;
    for dev in glove_devices(take) {
        let cal = stored
            .iter()
            .find(|c| c.hand_side() == Some(dev.hand) && c.glove_model() == Some(dev.model))
            .cloned()
            .map(|mut c| {
                c.source = "stored".into();
                c
            });
        r.gloves.push(replay_glove(take, &dev, cal, hold_s)?);
    }
    if let Some(skel) = r.skeleton.clone() {
        join_hands(&mut r.poses, &r.clock, &skel, &r.gloves);
    }
    if let Some(c) = r.calibration.as_mut() {
        c.gloves = r
            .gloves
            .iter()
            .filter_map(|g| g.calibration.clone())
            .collect();
    }
    Ok(r)
}
