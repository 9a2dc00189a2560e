//! Replay: a take re-solved from its recorded raw bytes with the live decoder and solver, and what the replay
//! takes from the take (the mid-stream calibration rule, the performer, the sample rate).
//!
//! Two ways through a take: [`resolve`] reads it whole ([`Take`]) and returns every pose (tests, FBX, most
//! commands on takes with gloves, which are joined to the body once all are solved); [`SuitStream`] solves
//! the suit's reads as [`crate::recording::visit_take`] hands them on, so the streamed commands (see
//! [`super::commands`]) run in memory that does not grow with the take.

use super::export::TimedPose;
use crate::recording::{Take, TakeMessage, TakeVisitor, Topic};
use anyhow::Context;
use mocap_drivers::exo1::{Descriptor, DriverConfig, DriverEvent, ExoDriver};
use mocap_drivers::{Transport, TransportError};
use mocap_solve::pipeline::{self, HostClock, SuitPipeline};
use mocap_solve::solver::{Calibration, SolvedPose, SolverConfig};
use std::path::Path;
use std::time::Duration;

/// The suit's sample rate when a take does not say it (the EXO-1's default).
pub const DEFAULT_RATE_HZ: f64 = 240.0;

/// The device name of the suit in a take.
pub const SUIT_DEVICE: &str = "exo";

/// A stored calibration file: a take's `/calibration` (suit and gloves), or the gloves alone as
/// `mocapd calibrate` writes them (`{"gloves": [...]}`).
#[derive(Debug, Clone, Default)]
pub struct StoredCalibration {
    pub body: Option<Calibration>,
    pub gloves: Vec<mocap_solve::gloves::GloveCalibration>,
}

/// Reads a stored calibration file (see [`StoredCalibration`]).
pub fn load_calibration(path: Option<&Path>) -> anyhow::Result<StoredCalibration> {
    let Some(p) = path else {
        return Ok(StoredCalibration::default());
    };
    let text = crate::formats::files::read_text(p, crate::formats::files::MAX_JSON_BYTES)?;
    parse_calibration(&text).with_context(|| format!("{}", p.display()))
}

/// Parses a stored calibration's JSON (see [`StoredCalibration`]).
pub fn parse_calibration(text: &str) -> anyhow::Result<StoredCalibration> {
    let v: serde_json::Value = serde_json::from_str(text).context("not JSON")?;
    if v.get("zeros").is_none() {
        if let Some(g) = v.get("gloves") {
            let gloves: Vec<mocap_solve::gloves::GloveCalibration> =
                serde_json::from_value(g.clone()).context("not a glove calibration")?;
            for g in &gloves {
                g.validate().context("not a usable glove calibration")?;
            }
            return Ok(StoredCalibration { body: None, gloves });
        }
    }
    let body = Calibration::from_json(&v).context("not a calibration")?;
    body.validate().context("not a usable calibration")?;
    Ok(StoredCalibration {
        gloves: body.gloves.clone(),
        body: Some(body),
    })
}

/// Re-solves the suit and gloves of a take (a stored calibration's gloves apply to the gloves they name).
pub fn resolve(
    take: &Take,
    calibration: Option<Calibration>,
) -> anyhow::Result<pipeline::Replayed> {
    let gloves = calibration
        .as_ref()
        .map(|c| c.gloves.clone())
        .unwrap_or_default();
    resolve_with(
        take,
        StoredCalibration {
            body: calibration,
            gloves,
        },
    )
}

/// As [`resolve`], from a stored calibration file's contents.
pub fn resolve_with(take: &Take, stored: StoredCalibration) -> anyhow::Result<pipeline::Replayed> {
    let cfg = solver_config(take, stored);
    let bar = progress_bar(
        take.devices
            .iter()
            .find(|d| d.name == SUIT_DEVICE)
            .map(|d| d.raw.len())
            .unwrap_or(0) as u64,
        "solving",
    );
    let r = pipeline::replay_take(take, cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    Ok(r)
}

/// The solver's configuration for a take: the stored calibration, or for a take started mid-stream (from the
/// page; it has no T-pose hold) the calibration it recorded; the performer it names.
pub fn solver_config(take: &Take, stored: StoredCalibration) -> SolverConfig {
    let mut stored = stored;
    let mid_stream = take
        .meta
        .as_ref()
        .and_then(|m| m.get("mid_stream"))
        .and_then(|v| v.as_bool())
        == Some(true);
    if mid_stream && stored.body.is_none() {
        if let Some(c) = take
            .calibration
            .as_ref()
            .and_then(|v| Calibration::from_json(v).ok())
        {
            if stored.gloves.is_empty() {
                stored.gloves = c.gloves.clone();
            }
            stored.body = Some(c);
        }
    }
    SolverConfig {
        calibration: stored.body,
        gloves: stored.gloves,
        proportions: performer_of(take),
        ..SolverConfig::default()
    }
}

/// The performer profile recorded in a take (body measurements an operator entered), if any.
pub fn performer_of(take: &Take) -> Option<mocap_solve::humanoid::Proportions> {
    let v = take.meta.as_ref()?.get("performer")?;
    serde_json::from_value(v.clone()).ok()
}

/// A suit descriptor's sample rate, or [`DEFAULT_RATE_HZ`] without one.
pub fn rate_of(descriptor: Option<&Descriptor>) -> f64 {
    descriptor
        .map(|d| d.ident.rate_hz as f64)
        .filter(|&r| r > 0.0)
        .unwrap_or(DEFAULT_RATE_HZ)
}

/// The sample rate a take recorded (its suit's last descriptor, `ident.rate_hz`), or [`DEFAULT_RATE_HZ`].
pub fn recorded_rate(take: &Take) -> f64 {
    take.devices
        .iter()
        .find(|d| d.name == SUIT_DEVICE)
        .and_then(|d| d.descriptors.last())
        .and_then(|v| v.pointer("/ident/rate_hz"))
        .and_then(|v| v.as_f64())
        .filter(|&r| r > 0.0)
        .unwrap_or(DEFAULT_RATE_HZ)
}

/// Re-solved poses as the offline path's pose type (host time of each sample attached).
pub fn timed_poses(r: &pipeline::Replayed) -> Vec<TimedPose> {
    r.poses
        .iter()
        .zip(&r.host_ns)
        .map(|(p, &h)| TimedPose::from_solved(p, h))
        .collect()
}

/// The re-solved poses of a take as frames on its uniform timeline at `rate` (each with the suit's foot
/// switches of the latest pose at or before it).
pub fn take_frames(r: &pipeline::Replayed, rate: f64) -> anyhow::Result<Vec<TimedPose>> {
    super::export::uniform_frames(&timed_poses(r), rate)
}

/// The foot switches of frames, or `None` when the suit never reported a contact (it sends no foot byte:
/// contact is then detected from the motion).
pub fn feet_of(frames: &[TimedPose]) -> Option<Vec<u8>> {
    frames
        .iter()
        .any(|f| f.feet != 0)
        .then(|| frames.iter().map(|f| f.feet).collect())
}

/// Frames between progress bar updates in per-frame loops (the bar is drawn at most a few times a second anyway).
pub(crate) const PROGRESS_EVERY: usize = 256;

/// A progress bar on stderr; hidden when stderr is not a terminal (indicatif's default draw target).
pub(crate) fn progress_bar(len: u64, msg: &'static str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}")
            .expect("template")
            .progress_chars("=> "),
    );
    bar.set_message(msg);
    bar
}

/// A take without its bulk: devices with their descriptors, `/meta`, `/calibration`, `/skeleton`, and how
/// many raw reads and recorded poses it holds. Read in one streaming pass ([`TakeHead::read`]).
#[derive(Debug, Default)]
pub struct TakeHead {
    /// The take, every per-sample list empty.
    pub take: Take,
    /// Raw reads per device (same index as `take.devices`).
    pub reads: Vec<u64>,
    /// `/pose/solved` messages.
    pub solved: u64,
    /// `/pose/truth` messages.
    pub truth: u64,
    /// Where reading stopped in a take without a footer (see [`Take::recovered`]).
    pub stop: Option<String>,
}

impl TakeHead {
    /// Reads the head of the take at `path`; a take without a footer holding no complete record after its
    /// header is an error, as for [`Take::open`] (which also warns of a recovered take: see [`Self::warn`]).
    pub fn read(path: &Path) -> anyhow::Result<TakeHead> {
        let mut head = TakeHead::default();
        head.stop = crate::recording::visit_take(path, &mut head)?;
        head.take.recovered = head.stop.is_some();
        if let Some(reason) = &head.stop {
            let empty = head.reads.iter().all(|&n| n == 0)
                && head.solved == 0
                && head.truth == 0
                && head.take
                    == (Take {
                        recovered: true,
                        ..Take::default()
                    });
            anyhow::ensure!(
                !empty,
                "{}: cannot read take: no complete record after its header (stopped at {reason})",
                path.display()
            );
        }
        Ok(head)
    }

    /// Warns, as [`Take::open`] does, if the take had no footer.
    pub fn warn(&self, path: &Path) {
        if let Some(reason) = &self.stop {
            tracing::warn!(
                "{}: take has no footer (writer killed?); recovered its complete chunks, stopped at {reason}",
                path.display()
            );
        }
    }

    /// Raw reads of the suit.
    pub fn suit_reads(&self) -> u64 {
        self.take
            .devices
            .iter()
            .position(|d| d.name == SUIT_DEVICE)
            .and_then(|i| self.reads.get(i).copied())
            .unwrap_or(0)
    }
}

impl TakeVisitor for TakeHead {
    fn wants(&self, topic: Topic) -> bool {
        !matches!(
            topic,
            Topic::Raw | Topic::Solved | Topic::Truth | Topic::HandTruth | Topic::Events
        )
    }

    fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
        match m {
            TakeMessage::Skipped {
                topic: Topic::Solved,
                ..
            } => self.solved += 1,
            TakeMessage::Skipped {
                topic: Topic::Truth,
                ..
            } => self.truth += 1,
            TakeMessage::Skipped { .. } => {}
            TakeMessage::Raw { device, .. } => self.count_read(device),
            other => self.take.message(other)?,
        }
        Ok(())
    }
}

impl TakeHead {
    fn count_read(&mut self, device: usize) {
        if self.reads.len() <= device {
            self.reads.resize(device + 1, 0);
        }
        self.reads[device] += 1;
    }
}

/// Device reads handed to the driver one at a time (what the replay transport does with a whole list).
#[derive(Default)]
struct FeedTransport {
    data: Vec<u8>,
    offset: usize,
    rx_ns: Option<u64>,
    done: bool,
}

impl Transport for FeedTransport {
    fn read(&mut self, buf: &mut [u8], _timeout: Duration) -> Result<usize, TransportError> {
        if self.offset >= self.data.len() {
            return if self.done {
                Err(TransportError::Disconnected)
            } else {
                Ok(0)
            };
        }
        let rest = &self.data[self.offset..];
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        self.offset += n;
        Ok(n)
    }

    fn write(&mut self, _data: &[u8]) -> Result<(), TransportError> {
        Ok(())
    }

    fn rx_time_ns(&self) -> Option<u64> {
        self.rx_ns
    }
}

/// The suit of a take solved read by read, as the reads arrive: the same driver, pipeline and host clock as
/// [`pipeline::replay_chunks`], the same poses with the same host times, none kept.
pub struct SuitStream {
    driver: ExoDriver<FeedTransport>,
    pipe: SuitPipeline,
    clock: HostClock,
    last_rx: u64,
    /// Poses solved so far.
    pub poses: u64,
}

/// What a streamed replay ends with.
pub struct SuitSummary {
    pub poses: u64,
    pub descriptor: Option<Descriptor>,
    pub calibration: Option<Calibration>,
    pub skeleton: Option<mocap_solve::skeleton::Skeleton>,
    pub driver: mocap_drivers::DriverStats,
    /// The suit's clock on the host's at the end of the take (what [`pipeline::join_hands`] maps poses with).
    pub clock: HostClock,
}

impl SuitStream {
    /// A stream solving with `cfg`; its poses carry the body's world rotations only (the offline passes keep
    /// the local ones: see [`SolverConfig::all_world`]).
    pub fn new(cfg: SolverConfig) -> Self {
        SuitStream {
            driver: ExoDriver::new(FeedTransport::default(), DriverConfig::default()),
            pipe: SuitPipeline::new(SolverConfig {
                all_world: false,
                ..cfg
            }),
            clock: HostClock::default(),
            last_rx: 0,
            poses: 0,
        }
    }

    /// The suit's solver, once a descriptor arrived.
    pub fn solver(&self) -> Option<&mocap_solve::solver::Solver> {
        self.pipe.solver()
    }

    /// One recorded read of the suit; each pose it completes goes to `on_pose` with its host time.
    pub fn push(
        &mut self,
        rx_ns: u64,
        data: &[u8],
        on_pose: &mut dyn FnMut(&SolvedPose, u64) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let t = self.driver.transport_mut();
        t.data.clear();
        t.data.extend_from_slice(data);
        t.offset = 0;
        t.rx_ns = Some(rx_ns);
        while {
            let t = self.driver.transport_mut();
            t.offset < t.data.len()
        } {
            self.poll(on_pose)?;
        }
        Ok(())
    }

    /// One driver poll (see [`pipeline::replay_chunks`]); false once the reads are over.
    fn poll(
        &mut self,
        on_pose: &mut dyn FnMut(&SolvedPose, u64) -> anyhow::Result<()>,
    ) -> anyhow::Result<bool> {
        let SuitStream {
            driver,
            pipe,
            clock,
            last_rx,
            poses,
        } = self;
        let mut failed = Ok(());
        let r = driver.poll(Duration::from_millis(1), &mut |ev| {
            match ev {
                DriverEvent::Raw { rx_time_ns, .. } => *last_rx = rx_time_ns,
                DriverEvent::Sample { t_us, .. } => clock.observe(t_us, *last_rx),
                DriverEvent::Rebooted => clock.reset(),
                _ => {}
            }
            let mut pose = |p: &SolvedPose| {
                *poses += 1;
                if failed.is_ok() {
                    failed = on_pose(p, clock.host_ns(p.t_us).unwrap_or(*last_rx));
                }
            };
            pipe.on_event(&ev, &mut pose, &mut |_| {});
        });
        failed?;
        match r {
            Ok(()) => Ok(true),
            Err(mocap_drivers::exo1::DriverError::Transport(TransportError::Disconnected)) => {
                Ok(false)
            }
            Err(e) => Err(e).context("replaying the take"),
        }
    }

    /// The reads are over.
    pub fn finish(
        mut self,
        on_pose: &mut dyn FnMut(&SolvedPose, u64) -> anyhow::Result<()>,
    ) -> anyhow::Result<SuitSummary> {
        self.driver.transport_mut().done = true;
        while self.poll(on_pose)? {}
        Ok(SuitSummary {
            poses: self.poses,
            descriptor: self.pipe.descriptor().cloned(),
            calibration: self.pipe.solver().and_then(|s| s.calibration().cloned()),
            skeleton: self.pipe.solver().map(|s| s.skeleton().clone()),
            driver: *self.driver.stats(),
            clock: self.clock,
        })
    }
}

/// The suit's reads handed from the reading thread to the solving one, in batches: their bytes back to back,
/// and each read's host time and end in `bytes`.
#[derive(Default)]
struct Reads {
    bytes: Vec<u8>,
    ends: Vec<(u64, usize)>,
}

/// A batch is sent once it holds this many bytes.
const BATCH_BYTES: usize = 32 << 10;
/// Batches waiting for the solver: while that many wait, the reading thread waits (a bounded queue). Used
/// batches come back for reuse, so at most `BATCHES + 2` exist (two more than the queue: the one being
/// filled and the one being solved).
const BATCHES: usize = 4;

/// Streams the suit of the take at `path` through a [`SuitStream`] (`head`: the take read by
/// [`TakeHead::read`]), each pose to `on_pose`. The take is read, decompressed and parsed on a second thread
/// while this one solves: the suit's reads come in order through a bounded queue of batches ([`BATCHES`] of
/// [`BATCH_BYTES`]), so memory stays flat and the poses are the one-thread ones. A reading error comes after
/// the poses of every read before it (as in one thread); should solving fail, the reading stops at its next
/// batch and the solving error is returned.
pub fn stream_suit(
    path: &Path,
    head: &TakeHead,
    cfg: SolverConfig,
    on_pose: &mut dyn FnMut(&SolvedPose, u64) -> anyhow::Result<()>,
) -> anyhow::Result<SuitSummary> {
    struct Forward {
        suit: Option<usize>,
        batch: Reads,
        full: crossbeam_channel::Sender<Reads>,
        free: crossbeam_channel::Receiver<Reads>,
    }
    impl Forward {
        fn send(&mut self) -> anyhow::Result<()> {
            let next = self.free.try_recv().unwrap_or_default();
            let batch = std::mem::replace(&mut self.batch, next);
            self.full
                .send(batch)
                .map_err(|_| anyhow::anyhow!("the solver stopped"))
        }
    }
    impl TakeVisitor for Forward {
        fn wants(&self, topic: Topic) -> bool {
            topic == Topic::Raw
        }
        fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
            match m {
                TakeMessage::Device { index, name, .. } if name == SUIT_DEVICE => {
                    self.suit = Some(index)
                }
                TakeMessage::Raw {
                    device,
                    log_ns,
                    data,
                } if Some(device) == self.suit => {
                    self.batch.bytes.extend_from_slice(data);
                    self.batch.ends.push((log_ns, self.batch.bytes.len()));
                    if self.batch.bytes.len() >= BATCH_BYTES {
                        self.send()?;
                    }
                }
                _ => {}
            }
            Ok(())
        }
    }
    anyhow::ensure!(
        head.take.devices.iter().any(|d| d.name == SUIT_DEVICE),
        "the take has no device {SUIT_DEVICE:?}"
    );
    let mut stream = SuitStream::new(cfg);
    let bar = progress_bar(head.suit_reads(), "solving");
    let (full, batches) = crossbeam_channel::bounded::<Reads>(BATCHES);
    let (give_back, free) = crossbeam_channel::bounded::<Reads>(BATCHES + 2);
    let (solved, read) = std::thread::scope(|scope| {
        let reader = scope.spawn(move || {
            let mut fwd = Forward {
                suit: None,
                batch: Reads::default(),
                full,
                free,
            };
            crate::recording::visit_take(path, &mut fwd)?;
            if !fwd.batch.ends.is_empty() {
                fwd.send()?;
            }
            anyhow::Ok(())
        });
        let mut reads = 0u64;
        let mut solve = || -> anyhow::Result<()> {
            for mut batch in batches.iter() {
                let mut start = 0;
                for &(log_ns, end) in &batch.ends {
                    reads += 1;
                    if reads % 4096 == 0 {
                        bar.set_position(reads);
                    }
                    stream.push(log_ns, &batch.bytes[start..end], on_pose)?;
                    start = end;
                }
                batch.bytes.clear();
                batch.ends.clear();
                let _ = give_back.try_send(batch);
            }
            Ok(())
        };
        let solved = solve();
        // The reader, blocked on a full queue, sees it closed and stops.
        drop(batches);
        let read = match reader.join() {
            Ok(r) => r,
            Err(panic) => std::panic::resume_unwind(panic),
        };
        (solved, read)
    });
    solved?;
    read?;
    bar.finish_and_clear();
    stream.finish(on_pose)
}
