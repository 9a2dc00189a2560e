//! What the capture loop shares with live sinks besides poses: the newest raw sensor values per sample, a status
//! snapshot once per interval, the performer skeleton once calibrated, and the control actions (calibrate, start
//! and stop recording) the sinks send back.
//!
//! **Overflow policy:** sensor frames go through a bounded drop-oldest queue of fixed-size `Copy` values (the
//! per-sample path allocates nothing and takes no lock); the status and skeleton are behind mutexes written only
//! on the rare paths (once per status interval, once per calibration); control actions go through a small
//! bounded queue the capture loop polls with `try_recv` (full: the action is refused, the caller says so).

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use mocap_solve::skeleton::Skeleton;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Sensor frames queued: 64 ms at 1000 Hz (the web sink takes the newest per device at each send).
pub const SENSOR_QUEUE: usize = 64;
/// Control actions queued.
pub const CONTROL_QUEUE: usize = 8;
/// Raw values one sensor frame carries (the EXO-1's channel limit; gloves have fewer).
pub const MAX_VALUES: usize = mocap_drivers::exo1::MAX_CHANNELS;

/// An action a sink asks the capture loop to take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Re-take the suit's zeros from the performer's T-pose over the next moment.
    Calibrate,
    /// Open a new take in the recording folder.
    StartRecording,
    /// Finish the current take.
    StopRecording,
}

impl Control {
    pub fn as_str(self) -> &'static str {
        match self {
            Control::Calibrate => "calibrate",
            Control::StartRecording => "record/start",
            Control::StopRecording => "record/stop",
        }
    }
}

/// One device's raw sample, copied as decoded.
#[derive(Debug, Clone, Copy)]
pub struct SensorFrame {
    /// Index in [`LiveFeed::devices`] (0 = the suit).
    pub device: u8,
    pub seq: u64,
    /// Device clock, µs (the suit's; 0 for gloves).
    pub t_us: u64,
    /// Host receive time, ns since the UNIX epoch.
    pub rx_ns: u64,
    pub n: u8,
    pub values: [u16; MAX_VALUES],
    pub quat: Option<[i16; 4]>,
    pub feet: Option<u8>,
}

impl SensorFrame {
    /// A frame of `values` (at most [`MAX_VALUES`] of them are kept), copied into the fixed array.
    pub fn new(
        device: u8,
        seq: u64,
        t_us: u64,
        rx_ns: u64,
        values: &[u16],
        quat: Option<[i16; 4]>,
        feet: Option<u8>,
    ) -> Self {
        let n = values.len().min(MAX_VALUES);
        let mut v = [0u16; MAX_VALUES];
        v[..n].copy_from_slice(&values[..n]);
        SensorFrame {
            device,
            seq,
            t_us,
            rx_ns,
            n: n as u8,
            values: v,
            quat,
            feet,
        }
    }

    pub fn values(&self) -> &[u16] {
        &self.values[..usize::from(self.n).min(MAX_VALUES)]
    }
}

/// One device on the status line.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DeviceStatus {
    pub name: String,
    /// `exo1` or the glove model.
    pub kind: String,
    pub connected: bool,
    pub state: String,
    /// Samples per second over the last interval.
    pub rate_hz: f64,
    pub samples: u64,
    /// Samples lost on the link (sequence gaps).
    pub lost: u64,
    pub decode_errors: u64,
    /// From the suit's STATUS message.
    pub battery_mv: Option<u16>,
    pub temperature_c: Option<f32>,
    /// Samples the suit could not send (its STATUS).
    pub device_dropped: Option<u16>,
    pub latency_p50_ms: Option<f32>,
    pub latency_max_ms: Option<f32>,
}

/// A sink's counters on the status line.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SinkStatus {
    pub name: String,
    pub queued: u64,
    pub dropped: u64,
    pub sent: u64,
    pub errors: u64,
    pub lagged: u64,
}

impl From<&super::SinkStats> for SinkStatus {
    fn from(s: &super::SinkStats) -> Self {
        SinkStatus {
            name: s.name.clone(),
            queued: s.queued.load(Ordering::Relaxed),
            dropped: s.dropped.load(Ordering::Relaxed),
            sent: s.sent.load(Ordering::Relaxed),
            errors: s.errors.load(Ordering::Relaxed),
            lagged: s.lagged.load(Ordering::Relaxed),
        }
    }
}

/// The capture's status, published once per interval.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LiveStatus {
    pub elapsed_s: f64,
    pub poses: u64,
    pub devices: Vec<DeviceStatus>,
    pub sinks: Vec<SinkStatus>,
    /// The take being written, if any.
    pub recording: Option<String>,
    pub recorder_drops: u64,
    /// Where `record/start` opens takes.
    pub record_dir: String,
    /// The last take finished during this capture.
    pub last_take: Option<String>,
    /// Source of the body calibration in use, if any.
    pub calibration: Option<String>,
    /// What the last control action did.
    pub message: String,
    /// The performer's name (`[performer] name`), if given.
    pub performer: Option<String>,
}

/// The shared state between one capture and its live sinks.
#[derive(Debug)]
pub struct LiveFeed {
    sensors_tx: Sender<SensorFrame>,
    sensors_rx: Receiver<SensorFrame>,
    /// Sensor frames thrown away because nobody took them in time.
    pub sensor_drops: AtomicU64,
    control_tx: Sender<Control>,
    control_rx: Receiver<Control>,
    status: Mutex<Option<LiveStatus>>,
    /// Bumped at every status publication.
    pub status_seq: AtomicU64,
    skeleton: Mutex<Option<Skeleton>>,
    pub skeleton_seq: AtomicU64,
    devices: Mutex<Vec<String>>,
    pub devices_seq: AtomicU64,
    encoder_channels: Mutex<Vec<(usize, String)>>,
    /// Bumped at every [`LiveFeed::set_encoder_channels`].
    pub encoder_channels_seq: AtomicU64,
}

impl LiveFeed {
    pub fn new() -> Arc<Self> {
        let (sensors_tx, sensors_rx) = bounded(SENSOR_QUEUE);
        let (control_tx, control_rx) = bounded(CONTROL_QUEUE);
        Arc::new(LiveFeed {
            sensors_tx,
            sensors_rx,
            sensor_drops: AtomicU64::new(0),
            control_tx,
            control_rx,
            status: Mutex::new(None),
            status_seq: AtomicU64::new(0),
            skeleton: Mutex::new(None),
            skeleton_seq: AtomicU64::new(0),
            devices: Mutex::new(Vec::new()),
            devices_seq: AtomicU64::new(0),
            encoder_channels: Mutex::new(Vec::new()),
            encoder_channels_seq: AtomicU64::new(0),
        })
    }

    /// Queues a sensor frame; never blocks, never allocates (drop-oldest).
    pub fn publish_sensors(&self, f: &SensorFrame) {
        let mut f = *f;
        loop {
            match self.sensors_tx.try_send(f) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    f = back;
                    if self.sensors_rx.try_recv().is_ok() {
                        self.sensor_drops.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
    }

    /// The sensor frames queued so far.
    pub fn sensors(&self) -> &Receiver<SensorFrame> {
        &self.sensors_rx
    }

    /// Asks the capture loop for `c`; false if its queue is full.
    pub fn request(&self, c: Control) -> bool {
        self.control_tx.try_send(c).is_ok()
    }

    /// The next action asked for, if any (the capture loop polls this).
    pub fn next_control(&self) -> Option<Control> {
        self.control_rx.try_recv().ok()
    }

    pub fn set_status(&self, s: LiveStatus) {
        if let Ok(mut g) = self.status.lock() {
            *g = Some(s);
        }
        self.status_seq.fetch_add(1, Ordering::Release);
    }

    pub fn status(&self) -> Option<LiveStatus> {
        self.status.lock().ok().and_then(|g| g.clone())
    }

    pub fn set_skeleton(&self, s: &Skeleton) {
        if let Ok(mut g) = self.skeleton.lock() {
            *g = Some(s.clone());
        }
        self.skeleton_seq.fetch_add(1, Ordering::Release);
    }

    pub fn skeleton(&self) -> Option<Skeleton> {
        self.skeleton.lock().ok().and_then(|g| g.clone())
    }

    /// Names the capture's devices (index = [`SensorFrame::device`]).
    pub fn set_devices(&self, names: Vec<String>) {
        if let Ok(mut g) = self.devices.lock() {
            *g = names;
        }
        self.devices_seq.fetch_add(1, Ordering::Release);
    }

    pub fn devices(&self) -> Vec<String> {
        self.devices.lock().map(|g| g.clone()).unwrap_or_default()
    }

    /// Names the suit's channels whose calibrated values the poses carry ([`SolvedPose::encoders`]): (channel
    /// index, descriptor channel name), set once per suit descriptor like the skeleton.
    ///
    /// [`SolvedPose::encoders`]: mocap_solve::solver::SolvedPose::encoders
    pub fn set_encoder_channels(&self, channels: &[(usize, String)]) {
        if let Ok(mut g) = self.encoder_channels.lock() {
            if g.as_slice() == channels {
                return;
            }
            *g = channels.to_vec();
        }
        self.encoder_channels_seq.fetch_add(1, Ordering::Release);
    }

    pub fn encoder_channels(&self) -> Vec<(usize, String)> {
        self.encoder_channels
            .lock()
            .map(|g| g.clone())
            .unwrap_or_default()
    }
}
