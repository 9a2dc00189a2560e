//! Live capture, the demo and device listing: `mocapd run`, `mocapd demo`, `mocapd devices` and `mocapd udev-rules`.
//!
//! [`capture`] is the live path: the calling thread polls an `ExoDriver`, feeds every event to the
//! [`SuitPipeline`] shared with replay, hands each pose to a sink and everything worth keeping to the
//! [`Recorder`] thread, and prints a status line every second. `run` captures a suit on a serial port and reopens
//! it when it is unplugged (keeping the calibration); `demo` plays a bundled recording through a suit emulator on
//! a pseudo-terminal and captures it exactly as `run` would.
//!
//! `run` finds the suit through [`SuitPorts`] (a path, a glob or `auto`) on every reopen and recognises it by its
//! IDENT serial: a reopened port's bytes wait until its descriptor says it is the take's suit; another suit is
//! reported and not recorded.
//!
//! With a live feed (`--web`), the capture loop also publishes raw sensor values per sample, a status snapshot
//! per interval and the skeleton, and polls the feed's control queue: `calibrate` re-takes the suit's zeros
//! from the next [`RECALIBRATE_HOLD_S`] seconds, `record/start` opens a take mid-stream in `--record-dir` (with the
//! suit's handshake reads and the calibration, so it replays), `record/stop` finishes it.
//!
//! **Invariant:** the capture thread never blocks on the recorder and does not allocate per sample (queue
//! messages are fixed-size; JSON only on the rare paths: descriptor, calibration, events, status lines).

mod calibrate;
mod devices;
mod gloves;
mod ports;
mod recorder;
mod status;

pub use calibrate::{calibrate, HOLD};
pub use devices::{driver_for, sysfs_usb, UsbIdent};
pub use gloves::{hardware_opener, GloveSpec, Opener, GLOVE_QUEUE, HAND_HISTORY};
pub use ports::{wildcard_match, SuitPorts, SUIT_USB_ID};
pub use recorder::{Recorder, FLUSH_EVERY, QUEUE_CAPACITY, RAW_CHUNK};

use crate::cli::RunArgs;
use crate::layout::descriptor_json;
use crate::pipeline::{apply_hand, GlovePipeline, HostClock, Note, SuitPipeline};
use crate::recording::{self, Take, TakeSummary, TakeWriter};
use crate::sinks::feed::{Control, DeviceStatus, LiveFeed, LiveStatus, SensorFrame, SinkStatus};
use crate::solver::{Calibration, SolvedPose, SolverConfig};
use anyhow::{bail, Context};
use gloves::{GloveMsg, GloveThreads, HandHistory};
use mocap_drivers::exo1::{
    encode, ChannelDesc, Descriptor, DriverConfig, DriverError, DriverEvent, DriverStats,
    EmulatorConfig, ExoDriver, Ident, Message, Sample, StreamDecoder, SuitEmulator, VecSource,
};
use mocap_drivers::{GloveInfo, Hand};
use mocap_drivers::{SerialTransport, Transport, TransportError};
use serde_json::json;
use status::{Counters, Status};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How long one driver poll waits for bytes.
pub const POLL_TIMEOUT: Duration = Duration::from_millis(20);
/// How often `run` tries to reopen a port whose device went away.
pub const REOPEN_EVERY: Duration = Duration::from_millis(250);
/// Baud rate asked of the port (ignored by USB CDC-ACM).
pub const BAUD: u32 = 921_600;
/// The recording `demo` plays by default, relative to the crate: a suit and two gloves.
pub const DEMO_TAKE: &str = "recordings/exo1-walk-gloves.mcap";
/// How long a (re)opened port may stay without a complete descriptor before `run` closes it and looks again (the
/// driver asks with HELLO every 500 ms meanwhile): a glob or `auto` may have matched a port that is no suit.
pub const IDENT_TIMEOUT: Duration = Duration::from_secs(3);
/// Raw bytes of a reconnected port held back until its IDENT says it is the take's suit.
pub const MAX_UNVERIFIED: usize = 1 << 20;
/// Where `demo` records by default (in the current folder).
pub const DEMO_RECORD: &str = "demo-take.mcap";
/// How long the performer holds the T-pose for a `calibrate` control action.
pub const RECALIBRATE_HOLD_S: f32 = 0.5;
/// Raw reads kept from a suit's connection (its handshake) for takes started mid-stream.
const MAX_HANDSHAKE_READS: usize = 256;

/// How to capture.
#[derive(Debug, Clone)]
pub struct CaptureOptions {
    /// Record the take here (refuses to overwrite).
    pub record: Option<PathBuf>,
    /// Stop after this many seconds.
    pub seconds: Option<f32>,
    pub solver: SolverConfig,
    /// No status lines or notices.
    pub quiet: bool,
    /// Device name in the take (`/device/<name>/raw`).
    pub device: String,
    /// Port label for the take and messages.
    pub port: String,
    pub status_interval: Duration,
    pub driver: DriverConfig,
    /// The gloves worn with the suit (their transports come with the capture call).
    pub gloves: Vec<GloveSpec>,
    /// Counters of the sinks fed by the capture's sink closure, for the status line.
    pub sink_stats: Vec<Arc<crate::sinks::SinkStats>>,
    /// The performer's name, written into the take's `/meta` as `performer_name`.
    pub performer: Option<String>,
    /// The live feed (status, raw sensor values, skeleton, control actions) for sinks that want it.
    pub feed: Option<Arc<LiveFeed>>,
    /// Where a `record/start` control action opens a take (default: the current folder).
    pub record_dir: Option<PathBuf>,
    /// Reopen as soon as `port`'s folder or USB says it may be back ([`crate::hotplug::PortWatcher`]), not only
    /// every [`REOPEN_EVERY`] (default on; off for the polling baseline).
    pub watch_port: bool,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions {
            record: None,
            seconds: None,
            solver: SolverConfig::default(),
            quiet: false,
            device: "exo".into(),
            port: String::new(),
            status_interval: Duration::from_secs(1),
            driver: DriverConfig::default(),
            gloves: Vec::new(),
            sink_stats: Vec::new(),
            performer: None,
            feed: None,
            record_dir: None,
            watch_port: true,
        }
    }
}

/// What a capture did.
#[derive(Debug, Clone)]
pub struct CaptureReport {
    pub samples: u64,
    pub poses: u64,
    pub decode_errors: u64,
    pub lost_samples: u64,
    /// Samples the driver could not use: before the descriptor was complete, a wrong channel count, or a
    /// repeated sequence number.
    pub discarded_samples: u64,
    /// Recorder messages dropped because its queue was full (or the take could not be written).
    pub recorder_drops: u64,
    pub reconnects: u64,
    pub calibration: Option<Calibration>,
    /// The take written, if recording.
    pub record: Option<TakeSummary>,
    pub elapsed: Duration,
    /// Per glove: device name and samples solved.
    pub gloves: Vec<(String, u64)>,
    /// Glove queue messages dropped because the capture thread fell behind.
    pub glove_drops: u64,
    /// Why the take could not be written, if it could not (the capture went on without it).
    pub record_error: Option<String>,
    /// Suits with another serial that answered on the port and were not recorded.
    pub other_suits: Vec<String>,
    /// Takes finished during the capture by a `record/stop` control action (the last one is `record`).
    pub takes: Vec<TakeSummary>,
}

impl CaptureReport {
    /// The take file written, if any.
    pub fn path(&self) -> Option<&Path> {
        self.record.as_ref().map(|r| r.path.as_path())
    }
}

/// Captures from `transport` until `opts.seconds` pass, `stop` is set or the transport disconnects.
pub fn capture<T: Transport>(
    transport: T,
    opts: &CaptureOptions,
    stop: &AtomicBool,
    sink: &mut dyn FnMut(&SolvedPose),
) -> anyhow::Result<CaptureReport> {
    capture_inner(transport, None, Vec::new(), opts, stop, sink)
}

/// As [`capture`] (or [`capture_reconnecting`] with `reopen`), with gloves: one opener per entry of
/// `opts.gloves`, each run on its own thread that reopens its glove when it goes away.
pub fn capture_with_gloves<T: Transport>(
    transport: T,
    reopen: Option<&mut dyn FnMut() -> Result<T, TransportError>>,
    openers: Vec<Opener>,
    opts: &CaptureOptions,
    stop: &'static AtomicBool,
    sink: &mut dyn FnMut(&SolvedPose),
) -> anyhow::Result<CaptureReport> {
    if openers.len() != opts.gloves.len() {
        bail!(
            "{} glove openers for {} gloves",
            openers.len(),
            opts.gloves.len()
        );
    }
    let hands = glove_hands(&opts.gloves)?;
    let gloves = opts
        .gloves
        .iter()
        .cloned()
        .zip(hands)
        .zip(openers)
        .map(|((s, h), o)| (s, h, o))
        .collect();
    capture_inner(transport, reopen, gloves, opts, stop, sink)
}

/// Which hand each glove is on: as given, else the first unclaimed of left, right.
pub fn glove_hands(specs: &[GloveSpec]) -> anyhow::Result<Vec<Hand>> {
    let mut taken: Vec<Hand> = specs.iter().filter_map(|s| s.hand).collect();
    let mut out = Vec::new();
    for s in specs {
        let h = match s.hand {
            Some(h) => h,
            None => {
                let h = [Hand::Left, Hand::Right]
                    .into_iter()
                    .find(|h| !taken.contains(h))
                    .context("more than two gloves")?;
                taken.push(h);
                h
            }
        };
        out.push(h);
    }
    for h in [Hand::Left, Hand::Right] {
        if out.iter().filter(|x| **x == h).count() > 1 {
            bail!("two gloves on the {h} hand");
        }
    }
    Ok(out)
}

/// As [`capture`], but a disconnect is not the end: `reopen` is tried every [`REOPEN_EVERY`] until the device
/// is back (same pipeline, so the calibration is kept) or the run ends.
pub fn capture_reconnecting<T: Transport>(
    transport: T,
    reopen: &mut dyn FnMut() -> Result<T, TransportError>,
    opts: &CaptureOptions,
    stop: &AtomicBool,
    sink: &mut dyn FnMut(&SolvedPose),
) -> anyhow::Result<CaptureReport> {
    capture_inner(transport, Some(reopen), Vec::new(), opts, stop, sink)
}

/// Host clock, ns since the UNIX epoch.
pub(crate) fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Driver counters summed over the drivers of one capture (one per connection).
#[derive(Debug, Clone, Copy, Default)]
struct Totals {
    samples: u64,
    decode_errors: u64,
    lost: u64,
    discarded: u64,
}

impl Totals {
    fn with(self, d: Option<&DriverStats>) -> Totals {
        let Some(d) = d else { return self };
        Totals {
            samples: self.samples + d.samples,
            decode_errors: self.decode_errors + d.decode.errors,
            lost: self.lost + d.lost_samples,
            discarded: self.discarded + d.no_descriptor + d.bad_n + d.duplicates,
        }
    }
}

/// The capture thread's state besides the driver.
struct Session<'a> {
    opts: &'a CaptureOptions,
    pipe: SuitPipeline,
    rec: Option<Recorder>,
    status: Status,
    sink: &'a mut dyn FnMut(&SolvedPose),
    /// Receive time of the current read.
    rx_ns: u64,
    poses: u64,
    skeleton_sent: bool,
    calibration: Option<Calibration>,
    gloves: Vec<LiveGlove>,
    /// The humanoid template, for the finger bones' parents.
    hand_skel: crate::skeleton::Skeleton,
    /// The suit's clock on the host's, from sample receive times (joins gloves to poses).
    clock: HostClock,
    /// The serial of the take's suit, from its first IDENT.
    serial: Option<String>,
    /// A reconnected port whose IDENT has not come yet: its raw reads wait here (the reconnect path only).
    unverified: Option<Vec<(u64, Vec<u8>)>>,
    /// A port answered with another suit's IDENT: close it.
    foreign: Option<String>,
    /// The current connection gave the take's suit's descriptor.
    identified: bool,
    other_suits: Vec<String>,
    feed: Option<Arc<LiveFeed>>,
    /// The suit's reads from connection until its descriptor was complete, with receive times: written first
    /// into a take started mid-stream, so it replays.
    handshake: Vec<(u64, Vec<u8>)>,
    handshake_done: bool,
    /// The suit's latest STATUS.
    suit_status: Option<mocap_drivers::exo1::Status>,
    /// What the last control action did.
    message: String,
    /// The take being written.
    recording: Option<PathBuf>,
    takes: Vec<TakeSummary>,
    /// Glove samples at the last status publication (for their rates).
    glove_counts: Vec<u64>,
}

/// One glove in a live capture.
struct LiveGlove {
    spec: GloveSpec,
    hand: Hand,
    pipe: GlovePipeline,
    history: HandHistory,
    /// Index of its device in the take.
    dev: u8,
    connected: bool,
    info: Option<GloveInfo>,
}

impl LiveGlove {
    fn name(&self) -> String {
        format!("glove-{}", self.hand)
    }

    /// What its lines on stderr start with: the model and the hand (`cyberglove22 left`).
    fn label(&self) -> String {
        format!("{} {}", self.spec.model, self.hand)
    }

    /// The device as one readable line: sensors, rate, full scale and what it said about itself.
    fn summary(&self) -> String {
        let model = self.spec.model;
        let mut s = format!(
            "{} sensors, {} Hz, full scale {}",
            model.sensors(),
            model.nominal_rate_hz(),
            self.info
                .as_ref()
                .map_or(self.spec.full_scale, |i| i.full_scale)
        );
        if let Some(i) = &self.info {
            if let Some(serial) = &i.serial {
                s += &format!(", serial {serial}");
            }
            if let Some(v) = &i.version {
                s += &format!(", version {v}");
            }
        }
        s + &format!(", on {}", self.spec.path)
    }

    fn descriptor(&self) -> serde_json::Value {
        json!({
            "model": self.spec.model.as_str(),
            "hand": self.hand.as_str(),
            "port": self.spec.path,
            "full_scale": self.info.as_ref().map_or(self.spec.full_scale, |i| i.full_scale),
            "serial": self.info.as_ref().and_then(|i| i.serial.clone()),
            "version": self.info.as_ref().and_then(|i| i.version.clone()),
            "rate_hz": self.spec.model.nominal_rate_hz(),
            "sensors": self.spec.model.sensor_names(),
        })
    }

    fn state(&self) -> &'static str {
        match (self.connected, self.pipe.calibration().is_some()) {
            (false, _) => "disconnected",
            (true, true) => "calibrated",
            (true, false) => "calibrating (open hand, fist, spread)",
        }
    }
}

impl Session<'_> {
    fn say(&self, text: std::fmt::Arguments<'_>) {
        self.say_as(&self.opts.device, text);
    }

    /// A line about one device, named by `who` (the suit's device name, a glove's model and hand).
    fn say_as(&self, who: &str, text: std::fmt::Arguments<'_>) {
        if !self.opts.quiet {
            eprintln!("{who}: {text}");
        }
    }

    fn event(&mut self, kind: &str) {
        if let Some(r) = &mut self.rec {
            r.event(wall_ns(), kind);
        }
    }

    /// A new connection: hold its bytes back until its IDENT names the take's suit.
    fn verify_next(&mut self) {
        if self.serial.is_some() {
            self.unverified = Some(Vec::new());
        }
    }

    fn flush_unverified(&mut self) {
        if let (Some(held), Some(r)) = (self.unverified.take(), self.rec.as_mut()) {
            for (t, b) in held {
                r.raw(t, &b);
            }
        }
    }

    fn on_event(&mut self, ev: &DriverEvent<'_>) {
        if self.foreign.is_some() {
            return;
        }
        match ev {
            DriverEvent::Raw { bytes, rx_time_ns } => {
                self.rx_ns = *rx_time_ns;
                if let Some(held) = &mut self.unverified {
                    held.push((*rx_time_ns, bytes.to_vec()));
                    if held.iter().map(|(_, b)| b.len()).sum::<usize>() > MAX_UNVERIFIED {
                        // Nothing identified the suit for a long while: keep its bytes after all.
                        self.flush_unverified();
                    }
                } else if let Some(r) = &mut self.rec {
                    r.raw(*rx_time_ns, bytes);
                }
                // Only until the descriptor is complete (the rare connection path).
                if !self.handshake_done && self.handshake.len() < MAX_HANDSHAKE_READS {
                    self.handshake.push((*rx_time_ns, bytes.to_vec()));
                }
            }
            DriverEvent::Descriptor(d)
                if self
                    .serial
                    .as_deref()
                    .is_some_and(|s| s != d.ident.serial_str()) =>
            {
                // Another suit on the port: not this take's; report it and close the port.
                let other = d.ident.serial_str().to_string();
                self.unverified = None;
                self.foreign = Some(other);
                return;
            }
            DriverEvent::Sample {
                t_us, seq, sample, ..
            } => {
                self.status.on_sample(self.rx_ns, *t_us);
                self.clock.observe(*t_us, self.rx_ns);
                if let Some(f) = &self.feed {
                    f.publish_sensors(&SensorFrame::new(
                        0,
                        *seq,
                        *t_us,
                        self.rx_ns,
                        sample.words(),
                        sample.quat,
                        sample.feet,
                    ));
                }
            }
            DriverEvent::Status(st) => self.suit_status = Some(**st),
            DriverEvent::ClockOffset { offset_us, .. } => self.status.set_offset(*offset_us),
            DriverEvent::Descriptor(d) => {
                self.serial = Some(d.ident.serial_str().to_string());
                self.identified = true;
                self.flush_unverified();
                self.handshake_done = true;
                if let Some(r) = &mut self.rec {
                    r.descriptor(self.rx_ns, descriptor_json(d));
                }
                let id = &d.ident;
                self.say(format_args!(
                    "suit {} (firmware {}.{}), {} channels, {} Hz",
                    id.serial_str(),
                    id.fw_major,
                    id.fw_minor,
                    d.channels.len(),
                    id.rate_hz
                ));
            }
            DriverEvent::Log(text) => self.say(format_args!("suit log: {text}")),
            DriverEvent::Rebooted => {
                self.clock.reset();
                // A new suit clock: latency waits for the next PING's offset.
                self.status.clear_offset();
                self.event("rebooted");
                self.say(format_args!("the suit rebooted; calibration kept"));
            }
            _ => {}
        }
        let Session {
            pipe,
            rec,
            status,
            sink,
            poses,
            rx_ns,
            gloves,
            hand_skel,
            clock,
            ..
        } = self;
        let (mut calibrated, mut described) = (false, false);
        pipe.on_event(
            ev,
            &mut |p| {
                *poses += 1;
                let host = clock.host_ns(p.t_us);
                let mut p = *p;
                for g in gloves.iter() {
                    if let Some(h) = g.history.at(host) {
                        apply_hand(&mut p, hand_skel, g.hand, &h.angles);
                    }
                }
                if let Some(r) = rec.as_mut() {
                    r.pose(host.or(status.host_ns(p.t_us)).unwrap_or(*rx_ns), &p);
                }
                sink(&p);
            },
            &mut |note| match note {
                Note::Calibrated(_) => calibrated = true,
                Note::Descriptor(_) => described = true,
                Note::Rebooted => {}
            },
        );
        if calibrated || described {
            self.note_calibration();
        }
    }

    /// Records a calibration the solver did not have before (from the T-pose hold, or a stored one that applies
    /// to this suit), and the skeleton once per take.
    fn note_calibration(&mut self) {
        let Some(solver) = self.pipe.solver() else {
            return;
        };
        let Some(c) = solver.calibration() else {
            return;
        };
        let mut c = c.clone();
        c.gloves = self
            .gloves
            .iter()
            .filter_map(|g| g.pipe.calibration().cloned())
            .collect();
        if self.calibration.as_ref() == Some(&c) {
            return;
        }
        if let Some(f) = &self.feed {
            f.set_skeleton(solver.skeleton());
        }
        if let Some(r) = &mut self.rec {
            r.json(recording::TOPIC_CALIBRATION, self.rx_ns, c.to_json());
            if !self.skeleton_sent {
                r.json(
                    recording::TOPIC_SKELETON,
                    self.rx_ns,
                    crate::skeleton_json(solver.skeleton()),
                );
                self.skeleton_sent = true;
            }
        }
        let body_new = self
            .calibration
            .as_ref()
            .is_none_or(|old| old.zeros != c.zeros || old.source != c.source);
        if !self.opts.quiet && body_new {
            eprintln!(
                "{}: calibrated ({}, {} samples)",
                self.opts.device, c.source, c.samples
            );
        }
        self.calibration = Some(c);
    }

    /// Takes everything the glove threads queued: raw reads to the recorder, samples through each glove's
    /// pipeline into its hand history.
    fn drain_gloves(&mut self, rx: &crossbeam_channel::Receiver<GloveMsg>) {
        while let Ok(m) = rx.try_recv() {
            match m {
                GloveMsg::Raw {
                    glove,
                    rx_ns,
                    len,
                    bytes,
                } => {
                    if let (Some(r), Some(g)) = (&mut self.rec, self.gloves.get(glove as usize)) {
                        r.raw_on(g.dev, rx_ns, &bytes[..len as usize]);
                    }
                }
                GloveMsg::Sample {
                    glove,
                    rx_ns,
                    sample,
                } => {
                    let Some(g) = self.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    if let Some(f) = &self.feed {
                        f.publish_sensors(&SensorFrame::new(
                            g.dev,
                            g.pipe.samples,
                            0,
                            rx_ns,
                            sample.values(),
                            None,
                            None,
                        ));
                    }
                    let history = &mut g.history;
                    let done = g.pipe.on_sample(rx_ns, &sample, &mut |h| history.push(*h));
                    if done {
                        let (label, src, warn) = {
                            let c = g.pipe.calibration().expect("just calibrated");
                            (g.label(), c.source.clone(), c.warnings.join("; "))
                        };
                        self.say_as(
                            &label,
                            format_args!(
                                "calibrated ({src}){}",
                                if warn.is_empty() {
                                    String::new()
                                } else {
                                    format!(": {warn}")
                                }
                            ),
                        );
                        self.note_calibration();
                    }
                }
                GloveMsg::Info { glove, info } => {
                    let Some(g) = self.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    g.info = Some(info);
                    let (dev, desc, label, summary) =
                        (g.dev, g.descriptor(), g.label(), g.summary());
                    if let Some(r) = &mut self.rec {
                        r.descriptor_on(dev, wall_ns(), desc);
                    }
                    self.say_as(&label, format_args!("{summary}"));
                }
                GloveMsg::Connected { glove } => {
                    let Some(g) = self.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    g.connected = true;
                    let (label, text) = (g.label(), format!("connected on {}", g.spec.path));
                    let kind = format!("{} connected", g.name());
                    self.say_as(&label, format_args!("{text}"));
                    self.event(&kind);
                }
                GloveMsg::Disconnected { glove, why } => {
                    let Some(g) = self.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    let was = std::mem::replace(&mut g.connected, false);
                    let (name, label) = (g.name(), g.label());
                    self.say_as(
                        &label,
                        format_args!("{why}; retrying every {} ms", REOPEN_EVERY.as_millis()),
                    );
                    if was {
                        self.event(&format!("{name} disconnected"));
                    }
                }
            }
        }
    }

    /// Does what a sink asked (the rare control path: allocation and file work are fine here).
    fn control(&mut self, c: Control) {
        self.message = match c {
            Control::Calibrate => {
                if self.pipe.recalibrate(RECALIBRATE_HOLD_S) {
                    self.event("recalibrate");
                    format!("calibrating: hold the T-pose for {RECALIBRATE_HOLD_S} s")
                } else {
                    "no calibrated suit yet (its first T-pose hold calibrates it)".into()
                }
            }
            Control::StartRecording => match &self.recording {
                Some(p) => format!("already recording {}", p.display()),
                None => match self.start_take() {
                    Ok(p) => {
                        let m = format!("recording {}", p.display());
                        self.recording = Some(p);
                        m
                    }
                    Err(e) => format!("cannot start recording: {e:#}"),
                },
            },
            Control::StopRecording => match self.rec.take() {
                None => "not recording".into(),
                Some(r) => {
                    self.recording = None;
                    match r.finish() {
                        Ok(t) => {
                            let m = format!("wrote {} ({} messages)", t.path.display(), t.messages);
                            self.takes.push(t);
                            m
                        }
                        Err(e) => format!("finishing the take failed: {e:#}"),
                    }
                }
            },
        };
        self.say(format_args!("{}: {}", c.as_str(), self.message));
    }

    /// Opens `take-YYYYMMDD-HHMMSS.mcap` (UTC) in the recording folder mid-stream: the suit's handshake reads
    /// first (original receive times), its descriptor, the gloves' descriptors, the current calibration and
    /// skeleton, so the take replays without a T-pose hold.
    fn start_take(&mut self) -> anyhow::Result<PathBuf> {
        let path = new_take_in(self.opts.record_dir.as_deref().unwrap_or(Path::new(".")))?;
        let mut r = open_recorder(&path, self.opts, &self.gloves, true)?;
        for (t, bytes) in &self.handshake {
            r.raw(*t, bytes);
        }
        if let Some(d) = self.pipe.descriptor() {
            r.descriptor(self.rx_ns, descriptor_json(d));
        }
        self.rec = Some(r);
        self.skeleton_sent = false;
        self.calibration = None;
        self.note_calibration();
        Ok(path)
    }

    /// The status snapshot for the live feed.
    fn live_status(&mut self, connected: bool, c: &Counters, t: &Totals) -> LiveStatus {
        let iv = self.status.figures;
        let suit_state = match self.pipe.solver() {
            _ if !connected => "disconnected",
            None => "waiting for the suit",
            Some(s) if s.is_recalibrating() => "recalibrating (T-pose)",
            Some(s) if s.is_calibrated() => "calibrated",
            Some(_) => "calibrating (T-pose)",
        };
        let mut devices = vec![DeviceStatus {
            name: self.opts.device.clone(),
            kind: "exo1".into(),
            connected,
            state: suit_state.into(),
            rate_hz: iv.rate_hz,
            samples: t.samples,
            lost: t.lost,
            decode_errors: t.decode_errors,
            battery_mv: self.suit_status.map(|s| s.battery_mv),
            temperature_c: self.suit_status.map(|s| f32::from(s.temp_c10) / 10.0),
            device_dropped: self.suit_status.map(|s| s.dropped),
            latency_p50_ms: iv.latency_p50_ms,
            latency_max_ms: iv.latency_max_ms,
        }];
        self.glove_counts.resize(self.gloves.len(), 0);
        // Over the same interval as the suit's rate (its real length, not the nominal one).
        let dt = iv.dt_s.max(1e-6);
        for (g, last) in self.gloves.iter().zip(self.glove_counts.iter_mut()) {
            let n = g.pipe.samples;
            devices.push(DeviceStatus {
                name: g.name(),
                kind: g.spec.model.as_str().into(),
                connected: g.connected,
                state: g.state().into(),
                rate_hz: n.saturating_sub(*last) as f64 / dt,
                samples: n,
                ..DeviceStatus::default()
            });
            *last = n;
        }
        LiveStatus {
            elapsed_s: iv.elapsed_s,
            poses: c.poses,
            devices,
            sinks: self
                .opts
                .sink_stats
                .iter()
                .map(|s| SinkStatus::from(s.as_ref()))
                .collect(),
            recording: self.recording.as_ref().map(|p| p.display().to_string()),
            recorder_drops: c.recorder_drops,
            record_dir: self
                .opts
                .record_dir
                .as_ref()
                .map_or_else(|| ".".into(), |p| p.display().to_string()),
            last_take: self.takes.last().map(|t| t.path.display().to_string()),
            calibration: self.calibration.as_ref().map(|c| c.source.clone()),
            message: self.message.clone(),
            performer: self.opts.performer.clone(),
        }
    }

    fn state(&self, connected: bool) -> String {
        let suit = match self.pipe.solver() {
            _ if !connected => "disconnected",
            None => "waiting for the suit",
            Some(s) if s.is_calibrated() => "calibrated",
            Some(_) => "calibrating (T-pose)",
        };
        let mut s = suit.to_string();
        for g in &self.gloves {
            s += &format!(
                " | {} {} ({} samples)",
                g.label(),
                g.state(),
                g.pipe.samples
            );
        }
        s
    }
}

fn send_stop<T: Transport>(d: &mut ExoDriver<T>) {
    let mut buf = [0u8; 16];
    if let Ok(n) = encode(&Message::Stop, &mut buf) {
        let _ = d.transport_mut().write(&buf[..n]);
    }
}

fn capture_inner<T: Transport>(
    transport: T,
    mut reopen: Option<&mut dyn FnMut() -> Result<T, TransportError>>,
    glove_openers: Vec<(GloveSpec, Hand, Opener)>,
    opts: &CaptureOptions,
    stop: &AtomicBool,
    sink: &mut dyn FnMut(&SolvedPose),
) -> anyhow::Result<CaptureReport> {
    let start = Instant::now();
    let deadline = opts
        .seconds
        .filter(|s| s.is_finite() && *s >= 0.0)
        .map(|s| start + Duration::from_secs_f32(s));
    let stored_gloves = opts.solver.gloves.clone();
    let live_gloves: Vec<LiveGlove> = glove_openers
        .iter()
        .enumerate()
        .map(|(i, (spec, hand, _))| {
            let stored = stored_gloves
                .iter()
                .find(|c| c.hand_side() == Some(*hand) && c.glove_model() == Some(spec.model))
                .cloned()
                .map(|mut c| {
                    c.source = "stored".into();
                    c
                });
            LiveGlove {
                spec: spec.clone(),
                hand: *hand,
                pipe: GlovePipeline::new(
                    spec.model,
                    *hand,
                    spec.full_scale,
                    stored,
                    opts.solver.hold_s,
                ),
                history: HandHistory::new(),
                dev: (i + 1) as u8,
                connected: false,
                info: None,
            }
        })
        .collect();
    let rec = match &opts.record {
        Some(path) => Some(open_recorder(path, opts, &live_gloves, false)?),
        None => None,
    };
    if let Some(f) = &opts.feed {
        let mut names = vec![opts.device.clone()];
        names.extend(live_gloves.iter().map(LiveGlove::name));
        f.set_devices(names);
    }
    let mut s = Session {
        opts,
        pipe: SuitPipeline::new(opts.solver.clone()),
        rec,
        status: Status::new(opts.status_interval),
        sink,
        rx_ns: 0,
        poses: 0,
        skeleton_sent: false,
        calibration: None,
        gloves: live_gloves,
        hand_skel: crate::humanoid::skeleton(&crate::humanoid::Proportions::for_height(1.75)),
        clock: HostClock::default(),
        serial: None,
        unverified: None,
        foreign: None,
        identified: false,
        other_suits: Vec::new(),
        feed: opts.feed.clone(),
        handshake: Vec::new(),
        handshake_done: false,
        suit_status: None,
        message: String::new(),
        recording: opts.record.clone(),
        takes: Vec::new(),
        glove_counts: Vec::new(),
    };
    // The glove threads stop with the capture (their own flag) or with Ctrl-C.
    let glove_threads = if glove_openers.is_empty() {
        None
    } else {
        Some(GloveThreads::spawn(glove_openers, interrupt_flag())?)
    };
    let mut driver = Some(ExoDriver::new(transport, opts.driver));
    let mut done = Totals::default();
    let mut reconnects = 0u64;
    let mut last_try = Instant::now();
    let mut last_error = String::new();
    let mut record_failed = false;
    let mut connected_at = Instant::now();
    let port_watch = match reopen.is_some() && opts.watch_port {
        true => crate::hotplug::PortWatcher::for_port(&opts.port),
        false => crate::hotplug::PortWatcher::polling(),
    };
    loop {
        let now = Instant::now();
        if stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| now >= d) {
            break;
        }
        if record_failed && s.rec.as_ref().is_some_and(|r| r.failure().is_none()) {
            // A take started since (from the page) is being written.
            record_failed = false;
        }
        if !record_failed {
            if let Some(e) = s.rec.as_ref().and_then(|r| r.failure()) {
                // Once, not per sample: the capture goes on; the status line counts what is not written.
                record_failed = true;
                eprintln!(
                    "{}: error: recording stopped: {e}; capture goes on without it (what reached the disk is kept)",
                    opts.device
                );
            }
        }
        if let Some(f) = &opts.feed {
            while let Some(c) = f.next_control() {
                s.control(c);
            }
        }
        if (!opts.quiet || opts.feed.is_some()) && s.status.due(now) {
            let t = done.with(driver.as_ref().map(|d| d.stats()));
            let c = Counters {
                samples: t.samples,
                poses: s.poses,
                decode_errors: t.decode_errors,
                lost: t.lost,
                recorder_drops: s.rec.as_ref().map_or(0, |r| r.dropped()),
            };
            let mut state = s.state(driver.is_some());
            if record_failed {
                state += " | NOT RECORDING";
            }
            for st in &opts.sink_stats {
                state += &format!(" | {}", st.summary());
            }
            let line = s.status.line(now, &c, &state);
            if !opts.quiet {
                eprintln!("{line}");
            }
            if let Some(f) = opts.feed.clone() {
                f.set_status(s.live_status(driver.is_some(), &c, &t));
            }
        }
        let Some(d) = driver.as_mut() else {
            // Disconnected and reconnecting: try the port again every REOPEN_EVERY, or at once when hot-plug says
            // it may be back.
            let Some(reopen) = reopen.as_mut() else { break };
            if now.saturating_duration_since(last_try) < REOPEN_EVERY
                && !port_watch
                    .wait_for_change(
                        POLL_TIMEOUT.min(REOPEN_EVERY - now.saturating_duration_since(last_try)),
                    )
                    .is_arrival()
            {
                continue;
            }
            last_try = now;
            if let Ok(t) = reopen() {
                driver = Some(ExoDriver::new(t, opts.driver));
                reconnects += 1;
                // A new connection has its own handshake.
                s.handshake.clear();
                s.handshake_done = false;
                // A new connection is a new clock: keep the calibration, forget the timeline.
                s.pipe
                    .on_event(&DriverEvent::Rebooted, &mut |_| {}, &mut |_| {});
                s.clock.reset();
                s.status.clear_offset();
                s.event("reconnected");
                s.verify_next();
                s.identified = false;
                connected_at = now;
                s.say(format_args!("{} is back", opts.port));
            }
            continue;
        };
        if let Some(g) = &glove_threads {
            s.drain_gloves(&g.rx);
        }
        if reopen.is_some()
            && !s.identified
            && now.saturating_duration_since(connected_at) >= IDENT_TIMEOUT
        {
            // No descriptor from this port: not (or no longer) a suit that answers; look again.
            done = done.with(Some(d.stats()));
            driver = None;
            // Not shown to be another suit: its bytes stay in the take.
            s.flush_unverified();
            let text = format!(
                "{}: no IDENT within {} s; closed, looking again",
                opts.port,
                IDENT_TIMEOUT.as_secs()
            );
            if text != last_error {
                s.say(format_args!("{text}"));
                last_error = text;
            }
            s.event("no answer");
            last_try = now;
            continue;
        }
        let polled = d.poll(POLL_TIMEOUT, &mut |ev| s.on_event(&ev));
        if let Some(other) = s.foreign.take() {
            // Not the take's suit: leave it stopped, close the port (its bytes are not recorded) and look again.
            // Its counters are not the take's.
            send_stop(d);
            driver = None;
            let expected = s.serial.clone().unwrap_or_default();
            if !s.other_suits.contains(&other) {
                eprintln!(
                    "{}: the suit on {} is {other}, not {expected}: not recorded; still looking for {expected}",
                    opts.device, opts.port
                );
                if let Some(r) = &mut s.rec {
                    r.json(
                        recording::TOPIC_EVENTS,
                        wall_ns(),
                        json!({ "kind": "other suit", "serial": other, "expected": expected }),
                    );
                }
                s.other_suits.push(other);
            }
            // Opening another suit's port was no reconnect.
            reconnects = reconnects.saturating_sub(1);
            last_try = now;
            if reopen.is_none() {
                break;
            }
            continue;
        }
        match polled {
            Ok(()) => {}
            Err(DriverError::Transport(TransportError::Disconnected)) => {
                done = done.with(Some(d.stats()));
                driver = None;
                s.flush_unverified();
                s.event("disconnected");
                if reopen.is_none() {
                    break;
                }
                s.say(format_args!(
                    "{} disconnected; reopening every {} ms (calibration kept)",
                    opts.port,
                    REOPEN_EVERY.as_millis()
                ));
                last_try = now;
            }
            Err(e) => {
                // Reported once per kind of failure; the driver keeps going (a rejected START waits for IDENT).
                let text = format!("{:#}", anyhow::Error::from(e));
                if text != last_error {
                    s.say(format_args!("{text}"));
                    last_error = text;
                }
                std::thread::sleep(POLL_TIMEOUT);
            }
        }
    }
    if let Some(d) = driver.as_mut() {
        send_stop(d);
    }
    let mut glove_drops = 0;
    if let Some(g) = glove_threads {
        s.drain_gloves(&g.rx);
        glove_drops = g.drops.load(Ordering::Relaxed);
        g.stop();
    }
    let glove_report: Vec<(String, u64)> =
        s.gloves.iter().map(|g| (g.name(), g.pipe.solved)).collect();
    let t = done.with(driver.as_ref().map(|d| d.stats()));
    let recorder_drops = s.rec.as_ref().map_or(0, |r| r.dropped());
    let mut record_error = None;
    let record = match s.rec.take() {
        Some(r) => match r.finish() {
            Ok(t) => Some(t),
            Err(e) => {
                record_error = Some(format!("{e:#}"));
                None
            }
        },
        None => None,
    };
    let mut takes = std::mem::take(&mut s.takes);
    let record = record.or_else(|| takes.last().cloned());
    if let Some(r) = &record {
        if takes.last() != Some(r) {
            takes.push(r.clone());
        }
    }
    Ok(CaptureReport {
        samples: t.samples,
        poses: s.poses,
        decode_errors: t.decode_errors,
        lost_samples: t.lost,
        discarded_samples: t.discarded,
        recorder_drops,
        reconnects,
        calibration: s.calibration,
        record,
        elapsed: start.elapsed(),
        gloves: glove_report,
        glove_drops,
        record_error,
        other_suits: s.other_suits,
        takes,
    })
}

/// A recorder for a take of this capture's devices: the suit, then each glove (with its descriptor), and `/meta`.
fn open_recorder(
    path: &Path,
    opts: &CaptureOptions,
    gloves: &[LiveGlove],
    mid_stream: bool,
) -> anyhow::Result<Recorder> {
    let names: Vec<String> = gloves.iter().map(LiveGlove::name).collect();
    let mut devices = vec![(opts.device.as_str(), "exo1", opts.port.as_str())];
    for (g, n) in gloves.iter().zip(&names) {
        devices.push((n.as_str(), g.spec.model.as_str(), g.spec.path.as_str()));
    }
    let mut r = Recorder::spawn_devices(TakeWriter::create(path)?, &devices)?;
    for g in gloves {
        r.descriptor_on(g.dev, wall_ns(), g.descriptor());
    }
    r.json(
        recording::TOPIC_META,
        wall_ns(),
        json!({ "kind": "live", "device": opts.device, "port": opts.port, "performer_name": opts.performer, "mocapd": env!("CARGO_PKG_VERSION"), "mid_stream": mid_stream }),
    );
    Ok(r)
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// The flag Ctrl-C sets (a second Ctrl-C exits at once).
pub(crate) fn interrupt_flag() -> &'static AtomicBool {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let r = ctrlc::set_handler(|| {
            if INTERRUPTED.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        });
        if let Err(e) = r {
            eprintln!("warning: Ctrl-C will not stop the capture cleanly: {e}");
        }
    });
    &INTERRUPTED
}

fn print_report(r: &CaptureReport) {
    eprintln!(
        "captured {:.1} s: {} samples, {} poses, decode errors {}, lost samples {}, discarded samples {}, recorder drops {}, reconnects {}, calibration: {}",
        r.elapsed.as_secs_f64(),
        r.samples,
        r.poses,
        r.decode_errors,
        r.lost_samples,
        r.discarded_samples,
        r.recorder_drops,
        r.reconnects,
        r.calibration.as_ref().map_or("none", |c| c.source.as_str())
    );
    for (name, n) in &r.gloves {
        eprintln!("{name}: {n} samples solved");
    }
    if r.glove_drops > 0 {
        eprintln!("glove queue drops: {}", r.glove_drops);
    }
    if let Some(t) = &r.record {
        eprintln!(
            "wrote {} ({} messages, {} bytes)",
            t.path.display(),
            t.messages,
            t.bytes
        );
    }
    if !r.other_suits.is_empty() {
        eprintln!(
            "other suits seen and not recorded: {}",
            r.other_suits.join(", ")
        );
    }
}

/// The end of `run` and `demo`: a take that could not be written fails the command (after the capture ran to its
/// end), naming what is left of it.
fn check_recorded(r: &CaptureReport, path: Option<&Path>) -> anyhow::Result<()> {
    match (&r.record_error, path) {
        (Some(e), Some(p)) => bail!(
            "the take {} is incomplete: {e}; {} records were not written; `mocapd replay {}` reads what reached the disk",
            p.display(),
            r.recorder_drops,
            p.display()
        ),
        (Some(e), None) => bail!("the take is incomplete: {e}"),
        _ => Ok(()),
    }
}

/// `mocapd run`: live capture from the suit on `--exo`, reopening it when it is unplugged, until `--seconds` or
/// Ctrl-C.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let stored = crate::cli::load_calibration(args.calibration.as_deref())?;
    let mut live = args.retarget.live(
        stored.body.as_ref().map(|c| c.proportions),
        (args.seconds.unwrap_or(60.0).max(1.0) * 250.0) as usize,
        args.quiet,
    )?;
    let exo = crate::config::require_exo(args)?.to_owned();
    let record = match (&args.record, args.record_new) {
        (Some(p), _) => Some(p.clone()),
        (None, true) => Some(new_take_in(
            args.record_dir.as_deref().unwrap_or(Path::new(".")),
        )?),
        (None, false) => None,
    };
    let mut ports = SuitPorts::new(&exo);
    let (transport, first) = if args.wait_for_suit {
        crate::hotplug::wait_for_suit(&mut ports, BAUD, &exo, args.seconds, args.quiet)?
    } else {
        ports
            .open(BAUD)
            .with_context(|| format!("opening the suit ({})", exo))?
    };
    if ports.is_pattern() && !args.quiet {
        eprintln!("exo: {} matches {first}", exo);
    }
    let mut gloves = args.glove.clone();
    for g in &mut gloves {
        if g.model == mocap_drivers::GloveModel::OpenGloves {
            g.full_scale = args.glove_full_scale;
        }
    }
    let hands = glove_hands(&gloves)?;
    let openers: Vec<Opener> = gloves
        .iter()
        .zip(&hands)
        .map(|(g, h)| hardware_opener(g, *h))
        .collect();
    let opts = CaptureOptions {
        record,
        seconds: args.seconds,
        solver: SolverConfig {
            calibration: stored.body,
            gloves: stored.gloves,
            ..SolverConfig::default()
        },
        quiet: args.quiet,
        port: exo.clone(),
        gloves,
        performer: args.performer.clone(),
        ..CaptureOptions::default()
    };
    let sinks = start_sinks(&args.sinks)?;
    let opts = CaptureOptions {
        sink_stats: sinks.stats(),
        feed: sinks.feed(),
        record_dir: args.record_dir.clone(),
        ..opts
    };
    let stop = interrupt_flag();
    let mut reopen = reopen_suit(ports, args.quiet);
    let report = capture_with_gloves(
        transport,
        Some(&mut reopen),
        openers,
        &opts,
        stop,
        &mut |p| {
            sinks.push(p);
            if let Some(l) = live.as_mut() {
                l.push(p)
            }
        },
    )?;
    finish_sinks(sinks);
    print_report(&report);
    if let Some(l) = live {
        l.finish()?;
    }
    check_recorded(&report, args.record.as_deref())
}

/// `run`'s reopen: the next port `ports` matches that opens, or `Disconnected` while there is none (the capture loop
/// tries again every [`REOPEN_EVERY`]).
pub fn reopen_suit(
    mut ports: SuitPorts,
    quiet: bool,
) -> impl FnMut() -> Result<SerialTransport, TransportError> {
    move || match ports.open(BAUD) {
        Ok((t, path)) => {
            if !quiet && ports.is_pattern() {
                eprintln!("exo: opened {path}");
            }
            Ok(t)
        }
        Err(_) => Err(TransportError::Disconnected),
    }
}

/// The sinks `--vmc`, `--web` and friends ask for, running; a busy `--web` port is an error.
pub fn start_sinks(args: &crate::cli::SinkArgs) -> anyhow::Result<crate::sinks::Sinks> {
    start_sinks_inner(args, false)
}

/// As [`start_sinks`], but a busy `--web` port falls back to a free one on the same address (for `demo`).
pub fn start_sinks_with_fallback(
    args: &crate::cli::SinkArgs,
) -> anyhow::Result<crate::sinks::Sinks> {
    start_sinks_inner(args, true)
}

fn start_sinks_inner(
    args: &crate::cli::SinkArgs,
    fallback: bool,
) -> anyhow::Result<crate::sinks::Sinks> {
    use crate::sinks::{vmc, web, Sinks, SINK_QUEUE};
    let mut sinks = Sinks::new();
    if let Some(target) = &args.vmc {
        let cfg = vmc::VmcConfig::new(target, args.vmc_rate)?;
        eprintln!(
            "vmc: sending to {} at {} Hz (VSeeFace, VMC-compatible receivers)",
            cfg.target, cfg.rate_hz
        );
        eprintln!(
            "vmc: while nothing listens there, the status line says `no receiver` (the refused datagrams are still counted); capture is unaffected"
        );
        sinks.spawn(vmc::VmcSender::new(cfg)?, SINK_QUEUE)?;
    }
    if args.web_token.is_some() && args.web.is_none() {
        bail!("--web-token needs --web");
    }
    if let Some(listen) = &args.web {
        let cfg = web::WebConfig {
            fallback,
            ..web::WebConfig::new(listen, args.web_token.clone())
        };
        let feed = sinks.feed_or_new();
        let w = web::WebSink::start(&cfg, feed)?;
        eprintln!(
            "web: {} (the page; its buttons use the token in this URL)",
            w.url()
        );
        eprintln!(
            "web: Foxglove/Lichtblick: open connection > Foxglove WebSocket > {}",
            w.ws_url()
        );
        sinks.spawn(w, SINK_QUEUE)?;
    }
    if let Some(target) = &args.rokoko {
        let cfg = crate::sinks::rokoko::RokokoConfig::new(
            target,
            args.rokoko_rate,
            args.performer.as_deref(),
        )?;
        eprintln!(
            "rokoko: Rokoko Studio Live to {} at {} Hz, actor {:?} (Rokoko's Unreal/Unity/Blender plugins, Warudo)",
            cfg.target, cfg.rate_hz, cfg.actor
        );
        let feed = sinks.feed_or_new();
        let s = crate::sinks::rokoko::RokokoSender::new(cfg, Some(feed))?;
        sinks.spawn(s, SINK_QUEUE)?;
    }
    if let Some(target) = &args.vrchat {
        let cfg = crate::sinks::vrchat::VrchatConfig::new(target, args.vrchat_rate)?;
        eprintln!(
            "vrchat: OSC trackers to {} at {} Hz (VRChat: Action Menu > Options > OSC > Enabled)",
            cfg.target, cfg.rate_hz
        );
        let feed = sinks.feed_or_new();
        let s = crate::sinks::vrchat::VrchatSender::new(cfg, Some(feed))?;
        sinks.spawn(s, SINK_QUEUE)?;
    }
    Ok(sinks)
}

fn finish_sinks(sinks: crate::sinks::Sinks) {
    for st in sinks.stats() {
        eprintln!("{}", st.summary());
    }
    sinks.finish();
}

/// `mocapd calibrate`: the guided glove calibration, written to `out` as `{"gloves": [...]}`.
pub fn calibrate_cmd(
    specs: &[GloveSpec],
    full_scale: u16,
    step_timeout_s: f32,
    out: &Path,
) -> anyhow::Result<()> {
    let mut specs = specs.to_vec();
    for g in &mut specs {
        if g.model == mocap_drivers::GloveModel::OpenGloves {
            g.full_scale = full_scale;
        }
    }
    let hands = glove_hands(&specs)?;
    let openers = specs
        .iter()
        .zip(&hands)
        .map(|(g, h)| hardware_opener(g, *h))
        .collect();
    let cals = calibrate(
        &specs,
        &hands,
        openers,
        Duration::from_secs_f32(step_timeout_s.max(1.0)),
        interrupt_flag(),
        &mut |s| eprintln!("{s}"),
    )?;
    write_glove_calibration(&cals, out)?;
    for c in &cals {
        eprintln!(
            "{} {}: gains from {}{}",
            c.hand,
            c.model,
            c.gain_source.join(","),
            if c.warnings.is_empty() {
                String::new()
            } else {
                format!("; {}", c.warnings.join("; "))
            }
        );
    }
    eprintln!(
        "wrote {}; use it with --calibration {}",
        out.display(),
        out.display()
    );
    Ok(())
}

/// Writes glove calibrations as `--calibration` reads them.
pub fn write_glove_calibration(
    cals: &[crate::gloves::GloveCalibration],
    out: &Path,
) -> anyhow::Result<()> {
    let doc =
        json!({ "gloves": cals, "created_ns": wall_ns(), "mocapd": env!("CARGO_PKG_VERSION") });
    std::fs::write(out, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", out.display()))
}

/// The suit's side of a recorded session: the descriptor its IDENT and CHANNELs announce and its samples, decoded
/// from the raw reads of the device.
pub fn suit_session<'a>(
    reads: impl IntoIterator<Item = &'a [u8]>,
) -> anyhow::Result<(Descriptor, Vec<Sample>)> {
    let mut dec = StreamDecoder::new();
    let mut ident: Option<Ident> = None;
    let mut channels: Vec<Option<ChannelDesc>> = Vec::new();
    let mut samples = Vec::new();
    for bytes in reads {
        dec.push(bytes, |m| match m {
            Ok(Message::Ident(i)) => {
                if ident != Some(i) {
                    channels = vec![None; i.channels as usize];
                }
                ident = Some(i);
            }
            Ok(Message::Channel(c)) => {
                if let Some(slot) = channels.get_mut(c.index as usize) {
                    *slot = Some(c);
                }
            }
            Ok(Message::Sample(s)) => samples.push(s),
            _ => {}
        });
    }
    let ident = ident.context("the recording has no IDENT")?;
    let channels: Vec<ChannelDesc> = channels.into_iter().flatten().collect();
    if channels.len() != ident.channels as usize {
        bail!(
            "the recording describes {} of {} channels",
            channels.len(),
            ident.channels
        );
    }
    samples.retain(|s: &Sample| s.n as usize == channels.len());
    if samples.is_empty() {
        bail!("the recording has no samples");
    }
    Ok((Descriptor { ident, channels }, samples))
}

fn default_demo_take() -> anyhow::Result<PathBuf> {
    let bundled = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/")).join(DEMO_TAKE);
    [bundled, PathBuf::from(DEMO_TAKE)].into_iter().find(|p| p.is_file()).with_context(|| {
        format!("the bundled recording {DEMO_TAKE} is missing; give one with --take (e.g. from `mocapd synth MOTION.bvh --out walk.mcap`)")
    })
}

/// `mocapd demo`: a virtual suit on a pseudo-terminal plays a recording; the daemon captures it as `run` would.
pub fn demo(
    seconds: Option<f32>,
    record: Option<PathBuf>,
    record_dir: Option<PathBuf>,
    take: Option<PathBuf>,
    retarget: &crate::cli::LiveCharacterArgs,
    sink_args: &crate::cli::SinkArgs,
) -> anyhow::Result<()> {
    let take_path = match take {
        Some(p) => p,
        None => default_demo_take()?,
    };
    let recorded = Take::open(&take_path)?;
    let dev = recorded
        .devices
        .iter()
        .find(|d| d.name == "exo")
        .with_context(|| format!("{}: no device \"exo\"", take_path.display()))?;
    let (descriptor, samples) = suit_session(dev.raw.iter().map(|(_, b)| b.as_slice()))
        .with_context(|| format!("{}", take_path.display()))?;
    let virtual_gloves = crate::pipeline::glove_devices(&recorded)
        .into_iter()
        .map(|g| {
            let values = glove_session(&recorded, &g)?;
            let raw = recorded
                .devices
                .iter()
                .find(|d| d.name == g.device)
                .map(|d| d.raw.clone())
                .unwrap_or_default();
            Ok((g, values, raw))
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .with_context(|| format!("{}", take_path.display()))?;
    drop(recorded);
    let rate = descriptor.ident.rate_hz.max(1);
    let length_s = samples.len() as f32 / f32::from(rate);
    let record = match record {
        Some(p) => p,
        None => {
            let p = PathBuf::from(DEMO_RECORD);
            if p.is_file() {
                // The demo's own output from an earlier run.
                std::fs::remove_file(&p).with_context(|| format!("replacing {}", p.display()))?;
            }
            p
        }
    };
    let mut live = retarget.live(
        None,
        (seconds.unwrap_or(length_s) * f32::from(rate) * 1.05) as usize + 16,
        false,
    )?;
    let sinks = start_sinks_with_fallback(sink_args)?;
    let (host, suit) = serialport::TTYPort::pair().context("opening a pseudo-terminal pair")?;
    let port = serialport::SerialPort::name(&suit).unwrap_or_else(|| "pty".into());
    let how_long = match seconds {
        Some(s) => format!("{s:.1} s"),
        None => "until Ctrl-C".to_string(),
    };
    eprintln!(
        "demo: virtual suit {} on {port} plays {} ({:.1} s at {rate} Hz) in a loop (each restart is a suit reboot: \
         a new timeline in the take); capturing {how_long} into {}",
        descriptor.ident.serial_str(),
        take_path.display(),
        length_s,
        record.display()
    );
    let emu_stop = Arc::new(AtomicBool::new(false));
    let emulator = {
        let stop = emu_stop.clone();
        let cfg = EmulatorConfig {
            descriptor,
            realtime: true,
            boot_log: true,
            ..EmulatorConfig::default()
        };
        std::thread::Builder::new()
            .name("mocapd-demo-suit".into())
            .spawn(move || demo_suit(SerialTransport::from_tty(suit), samples, cfg, &stop))
            .context("starting the virtual suit")?
    };
    let mut specs = Vec::new();
    let mut openers: Vec<Opener> = Vec::new();
    let mut glove_emulators = Vec::new();
    for (g, values, raw) in virtual_gloves {
        let (spec, opener, thread) = virtual_glove(&g, values, raw, emu_stop.clone())?;
        eprintln!(
            "demo: virtual {} glove ({}) on {}",
            g.hand, g.model, spec.path
        );
        specs.push(spec);
        openers.push(opener);
        if let Some(t) = thread {
            glove_emulators.push(t);
        }
    }
    let opts = CaptureOptions {
        record: Some(record),
        seconds,
        port,
        gloves: specs,
        sink_stats: sinks.stats(),
        feed: sinks.feed(),
        record_dir,
        performer: sink_args.performer.clone(),
        ..CaptureOptions::default()
    };
    let report = capture_with_gloves(
        SerialTransport::from_tty(host),
        None,
        openers,
        &opts,
        interrupt_flag(),
        &mut |p| {
            sinks.push(p);
            if let Some(l) = live.as_mut() {
                l.push(p)
            }
        },
    );
    finish_sinks(sinks);
    emu_stop.store(true, Ordering::Relaxed);
    let emulated = emulator.join();
    for t in glove_emulators {
        let _ = t.join();
    }
    let report = report?;
    match emulated {
        Ok(Ok((st, passes))) => eprintln!(
            "demo: the virtual suit sent {} samples ({passes} times the recording, whole or in part)",
            st.samples
        ),
        Ok(Err(e)) => eprintln!(
            "demo: the virtual suit failed: {:#}",
            anyhow::Error::from(e)
        ),
        Err(_) => eprintln!("demo: the virtual suit panicked"),
    }
    print_report(&report);
    if let Some(l) = live {
        l.finish()?;
    }
    check_recorded(&report, opts.record.as_deref())?;
    if let Some(p) = report.path() {
        eprintln!(
            "demo: the take is in {0}; try `mocapd replay {0} --export demo.bvh`",
            p.display()
        );
    }
    Ok(())
}

/// The demo's virtual suit: plays the recording's samples, then starts over as a suit does when it reboots (boot
/// log and IDENT, seq and clock from 0), so the take marks each restart the way it marks a reboot (an `/events`
/// `rebooted`, pose flag bit1) and still replays; until `stop` or the host end closes. Returns the counters summed
/// over the passes, and how many passes began.
fn demo_suit(
    transport: SerialTransport,
    samples: Vec<Sample>,
    cfg: EmulatorConfig,
    stop: &AtomicBool,
) -> Result<(mocap_drivers::exo1::EmulatorStats, u32), TransportError> {
    let mut total = mocap_drivers::exo1::EmulatorStats::default();
    let (mut transport, mut passes) = (Some(transport), 0u32);
    while let Some(t) = transport.take() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        passes += 1;
        if passes > 1 {
            eprintln!("demo: the recording starts over (pass {passes}): the virtual suit reboots");
        }
        let mut emu = SuitEmulator::new(t, VecSource::new(samples.clone(), false), cfg.clone());
        let st = emu.run(stop)?;
        total.samples += st.samples;
        total.dropped += st.dropped;
        total.hellos += st.hellos;
        total.starts += st.starts;
        total.stops += st.stops;
        total.pings += st.pings;
        total.statuses += st.statuses;
        total.rx_errors += st.rx_errors;
        // The whole recording went out: play it again. Fewer samples: stopped, or the host end closed.
        if st.samples >= samples.len() as u64 {
            transport = Some(emu.into_transport());
        }
    }
    Ok((total, passes))
}

/// The raw sensor values of a recorded glove, sample by sample, decoded by its driver.
pub fn glove_session(
    take: &Take,
    g: &crate::pipeline::GloveDevice,
) -> anyhow::Result<Vec<Vec<u16>>> {
    let mut out = Vec::new();
    crate::pipeline::replay_glove_samples(take, g, &mut |_, s| out.push(s.values().to_vec()))
        .context("decoding the recorded glove")?;
    if out.is_empty() {
        bail!("glove {} has no samples", g.device);
    }
    Ok(out)
}

/// A virtual glove for the demo: serial gloves get their device-side emulator on a pseudo-terminal; a 5DT (USB
/// HID, no pseudo-terminal) replays its recorded reports in real time through the HID replay backend.
#[allow(clippy::type_complexity)]
fn virtual_glove(
    g: &crate::pipeline::GloveDevice,
    values: Vec<Vec<u16>>,
    raw: Vec<(u64, Vec<u8>)>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<(GloveSpec, Opener, Option<std::thread::JoinHandle<()>>)> {
    use mocap_drivers::GloveModel;
    let spec_for = |path: String| GloveSpec {
        model: g.model,
        path,
        hand: Some(g.hand),
        full_scale: g.full_scale,
    };
    if g.model.is_hid() {
        let chunks: Vec<mocap_drivers::ReplayChunk> = raw
            .into_iter()
            .map(|(t, data)| mocap_drivers::ReplayChunk {
                rx_time_ns: t,
                data,
            })
            .collect();
        // At the end of its recording the replay reads as unplugged; the reopen plays it again (a loop, with a
        // disconnect and connect in the take's `/events` at each restart).
        let opener: Opener = Box::new(move || {
            Ok(
                Box::new(mocap_drivers::ReplayTransport::new(chunks.clone()).realtime())
                    as Box<dyn Transport>,
            )
        });
        return Ok((spec_for("hid-replay".into()), opener, None));
    }
    let (host, dev) =
        serialport::TTYPort::pair().context("opening a pseudo-terminal pair for a glove")?;
    let path = serialport::SerialPort::name(&dev).unwrap_or_else(|| "pty".into());
    let rate = g.model.nominal_rate_hz();
    let model = g.model;
    let full_scale = g.full_scale;
    let thread = std::thread::Builder::new()
        .name(format!("mocapd-demo-glove-{}", g.hand))
        .spawn(move || {
            let mut k = 0usize;
            let t = SerialTransport::from_tty(dev);
            let _ = match model {
                GloveModel::OpenGloves => {
                    use mocap_drivers::opengloves::{EmuFrame, EmulatorConfig, GloveEmulator};
                    let src = move |f: &mut EmuFrame| {
                        // In a loop, as the suit plays its recording.
                        let Some(v) = values.get(k % values.len().max(1)) else {
                            return false;
                        };
                        k += 1;
                        f.curl.copy_from_slice(&v[..5]);
                        f.splay.copy_from_slice(&v[5..10]);
                        true
                    };
                    let cfg = EmulatorConfig {
                        full_scale,
                        rate_hz: rate,
                        realtime: true,
                        send_splay: true,
                        ..EmulatorConfig::default()
                    };
                    GloveEmulator::new(t, src, cfg).run(&stop).map(|_| ())
                }
                _ => {
                    use mocap_drivers::cyberglove::{EmulatorConfig, GloveEmulator};
                    let src = move |out: &mut [u16]| {
                        let Some(v) = values.get(k % values.len().max(1)) else {
                            return false;
                        };
                        k += 1;
                        let n = out.len().min(v.len());
                        out[..n].copy_from_slice(&v[..n]);
                        true
                    };
                    let cfg = EmulatorConfig {
                        model,
                        realtime: true,
                        rate_hz: rate,
                        ..EmulatorConfig::default()
                    };
                    GloveEmulator::new(t, src, cfg).run(&stop).map(|_| ())
                }
            };
        })
        .context("starting a virtual glove")?;
    let mut once = Some(host);
    let opener: Opener = Box::new(move || {
        once.take()
            .map(|h| Box::new(SerialTransport::from_tty(h)) as Box<dyn Transport>)
            .context("the virtual glove has gone")
    });
    Ok((spec_for(path), opener, Some(thread)))
}

/// What `mocapd udev-rules` prints.
pub const UDEV_RULES: &str = r#"# mocapd: give a non-root user the suit's and gloves' ports.
# Install as /etc/udev/rules.d/70-mocapd.rules (it must sort before 73-seat-late.rules for uaccess), then:
#   sudo udevadm control --reload-rules && sudo udevadm trigger
# and replug the devices. TAG+="uaccess" covers the user at the console; GROUP="plugdev", MODE="0660" covers
# headless and SSH use (add the user to plugdev).

# EXO-1 suit: USB CDC-ACM (1209:0001); keep ModemManager off it.
SUBSYSTEM=="tty", ATTRS{idVendor}=="1209", ATTRS{idProduct}=="0001", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"

# 5DT Data Glove Ultra: hidraw (vendor 5d70).
KERNEL=="hidraw*", SUBSYSTEM=="hidraw", ATTRS{idVendor}=="5d70", TAG+="uaccess", GROUP="plugdev", MODE="0660"

# USB-serial bridges of CyberGlove and OpenGloves boards: CP2102, CH340, FTDI FT232R and FT231X.
SUBSYSTEM=="tty", ATTRS{idVendor}=="10c4", ATTRS{idProduct}=="ea60", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="1a86", ATTRS{idProduct}=="7523", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6001", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6015", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
"#;

/// `mocapd devices`: serial ports, HID and USB devices with VID:PID and the driver that would claim each; with
/// `--watch` (or `--watch-dir`), then arrivals and departures until Ctrl-C.
pub fn devices(args: &crate::cli::DevicesArgs) -> anyhow::Result<()> {
    devices::list()?;
    crate::usb::print_list();
    if args.watch || !args.watch_dir.is_empty() {
        crate::hotplug::watch(&args.watch_dir, interrupt_flag())?;
    }
    Ok(())
}

/// A new take's path in `dir` (created if missing): `take-YYYYMMDD-HHMMSS.mcap` (UTC), with `-2`, `-3`, ... when
/// a take of that second is already there.
pub fn new_take_in(dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the recording folder {}", dir.display()))?;
    let name = recording::take_file_name(SystemTime::now());
    let mut path = dir.join(&name);
    let stem = name.trim_end_matches(".mcap");
    let mut n = 2;
    while path.exists() {
        path = dir.join(format!("{stem}-{n}.mcap"));
        n += 1;
    }
    Ok(path)
}
