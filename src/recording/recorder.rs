//! The recorder: a named thread that owns the [`TakeWriter`], fed by a bounded queue the capture thread never
//! blocks on.
//!
//! Overflow policy of the queue: drop and count. A raw chunk or pose that does not fit is counted (atomically, so
//! the status line can show it) and, once there is room again, a `/events` `{"kind":"dropped","count":N}` says how
//! many went missing. Rare records (descriptor, calibration, skeleton, events) are never dropped: they wait in a
//! small backlog on the capture side and go out first when the queue has room. Messages are fixed-size, so the
//! per-sample path does not allocate; nor does it make a syscall: the writer thread takes what is queued every
//! [`DRAIN_EVERY`] instead of waiting on the queue, so a push has no sleeping receiver to wake (and the writer's
//! work comes in batches, not 3 000 wake-ups a second at 1 kHz). The writer thread flushes every [`FLUSH_EVERY`]
//! (a killed daemon leaves recoverable chunks) and finishes the take when the capture side hangs up (Ctrl-C leaves an indexed file).
//!
//! Besides the take's own channels, each solved pose can go out on more channels encoded on the writer thread
//! ([`PoseChannels`]: the ROS 2 channels of `ros2::take`, given by the capture that starts the recorder, so this
//! layer knows nothing of ROS 2).

use crate::recording::{self, DeviceChannels, TakeSummary, TakeWriter};
use anyhow::Context;
use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use glam::{Quat, Vec3};
use mocap_drivers::sched::{self, ThreadClass};
use mocap_solve::solver::{SolvedPose, BONES};
use serde_json::json;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Largest raw read one queue message carries; longer reads are split (the decoder does not care how).
pub const RAW_CHUNK: usize = 512;
/// Queue capacity in messages: a raw chunk and a pose per sample, so about 17 s at 240 Hz.
pub const QUEUE_CAPACITY: usize = 8192;
/// How often the writer thread hands its open chunk to the OS.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);
/// How often the writer thread looks at the queue: it takes every record there, then sleeps this long (it never
/// blocks on the queue, so a push never wakes it). 1 ms is about 3 records at 1 kHz with two gloves, far inside
/// [`QUEUE_CAPACITY`], so its bursts of encoding stay near 0.1 ms and a thread on a sample's path that lands on
/// its CPU waits at most that: in a 15 s run at 1 kHz (`perf sched`), the kernel worker's waits of over 0.2 ms
/// spent 6 ms behind the recorder against 30 ms at 5 ms, the capture thread's 10 ms against 19 ms; the sleeps
/// cost about 1 000 wake-ups a second.
pub const DRAIN_EVERY: Duration = Duration::from_millis(1);
/// How long shutdown waits to hand over the last records before counting them as dropped.
const SHUTDOWN_WAIT: Duration = Duration::from_secs(5);

/// One queue message. Fixed-size on purpose: the variants sent per sample hold arrays, not heap data.
#[allow(clippy::large_enum_variant)] // a boxed pose would allocate per sample
pub(crate) enum Record {
    Raw {
        /// Index of the device in the take (0 = the suit).
        dev: u8,
        rx_ns: u64,
        len: u16,
        bytes: [u8; RAW_CHUNK],
    },
    Pose {
        time_ns: u64,
        seq: u64,
        t_us: u64,
        flags: u32,
        root: Vec3,
        local: [Quat; BONES],
    },
    Descriptor {
        dev: u8,
        time_ns: u64,
        json: serde_json::Value,
    },
    Json {
        topic: &'static str,
        time_ns: u64,
        json: serde_json::Value,
    },
    Dropped {
        time_ns: u64,
        count: u64,
    },
}

impl Record {
    fn is_per_sample(&self) -> bool {
        matches!(self, Record::Raw { .. } | Record::Pose { .. })
    }
}

/// The capture side of the recorder.
pub struct Recorder {
    tx: Option<Sender<Record>>,
    /// Records dropped so far (all of them, reported or not).
    dropped: Arc<AtomicU64>,
    /// Drops not yet reported in `/events`.
    unreported: u64,
    /// Rare records waiting for room, in order.
    backlog: VecDeque<Record>,
    /// Set once by the writer thread when the take cannot be written (disk full): why.
    failure: Arc<OnceLock<String>>,
    thread: Option<JoinHandle<anyhow::Result<TakeSummary>>>,
}

/// More channels for each solved pose, encoded on the writer thread (never on the capture thread): told the
/// performer's skeleton (the take's `/skeleton`) and name (`/meta` `performer_name`) as they are recorded.
pub trait PoseChannels: Send {
    fn set_skeleton(&mut self, s: &mocap_solve::skeleton::Skeleton);
    fn set_performer(&mut self, name: &str);
    fn write(
        &mut self,
        w: &mut TakeWriter,
        time_ns: u64,
        root: Vec3,
        local: &[Quat; BONES],
    ) -> anyhow::Result<()>;
}

impl Recorder {
    /// Starts the writer thread for a take with one device.
    pub fn spawn(
        writer: TakeWriter,
        device: &str,
        driver: &str,
        port: &str,
    ) -> anyhow::Result<Self> {
        Self::spawn_devices(writer, &[(device, driver, port)])
    }

    /// Starts the writer thread for a take with several devices (name, driver, port); they are numbered in this
    /// order for [`Recorder::raw_on`] and [`Recorder::descriptor_on`].
    pub fn spawn_devices(
        writer: TakeWriter,
        devices: &[(&str, &str, &str)],
    ) -> anyhow::Result<Self> {
        Self::spawn_inner(writer, devices, QUEUE_CAPACITY, None, None)
    }

    /// As [`spawn_devices`](Self::spawn_devices), each solved pose also written on `channels`' channels.
    pub fn spawn_devices_with(
        writer: TakeWriter,
        devices: &[(&str, &str, &str)],
        channels: Box<dyn PoseChannels>,
    ) -> anyhow::Result<Self> {
        Self::spawn_inner(writer, devices, QUEUE_CAPACITY, None, Some(channels))
    }

    /// As [`spawn`](Self::spawn), with a queue capacity and, for tests, a gate the writer thread waits on before
    /// it takes the first record (it opens when a `()` arrives or the sender is dropped).
    #[cfg(test)]
    pub(crate) fn spawn_with(
        writer: TakeWriter,
        device: &str,
        driver: &str,
        port: &str,
        capacity: usize,
        gate: Option<Receiver<()>>,
    ) -> anyhow::Result<Self> {
        Self::spawn_inner(writer, &[(device, driver, port)], capacity, gate, None)
    }

    fn spawn_inner(
        mut writer: TakeWriter,
        devices: &[(&str, &str, &str)],
        capacity: usize,
        gate: Option<Receiver<()>>,
        channels: Option<Box<dyn PoseChannels>>,
    ) -> anyhow::Result<Self> {
        if devices.is_empty() || devices.len() > usize::from(u8::MAX) {
            anyhow::bail!("a take records 1..=255 devices");
        }
        let dev = devices
            .iter()
            .map(|(name, driver, port)| writer.add_device(name, driver, port))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let failure = Arc::new(OnceLock::new());
        let failed = failure.clone();
        let thread = std::thread::Builder::new()
            .name("mocapd-recorder".into())
            .spawn(move || {
                // Below the threads on the sample's path: its bursts of encoding wait for them (the policy of
                // ARCHITECTURE.md: the queue holds about 3.5 s at 1 kHz with two gloves, and a drop is counted and written).
                sched::apply_or_note(ThreadClass::Background, |e| {
                    eprintln!("{}: {e}", sched::NOTE)
                });
                if let Some(g) = gate {
                    let _ = g.recv();
                }
                // On a write error the thread ends: the queue hangs up, so every later record counts as dropped.
                let r = writer_main(writer, dev, rx, channels);
                if let Err(e) = &r {
                    let _ = failed.set(format!("{e:#}"));
                }
                r
            })
            .context("starting the recorder thread")?;
        Ok(Recorder {
            tx: Some(tx),
            dropped: Arc::new(AtomicU64::new(0)),
            unreported: 0,
            backlog: VecDeque::new(),
            failure,
            thread: Some(thread),
        })
    }

    /// Why the take could not be written, once the writer failed (a full disk, a file size limit).
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    /// Records dropped so far because the queue was full (or the writer had failed).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Bytes of one read of the first device (the suit), split into queue-sized pieces.
    pub fn raw(&mut self, rx_ns: u64, data: &[u8]) {
        self.raw_on(0, rx_ns, data)
    }

    /// Bytes of one read of device `dev`, split into queue-sized pieces.
    pub fn raw_on(&mut self, dev: u8, rx_ns: u64, data: &[u8]) {
        for piece in data.chunks(RAW_CHUNK) {
            let mut bytes = [0u8; RAW_CHUNK];
            bytes[..piece.len()].copy_from_slice(piece);
            self.push(Record::Raw {
                dev,
                rx_ns,
                len: piece.len() as u16,
                bytes,
            });
        }
    }

    /// A solved pose, stamped `time_ns` (host time of the sample).
    pub fn pose(&mut self, time_ns: u64, p: &SolvedPose) {
        self.push(Record::Pose {
            time_ns,
            seq: p.seq,
            t_us: p.t_us,
            flags: p.flags,
            root: p.root,
            local: p.local,
        });
    }

    /// The first device's descriptor (JSON).
    pub fn descriptor(&mut self, time_ns: u64, json: serde_json::Value) {
        self.descriptor_on(0, time_ns, json)
    }

    /// Device `dev`'s descriptor (JSON).
    pub fn descriptor_on(&mut self, dev: u8, time_ns: u64, json: serde_json::Value) {
        self.push(Record::Descriptor { dev, time_ns, json });
    }

    /// JSON to `/calibration`, `/skeleton`, `/meta` or `/events`.
    pub fn json(&mut self, topic: &'static str, time_ns: u64, json: serde_json::Value) {
        self.push(Record::Json {
            topic,
            time_ns,
            json,
        });
    }

    /// An `/events` entry `{"kind": kind}`.
    pub fn event(&mut self, time_ns: u64, kind: &str) {
        self.json(recording::TOPIC_EVENTS, time_ns, json!({ "kind": kind }));
    }

    fn push(&mut self, rec: Record) {
        let Some(tx) = &self.tx else { return };
        // Rare records that waited go first, in order.
        while let Some(front) = self.backlog.pop_front() {
            match tx.try_send(front) {
                Ok(()) => {}
                Err(TrySendError::Full(r)) => {
                    self.backlog.push_front(r);
                    break;
                }
                Err(TrySendError::Disconnected(_)) => {
                    self.dropped
                        .fetch_add(1 + self.backlog.len() as u64, Ordering::Relaxed);
                    self.backlog.clear();
                }
            }
        }
        if self.unreported > 0 && self.backlog.is_empty() && !tx.is_full() {
            let time_ns = match &rec {
                Record::Raw { rx_ns, .. } => *rx_ns,
                _ => crate::recording::wall_ns(),
            };
            if tx
                .try_send(Record::Dropped {
                    time_ns,
                    count: self.unreported,
                })
                .is_ok()
            {
                self.unreported = 0;
            }
        }
        let per_sample = rec.is_per_sample();
        if !self.backlog.is_empty() {
            if per_sample {
                self.count_drop();
            } else {
                self.backlog.push_back(rec);
            }
            return;
        }
        match tx.try_send(rec) {
            Ok(()) => {}
            Err(TrySendError::Full(r)) if !per_sample => self.backlog.push_back(r),
            Err(_) => self.count_drop(),
        }
    }

    fn count_drop(&mut self) {
        self.unreported += 1;
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// Hands over what is left, reports unreported drops, and waits for the writer to finish the take.
    pub fn finish(mut self) -> anyhow::Result<TakeSummary> {
        if let Some(tx) = self.tx.take() {
            let deadline = Instant::now() + SHUTDOWN_WAIT;
            for rec in std::mem::take(&mut self.backlog) {
                if tx.send_deadline(rec, deadline).is_err() {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    self.unreported += 1;
                }
            }
            if self.unreported > 0 {
                let _ = tx.send_deadline(
                    Record::Dropped {
                        time_ns: crate::recording::wall_ns(),
                        count: self.unreported,
                    },
                    deadline,
                );
            }
        }
        let thread = self.thread.take().context("recorder already finished")?;
        match thread.join() {
            Ok(r) => r,
            Err(_) => anyhow::bail!("the recorder thread panicked"),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Dropped without finish (an error path): hang up and let the writer finish the take.
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The writer thread: records in, take out. Poses that arrive before the skeleton (the T-pose hold's poses are
/// solved, and sent, just before the calibration that completes it) wait until it is written.
fn writer_main(
    mut w: TakeWriter,
    dev: Vec<DeviceChannels>,
    rx: Receiver<Record>,
    mut ros: Option<Box<dyn PoseChannels>>,
) -> anyhow::Result<TakeSummary> {
    let mut next_flush = Instant::now() + FLUSH_EVERY;
    let mut skeleton = false;
    let mut held: Vec<Record> = Vec::new();
    // `/tf` needs the performer skeleton's offsets: from the take's `/skeleton`, else the template's.
    let mut tf = crate::formats::foxglove::TfEncoder::template();
    loop {
        // Look at the queue every DRAIN_EVERY and take what came, rather than block on it: a blocked receiver
        // would be woken (a syscall, and often a preemption) by the capture thread's every record.
        match rx.try_recv() {
            Ok(rec) => {
                if let Record::Json {
                    topic: recording::TOPIC_SKELETON,
                    ..
                } = rec
                {
                    if skeleton {
                        continue;
                    }
                    if let Record::Json { json, .. } = &rec {
                        if let Ok(s) =
                            serde_json::from_value::<mocap_solve::skeleton::Skeleton>(json.clone())
                        {
                            tf = crate::formats::foxglove::TfEncoder::new(&s);
                            if let Some(r) = ros.as_mut() {
                                r.set_skeleton(&s);
                            }
                        }
                    }
                    write(&mut w, &dev, &mut tf, ros.as_deref_mut(), rec)?;
                    skeleton = true;
                    for h in held.drain(..) {
                        write(&mut w, &dev, &mut tf, ros.as_deref_mut(), h)?;
                    }
                } else if !skeleton && matches!(rec, Record::Pose { .. }) {
                    held.push(rec);
                } else {
                    if let Record::Json {
                        topic: recording::TOPIC_META,
                        json,
                        ..
                    } = &rec
                    {
                        if let Some(name) = json["performer_name"].as_str() {
                            if let Some(r) = ros.as_mut() {
                                r.set_performer(name);
                            }
                        }
                    }
                    write(&mut w, &dev, &mut tf, ros.as_deref_mut(), rec)?;
                }
            }
            Err(TryRecvError::Empty) => std::thread::sleep(DRAIN_EVERY),
            Err(TryRecvError::Disconnected) => break,
        }
        if Instant::now() >= next_flush {
            w.flush()?;
            next_flush = Instant::now() + FLUSH_EVERY;
        }
    }
    for h in held {
        write(&mut w, &dev, &mut tf, ros.as_deref_mut(), h)?;
    }
    w.finish()
}

fn write(
    w: &mut TakeWriter,
    devs: &[DeviceChannels],
    tf: &mut crate::formats::foxglove::TfEncoder,
    ros: Option<&mut (dyn PoseChannels + 'static)>,
    rec: Record,
) -> anyhow::Result<()> {
    let dev_of = |i: u8| {
        devs.get(usize::from(i))
            .context("record for a device the take does not have")
    };
    match rec {
        Record::Raw {
            dev,
            rx_ns,
            len,
            bytes,
        } => w.write_raw(dev_of(dev)?, rx_ns, &bytes[..len as usize]),
        Record::Pose {
            time_ns,
            seq,
            t_us,
            flags,
            root,
            local,
        } => {
            w.write_pose(
                recording::TOPIC_POSE_SOLVED,
                time_ns,
                seq,
                t_us,
                flags,
                root,
                &local,
            )?;
            // The same pose for Foxglove, serialised here on the writer thread (never on the capture thread).
            w.write_tf(time_ns, tf.encode(time_ns, root, &local))?;
            match ros {
                Some(r) => r.write(w, time_ns, root, &local),
                None => Ok(()),
            }
        }
        Record::Descriptor { dev, time_ns, json } => {
            w.write_descriptor(dev_of(dev)?, time_ns, &json)
        }
        Record::Json {
            topic,
            time_ns,
            json,
        } => w.write_json(topic, time_ns, &json),
        Record::Dropped { time_ns, count } => w.write_json(
            recording::TOPIC_EVENTS,
            time_ns,
            &json!({ "kind": "dropped", "count": count }),
        ),
    }
}

#[cfg(test)]
mod tests;
