//! Faults a capture must survive, replayed through the daemon's real paths: the suit emulator (and glove emulators)
//! on pseudo-terminals, the real drivers, the live capture loop, the recorder and the take reader; `mocapd run` as a
//! subprocess for a full disk, Ctrl-C and `kill -9`. Only the device side of the wire is wrapped: [`Tap`] applies a
//! fault plan to each frame the emulator writes and keeps a copy of exactly what went into the pty.
//!
//! Every test checks the invariants that apply through [`check_take`]: the raw bytes in the take are exactly the
//! bytes the port delivered; every pose not marked filled comes from a sample frame that reached the host intact
//! (and, with a known calibration, has the rotations a clean replay gives that sample); the timeline has no skipped
//! frames (gaps filled and flagged, restarts flagged); the counters account for every sample sent.
//!
//! One module per fault family: [`link`] (the wire), [`replug`] (the suit's port), [`gloves`], [`sinks`], [`process`]
//! (`mocapd run` killed, interrupted, out of disk); this module holds the clean session, the device side of the wire
//! and the checker they share.
//!
//! Real-time tests: they assert on content, with generous timeouts, never on timing (except the 2 s reconnect
//! bound the issue demands, measured from the moment the port reappears).
//!
//! Inventory (issue 6): fault → what covered it before → what this file adds.
//! - open mid-frame / mid-stream: `drivers/tests/it/{garbage,driver}.rs` (decoder, replay) → over a pty into a take:
//!   [`link::opened_mid_frame_in_a_running_stream`].
//! - bit errors, dropped bytes: `garbage.rs` (decoder only) → through the daemon, poses checked against a clean
//!   replay: [`link::bit_errors_one_in_a_thousand_bytes`], [`link::dropped_bytes_one_in_a_thousand`].
//! - seq gaps, clock wrap: `driver.rs` (replay), `pty.rs` (driver) → filled, flagged, counted in a take:
//!   [`link::sequence_gaps_are_filled_and_flagged`], [`link::suit_clock_wraps_mid_take`].
//! - MAG, STALE: driver counters only → the solver keeps the last good value: [`link::mag_and_stale_words_keep_the_last_good_value`].
//! - LOG, STATUS interleaved: the emulator's STATUS only → injected between samples: [`link::log_and_status_interleaved_with_samples`].
//! - descriptor corrupted or missing: `driver.rs` (one lost CHANNEL, replay) → IDENT and CHANNEL damaged or lost over
//!   a pty: [`link::corrupted_channel_descriptor_is_asked_for_again`], [`link::missing_descriptor_messages_are_asked_for_again`].
//! - unplug/replug: `tests/live.rs` (a reopen closure handing a new pty, no path) → by path, same and another name,
//!   a foreign suit, a reboot on the same port, 2 s bound: the `replug::suit_*` tests and
//!   [`replug::a_different_suit_on_the_new_path_is_reported_not_recorded`].
//! - gloves: reopen threads, untested for unplug → each model unplugged and replugged: the `gloves::*_unplugged_and_replugged_*` tests.
//! - sink stalls / vanishes: `tests/vmc.rs` (a receiver that never reads) → one that goes and comes back:
//!   [`sinks::vmc_receiver_vanishes_and_comes_back`].
//! - disk full: nothing → [`process::disk_full_during_a_take_capture_goes_on_and_says_so`].
//! - kill -9: `tests/it/recording/killed.rs` (a child writer, not the daemon) → `mocapd run` killed:
//!   [`process::kill_9_during_a_take_recovers_up_to_the_last_chunk`].
//! - Ctrl-C: nothing → [`process::ctrl_c_during_a_take_leaves_a_clean_indexed_file`].

use mocap_drivers::exo1::*;
use mocap_drivers::{SerialTransport, Transport, TransportError};
use mocap_solve::solver::{Calibration, SolvedPose, SolverConfig};
use mocapd::capture::{self, CaptureOptions, CaptureReport, SuitPorts};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions};
use mocapd::recording::{PoseRecord, Take, POSE_FLAG_FILLED, POSE_FLAG_GAP};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

mod gloves;
mod link;
mod process;
mod replug;
mod sinks;

/// The suit rate of every test stream.
const RATE: u16 = 500;
/// The largest reconnect time the issue allows, from the port reappearing to the first new pose.
const RECONNECT_BOUND: Duration = Duration::from_secs(2);

// The pty/fork lock is the binary's (see `support`): `ptys()` for tests whose unplug matters, `forks()` while a
// test spawns `mocapd`, `alone()` for the tests that spawn `mocapd run` on a suit of their own.
use crate::support::suit::VirtualSuit;
use crate::support::temp_dir;
use crate::support::{alone, forks, ptys, wall_ns};

// ---------------------------------------------------------------------------------------------
// The clean session every test plays, and its poses from a clean replay.

struct Session {
    descriptor: Descriptor,
    samples: Vec<Sample>,
    /// The clean replay's pose of `samples[k]`, at index k.
    reference: Vec<SolvedPose>,
    /// The clean replay's calibration (from the T-pose hold).
    calibration: Calibration,
}

fn session() -> &'static Session {
    static S: OnceLock<Session> = OnceLock::new();
    S.get_or_init(|| {
        let bvh = Bvh::from_path(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/data/motion/cmu_max_jumping_jacks.bvh"),
        )
        .unwrap();
        let mut descriptor = default_layout();
        descriptor.ident.rate_hz = RATE;
        let opts = SynthOptions {
            rate_hz: RATE,
            seconds: Some(3.0),
            descriptor,
            ..SynthOptions::default()
        };
        let s = synth::synthesize(&bvh, "jumping jacks", &opts).unwrap();
        let (descriptor, samples) =
            capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
        let chunks = s
            .chunks
            .iter()
            .map(|(t, b)| mocap_drivers::ReplayChunk {
                rx_time_ns: *t,
                data: b.clone(),
            })
            .collect();
        let r = mocap_solve::pipeline::replay_chunks(chunks, SolverConfig::default(), |_, _| {})
            .unwrap();
        assert_eq!(r.poses.len(), samples.len());
        for (k, p) in r.poses.iter().enumerate() {
            assert_eq!((p.seq, p.flags), (k as u64, 0), "clean replay");
        }
        Session {
            descriptor,
            samples,
            reference: r.poses,
            calibration: r.calibration.expect("clean replay calibrates"),
        }
    })
}

fn stored(cal: &Calibration) -> SolverConfig {
    SolverConfig {
        calibration: Some(cal.clone()),
        ..SolverConfig::default()
    }
}

// ---------------------------------------------------------------------------------------------
// The device side of the wire.

/// One frame the emulator wrote, as it went into the pty.
#[derive(Debug, Clone, Copy)]
struct Frame {
    /// Offset in [`Wire::bytes`].
    at: usize,
    len: usize,
    kind: u8,
    /// SAMPLE frames: raw seq and t_us.
    sample: Option<(u16, u32)>,
    /// The frame reached the wire as a valid frame (unchanged, or rewritten by the plan into another valid one).
    ok: bool,
    /// When the emulator wrote it (for a sample: when the suit sent it).
    sent: Instant,
}

/// Everything that went into one pty from the device side.
#[derive(Debug, Default, Clone)]
struct Wire {
    bytes: Vec<u8>,
    frames: Vec<Frame>,
}

impl Wire {
    fn samples(&self) -> impl Iterator<Item = (&Frame, u16, u32)> {
        self.frames
            .iter()
            .filter_map(|f| f.sample.map(|(s, t)| (f, s, t)))
    }
}

/// What a plan does with one frame: the bytes to put on the wire instead, and whether the frame stays valid.
type Plan = Box<dyn FnMut(&Message<'_>, &[u8], &mut Vec<u8>) -> bool + Send>;

fn clean() -> Plan {
    Box::new(|_, data, out| {
        out.extend_from_slice(data);
        true
    })
}

fn frame_of(m: &Message<'_>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(m, &mut out).unwrap();
    out[..n].to_vec()
}

/// The emulator's transport: each write (one frame) goes through the plan, then to the pty; what went in is kept.
struct Tap<T> {
    inner: T,
    plan: Plan,
    wire: Arc<Mutex<Wire>>,
    /// Writes before the host spoke are lost, as on a USB port nobody has open.
    wait_for_host: bool,
    heard: bool,
}

impl<T: Transport> Transport for Tap<T> {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let n = self.inner.read(buf, timeout)?;
        self.heard |= n > 0;
        Ok(n)
    }

    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        if self.wait_for_host && !self.heard {
            return Ok(());
        }
        let mut out = Vec::new();
        let (mut kind, mut sample, mut ok) = (0u8, None, true);
        let mut decoded = false;
        StreamDecoder::new().push(data, |m| {
            let Ok(m) = m else { return };
            decoded = true;
            kind = m.msg_type();
            if let Message::Sample(s) = &m {
                sample = Some((s.seq, s.t_us));
            }
            ok = (self.plan)(&m, data, &mut out);
        });
        assert!(decoded, "the emulator writes one frame per write");
        self.inner.write(&out)?;
        let mut w = self.wire.lock().unwrap();
        let at = w.bytes.len();
        w.frames.push(Frame {
            at,
            len: out.len(),
            kind,
            sample,
            ok,
            sent: Instant::now(),
        });
        w.bytes.extend_from_slice(&out);
        Ok(())
    }
}

/// A virtual suit (`support::suit`) playing `samples` through a [`Tap`]; stays connected after its samples until
/// unplugged.
struct Suit {
    wire: Arc<Mutex<Wire>>,
    emulator: Option<VirtualSuit<Tap<SerialTransport>>>,
}

impl Suit {
    fn spawn(
        transport: SerialTransport,
        samples: Vec<Sample>,
        cfg: EmulatorConfig,
        plan: Plan,
        wait_for_host: bool,
    ) -> Suit {
        let wire = Arc::new(Mutex::new(Wire::default()));
        let tap = Tap {
            inner: transport,
            plan,
            wire: wire.clone(),
            wait_for_host,
            heard: false,
        };
        Suit {
            wire,
            emulator: Some(VirtualSuit::spawn(tap, samples, false, cfg)),
        }
    }

    fn wire(&self) -> Wire {
        self.wire.lock().unwrap().clone()
    }

    /// Pulls the plug: the emulator stops and its end of the pty closes.
    fn unplug(&mut self) -> EmulatorStats {
        self.emulator.take().unwrap().finish()
    }
}

fn emulator_cfg(t0_us: u32, boot_log: bool) -> EmulatorConfig {
    EmulatorConfig {
        descriptor: session().descriptor.clone(),
        realtime: true,
        boot_log,
        t0_us,
        status_every_s: 0.25,
    }
}

// A port that comes and goes: the daemon opens it by path (a symlink to a pty's device end, as udev makes them);
// the suit emulator sits on the master end.

/// A suit plugged in at `dir/name`.
struct Plugged {
    suit: Suit,
    link: PathBuf,
    /// The pty's device end stays open here, so the pty lives until unplugged.
    _keep: serialport::TTYPort,
}

fn plug(dir: &Path, name: &str, samples: Vec<Sample>, cfg: EmulatorConfig) -> (Plugged, Instant) {
    use serialport::SerialPort;
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let pts = slave.name().unwrap();
    let suit = Suit::spawn(
        SerialTransport::from_tty(master),
        samples,
        cfg,
        clean(),
        true,
    );
    let link = dir.join(name);
    std::os::unix::fs::symlink(&pts, &link).unwrap();
    let at = Instant::now();
    (
        Plugged {
            suit,
            link,
            _keep: slave,
        },
        at,
    )
}

impl Plugged {
    /// Waits for the daemon to read what the suit sent, then pulls the plug and removes the port.
    fn unplug(mut self) -> Wire {
        std::thread::sleep(Duration::from_millis(200));
        self.suit.unplug();
        std::fs::remove_file(&self.link).unwrap();
        self.suit.wire()
    }
}

// ---------------------------------------------------------------------------------------------
// The shared checker.

/// What one connection of a take must match: the wire of its suit, from byte `skip` on (what the host read before
/// the daemon opened the port), and which clean sample a raw seq is (`offset + seq`), when the calibration is the
/// clean replay's.
struct Conn<'a> {
    wire: &'a Wire,
    skip: usize,
    offset: Option<usize>,
}

/// Checks the invariants of a take made over `conns` (in connection order).
fn check_take(what: &str, take: &Take, report: &CaptureReport, conns: &[Conn<'_>]) {
    let s = session();
    // The raw bytes in the take are exactly the bytes the port delivered: the wires, in order, each up to where
    // the daemon stopped reading (bytes after that were never delivered, and hold no sample).
    let exo = take.devices.iter().find(|d| d.name == "exo").expect("exo");
    let raw: Vec<u8> = exo
        .raw
        .iter()
        .flat_map(|(_, b)| b.iter().copied())
        .collect();
    let mut at = 0;
    for (i, c) in conns.iter().enumerate() {
        let delivered = &c.wire.bytes[c.skip..];
        let rest = &raw[at..];
        let n = if i + 1 == conns.len() {
            rest.len()
        } else {
            delivered.len()
        };
        assert!(
            n <= delivered.len() && rest[..n] == delivered[..n],
            "{what}: connection {i}: the take's raw bytes differ from the wire ({} recorded, {} on the wire)",
            rest.len(),
            delivered.len()
        );
        let unread = c
            .wire
            .samples()
            .filter(|(f, _, _)| f.at + f.len > c.skip + n)
            .count();
        assert_eq!(
            unread, 0,
            "{what}: connection {i}: sample frames on the wire after the take's raw bytes end"
        );
        at += n;
    }
    assert_eq!(at, raw.len(), "{what}: more raw bytes than on the wires");

    // The timeline: consecutive seqs, filled gaps flagged, a restart only at a pose flagged GAP.
    let poses = &take.solved;
    assert_eq!(poses.len() as u64, report.poses, "{what}: poses recorded");
    assert_eq!(report.recorder_drops, 0, "{what}");
    let mut segments: Vec<Vec<&PoseRecord>> = vec![Vec::new()];
    for (k, p) in poses.iter().enumerate() {
        if k > 0 && p.flags & POSE_FLAG_GAP != 0 {
            segments.push(Vec::new());
        } else if k > 0 {
            assert_eq!(
                p.seq,
                poses[k - 1].seq + 1,
                "{what}: pose {k} skips from seq {} to {} without a gap flag",
                poses[k - 1].seq,
                p.seq
            );
            assert!(
                p.t_us > poses[k - 1].t_us,
                "{what}: pose {k}: time goes back"
            );
        }
        segments.last_mut().unwrap().push(p);
    }
    assert_eq!(
        segments.len(),
        conns.len(),
        "{what}: one timeline segment per connection"
    );
    let filled = poses
        .iter()
        .filter(|p| p.flags & POSE_FLAG_FILLED != 0)
        .count() as u64;
    assert_eq!(
        filled, report.lost_samples,
        "{what}: every lost sample is a filled pose"
    );

    // Every pose not filled comes from a sample frame that reached the host valid, and with the clean calibration
    // it has the rotations the clean replay gives that sample.
    let mut sent = 0u64;
    for (i, (c, seg)) in conns.iter().zip(&segments).enumerate() {
        let ok: std::collections::HashSet<(u16, u32)> = c
            .wire
            .samples()
            .filter(|(f, _, _)| f.ok && f.at >= c.skip)
            .map(|(_, s, t)| (s, t))
            .collect();
        sent += c.wire.samples().filter(|(f, _, _)| f.at >= c.skip).count() as u64;
        for p in seg.iter().filter(|p| p.flags & POSE_FLAG_FILLED == 0) {
            assert!(
                ok.contains(&(p.seq as u16, p.t_us as u32)),
                "{what}: connection {i}: pose seq {} t {} has no intact sample frame",
                p.seq,
                p.t_us
            );
            if let Some(off) = c.offset {
                let r = &s.reference[off + p.seq as usize];
                for (b, (q, w)) in p.rotations.iter().zip(&r.local).enumerate() {
                    let d = (glam::Vec4::from(*q) - glam::Vec4::from(*w))
                        .abs()
                        .max_element();
                    assert!(
                        d <= 1e-5,
                        "{what}: connection {i}: seq {} bone {b}: {q} vs clean {w}",
                        p.seq
                    );
                }
            }
        }
    }
    // Counters: every sample sent is solved, counted lost (a seq gap) or counted discarded (no descriptor yet).
    let solved = poses.len() as u64 - filled;
    assert_eq!(report.samples, solved, "{what}: {report:?}");
    assert_eq!(
        sent,
        report.samples + report.lost_samples + report.discarded_samples,
        "{what}: samples sent vs solved + lost + discarded: {report:?}"
    );
    assert!(
        !take.events.iter().any(|e| e["kind"] == "dropped"),
        "{what}: {:?}",
        take.events
    );
}

fn event_kinds(take: &Take) -> Vec<String> {
    take.events
        .iter()
        .filter_map(|e| e["kind"].as_str().map(str::to_owned))
        .collect()
}
