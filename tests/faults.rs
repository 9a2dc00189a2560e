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
//! Real-time tests: they assert on content, with generous timeouts, never on timing (except the 2 s reconnect
//! bound the issue demands, measured from the moment the port reappears).
//!
//! Inventory (issue 6): fault → what covered it before → what this file adds.
//! - open mid-frame / mid-stream: `drivers/tests/it/{garbage,driver}.rs` (decoder, replay) → over a pty into a take:
//!   [`opened_mid_frame_in_a_running_stream`].
//! - bit errors, dropped bytes: `garbage.rs` (decoder only) → through the daemon, poses checked against a clean
//!   replay: [`bit_errors_one_in_a_thousand_bytes`], [`dropped_bytes_one_in_a_thousand`].
//! - seq gaps, clock wrap: `driver.rs` (replay), `pty.rs` (driver) → filled, flagged, counted in a take:
//!   [`sequence_gaps_are_filled_and_flagged`], [`suit_clock_wraps_mid_take`].
//! - MAG, STALE: driver counters only → the solver keeps the last good value: [`mag_and_stale_words_keep_the_last_good_value`].
//! - LOG, STATUS interleaved: the emulator's STATUS only → injected between samples: [`log_and_status_interleaved_with_samples`].
//! - descriptor corrupted or missing: `driver.rs` (one lost CHANNEL, replay) → IDENT and CHANNEL damaged or lost over
//!   a pty: [`corrupted_channel_descriptor_is_asked_for_again`], [`missing_descriptor_messages_are_asked_for_again`].
//! - unplug/replug: `tests/live.rs` (a reopen closure handing a new pty, no path) → by path, same and another name,
//!   a foreign suit, a reboot on the same port, 2 s bound: the `suit_*` tests and
//!   [`a_different_suit_on_the_new_path_is_reported_not_recorded`].
//! - gloves: reopen threads, untested for unplug → each model unplugged and replugged: the `*_unplugged_and_replugged_*` tests.
//! - sink stalls / vanishes: `tests/vmc.rs` (a receiver that never reads) → one that goes and comes back:
//!   [`vmc_receiver_vanishes_and_comes_back`].
//! - disk full: nothing → [`disk_full_during_a_take_capture_goes_on_and_says_so`].
//! - kill -9: `tests/recording.rs` (a child writer, not the daemon) → `mocapd run` killed:
//!   [`kill_9_during_a_take_recovers_up_to_the_last_chunk`].
//! - Ctrl-C: nothing → [`ctrl_c_during_a_take_leaves_a_clean_indexed_file`].

use mocap_drivers::exo1::*;
use mocap_drivers::{SerialTransport, Transport, TransportError};
use mocapd::bvh::Bvh;
use mocapd::live::{self, CaptureOptions, CaptureReport, SuitPorts};
use mocapd::recording::{PoseRecord, Take, POSE_FLAG_FILLED, POSE_FLAG_GAP};
use mocapd::solver::{Calibration, SolvedPose, SolverConfig};
use mocapd::synth::{self, SynthOptions};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The suit rate of every test stream.
const RATE: u16 = 500;
/// The largest reconnect time the issue allows, from the port reappearing to the first new pose.
const RECONNECT_BOUND: Duration = Duration::from_secs(2);

/// Pseudo-terminals are opened without `O_CLOEXEC` (serialport's `pair()`), so a child spawned while one is open
/// keeps it open for its whole life, and closing "our" end no longer hangs the pty up. Tests that spawn children
/// hold this lock for writing; tests with ptys whose unplug matters hold it for reading.
static FORK: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn ptys() -> std::sync::RwLockReadGuard<'static, ()> {
    FORK.read().unwrap_or_else(|e| e.into_inner())
}

fn forks() -> std::sync::RwLockWriteGuard<'static, ()> {
    FORK.write().unwrap_or_else(|e| e.into_inner())
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn temp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mocapd-faults-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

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
            live::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
        let chunks = s
            .chunks
            .iter()
            .map(|(t, b)| mocap_drivers::ReplayChunk {
                rx_time_ns: *t,
                data: b.clone(),
            })
            .collect();
        let r =
            mocapd::pipeline::replay_chunks(chunks, SolverConfig::default(), |_, _| {}).unwrap();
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

/// A virtual suit playing `samples` through a [`Tap`]; stays connected after its samples until unplugged.
struct Suit {
    wire: Arc<Mutex<Wire>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<EmulatorStats>>,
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
        let stop = Arc::new(AtomicBool::new(false));
        let tap = Tap {
            inner: transport,
            plan,
            wire: wire.clone(),
            wait_for_host,
            heard: false,
        };
        let st = stop.clone();
        let thread = std::thread::Builder::new()
            .name("faults-suit".into())
            .spawn(move || {
                let mut emu = SuitEmulator::new(tap, VecSource::new(samples, false), cfg);
                let stats = emu.run(&st).unwrap();
                // Stay plugged in until told: a closed pty would cut off what the host has not read yet.
                while !st.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(5));
                }
                stats
            })
            .unwrap();
        Suit {
            wire,
            stop,
            thread: Some(thread),
        }
    }

    fn wire(&self) -> Wire {
        self.wire.lock().unwrap().clone()
    }

    /// Pulls the plug: the emulator stops and its end of the pty closes.
    fn unplug(&mut self) -> EmulatorStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Suit {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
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

// ---------------------------------------------------------------------------------------------
// Link faults: one suit over a pty pair, the daemon on the master end.

struct LinkRun {
    take: Take,
    report: CaptureReport,
    wire: Wire,
    skip: usize,
    emulator: EmulatorStats,
}

/// Plays `samples[..n]` through `plan` into a live capture with the clean calibration stored; with `mid_stream` the
/// suit is already streaming (started by an earlier host) and the daemon opens the port in the middle of a frame.
fn run_link(test: &str, n: usize, t0_us: u32, plan: Plan, mid_stream: bool) -> LinkRun {
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir(test);
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let mut host = SerialTransport::from_tty(host);
    let mut suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        s.samples[..n].to_vec(),
        emulator_cfg(t0_us, !mid_stream),
        plan,
        false,
    );
    let mut skip = 0;
    if mid_stream {
        // An earlier host started the stream and went away; whatever it read is gone. Stop inside a frame.
        host.write(&frame_of(&Message::Start { rate_hz: RATE }))
            .unwrap();
        let mut buf = [0u8; 37];
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let inside = {
                let w = suit.wire.lock().unwrap();
                skip >= 3000
                    && w.frames
                        .iter()
                        .any(|f| f.sample.is_some() && f.at < skip && skip < f.at + f.len)
            };
            if inside || Instant::now() > deadline {
                break;
            }
            let want = if skip >= 3000 { 1 } else { buf.len() };
            skip += host
                .read(&mut buf[..want], Duration::from_millis(50))
                .unwrap();
        }
    }
    if mid_stream {
        // Samples pile up before the daemon reads: it meets a stream without IDENT.
        std::thread::sleep(Duration::from_millis(100));
    }
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        solver: stored(&s.calibration),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    // The suit numbers its samples from 0: the last one is n - 1.
    let last = n as u64 - 1;
    let report = live::capture(host, &opts, &done, &mut |p| {
        if p.seq == last {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let emulator = suit.unplug();
    let wire = suit.wire();
    let take = Take::open(&take_path).unwrap();
    assert!(!take.recovered);
    let _ = std::fs::remove_dir_all(&dir);
    LinkRun {
        take,
        report,
        wire,
        skip,
        emulator,
    }
}

impl LinkRun {
    fn check(&self, what: &str) {
        check_take(
            what,
            &self.take,
            &self.report,
            &[Conn {
                wire: &self.wire,
                skip: self.skip,
                offset: Some(0),
            }],
        );
    }

    fn samples_sent(&self) -> usize {
        self.wire.samples().count()
    }
}

/// Faults only between the 50th sample frame and the 30th before the end, so that the first and last samples
/// frame the losses (a loss at either end leaves no seq gap to count it by).
struct Window {
    k: usize,
    n: usize,
}

impl Window {
    fn new(n: usize) -> Self {
        Window { k: 0, n }
    }
    /// Call once per frame; true inside the window.
    fn inside(&mut self, m: &Message<'_>) -> bool {
        let Message::Sample(_) = m else {
            return self.k > 50 && self.k + 30 < self.n;
        };
        self.k += 1;
        self.k > 50 && self.k + 30 < self.n
    }
}

/// xorshift64*.
struct Rng(u64);
impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % n
    }
}

#[test]
fn opened_mid_frame_in_a_running_stream() {
    let r = run_link("midstream", 1200, 5_000, clean(), true);
    r.check("mid-stream");
    assert!(r.skip > 0);
    // The daemon saw samples without IDENT, asked (HELLO), and solved nothing before the descriptor.
    assert!(r.emulator.hellos >= 1, "{:?}", r.emulator);
    assert!(r.report.discarded_samples > 0, "{:?}", r.report);
    assert!(r.report.decode_errors <= 1, "{:?}", r.report);
    let first_pose = r.take.solved.first().expect("poses").seq;
    assert!(first_pose > 0);
    assert_eq!(r.take.devices[0].descriptors.len(), 1);
    eprintln!(
        "mid-stream: opened {} bytes in, {} samples discarded before the descriptor, {} solved",
        r.skip, r.report.discarded_samples, r.report.samples
    );
}

#[test]
fn bit_errors_one_in_a_thousand_bytes() {
    let n = 1500;
    let mut win = Window::new(n);
    let mut rng = Rng(0x5EED_0001);
    let flips = Arc::new(AtomicUsize::new(0));
    let f = flips.clone();
    let plan: Plan = Box::new(move |m, data, out| {
        let inside = win.inside(m);
        let start = out.len();
        out.extend_from_slice(data);
        if !inside {
            return true;
        }
        let mut ok = true;
        for b in &mut out[start..] {
            if rng.below(1000) == 0 {
                *b ^= 1 << rng.below(8);
                f.fetch_add(1, Ordering::Relaxed);
                ok = false;
            }
        }
        ok
    });
    let r = run_link("bitflips", n, 1_000, plan, false);
    r.check("bit errors");
    let flips = flips.load(Ordering::Relaxed) as u64;
    assert!(flips > 50, "{flips} flips");
    assert!(r.report.decode_errors > 0 && r.report.lost_samples > 0);
    eprintln!(
        "bit errors: {flips} bits flipped in {} sample frames, {} frames rejected, {} samples lost and filled, {} solved",
        r.samples_sent(),
        r.report.decode_errors,
        r.report.lost_samples,
        r.report.samples
    );
}

#[test]
fn dropped_bytes_one_in_a_thousand() {
    let n = 1500;
    let mut win = Window::new(n);
    let mut rng = Rng(0x5EED_0002);
    let drops = Arc::new(AtomicUsize::new(0));
    let d = drops.clone();
    let plan: Plan = Box::new(move |m, data, out| {
        if !win.inside(m) {
            out.extend_from_slice(data);
            return true;
        }
        let before = out.len();
        out.extend(data.iter().copied().filter(|_| rng.below(1000) != 0));
        let dropped = data.len() - (out.len() - before);
        d.fetch_add(dropped, Ordering::Relaxed);
        dropped == 0
    });
    let r = run_link("drops", n, 1_000, plan, false);
    r.check("dropped bytes");
    let drops = drops.load(Ordering::Relaxed);
    assert!(drops > 50, "{drops} bytes dropped");
    assert!(r.report.decode_errors > 0 && r.report.lost_samples > 0);
    eprintln!(
        "dropped bytes: {drops} bytes dropped, {} frames rejected, {} samples lost and filled",
        r.report.decode_errors, r.report.lost_samples
    );
}

#[test]
fn sequence_gaps_are_filled_and_flagged() {
    let n = 1500;
    // Whole samples lost on the way: runs of 1, 3, 10 and 40.
    let lose = |k: usize| {
        (200..201).contains(&k)
            || (400..403).contains(&k)
            || (700..710).contains(&k)
            || (1000..1040).contains(&k)
    };
    let mut k = 0;
    let plan: Plan = Box::new(move |m, data, out| {
        if let Message::Sample(_) = m {
            k += 1;
            if lose(k - 1) {
                return false;
            }
        }
        out.extend_from_slice(data);
        true
    });
    let r = run_link("gaps", n, 1_000, plan, false);
    r.check("seq gaps");
    assert_eq!(r.report.lost_samples, 54, "{:?}", r.report);
    assert_eq!(r.report.decode_errors, 0);
    let filled: Vec<u64> = r
        .take
        .solved
        .iter()
        .filter(|p| p.flags & POSE_FLAG_FILLED != 0)
        .map(|p| p.seq)
        .collect();
    let want: Vec<u64> = (0..n as u64).filter(|k| lose(*k as usize)).collect();
    assert_eq!(
        filled, want,
        "the filled poses are exactly the lost samples"
    );
}

#[test]
fn suit_clock_wraps_mid_take() {
    // The suit clock wraps 1 s into the stream.
    let r = run_link("clockwrap", 1200, u32::MAX - 1_000_000, clean(), false);
    r.check("clock wrap");
    let p = &r.take.solved;
    assert!(p.first().unwrap().t_us < u64::from(u32::MAX));
    assert!(p.last().unwrap().t_us > u64::from(u32::MAX));
    for w in p.windows(2) {
        assert_eq!(w[1].t_us - w[0].t_us, 1_000_000 / u64::from(RATE));
    }
    assert_eq!((r.report.lost_samples, r.report.decode_errors), (0, 0));
}

#[test]
fn mag_and_stale_words_keep_the_last_good_value() {
    // Channel 27 is the left knee (LeftLowerLeg's only stage): STALE on every 10th sample, MAG on the 5th of ten.
    let knee = mocapd::humanoid::idx::L_LOWER_LEG;
    let mut k = 0u64;
    let plan: Plan = Box::new(move |m, data, out| {
        let Message::Sample(s) = m else {
            out.extend_from_slice(data);
            return true;
        };
        k += 1;
        let mut s = *s;
        match (k - 1) % 10 {
            0 if k > 1 => s.words[27] |= WORD_STALE,
            5 => s.words[27] = (s.words[27] ^ 0x155) | WORD_MAG,
            _ => {}
        }
        out.extend(frame_of(&Message::Sample(s)));
        true
    });
    let r = run_link("magstale", 1000, 1_000, plan, false);
    // Without the clean comparison (the held knee differs from the clean one by design); it is done below.
    check_take(
        "MAG and STALE",
        &r.take,
        &r.report,
        &[Conn {
            wire: &r.wire,
            skip: 0,
            offset: None,
        }],
    );
    let take = &r.take;
    let s = session();
    let mut held = 0;
    for w in take.solved.windows(2) {
        let (prev, p) = (&w[0], &w[1]);
        let clean = &s.reference[p.seq as usize];
        for (b, (q, c)) in p.rotations.iter().zip(&clean.local).enumerate() {
            let d = (glam::Vec4::from(*q) - glam::Vec4::from(*c))
                .abs()
                .max_element();
            if b == knee && matches!(p.seq % 10, 0 | 5) {
                assert_eq!(
                    *q, prev.rotations[b],
                    "seq {}: a MAG or STALE knee keeps the last good value",
                    p.seq
                );
                held += 1;
            } else {
                assert!(d <= 1e-5, "seq {} bone {b}: {q} vs clean {c}", p.seq);
            }
        }
    }
    assert!(held >= 180, "{held} held knee values");
    assert_eq!(
        (
            r.report.samples,
            r.report.lost_samples,
            r.report.decode_errors
        ),
        (1000, 0, 0)
    );
}

#[test]
fn log_and_status_interleaved_with_samples() {
    let mut k = 0u64;
    let plan: Plan = Box::new(move |m, data, out| {
        out.extend_from_slice(data);
        if let Message::Sample(_) = m {
            k += 1;
            if k % 7 == 0 {
                out.extend(frame_of(&Message::Log("encoder 27: magnet weak")));
            }
            if k % 11 == 0 {
                out.extend(frame_of(&Message::Status(Status {
                    battery_mv: 3800,
                    temp_c10: 350,
                    dropped: 0,
                    rx_errors: 0,
                })));
            }
        }
        true
    });
    let r = run_link("interleaved", 1200, 1_000, plan, false);
    r.check("LOG and STATUS interleaved");
    assert_eq!(
        (
            r.report.samples,
            r.report.lost_samples,
            r.report.decode_errors
        ),
        (1200, 0, 0)
    );
    let samples = r
        .wire
        .frames
        .iter()
        .filter(|f| f.kind == msg_type::SAMPLE)
        .count();
    assert_eq!(samples, 1200);
}

#[test]
fn corrupted_channel_descriptor_is_asked_for_again() {
    // The first CHANNEL 5 and the first two IDENTs (the boot one and the first answer to HELLO) are damaged.
    let (mut channel5, mut idents) = (0, 0);
    let plan: Plan = Box::new(move |m, data, out| {
        let start = out.len();
        out.extend_from_slice(data);
        let damage = match m {
            Message::Channel(c) if c.index == 5 => {
                channel5 += 1;
                channel5 == 1
            }
            Message::Ident(_) => {
                idents += 1;
                idents <= 2
            }
            _ => false,
        };
        if damage {
            out[start + 3] ^= 0x20;
        }
        !damage
    });
    let r = run_link("descriptor", 800, 1_000, plan, false);
    r.check("corrupted descriptor");
    // Asked again: more than one HELLO reached the suit, and the descriptor in the take is complete.
    assert!(r.emulator.hellos >= 2, "{:?}", r.emulator);
    let d = &r.take.devices[0].descriptors;
    assert_eq!(d.len(), 1);
    assert_eq!(
        d[0],
        mocapd::layout::descriptor_json(&session().descriptor),
        "the descriptor recorded is the whole layout"
    );
    assert!(r.report.decode_errors >= 3);
    assert_eq!(r.report.samples, 800);
}

#[test]
fn missing_descriptor_messages_are_asked_for_again() {
    // The boot IDENT and CHANNEL 12 of the first answer never arrive.
    let mut channel12 = 0;
    let mut idents = 0;
    let plan: Plan = Box::new(move |m, data, out| {
        let lose = match m {
            Message::Ident(_) => {
                idents += 1;
                idents == 1
            }
            Message::Channel(c) if c.index == 12 => {
                channel12 += 1;
                channel12 == 1
            }
            _ => false,
        };
        if !lose {
            out.extend_from_slice(data);
        }
        !lose
    });
    let r = run_link("missingdesc", 800, 1_000, plan, false);
    r.check("missing descriptor");
    assert!(r.emulator.hellos >= 2, "{:?}", r.emulator);
    assert_eq!(r.report.decode_errors, 0);
    assert_eq!(r.report.samples, 800);
}

// ---------------------------------------------------------------------------------------------
// Unplug and replug: the daemon opens the port by path (a symlink to a pty's device end, as udev makes them); the
// suit emulator sits on the master end.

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

/// What the sink saw.
#[derive(Default)]
struct Seen {
    poses: Vec<(Instant, SolvedPose)>,
}

struct ReplugRun {
    take: Take,
    /// The take's file.
    file: Vec<u8>,
    report: CaptureReport,
    wires: Vec<Wire>,
    /// The clean sample each connection starts at.
    offsets: Vec<usize>,
    /// Clean samples played, over all connections.
    samples: usize,
    /// From the port reappearing to the first pose after it (the longest of the reconnects).
    reconnect: Duration,
    poses: Vec<(Instant, SolvedPose)>,
}

/// The suit's clock when it is plugged in.
#[derive(Clone, Copy)]
enum Clock {
    /// A new boot: its clock starts at this µs.
    Boot(u32),
    /// Not rebooted (only unplugged): its clock went on running.
    Continues,
}

/// One connection of a replug run: the port name, the suit's clock, how many of the clean samples (the next
/// ones) it plays.
struct Plug {
    name: &'static str,
    clock: Clock,
    samples: usize,
}

/// Suit A plays `samples[..first]`, is unplugged, and suit B (a new boot: new clock, `t0_b`) plays
/// `samples[first..first + second]` on `second_name`; `extra` may plug other ports before B.
fn replug(
    test: &str,
    spec_of: impl Fn(&Path) -> String,
    second_name: &'static str,
    extra: impl FnOnce(&Path) -> Vec<Plugged> + Send + 'static,
) -> ReplugRun {
    let plugs = vec![
        Plug {
            name: "suit0",
            clock: Clock::Boot(7_000),
            samples: 900,
        },
        Plug {
            name: second_name,
            clock: Clock::Boot(3_000_000_000),
            samples: 600,
        },
    ];
    replugs(test, spec_of, plugs, extra)
}

/// The suit plays each of `plugs` in turn (the first plugged in at the start, each next one half a second after
/// the previous one is unplugged, once its poses are in); `extra` may plug other ports before the second.
fn replugs(
    test: &str,
    spec_of: impl Fn(&Path) -> String,
    plugs: Vec<Plug>,
    extra: impl FnOnce(&Path) -> Vec<Plugged> + Send + 'static,
) -> ReplugRun {
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir(test);
    let mut offsets = vec![0usize];
    for p in &plugs {
        offsets.push(offsets.last().unwrap() + p.samples);
    }
    let total = offsets.pop().unwrap();
    assert!(total <= s.samples.len());
    let Clock::Boot(t0) = plugs[0].clock else {
        panic!("the first connection is a boot")
    };
    let (a, a_at) = plug(
        &dir,
        plugs[0].name,
        s.samples[..plugs[0].samples].to_vec(),
        emulator_cfg(t0, true),
    );
    let spec = spec_of(&dir);
    let mut ports = SuitPorts::new(&spec);
    let (t, _) = ports.open(live::BAUD).unwrap();
    let seen = Arc::new(Mutex::new(Seen::default()));
    let done = Arc::new(AtomicBool::new(false));
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: std::env::var_os("FAULTS_VERBOSE").is_none(),
        port: spec.clone(),
        ..CaptureOptions::default()
    };
    // The studio side: unplug each connection once its poses are in, plug the next half a second later.
    let (seen2, done2, dir2, offsets2) = (seen.clone(), done.clone(), dir.clone(), offsets.clone());
    let studio = std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(40);
        // Until the sink has seen `n` poses, the last one numbered `last` (each boot numbers from 0).
        let wait = |n: usize, last: u64| {
            while Instant::now() < deadline {
                let s = seen2.lock().unwrap();
                if s.poses.len() >= n && s.poses.last().is_some_and(|(_, p)| p.seq == last) {
                    break;
                }
                drop(s);
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        let (mut current, mut booted, mut t0) = (a, a_at, t0);
        let mut wires = Vec::new();
        let mut backs = Vec::new();
        let mut extra = Some(extra);
        let mut others = Vec::new();
        for (i, p) in plugs.iter().enumerate().skip(1) {
            wait(offsets2[i], plugs[i - 1].samples as u64 - 1);
            wires.push(current.unplug());
            std::thread::sleep(Duration::from_millis(500));
            if let Some(extra) = extra.take() {
                others = extra(&dir2);
            }
            t0 = match p.clock {
                Clock::Boot(t) => t,
                Clock::Continues => t0.wrapping_add(booted.elapsed().as_micros() as u32),
            };
            let mut cfg = emulator_cfg(t0, true);
            cfg.descriptor = session().descriptor.clone();
            let from = offsets2[i];
            let (next, back) = plug(
                &dir2,
                p.name,
                session().samples[from..from + p.samples].to_vec(),
                cfg,
            );
            if matches!(p.clock, Clock::Boot(_)) {
                booted = back;
            }
            backs.push(back);
            current = next;
        }
        wait(total, plugs.last().unwrap().samples as u64 - 1);
        std::thread::sleep(Duration::from_millis(200));
        done2.store(true, Ordering::Relaxed);
        (wires, current, backs, others)
    });
    // `run`'s own reopen.
    let mut open = live::reopen_suit(ports, opts.quiet);
    let seen3 = seen.clone();
    let report = live::capture_reconnecting(t, &mut open, &opts, &done, &mut |p| {
        seen3.lock().unwrap().poses.push((Instant::now(), *p));
    })
    .unwrap();
    let (mut wires, last, backs, others) = studio.join().unwrap();
    wires.push(last.unplug());
    drop(others);
    let poses = std::mem::take(&mut seen.lock().unwrap().poses);
    let reconnect = backs
        .iter()
        .zip(&offsets[1..])
        .map(|(back, &from)| {
            let after = poses.get(from).expect("poses after the replug").0;
            after.saturating_duration_since(*back)
        })
        .max()
        .unwrap_or_default();
    let take = Take::open(&take_path).unwrap();
    let file = std::fs::read(&take_path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    ReplugRun {
        take,
        file,
        report,
        wires,
        offsets,
        samples: total,
        reconnect,
        poses,
    }
}

impl ReplugRun {
    fn check(&self, what: &str) {
        let conns: Vec<Conn<'_>> = self
            .wires
            .iter()
            .zip(&self.offsets)
            .map(|(wire, &offset)| Conn {
                wire,
                skip: 0,
                offset: Some(offset),
            })
            .collect();
        check_take(what, &self.take, &self.report, &conns);
        let reconnects = self.wires.len() - 1;
        assert_eq!(
            self.report.reconnects, reconnects as u64,
            "{what}: {:?}",
            self.report
        );
        assert!(
            self.reconnect < RECONNECT_BOUND,
            "{what}: reconnected {:?} after the port came back",
            self.reconnect
        );
        // The calibration is the first connection's T-pose hold, kept: the take holds one, the clean replay's.
        let cal = Calibration::from_json(self.take.calibration.as_ref().unwrap()).unwrap();
        assert_eq!(cal, session().calibration, "{what}");
        assert_eq!(self.report.calibration.as_ref(), Some(&cal));
        // The gap is marked: /events and the flag on the first pose after it.
        let kinds = event_kinds(&self.take);
        assert!(
            kinds.iter().any(|k| k == "disconnected") && kinds.iter().any(|k| k == "reconnected"),
            "{what}: {kinds:?}"
        );
        let gap: Vec<&PoseRecord> = self
            .take
            .solved
            .iter()
            .filter(|p| p.flags & POSE_FLAG_GAP != 0)
            .collect();
        assert_eq!(gap.len(), reconnects, "{what}");
        assert!(
            gap.iter().all(|p| p.seq == 0),
            "{what}: each boot restarts the seq"
        );
        assert_eq!(self.poses.len(), self.samples, "{what}");
        // The take replays into the poses it was captured with, across the replug.
        let again = mocapd::pipeline::replay(&self.take, "exo", SolverConfig::default(), |_, _| {})
            .unwrap();
        assert_eq!(again.poses.len(), self.take.solved.len(), "{what}: replay");
        for (r, p) in again.poses.iter().zip(&self.take.solved) {
            assert_eq!(
                (r.seq, r.t_us, r.flags),
                (p.seq, p.t_us, p.flags),
                "{what}: replay"
            );
            assert_eq!(
                &r.local[..],
                &p.rotations[..],
                "{what}: replay seq {}",
                p.seq
            );
        }
        eprintln!(
            "{what}: reconnected {:.0} ms after the port came back; {} poses, calibration kept ({})",
            self.reconnect.as_secs_f64() * 1e3,
            self.poses.len(),
            cal.source
        );
    }
}

#[test]
fn suit_replugged_under_the_same_path() {
    let r = replug(
        "samepath",
        |d| d.join("suit0").to_string_lossy().into_owned(),
        "suit0",
        |_| Vec::new(),
    );
    r.check("same path");
}

#[test]
fn suit_replugged_under_another_path_found_by_glob() {
    let r = replug(
        "otherpath",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        "suit1",
        |_| Vec::new(),
    );
    r.check("another path");
    assert!(r.report.other_suits.is_empty());
}

#[test]
fn a_take_across_two_unplugs_exports_at_its_real_length() {
    // Unplugged twice for half a second: back on the same port rebooted (its clock restarting far below where it
    // was), then under a new name, not rebooted (its clock went on).
    let plugs = vec![
        Plug {
            name: "suit0",
            clock: Clock::Boot(2_000_000_000),
            samples: 600,
        },
        Plug {
            name: "suit0",
            clock: Clock::Boot(5_000),
            samples: 450,
        },
        Plug {
            name: "suit1",
            clock: Clock::Continues,
            samples: 450,
        },
    ];
    let r = replugs(
        "twounplugs",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        plugs,
        |_| Vec::new(),
    );
    r.check("two unplugs");
    let take = &r.take;
    // Each pose's real time, µs after the first frame the suit sent: the suit paces its samples by its own clock,
    // so within a connection a sample's time is the connection's offset (earliest send time − suit time) plus its
    // suit time.
    let origin = r.wires[0].frames[0].sent;
    let mut conn = 0usize;
    let mut conn_of = Vec::new();
    let mut real_us = Vec::new();
    let offsets: Vec<f64> = r
        .wires
        .iter()
        .map(|w| {
            w.samples()
                .map(|(f, _, t)| f.sent.duration_since(origin).as_secs_f64() * 1e6 - f64::from(t))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    for (i, p) in take.solved.iter().enumerate() {
        if i > 0 && p.flags & POSE_FLAG_GAP != 0 {
            conn += 1;
        }
        let (_, _, t) = r.wires[conn]
            .samples()
            .find(|&(_, seq, t)| u64::from(seq) == p.seq && u64::from(t) == p.t_us & 0xffff_ffff)
            .unwrap_or_else(|| panic!("pose {i} (seq {}) is a sample of connection {conn}", p.seq));
        conn_of.push(conn);
        real_us.push(offsets[conn] + f64::from(t));
    }
    assert_eq!(conn, 2, "three connections");
    let skel: mocapd::skeleton::Skeleton =
        serde_json::from_value(take.skeleton.clone().expect("skeleton")).unwrap();
    let rate = f64::from(RATE);
    let frame_us = 1e6 / rate;
    let length_us = real_us.last().unwrap() - real_us[0];
    let dir = temp_dir("twounplugs-export");
    let take_path = dir.join("take.mcap");
    std::fs::write(&take_path, &r.file).unwrap();
    // An angle (rad) a BVH frame may differ from the pose it holds: the file's 4 decimals of a degree, and f32
    // Euler angles near gimbal lock (0.04° seen).
    const TOL: f32 = 1.5e-3;
    for (how, args) in [
        ("export", vec!["export", "take.mcap", "--out", "export.bvh"]),
        (
            "replay --export",
            vec!["replay", "take.mcap", "--export", "replay.bvh"],
        ),
    ] {
        let out = {
            let _forks = forks();
            Command::new(env!("CARGO_BIN_EXE_mocapd"))
                .args(&args)
                .current_dir(&dir)
                .output()
                .unwrap()
        };
        assert!(
            out.status.success(),
            "{how}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bvh = Bvh::from_path(&dir.join(args[3])).unwrap();
        assert!(
            (bvh.frame_time - 1.0 / rate).abs() < 1e-9,
            "{how}: frame time {}",
            bvh.frame_time
        );
        let n = bvh.num_frames();
        let file_us = (n - 1) as f64 * frame_us;
        eprintln!(
            "{how}: {n} frames ({:.4} s) for a take of {:.4} s ({} poses)",
            file_us / 1e6,
            length_us / 1e6,
            take.solved.len()
        );
        assert!(
            (file_us - length_us).abs() <= frame_us,
            "{how}: the file lasts {file_us:.0} µs, the take {length_us:.0} µs"
        );
        let joint: Vec<usize> = skel
            .joints()
            .iter()
            .map(|j| {
                bvh.joints
                    .iter()
                    .position(|b| b.name == j.name)
                    .expect(&j.name)
            })
            .collect();
        let err = |f: usize, p: &PoseRecord| -> f32 {
            joint
                .iter()
                .zip(&p.rotations)
                .map(|(&k, q)| bvh.local_rotation(f, k).angle_between(*q))
                .fold(0.0, f32::max)
        };
        // Every pose is in the file within one frame of its real time.
        let mut placed = Vec::new();
        for (i, p) in take.solved.iter().enumerate() {
            let e = (real_us[i] - real_us[0]) / frame_us;
            let lo = (e - 1.0).ceil().max(0.0) as usize;
            let hi = ((e + 1.0).floor() as usize).min(n - 1);
            let best = (lo..=hi)
                .min_by(|&a, &b| err(a, p).total_cmp(&err(b, p)))
                .unwrap_or_else(|| panic!("{how}: pose {i} at frame {e:.1}, past the file's end"));
            let wide = (lo.saturating_sub(20)..(hi + 20).min(n - 1))
                .min_by(|&a, &b| err(a, p).total_cmp(&err(b, p)))
                .unwrap();
            assert!(
                err(best, p) <= TOL,
                "{how}: pose {i} (connection {}, seq {}) is not within a frame of frame {e:.2}: {:.4}° off at best (frame {wide}: {:.4}°)",
                conn_of[i],
                p.seq,
                err(best, p).to_degrees(),
                err(wide, p).to_degrees()
            );
            placed.push(e.round() as usize);
        }
        // That check can fail: were a connection after a gap placed two frames later, most of its poses would not
        // match (the first one opens on the T-pose hold).
        for c in 1..=2 {
            let (all, off) = take
                .solved
                .iter()
                .zip(&placed)
                .zip(&conn_of)
                .filter(|&(_, &k)| k == c)
                .fold((0, 0), |(all, off), ((p, &f), _)| {
                    (all + 1, off + usize::from(f + 2 < n && err(f + 2, p) > TOL))
                });
            eprintln!(
                "{how}: {off} of the {all} poses of connection {c} would be off two frames later"
            );
            assert!(
                off > all / 2,
                "{how}: connection {c}: too slow to tell frames apart"
            );
        }
        // The gaps hold the last pose before them.
        for c in 1..=2 {
            let last = conn_of.iter().rposition(|&k| k == c - 1).unwrap();
            let first = last + 1;
            let held = placed[last] + 2..placed[first] - 1;
            assert!(
                held.len() > 100,
                "{how}: gap {c} lasts {} frames",
                held.len()
            );
            for f in held {
                assert!(
                    err(f, &take.solved[last]) <= TOL,
                    "{how}: frame {f} in gap {c} is not the held pose"
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_different_suit_on_the_new_path_is_reported_not_recorded() {
    // After the unplug, another suit (serial EXO1-000777) appears as suit1 before ours comes back as suit2.
    let r = replug(
        "othersuit",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        "suit2",
        |dir| {
            let mut cfg = emulator_cfg(1_000, true);
            cfg.descriptor.ident.serial = nul_pad("EXO1-000777");
            let (p, _) = plug(dir, "suit1", session().samples.clone(), cfg);
            // Give the daemon time to find it before ours is back.
            std::thread::sleep(Duration::from_millis(600));
            vec![p]
        },
    );
    r.check("a different suit");
    assert_eq!(r.report.other_suits, vec!["EXO1-000777".to_string()]);
    let other: Vec<&serde_json::Value> = r
        .take
        .events
        .iter()
        .filter(|e| e["kind"] == "other suit")
        .collect();
    assert!(!other.is_empty());
    assert_eq!(other[0]["serial"], "EXO1-000777");
    assert_eq!(other[0]["expected"], "EXO1-000001");
    // Nothing of the other suit in the take: one descriptor per connection of ours, all of our serial.
    let d = &r.take.devices[0].descriptors;
    assert_eq!(d.len(), 2);
    assert!(
        d.iter().all(|d| d["ident"]["serial"] == "EXO1-000001"),
        "{d:?}"
    );
}

#[test]
fn suit_reboots_with_a_new_clock_on_the_same_port() {
    // No unplug: the suit resets (firmware watchdog) and boots again with a new clock; the driver sees IDENT
    // mid-stream.
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("reboot");
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let first = 900usize;
    let wire = Arc::new(Mutex::new(Wire::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let progress = Arc::new(AtomicUsize::new(0));
    let (w, st, pr) = (wire.clone(), stop.clone(), progress.clone());
    let suit = std::thread::spawn(move || {
        let s = session();
        let tap = Tap {
            inner: SerialTransport::from_tty(dev),
            plan: clean(),
            wire: w,
            wait_for_host: false,
            heard: false,
        };
        let mut emu = SuitEmulator::new(
            tap,
            VecSource::new(s.samples[..first].to_vec(), false),
            emulator_cfg(7_000, true),
        );
        emu.run(&st).unwrap();
        while pr.load(Ordering::Relaxed) < first && !st.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        // Reboot: same port, new clock, seq from 0.
        let tap = emu.into_transport();
        let mut emu = SuitEmulator::new(
            tap,
            VecSource::new(s.samples[first..first + 600].to_vec(), false),
            emulator_cfg(2_500_000_000, true),
        );
        let stats = emu.run(&st).unwrap();
        while !st.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        stats
    });
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    let mut n = 0usize;
    let report = live::capture(SerialTransport::from_tty(host), &opts, &done, &mut |_| {
        n += 1;
        progress.store(n, Ordering::Relaxed);
        if n == 1500 {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    stop.store(true, Ordering::Relaxed);
    let second = suit.join().unwrap();
    assert_eq!(second.samples, 600);
    let wire = wire.lock().unwrap().clone();
    let take = Take::open(&take_path).unwrap();
    // One wire, two boots: check it as two connections split at the second boot's first frame.
    let split = wire
        .frames
        .iter()
        .filter(|f| f.kind == msg_type::LOG)
        .nth(1)
        .expect("second boot")
        .at;
    let first_wire = Wire {
        bytes: wire.bytes[..split].to_vec(),
        frames: wire
            .frames
            .iter()
            .copied()
            .filter(|f| f.at < split)
            .collect(),
    };
    check_take(
        "reboot",
        &take,
        &report,
        &[
            Conn {
                wire: &first_wire,
                skip: 0,
                offset: Some(0),
            },
            Conn {
                wire: &wire,
                skip: split,
                offset: Some(first),
            },
        ],
    );
    assert!(event_kinds(&take).contains(&"rebooted".to_string()));
    let cal = Calibration::from_json(take.calibration.as_ref().unwrap()).unwrap();
    assert_eq!(cal, s.calibration, "calibration kept through the reboot");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Gloves: each model unplugged and replugged in turn while the suit and the other glove go on. Serial gloves
// (CyberGlove, OpenGloves) run their emulators on ptys opened by path through the hardware opener; the 5DT (USB HID,
// no pty) replays its recorded reports through a transport that can be pulled.

/// A glove the studio can unplug and plug in again.
struct VirtualGlove {
    spec: live::GloveSpec,
    opener: live::Opener,
    /// `false` pulls the plug, `true` plugs it in again.
    plug: Box<dyn FnMut(bool) + Send>,
}

/// A serial glove emulator on the master end of a pty whose device end is linked at `link`.
struct SerialGlove {
    link: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    _keep: serialport::TTYPort,
}

impl Drop for SerialGlove {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.link);
    }
}

fn plug_serial_glove(
    link: &Path,
    model: mocap_drivers::GloveModel,
    full_scale: u16,
    values: Arc<Vec<Vec<u16>>>,
    start: usize,
) -> SerialGlove {
    use mocap_drivers::GloveModel;
    use serialport::SerialPort;
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let st = stop.clone();
    let thread = std::thread::spawn(move || {
        let t = SerialTransport::from_tty(master);
        let mut k = start;
        if model == GloveModel::OpenGloves {
            use mocap_drivers::opengloves::{EmuFrame, EmulatorConfig, GloveEmulator};
            let src = move |f: &mut EmuFrame| {
                let v = &values[k % values.len()];
                k += 1;
                f.curl.copy_from_slice(&v[..5]);
                f.splay.copy_from_slice(&v[5..10]);
                true
            };
            let cfg = EmulatorConfig {
                full_scale,
                rate_hz: model.nominal_rate_hz(),
                realtime: true,
                send_splay: true,
                ..EmulatorConfig::default()
            };
            let _ = GloveEmulator::new(t, src, cfg).run(&st);
        } else {
            use mocap_drivers::cyberglove::{EmulatorConfig, GloveEmulator};
            let src = move |out: &mut [u16]| {
                let v = &values[k % values.len()];
                k += 1;
                let n = out.len().min(v.len());
                out[..n].copy_from_slice(&v[..n]);
                true
            };
            let cfg = EmulatorConfig {
                model,
                realtime: true,
                rate_hz: model.nominal_rate_hz(),
                ..EmulatorConfig::default()
            };
            let _ = GloveEmulator::new(t, src, cfg).run(&st);
        }
    });
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(slave.name().unwrap(), link).unwrap();
    SerialGlove {
        link: link.to_owned(),
        stop,
        thread: Some(thread),
        _keep: slave,
    }
}

/// A transport that reports `Disconnected` once its plug is pulled (the 5DT's HID device going away).
struct Pullable<T> {
    inner: T,
    plugged: Arc<AtomicBool>,
}

impl<T: Transport> Transport for Pullable<T> {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if !self.plugged.load(Ordering::Relaxed) {
            return Err(TransportError::Disconnected);
        }
        self.inner.read(buf, timeout)
    }
    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        self.inner.write(data)
    }
    fn rx_time_ns(&self) -> Option<u64> {
        None
    }
}

/// The gloves of a take, as virtual gloves of their models, with their stored calibrations.
fn virtual_gloves(
    dir: &Path,
    take: &Take,
) -> (Vec<VirtualGlove>, Vec<mocapd::gloves::GloveCalibration>) {
    let replayed = mocapd::offline::resolve(take, None).unwrap();
    let mut out = Vec::new();
    let mut cals = Vec::new();
    for (g, r) in mocapd::pipeline::glove_devices(take)
        .iter()
        .zip(&replayed.gloves)
    {
        cals.push(
            r.calibration
                .clone()
                .expect("the take calibrates its gloves"),
        );
        if g.model.is_hid() {
            let chunks = take
                .devices
                .iter()
                .find(|d| d.name == g.device)
                .unwrap()
                .replay_chunks();
            let plugged = Arc::new(AtomicBool::new(true));
            let p = plugged.clone();
            let opener: live::Opener = Box::new(move || {
                if !p.load(Ordering::Relaxed) {
                    anyhow::bail!("no 5DT glove found");
                }
                let t = mocap_drivers::ReplayTransport::new(chunks.clone()).realtime();
                Ok(Box::new(Pullable {
                    inner: t,
                    plugged: p.clone(),
                }) as Box<dyn Transport>)
            });
            out.push(VirtualGlove {
                spec: live::GloveSpec {
                    model: g.model,
                    path: "hid-replay".into(),
                    hand: Some(g.hand),
                    full_scale: g.full_scale,
                },
                opener,
                plug: Box::new(move |on| plugged.store(on, Ordering::Relaxed)),
            });
            continue;
        }
        let link = dir.join(format!("glove-{}", g.hand));
        let spec = live::GloveSpec {
            model: g.model,
            path: link.to_string_lossy().into_owned(),
            hand: Some(g.hand),
            full_scale: g.full_scale,
        };
        let values = Arc::new(live::glove_session(take, g).unwrap());
        let (model, fs) = (g.model, g.full_scale);
        let mut current = Some(plug_serial_glove(&link, model, fs, values.clone(), 0));
        out.push(VirtualGlove {
            opener: live::hardware_opener(&spec, g.hand),
            spec,
            plug: Box::new(move |on| {
                // Unplugged: the pty closes and the path goes away. Back: a new pty under the same path.
                drop(current.take());
                if on {
                    let _ =
                        current.insert(plug_serial_glove(&link, model, fs, values.clone(), 300));
                }
            }),
        });
    }
    (out, cals)
}

/// The bundled take's two CyberGloves, or a synthesized take with two gloves of `model`.
fn glove_take(dir: &Path, model: &str) -> Take {
    if model == "cyberglove22" {
        return Take::open(&Path::new(env!("CARGO_MANIFEST_DIR")).join(live::DEMO_TAKE)).unwrap();
    }
    let motion = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/motion");
    let out = dir.join(format!("{model}.mcap"));
    let st = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("synth")
        .arg(motion.join("cmu_max_131_01_mj_walk.bvh"))
        .args(["--seconds", "2", "--glove", model, "--left-hand"])
        .arg(motion.join("hand/leap_grab.json"))
        .arg("--right-hand")
        .arg(motion.join("hand/leap_HandSplay-110fps.json"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    Take::open(&out).unwrap()
}

fn gloves_unplugged_and_replugged(test: &str, model: &str, done: &'static AtomicBool) {
    let s = session();
    let dir = temp_dir(test);
    let take = {
        let _forks = forks();
        glove_take(&dir, model)
    };
    let _ptys = ptys();
    let (gloves, stored_gloves) = virtual_gloves(&dir, &take);
    assert_eq!(gloves.len(), 2);
    let specs: Vec<live::GloveSpec> = gloves.iter().map(|g| g.spec.clone()).collect();
    let mut plugs = Vec::new();
    let mut openers = Vec::new();
    for g in gloves {
        openers.push(g.opener);
        plugs.push(g.plug);
    }
    // The suit on a plain pty pair, 6 s at 500 Hz (the session's samples, then again).
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let mut all = s.samples.clone();
    all.extend_from_slice(&s.samples[..500]);
    let total = all.len();
    let mut suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        all,
        emulator_cfg(1_000, true),
        clean(),
        false,
    );
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        gloves: specs.clone(),
        solver: SolverConfig {
            calibration: Some(s.calibration.clone()),
            gloves: stored_gloves.clone(),
            ..SolverConfig::default()
        },
        ..CaptureOptions::default()
    };
    // The studio: 1.5 s in, the left glove goes for 1 s; 3.5 s in, the right one.
    let count = Arc::new(AtomicUsize::new(0));
    let c2 = count.clone();
    let studio = std::thread::spawn(move || {
        let wait = |n: usize| {
            let deadline = Instant::now() + Duration::from_secs(40);
            while c2.load(Ordering::Relaxed) < n && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        let mut windows = Vec::new();
        for (i, at) in [(0usize, 750usize), (1, 1750)] {
            wait(at);
            let gone = now_ns();
            (plugs[i])(false);
            wait(at + 500);
            let back = now_ns();
            (plugs[i])(true);
            windows.push((gone, back));
        }
        wait(total);
        done.store(true, Ordering::Relaxed);
        (windows, plugs)
    });
    let report = live::capture_with_gloves(
        SerialTransport::from_tty(host),
        None,
        openers,
        &opts,
        done,
        &mut |_| {
            count.fetch_add(1, Ordering::Relaxed);
        },
    )
    .unwrap();
    let (windows, plugs) = studio.join().unwrap();
    drop(plugs);
    let wire = suit.wire();
    suit.unplug();
    let rec = Take::open(&take_path).unwrap();
    // The suit went on at full rate through both outages: every sample solved, nothing lost.
    check_take(
        model,
        &rec,
        &report,
        &[Conn {
            wire: &wire,
            skip: 0,
            offset: None,
        }],
    );
    assert_eq!(report.samples, total as u64, "{model}: {report:?}");
    let kinds = event_kinds(&rec);
    for name in ["glove-left", "glove-right"] {
        let seq: Vec<&String> = kinds.iter().filter(|k| k.starts_with(name)).collect();
        assert_eq!(
            seq,
            vec![
                &format!("{name} connected"),
                &format!("{name} disconnected"),
                &format!("{name} connected")
            ],
            "{model}: {kinds:?}"
        );
    }
    // While one glove was gone the other kept sending (its reads go on inside the window, at least half its
    // nominal rate), and the gone one came back with reads after its window.
    let device = |i: usize| {
        let name = format!("glove-{}", specs[i].hand.unwrap());
        rec.devices.iter().find(|d| d.name == name).unwrap()
    };
    let rate = f64::from(specs[0].model.nominal_rate_hz());
    for (i, (gone, back)) in windows.iter().enumerate() {
        let (this, other) = (device(i), device(1 - i));
        let inside = other
            .raw
            .iter()
            .filter(|(t, _)| *t > *gone && *t < *back)
            .count();
        let want = (rate * (back - gone) as f64 * 1e-9 * 0.5) as usize;
        assert!(
            inside >= want,
            "{model}: {}: {inside} reads while {} was gone (want {want})",
            other.name,
            this.name
        );
        let after = this.raw.iter().filter(|(t, _)| *t > *back).count();
        assert!(
            after > 20,
            "{model}: {}: {after} reads after it came back",
            this.name
        );
    }
    // The gloves kept their calibrations (the stored ones, never replaced) and solved samples after coming back.
    let cal = rec.calibration.as_ref().unwrap();
    let recorded: Vec<mocapd::gloves::GloveCalibration> =
        serde_json::from_value(cal["gloves"].clone()).unwrap();
    assert_eq!(recorded.len(), 2);
    for (r, st) in recorded.iter().zip(&stored_gloves) {
        assert_eq!(r.source, "stored");
        assert_eq!((&r.open, &r.gain), (&st.open, &st.gain), "{model}");
    }
    for (name, n) in &report.gloves {
        assert!(*n > 100, "{model}: {name}: {n} samples solved");
    }
    assert_eq!(report.glove_drops, 0);
    eprintln!(
        "{model}: gloves solved {:?} through two unplugs; suit {} of {total} samples",
        report.gloves, report.samples
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cyberglove_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("cyberglove", "cyberglove22", &DONE);
}

#[test]
fn opengloves_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("opengloves", "opengloves", &DONE);
}

#[test]
fn fivedt_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("fivedt", "5dt14", &DONE);
}

// ---------------------------------------------------------------------------------------------
// Sinks: a VMC receiver that goes away and comes back.

#[test]
fn vmc_receiver_vanishes_and_comes_back() {
    use mocapd::sinks::{vmc, Sinks, SINK_QUEUE};
    use std::net::UdpSocket;
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("vmc");
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = receiver.local_addr().unwrap();
    let mut sinks = Sinks::new();
    sinks
        .spawn(
            vmc::VmcSender::new(vmc::VmcConfig::new(&addr.to_string(), 200.0).unwrap()).unwrap(),
            SINK_QUEUE,
        )
        .unwrap();
    let stats = sinks.stats();
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let n = 2000;
    let suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        s.samples[..n].to_vec(),
        emulator_cfg(1_000, true),
        clean(),
        false,
    );
    // The receiver: reads a while, closes its socket (the sender gets ICMP port unreachable), comes back.
    let st = stats[0].clone();
    let receiving = std::thread::spawn(move || {
        let mut buf = [0u8; 9000];
        receiver
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut before = 0;
        while before < 20 {
            receiver.recv(&mut buf).unwrap();
            before += 1;
        }
        drop(receiver);
        let deadline = Instant::now() + Duration::from_secs(20);
        while st.errors.load(Ordering::Relaxed) == 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        let errors_while_gone = st.errors.load(Ordering::Relaxed);
        let back = UdpSocket::bind(addr).unwrap();
        back.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut after = 0;
        while after < 20 {
            back.recv(&mut buf).unwrap();
            after += 1;
        }
        (before, errors_while_gone, after)
    });
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        solver: stored(&s.calibration),
        sink_stats: stats.clone(),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    let last = n as u64 - 1;
    let report = live::capture(SerialTransport::from_tty(host), &opts, &done, &mut |p| {
        sinks.push(p);
        if p.seq == last {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let (before, errors, after) = receiving.join().unwrap();
    sinks.finish();
    let mut suit = suit;
    let wire = suit.wire();
    suit.unplug();
    let take = Take::open(&take_path).unwrap();
    check_take(
        "vmc vanishes",
        &take,
        &report,
        &[Conn {
            wire: &wire,
            skip: 0,
            offset: Some(0),
        }],
    );
    assert_eq!(report.samples, n as u64);
    assert!(
        errors > 0,
        "send errors counted while the receiver was gone"
    );
    assert_eq!((before, after), (20, 20));
    eprintln!(
        "vmc: {}; errors while gone {errors}; 20 datagrams before and after",
        stats[0].summary()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// `mocapd run` as a subprocess on a suit plugged in at a path: a full disk, Ctrl-C, kill -9.

fn mocapd_run(dir: &Path, extra: &[&str], prefix: &[&str]) -> Child {
    let exe = env!("CARGO_BIN_EXE_mocapd");
    let mut args: Vec<String> = prefix.iter().map(|s| s.to_string()).collect();
    args.push(exe.into());
    args.extend(
        [
            "run",
            "--exo",
            &dir.join("suit0").to_string_lossy(),
            "--record",
            &dir.join("take.mcap").to_string_lossy(),
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    args.extend(extra.iter().map(|s| s.to_string()));
    Command::new(&args[0])
        .args(&args[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Reads the child's stderr on a thread; the lines so far.
fn collect_stderr(child: &mut Child) -> Arc<Mutex<Vec<String>>> {
    use std::io::BufRead;
    let lines = Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            l.lock().unwrap().push(line);
        }
    });
    lines
}

fn wait_for(lines: &Arc<Mutex<Vec<String>>>, what: impl Fn(&[String]) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !what(&lines.lock().unwrap()) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn status_lines(lines: &[String]) -> usize {
    lines.iter().filter(|l| l.contains(" Hz | poses ")).count()
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// The raw bytes of a take are a prefix of the wire, and its poses come from samples on it.
fn check_prefix(what: &str, take: &Take, wire: &Wire) {
    let raw: Vec<u8> = take.devices[0]
        .raw
        .iter()
        .flat_map(|(_, b)| b.iter().copied())
        .collect();
    assert!(!raw.is_empty(), "{what}: no raw bytes");
    assert!(
        raw.len() <= wire.bytes.len() && raw[..] == wire.bytes[..raw.len()],
        "{what}: the take's raw bytes are not what the port delivered"
    );
    let sent: std::collections::HashSet<(u16, u32)> =
        wire.samples().map(|(_, s, t)| (s, t)).collect();
    assert!(!take.solved.is_empty(), "{what}: no poses");
    for w in take.solved.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "{what}: skipped frames");
    }
    for p in &take.solved {
        assert!(sent.contains(&(p.seq as u16, p.t_us as u32)), "{what}");
    }
}

/// The MCAP footer points at a summary section (an indexed file).
fn summary_start(path: &Path) -> u64 {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[b.len() - 8..], mcap::MAGIC, "end magic");
    let footer = &b[b.len() - 8 - 29..b.len() - 8];
    assert_eq!(footer[0], 0x02, "footer record");
    u64::from_le_bytes(footer[9..17].try_into().unwrap())
}

fn python_mcap_summary(path: &Path) -> Option<serde_json::Value> {
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    if !dir.join("py/mcap").is_dir() {
        eprintln!(
            "python mcap reader not installed; the footer and our indexed reader are checked"
        );
        return None;
    }
    let script = "import sys, json\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\ns = r.get_summary()\nprint(json.dumps({'summary': s is not None, 'messages': s.statistics.message_count if s and s.statistics else 0, 'chunks': len(s.chunk_indexes) if s else 0}))\n";
    let out = Command::new("python3")
        .env("PYTHONPATH", dir.join("py"))
        .args(["-c", script])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn ctrl_c_during_a_take_leaves_a_clean_indexed_file() {
    let s = session();
    let _forks = forks();
    let dir = temp_dir("ctrlc");
    let (p, _) = plug(&dir, "suit0", s.samples.clone(), emulator_cfg(1_000, true));
    let mut child = mocapd_run(&dir, &[], &[]);
    let lines = collect_stderr(&mut child);
    wait_for(&lines, |l| status_lines(l) >= 3);
    signal(&child, "-INT");
    let status = child.wait().unwrap();
    let wire = p.unplug();
    let stderr = lines.lock().unwrap().join("\n");
    assert!(status.success(), "exit {status:?}:\n{stderr}");
    let path = dir.join("take.mcap");
    let take = Take::open(&path).unwrap();
    assert!(!take.recovered, "a finished take has its footer");
    assert!(summary_start(&path) > 0, "the footer points at a summary");
    check_prefix("ctrl-c", &take, &wire);
    if let Some(py) = python_mcap_summary(&path) {
        assert_eq!(py["summary"], true, "{py}");
        assert!(py["chunks"].as_u64().unwrap() > 0, "{py}");
        let messages: usize = take
            .devices
            .iter()
            .map(|d| d.raw.len() + d.descriptors.len())
            .sum::<usize>()
            + take.solved.len();
        assert!(
            py["messages"].as_u64().unwrap() as usize >= messages,
            "{py}"
        );
    }
    assert!(
        stderr.contains("wrote "),
        "the take's summary line:\n{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kill_9_during_a_take_recovers_up_to_the_last_chunk() {
    let s = session();
    let _forks = forks();
    let dir = temp_dir("kill9");
    let (p, _) = plug(&dir, "suit0", s.samples.clone(), emulator_cfg(1_000, true));
    let mut child = mocapd_run(&dir, &[], &[]);
    let lines = collect_stderr(&mut child);
    // Calibrated and at least two flushes (500 ms each) into the motion.
    wait_for(&lines, |l| status_lines(l) >= 3);
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    let wire = p.unplug();
    let path = dir.join("take.mcap");
    let take = Take::open(&path).unwrap();
    assert!(take.recovered, "no footer after kill -9");
    check_prefix("kill -9", &take, &wire);
    // At 500 Hz, 3 status lines in: more than a second of poses reached the disk.
    assert!(
        take.solved.len() > 500,
        "{} poses recovered",
        take.solved.len()
    );
    assert!(take.calibration.is_some() && take.skeleton.is_some());
    eprintln!(
        "kill -9: recovered {} poses and {} raw reads",
        take.solved.len(),
        take.devices[0].raw.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn disk_full_during_a_take_capture_goes_on_and_says_so() {
    use std::net::UdpSocket;
    let s = session();
    let _forks = forks();
    let dir = temp_dir("diskfull");
    let mut twice = s.samples.clone();
    twice.extend_from_slice(&s.samples);
    let (p, _) = plug(&dir, "suit0", twice, emulator_cfg(1_000, true));
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    receiver
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let vmc = receiver.local_addr().unwrap().to_string();
    // The take may not grow past 160 KiB: writes past it fail with EFBIG (SIGXFSZ ignored, as a daemon under a
    // file size limit sees them), as they would with ENOSPC on a full disk.
    let limit = 160 * 1024u64;
    let fsize = format!("--fsize={limit}");
    let mut child = mocapd_run(
        &dir,
        &["--seconds", "6", "--vmc", &vmc, "--vmc-rate", "50"],
        &[
            "sh",
            "-c",
            "trap '' XFSZ; exec \"$@\"",
            "sh",
            "prlimit",
            &fsize,
            "--",
        ],
    );
    let lines = collect_stderr(&mut child);
    let mut datagrams = Vec::new();
    let mut buf = [0u8; 9000];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        match receiver.recv(&mut buf) {
            Ok(_) => datagrams.push(Instant::now()),
            Err(_) => {
                if child.try_wait().unwrap().is_some() {
                    break;
                }
            }
        }
    }
    let status = child.wait().unwrap();
    let wire = p.unplug();
    let lines = lines.lock().unwrap().clone();
    let stderr = lines.join("\n");
    assert!(
        !status.success(),
        "a take that could not be written fails the run:\n{stderr}"
    );
    let errors: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains("error: recording stopped"))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(errors.len(), 1, "said once:\n{stderr}");
    let after = status_lines(&lines[errors[0]..]);
    assert!(after >= 2, "capture goes on after the failure:\n{stderr}");
    assert!(
        lines[errors[0]..]
            .iter()
            .any(|l| l.contains(" Hz | poses ") && l.contains("NOT RECORDING")),
        "{stderr}"
    );
    assert!(stderr.contains("is incomplete"), "{stderr}");
    // The sink went on the whole time: 50 Hz for 6 s.
    assert!(datagrams.len() > 200, "{} VMC datagrams", datagrams.len());
    // What reached the disk is recoverable and true to the wire.
    let path = dir.join("take.mcap");
    assert!(std::fs::metadata(&path).unwrap().len() <= limit);
    let take = Take::open(&path).unwrap();
    assert!(take.recovered);
    check_prefix("disk full", &take, &wire);
    let drops: u64 = lines
        .iter()
        .filter(|l| l.starts_with("captured "))
        .find_map(|l| {
            l.split("recorder drops ")
                .nth(1)
                .and_then(|r| r.split(',').next())
                .and_then(|n| n.trim().parse().ok())
        })
        .expect("the report counts what was not written");
    assert!(drops > 0, "{stderr}");
    eprintln!(
        "disk full: {} poses recovered from {} bytes, {drops} records not written, {} VMC datagrams",
        take.solved.len(),
        std::fs::metadata(&path).unwrap().len(),
        datagrams.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
