//! Live capture, the demo and device listing: `mocapd run`, `mocapd demo`, `mocapd devices` and `mocapd udev-rules`.
//!
//! [`capture`] is the live path, on the calling thread: `run::Capture` is the loop (a state machine of small
//! steps), `link::Link` the suit's port (open, reopen, identify: the take's suit, another suit, lost, no
//! answer), `session::Session` the one match over the suit's driver events, feeding the `SuitPipeline` shared
//! with replay, each pose to a sink and everything worth keeping to the [`Recorder`] thread, with a status line
//! every second. `run` (in `cmd`) captures a suit on a serial port and reopens it when it is unplugged
//! (keeping the calibration); `demo` plays a bundled recording through a suit emulator on a pseudo-terminal and
//! captures it exactly as `run` would.
//!
//! `run` finds the suit through [`SuitPorts`] (a path, a glob or `auto`) on every reopen and recognises it by its
//! IDENT serial: a reopened port's bytes wait until its descriptor says it is the take's suit; another suit is
//! reported once and not recorded, and its port is no reconnect.
//!
//! With a live feed (`--web`), the capture loop also publishes raw sensor values per sample, a status snapshot
//! per interval and the skeleton, and polls the feed's control queue: `calibrate` re-takes the suit's zeros
//! from the next [`RECALIBRATE_HOLD_S`] seconds, `record/start` opens a take mid-stream in `--record-dir` (with the
//! suit's handshake reads and the calibration, so it replays), `record/stop` finishes it.
//!
//! **Invariant:** the capture thread never blocks on the recorder or a sink and does not allocate per sample
//! (queue messages are fixed-size; JSON only on the rare paths: descriptor, calibration, events, status lines).

mod calibrate;
mod cmd;
mod demo;
mod devices;
mod gloves;
pub mod hotplug;
mod link;
mod plan;
mod ports;
mod run;
mod session;
mod status;
mod udev;
pub mod usb;

pub use crate::recording::recorder::{Recorder, FLUSH_EVERY, QUEUE_CAPACITY, RAW_CHUNK};
pub use crate::recording::{new_take_in, wall_ns};
pub use calibrate::{calibrate, HOLD};
pub use cmd::{
    calibrate_cmd, reopen_suit, run, start_sinks, start_sinks_with_fallback,
    write_glove_calibration,
};
pub use demo::{demo, glove_session, suit_session};
pub use devices::{driver_for, sysfs_usb, UsbIdent};
pub use gloves::{hardware_opener, GloveSpec, Opener, GLOVE_QUEUE, HAND_HISTORY};
pub use plan::{Calibrations, CharacterPlan, DemoPlan, Record, RunPlan, SinksPlan};
pub use ports::{wildcard_match, SuitPorts, SUIT_USB_ID};
pub use udev::UDEV_RULES;

use crate::recording::TakeSummary;
use crate::sinks::feed::LiveFeed;
use anyhow::{bail, Context};
use mocap_drivers::exo1::DriverConfig;
use mocap_drivers::Hand;
use mocap_drivers::{Transport, TransportError};
use mocap_solve::solver::{Calibration, SolvedPose, SolverConfig};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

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
pub(crate) const MAX_HANDSHAKE_READS: usize = 256;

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
    /// Reopen as soon as `port`'s folder or USB says it may be back ([`hotplug::PortWatcher`]), not only every
    /// [`REOPEN_EVERY`] (default on; off for the polling baseline).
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
    run::Capture::new(transport, None, Vec::new(), opts, stop, sink)?.run()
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
    run::Capture::new(transport, reopen, gloves, opts, stop, sink)?.run()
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
    run::Capture::new(transport, Some(reopen), Vec::new(), opts, stop, sink)?.run()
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

/// `mocapd devices`: serial ports and HID devices with VID:PID and the driver that would claim each.
pub fn devices(watch: bool, watch_dirs: &[PathBuf]) -> anyhow::Result<()> {
    let list = || {
        devices::list()?;
        usb::print_list();
        Ok(())
    };
    if watch || !watch_dirs.is_empty() {
        hotplug::watch(watch_dirs, interrupt_flag(), list)
    } else {
        list()
    }
}
