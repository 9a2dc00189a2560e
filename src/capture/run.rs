//! The capture loop: one [`Capture`] per call of [`super::capture`] and friends, a state machine of small steps.
//!
//! Each turn of [`Capture::run`] checks the end (`seconds`, the stop flag), the recorder's health, the sinks'
//! control actions and the status line, then takes one step on the port: while it is away, the one wait for it
//! ([`Link::wait_for_port`]); while it is open, the gloves' queue, the answer timeout, and one driver poll whose
//! events and news go to [`Session::on`]. The report is made at the end.

use super::gloves::{GloveSpec, GloveThreads, HandHistory, Opener};
use super::link::{Link, News, Reopen, Seen};
use super::session::{LiveGlove, Session};
use super::status::Counters;
use super::{interrupt_flag, CaptureOptions, CaptureReport, IDENT_TIMEOUT, POLL_TIMEOUT};
use crate::recording::recorder::Recorder;
use crate::recording::{self, wall_ns, TakeWriter};
use mocap_drivers::sched::{self, ThreadClass};
use mocap_drivers::{Hand, Transport};
use mocap_solve::pipeline::GlovePipeline;
use mocap_solve::solver::SolvedPose;
use serde_json::json;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One capture: the port, the session, the glove threads and the loop's own bookkeeping.
pub(crate) struct Capture<'a, 'r, T: Transport> {
    link: Link<'r, T>,
    s: Session<'a>,
    glove_threads: Option<GloveThreads>,
    stop: &'a AtomicBool,
    start: Instant,
    deadline: Option<Instant>,
    /// The last failure reported (each kind once in a row).
    last_error: String,
    /// The take's writer failed and that was said.
    record_failed: bool,
}

impl<'a, 'r, T: Transport> Capture<'a, 'r, T> {
    /// Opens the take (if any), starts the glove threads and the session.
    pub(super) fn new(
        transport: T,
        reopen: Option<Reopen<'r, T>>,
        glove_openers: Vec<(GloveSpec, Hand, Opener)>,
        opts: &'a CaptureOptions,
        stop: &'a AtomicBool,
        sink: &'a mut dyn FnMut(&SolvedPose),
    ) -> anyhow::Result<Self> {
        let start = Instant::now();
        let deadline = opts
            .seconds
            .filter(|s| s.is_finite() && *s >= 0.0)
            .map(|s| start + Duration::from_secs_f32(s));
        let watcher = match reopen.is_some() && opts.watch_port {
            true => super::hotplug::PortWatcher::for_port(&opts.port),
            false => super::hotplug::PortWatcher::polling(),
        };
        let gloves = live_gloves(&glove_openers, opts);
        let rec = match &opts.record {
            Some(path) => Some(open_recorder(path, opts, &gloves, false)?),
            None => None,
        };
        if let Some(f) = &opts.feed {
            let mut names = vec![opts.device.clone()];
            names.extend(gloves.iter().map(LiveGlove::name));
            f.set_devices(names);
        }
        let s = Session::new(opts, gloves, rec, sink);
        // The glove threads stop with the capture (their own flag) or with Ctrl-C.
        let glove_threads = if glove_openers.is_empty() {
            None
        } else {
            Some(GloveThreads::spawn(
                glove_openers,
                interrupt_flag(),
                opts.watch_port,
            )?)
        };
        Ok(Capture {
            link: Link::new(transport, reopen, opts.driver, watcher),
            s,
            glove_threads,
            stop,
            start,
            deadline,
            last_error: String::new(),
            record_failed: false,
        })
    }

    /// Runs until the end and reports.
    pub(super) fn run(mut self) -> anyhow::Result<CaptureReport> {
        // This thread reads the suit and solves each sample: its wake-up should not wait out another thread's
        // slice (the recorder and the sinks set their own class as they start).
        sched::apply_or_note(ThreadClass::Latency, |e| eprintln!("{}: {e}", sched::NOTE));
        loop {
            let now = Instant::now();
            if self.stop.load(Ordering::Relaxed) || self.deadline.is_some_and(|d| now >= d) {
                break;
            }
            self.check_recorder();
            self.controls();
            self.status_line(now);
            if !self.step(now) {
                break;
            }
        }
        Ok(self.finish())
    }

    /// Says once that the take's writer failed (the capture goes on; the status line counts what is lost).
    fn check_recorder(&mut self) {
        let failure = self.s.take.rec.as_ref().and_then(|r| r.failure());
        match (self.record_failed, failure) {
            // A take started since (from the page) is being written.
            (true, None) if self.s.take.rec.is_some() => self.record_failed = false,
            (false, Some(e)) => {
                self.record_failed = true;
                self.s.warn(format_args!(
                    "error: recording stopped: {e}; capture goes on without it (what reached the disk is kept)"
                ));
            }
            _ => {}
        }
    }

    fn controls(&mut self) {
        if let Some(f) = self.s.opts.feed.clone() {
            while let Some(c) = f.next_control() {
                self.s.control(c);
            }
        }
    }

    fn status_line(&mut self, now: Instant) {
        let opts = self.s.opts;
        if (opts.quiet && opts.feed.is_none()) || !self.s.suit.status.due(now) {
            return;
        }
        let t = self.link.totals();
        let c = Counters {
            samples: t.samples,
            poses: self.s.poses,
            decode_errors: t.decode_errors,
            lost: t.lost,
            recorder_drops: self.s.take.rec.as_ref().map_or(0, |r| r.dropped()),
        };
        let connected = self.link.is_open();
        let mut state = self.s.state(connected);
        if self.record_failed {
            state += " | NOT RECORDING";
        }
        for st in &opts.sink_stats {
            state += &format!(" | {}", st.summary());
        }
        let line = self.s.suit.status.line(now, &c, &state);
        if !opts.quiet {
            eprintln!("{line}");
        }
        if let Some(f) = opts.feed.clone() {
            f.set_status(self.s.live_status(connected, &c, &t));
        }
    }

    /// One step on the port; false when the capture is over (a closed port that is not reopened).
    fn step(&mut self, now: Instant) -> bool {
        if !self.link.is_open() {
            if !self.link.reopens() {
                return false;
            }
            if self.link.wait_for_port(Instant::now() + POLL_TIMEOUT) {
                let verify = self.link.unverified();
                self.s.opened(verify);
            }
            return true;
        }
        if let Some(g) = &self.glove_threads {
            self.s.drain_gloves(&g.rx);
        }
        if let Some(news) = self.link.check_answer(now) {
            self.s.on(Seen::News(news));
            let text = format!(
                "{}: no IDENT within {} s; closed, looking again",
                self.s.opts.port,
                IDENT_TIMEOUT.as_secs()
            );
            self.say_once(text);
            return true;
        }
        let (s, mut lost, mut foreign) = (&mut self.s, false, false);
        let polled = self.link.poll(&mut |seen| {
            lost |= matches!(seen, Seen::News(News::Lost));
            foreign |= matches!(seen, Seen::News(News::Foreign { .. }));
            s.on(seen);
        });
        if lost || foreign {
            if !self.link.reopens() {
                return false;
            }
            if lost {
                let port = &self.s.opts.port;
                let when = self.link.reopens_when();
                self.s.say(format_args!(
                    "{port} disconnected; reopening {when} (calibration kept)"
                ));
            }
            return true;
        }
        if let Err(e) = polled {
            // Reported once per kind of failure; the driver keeps going (a rejected START waits for IDENT).
            self.say_once(format!("{:#}", anyhow::Error::from(e)));
            std::thread::sleep(POLL_TIMEOUT);
        }
        true
    }

    fn say_once(&mut self, text: String) {
        if text != self.last_error {
            self.s.say(format_args!("{text}"));
            self.last_error = text;
        }
    }

    fn finish(mut self) -> CaptureReport {
        self.link.send_stop();
        let mut glove_drops = 0;
        if let Some(g) = self.glove_threads.take() {
            self.s.drain_gloves(&g.rx);
            glove_drops = g.drops.load(Ordering::Relaxed);
            g.stop();
        }
        let s = &mut self.s;
        let gloves = s
            .hands
            .gloves
            .iter()
            .map(|g| (g.name(), g.pipe.solved))
            .collect();
        let t = self.link.totals();
        let recorder_drops = s.take.rec.as_ref().map_or(0, |r| r.dropped());
        let mut record_error = None;
        let record = s.take.rec.take().and_then(|r| {
            r.finish()
                .map_err(|e| record_error = Some(format!("{e:#}")))
                .ok()
        });
        let mut takes = std::mem::take(&mut s.take.done);
        let record = record.or_else(|| takes.last().cloned());
        if let Some(r) = &record {
            if takes.last() != Some(r) {
                takes.push(r.clone());
            }
        }
        CaptureReport {
            samples: t.samples,
            poses: s.poses,
            decode_errors: t.decode_errors,
            lost_samples: t.lost,
            discarded_samples: t.discarded,
            recorder_drops,
            reconnects: self.link.reconnects(),
            calibration: s.calibration.take(),
            record,
            elapsed: self.start.elapsed(),
            gloves,
            glove_drops,
            record_error,
            other_suits: std::mem::take(&mut s.other_suits),
            takes,
        }
    }
}

/// Each glove's state in the session, with a stored calibration of its hand and model when there is one.
fn live_gloves(openers: &[(GloveSpec, Hand, Opener)], opts: &CaptureOptions) -> Vec<LiveGlove> {
    openers
        .iter()
        .enumerate()
        .map(|(i, (spec, hand, _))| {
            let stored = opts
                .solver
                .gloves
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
        .collect()
}

/// A recorder for a take of this capture's devices: the suit, then each glove (with its descriptor), and `/meta`.
pub(crate) fn open_recorder(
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
    // The take's ROS 2 channels (`ros2::take`) beside its own, encoded on the writer thread.
    let ros2 = Box::new(crate::ros2::take::TakeEncoder::default());
    let mut r = Recorder::spawn_devices_with(TakeWriter::create(path)?, &devices, ros2)?;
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
