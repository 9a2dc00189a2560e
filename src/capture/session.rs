//! The capture thread's state: what it makes of the suit's events, the gloves' queue and the sinks' control
//! actions, and what it writes into the take.
//!
//! [`Session::on`] is the one place that reads the suit's driver events (and the link's news among them): raw
//! reads to the take, the descriptor and samples to the [`SuitPipeline`], each pose joined with the gloves'
//! hands to the take and the sink. The loop around it is `super::run`; the port is `super::link`.

use super::gloves::{GloveMsg, GloveSpec, HandHistory};
use super::link::{News, Seen, Totals};
use super::status::{Counters, Status};
use super::{CaptureOptions, MAX_HANDSHAKE_READS, MAX_UNVERIFIED, RECALIBRATE_HOLD_S};
use crate::recording::recorder::Recorder;
use crate::recording::{self, new_take_in, wall_ns, TakeSummary};
use crate::sinks::feed::{Control, DeviceStatus, LiveFeed, LiveStatus, SensorFrame, SinkStatus};
use mocap_drivers::exo1::DriverEvent;
use mocap_drivers::{GloveInfo, Hand};
use mocap_solve::layout::descriptor_json;
use mocap_solve::pipeline::{apply_hand, GlovePipeline, HostClock, SuitPipeline};
use mocap_solve::solver::{Calibration, SolvedPose};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The capture thread's state besides the port: the suit's, the gloves', the take's, and what is reported.
pub(crate) struct Session<'a> {
    pub opts: &'a CaptureOptions,
    sink: &'a mut dyn FnMut(&SolvedPose),
    feed: Option<Arc<LiveFeed>>,
    pub suit: Suit,
    pub hands: Hands,
    pub take: Takes,
    pub poses: u64,
    pub calibration: Option<Calibration>,
    pub other_suits: Vec<String>,
    /// What the last control action did.
    message: String,
}

/// The suit's side of the session: its pipeline, clock and connection.
pub(crate) struct Suit {
    pub pipe: SuitPipeline,
    /// The suit's clock on the host's, from sample receive times (joins gloves to poses).
    clock: HostClock,
    pub status: Status,
    /// The suit's latest STATUS.
    last_status: Option<mocap_drivers::exo1::Status>,
    /// Receive time of the current read.
    rx_ns: u64,
    handshake: Handshake,
    /// A reopened port whose IDENT has not come yet: its raw reads wait here until the link says whose it is.
    held: Option<Vec<(u64, Vec<u8>)>>,
    /// When the current connection's port opened (host clock), for its `reconnected` event.
    opened_ns: u64,
}

/// The gloves' side: each glove's state and the template whose finger bones they move.
pub(crate) struct Hands {
    pub gloves: Vec<LiveGlove>,
    /// The humanoid template, for the finger bones' parents.
    skel: mocap_solve::skeleton::Skeleton,
    /// Glove samples at the last status publication (for their rates).
    counts: Vec<u64>,
}

/// The take being written, and those finished.
pub(crate) struct Takes {
    pub rec: Option<Recorder>,
    /// Its path.
    recording: Option<PathBuf>,
    /// Finished by a `record/stop` control action.
    pub done: Vec<TakeSummary>,
    skeleton_sent: bool,
}

/// The suit's reads from connection until its descriptor was complete, with receive times: written first into a
/// take started mid-stream, so it replays.
#[derive(Default)]
struct Handshake {
    reads: Vec<(u64, Vec<u8>)>,
    done: bool,
}

/// One glove in a live capture.
pub(crate) struct LiveGlove {
    pub spec: GloveSpec,
    pub hand: Hand,
    pub pipe: GlovePipeline,
    pub history: HandHistory,
    /// Index of its device in the take.
    pub dev: u8,
    pub connected: bool,
    pub info: Option<GloveInfo>,
}

impl LiveGlove {
    pub(super) fn name(&self) -> String {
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

    pub(super) fn descriptor(&self) -> serde_json::Value {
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

impl<'a> Session<'a> {
    pub(super) fn new(
        opts: &'a CaptureOptions,
        gloves: Vec<LiveGlove>,
        rec: Option<Recorder>,
        sink: &'a mut dyn FnMut(&SolvedPose),
    ) -> Self {
        Session {
            opts,
            sink,
            feed: opts.feed.clone(),
            suit: Suit {
                pipe: SuitPipeline::new(opts.solver.clone()),
                clock: HostClock::default(),
                status: Status::new(opts.status_interval),
                last_status: None,
                rx_ns: 0,
                handshake: Handshake::default(),
                held: None,
                opened_ns: wall_ns(),
            },
            hands: Hands {
                gloves,
                skel: mocap_solve::humanoid::skeleton(
                    &mocap_solve::humanoid::Proportions::for_height(1.75),
                ),
                counts: Vec::new(),
            },
            take: Takes {
                rec,
                recording: opts.record.clone(),
                done: Vec::new(),
                skeleton_sent: false,
            },
            poses: 0,
            calibration: None,
            other_suits: Vec::new(),
            message: String::new(),
        }
    }
}

impl Session<'_> {
    pub(super) fn say(&self, text: std::fmt::Arguments<'_>) {
        self.say_as(&self.opts.device, text);
    }

    /// A line about one device, named by `who` (the suit's device name, a glove's model and hand).
    fn say_as(&self, who: &str, text: std::fmt::Arguments<'_>) {
        if !self.opts.quiet {
            eprintln!("{who}: {text}");
        }
    }

    /// A line on stderr whether quiet or not (a problem the user must see).
    pub(super) fn warn(&self, text: std::fmt::Arguments<'_>) {
        eprintln!("{}: {text}", self.opts.device);
    }

    pub(super) fn event(&mut self, kind: &str) {
        self.event_at(wall_ns(), kind);
    }

    fn event_at(&mut self, t_ns: u64, kind: &str) {
        if let Some(r) = &mut self.take.rec {
            r.event(t_ns, kind);
        }
    }

    /// The link opened a port again: a new connection with its own handshake and a new clock (the calibration
    /// is kept, the timeline forgotten). Its bytes wait for its IDENT when `verify`.
    pub(super) fn opened(&mut self, verify: bool) {
        self.suit.handshake = Handshake::default();
        self.suit.pipe.new_timeline();
        self.suit.clock.reset();
        self.suit.status.clear_offset();
        self.suit.opened_ns = wall_ns();
        if verify {
            self.suit.held = Some(Vec::new());
        }
    }

    fn flush_held(&mut self) {
        if let (Some(held), Some(r)) = (self.suit.held.take(), self.take.rec.as_mut()) {
            for (t, b) in held {
                r.raw(t, &b);
            }
        }
    }

    /// What the link hands on: the one match over the suit's driver events and the link's news.
    pub(super) fn on(&mut self, seen: Seen<'_, '_>) {
        let ev = match seen {
            Seen::News(n) => return self.on_news(n),
            Seen::Event(ev) => ev,
        };
        match ev {
            DriverEvent::Raw { bytes, rx_time_ns } => self.on_raw(*rx_time_ns, bytes),
            DriverEvent::Descriptor(d) => {
                self.flush_held();
                self.suit.handshake.done = true;
                if let Some(r) = &mut self.take.rec {
                    r.descriptor(self.suit.rx_ns, descriptor_json(d));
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
                self.suit.pipe.on_descriptor(d);
                self.note_calibration();
            }
            DriverEvent::Sample {
                t_us,
                seq,
                sample,
                lost,
            } => {
                self.suit.status.on_sample(self.suit.rx_ns, *t_us);
                self.suit.clock.observe(*t_us, self.suit.rx_ns);
                if let Some(f) = &self.feed {
                    f.publish_sensors(&SensorFrame::new(
                        0,
                        *seq,
                        *t_us,
                        self.suit.rx_ns,
                        sample.words(),
                        sample.quat,
                        sample.feet,
                    ));
                }
                self.on_sample(*seq, *t_us, *lost, sample);
            }
            DriverEvent::Status(st) => self.suit.last_status = Some(**st),
            DriverEvent::ClockOffset { offset_us, .. } => self.suit.status.set_offset(*offset_us),
            DriverEvent::Log(text) => self.say(format_args!("suit log: {text}")),
            DriverEvent::Rebooted => {
                self.suit.pipe.new_timeline();
                self.suit.clock.reset();
                // A new suit clock: latency waits for the next PING's offset.
                self.suit.status.clear_offset();
                self.event("rebooted");
                self.say(format_args!("the suit rebooted; calibration kept"));
            }
            DriverEvent::Streaming | DriverEvent::Ack(_) | DriverEvent::DecodeError(_) => {}
        }
    }

    fn on_raw(&mut self, rx_ns: u64, bytes: &[u8]) {
        self.suit.rx_ns = rx_ns;
        if let Some(held) = &mut self.suit.held {
            held.push((rx_ns, bytes.to_vec()));
            if held.iter().map(|(_, b)| b.len()).sum::<usize>() > MAX_UNVERIFIED {
                // Nothing identified the suit for a long while: keep its bytes after all.
                self.flush_held();
            }
        } else if let Some(r) = &mut self.take.rec {
            r.raw(rx_ns, bytes);
        }
        // Only until the descriptor is complete (the rare connection path).
        if !self.suit.handshake.done && self.suit.handshake.reads.len() < MAX_HANDSHAKE_READS {
            self.suit.handshake.reads.push((rx_ns, bytes.to_vec()));
        }
    }

    /// One suit sample through the solver; each pose it gives, joined with the gloves' hands at its host time,
    /// to the take and the sink.
    fn on_sample(&mut self, seq: u64, t_us: u64, lost: u64, sample: &mocap_drivers::exo1::Sample) {
        let Session {
            suit,
            hands,
            take,
            sink,
            poses,
            ..
        } = self;
        let Suit {
            pipe,
            clock,
            status,
            rx_ns,
            ..
        } = suit;
        let rec = &mut take.rec;
        let calibrated = pipe
            .on_sample(seq, t_us, lost, sample, &mut |p| {
                *poses += 1;
                let host = clock.host_ns(p.t_us);
                let mut p = *p;
                for g in &hands.gloves {
                    if let Some(h) = g.history.at(host) {
                        apply_hand(&mut p, &hands.skel, g.hand, &h.angles);
                    }
                }
                if let Some(r) = rec.as_mut() {
                    r.pose(host.or(status.host_ns(p.t_us)).unwrap_or(*rx_ns), &p);
                }
                sink(&p);
            })
            .is_some();
        if calibrated {
            self.note_calibration();
        }
    }

    fn on_news(&mut self, news: News) {
        match news {
            News::Connected { back: false } => {}
            News::Connected { back: true } => {
                self.event_at(self.suit.opened_ns, "reconnected");
                self.say(format_args!("{} is back", self.opts.port));
            }
            News::Foreign {
                serial: other,
                expected,
            } => {
                // Not the take's suit: left stopped, its port closed, its bytes not recorded.
                self.suit.held = None;
                if self.other_suits.contains(&other) {
                    return;
                }
                self.warn(format_args!(
                    "the suit on {} is {other}, not {expected}: not recorded; still looking for {expected}",
                    self.opts.port
                ));
                if let Some(r) = &mut self.take.rec {
                    r.json(
                        recording::TOPIC_EVENTS,
                        wall_ns(),
                        json!({ "kind": "other suit", "serial": other, "expected": expected }),
                    );
                }
                self.other_suits.push(other);
            }
            News::Lost => {
                self.flush_held();
                self.event("disconnected");
            }
            News::NoAnswer => {
                // Not shown to be another suit: its bytes stay in the take.
                self.flush_held();
                self.event("no answer");
            }
        }
    }

    /// Records a calibration the solver did not have before (from the T-pose hold, or a stored one that applies
    /// to this suit), and the skeleton once per take.
    pub(super) fn note_calibration(&mut self) {
        let Some(solver) = self.suit.pipe.solver() else {
            return;
        };
        let Some(c) = solver.calibration() else {
            return;
        };
        let mut c = c.clone();
        c.gloves = self
            .hands
            .gloves
            .iter()
            .filter_map(|g| g.pipe.calibration().cloned())
            .collect();
        if self.calibration.as_ref() == Some(&c) {
            return;
        }
        if let Some(f) = &self.feed {
            f.set_encoder_channels(solver.encoder_channels());
            f.set_skeleton(solver.skeleton());
        }
        if let Some(r) = &mut self.take.rec {
            r.json(recording::TOPIC_CALIBRATION, self.suit.rx_ns, c.to_json());
            if !self.take.skeleton_sent {
                r.json(
                    recording::TOPIC_SKELETON,
                    self.suit.rx_ns,
                    crate::skeleton_json(solver.skeleton()),
                );
                self.take.skeleton_sent = true;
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
    pub(super) fn drain_gloves(&mut self, rx: &crossbeam_channel::Receiver<GloveMsg>) {
        while let Ok(m) = rx.try_recv() {
            match m {
                GloveMsg::Raw {
                    glove,
                    rx_ns,
                    len,
                    bytes,
                } => {
                    if let (Some(r), Some(g)) =
                        (&mut self.take.rec, self.hands.gloves.get(glove as usize))
                    {
                        r.raw_on(g.dev, rx_ns, &bytes[..len as usize]);
                    }
                }
                GloveMsg::Sample {
                    glove,
                    rx_ns,
                    sample,
                } => {
                    let Some(g) = self.hands.gloves.get_mut(glove as usize) else {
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
                    let Some(g) = self.hands.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    g.info = Some(info);
                    let (dev, desc, label, summary) =
                        (g.dev, g.descriptor(), g.label(), g.summary());
                    if let Some(r) = &mut self.take.rec {
                        r.descriptor_on(dev, wall_ns(), desc);
                    }
                    self.say_as(&label, format_args!("{summary}"));
                }
                GloveMsg::Connected { glove } => {
                    let Some(g) = self.hands.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    g.connected = true;
                    let (label, text) = (g.label(), format!("connected on {}", g.spec.path));
                    let kind = format!("{} connected", g.name());
                    self.say_as(&label, format_args!("{text}"));
                    self.event(&kind);
                }
                GloveMsg::Disconnected { glove, why, when } => {
                    let Some(g) = self.hands.gloves.get_mut(glove as usize) else {
                        continue;
                    };
                    let was = std::mem::replace(&mut g.connected, false);
                    let (name, label) = (g.name(), g.label());
                    self.say_as(&label, format_args!("{why}; retrying {when}"));
                    if was {
                        self.event(&format!("{name} disconnected"));
                    }
                }
            }
        }
    }

    /// Does what a sink asked (the rare control path: allocation and file work are fine here).
    pub(super) fn control(&mut self, c: Control) {
        self.message = match c {
            Control::Calibrate => {
                if self.suit.pipe.recalibrate(RECALIBRATE_HOLD_S) {
                    self.event("recalibrate");
                    format!("calibrating: hold the T-pose for {RECALIBRATE_HOLD_S} s")
                } else {
                    "no calibrated suit yet (its first T-pose hold calibrates it)".into()
                }
            }
            Control::StartRecording => match &self.take.recording {
                Some(p) => format!("already recording {}", p.display()),
                None => match self.start_take() {
                    Ok(p) => {
                        let m = format!("recording {}", p.display());
                        self.take.recording = Some(p);
                        m
                    }
                    Err(e) => format!("cannot start recording: {e:#}"),
                },
            },
            Control::StopRecording => match self.take.rec.take() {
                None => "not recording".into(),
                Some(r) => {
                    self.take.recording = None;
                    match r.finish() {
                        Ok(t) => {
                            let m = format!("wrote {} ({} messages)", t.path.display(), t.messages);
                            self.take.done.push(t);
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
        let mut r = super::run::open_recorder(&path, self.opts, &self.hands.gloves, true)?;
        for (t, bytes) in &self.suit.handshake.reads {
            r.raw(*t, bytes);
        }
        if let Some(d) = self.suit.pipe.descriptor() {
            r.descriptor(self.suit.rx_ns, descriptor_json(d));
        }
        self.take.rec = Some(r);
        self.take.skeleton_sent = false;
        self.calibration = None;
        self.note_calibration();
        Ok(path)
    }

    /// The status snapshot for the live feed.
    pub(super) fn live_status(&mut self, connected: bool, c: &Counters, t: &Totals) -> LiveStatus {
        let iv = self.suit.status.figures;
        let suit_state = match self.suit.pipe.solver() {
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
            battery_mv: self.suit.last_status.map(|s| s.battery_mv),
            temperature_c: self.suit.last_status.map(|s| f32::from(s.temp_c10) / 10.0),
            device_dropped: self.suit.last_status.map(|s| s.dropped),
            latency_p50_ms: iv.latency_p50_ms,
            latency_max_ms: iv.latency_max_ms,
        }];
        self.hands.counts.resize(self.hands.gloves.len(), 0);
        // Over the same interval as the suit's rate (its real length, not the nominal one).
        let dt = iv.dt_s.max(1e-6);
        for (g, last) in self.hands.gloves.iter().zip(self.hands.counts.iter_mut()) {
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
            recording: self
                .take
                .recording
                .as_ref()
                .map(|p| p.display().to_string()),
            recorder_drops: c.recorder_drops,
            record_dir: self
                .opts
                .record_dir
                .as_ref()
                .map_or_else(|| ".".into(), |p| p.display().to_string()),
            last_take: self.take.done.last().map(|t| t.path.display().to_string()),
            calibration: self.calibration.as_ref().map(|c| c.source.clone()),
            message: self.message.clone(),
            performer: self.opts.performer.clone(),
        }
    }

    pub(super) fn state(&self, connected: bool) -> String {
        let suit = match self.suit.pipe.solver() {
            _ if !connected => "disconnected",
            None => "waiting for the suit",
            Some(s) if s.is_calibrated() => "calibrated",
            Some(_) => "calibrating (T-pose)",
        };
        let mut s = suit.to_string();
        for g in &self.hands.gloves {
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
