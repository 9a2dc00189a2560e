//! End-to-end latency: a suit sample's last byte written to the pseudo-terminal → the VMC datagram carrying its
//! pose received on a loopback UDP socket, with two gloves, every sink on (VMC, and the web sink with a Foxglove
//! client subscribed to every channel and reading) and recording on, the suit at 1000 Hz with VMC at 1000, 120 and
//! 60 Hz, and the suit at 240 Hz with VMC at 60 Hz. `cargo bench --bench latency`.
//!
//! The suit emulator writes through a wrapper that stamps `Instant::now()` right before each write and
//! decodes the frame it wrote, so every SAMPLE has a write time keyed by its seq. The capture's sink closure stamps
//! each pose as it is handed to the sinks (seq, suit time, and its Hips bone as VMC encodes it). A receiver thread
//! stamps each datagram right after `recv` returns; on loopback that is within microseconds of `send_to` (the
//! kernel hands the datagram over synchronously; the receiver is blocked in `recv`). A datagram is matched to its
//! pose by the Hips message's seven floats (position and rotation, bit for bit), and checked against
//! `/VMC/Ext/T` (suit time since the first frame sent). The VMC sender sends each pose on arrival when its rate
//! allows, else the newest waiting one the moment it does (`sinks::pace`): the end-to-end figures include that
//! pacing wait. Samples whose pose was replaced by a newer one before it could go are superseded: they are not
//! in the sent rows, but the "every sample" row times each measured sample to the first datagram carrying its
//! pose or a newer one (how stale the receiver's view is; at a sink rate below the suit's this is about half a
//! sink period by construction, whatever the pacing).
//!
//! Baseline, same process: the bare pty round trip (a SAMPLE frame written on the master, read on the slave
//! through the same `SerialTransport`), paced at 1000 Hz. The table gives our latency ÷ the baseline's.

#![forbid(unsafe_code)]

use mocap_drivers::exo1::{encode, EmulatorConfig, Message, StreamDecoder, MAX_FRAME};
use mocap_drivers::{GloveModel, SerialTransport, Transport, TransportError};
use mocapd::capture::{self, CaptureOptions, GloveSpec, Opener};
use mocapd::cli::SinkArgs;
use mocapd::offline::synth::{self, SynthOptions};
use mocapd::sinks::vmc::{to_unity_position, to_unity_rotation};
use mocapd::sinks::web::{WebConfig, WebSink};
use mocapd::sinks::SINK_QUEUE;
use std::collections::HashMap;
use std::net::UdpSocket;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

// The tests' virtual suit and glove (one rig for the tests, the bench and nothing else to keep in step).
#[allow(dead_code)]
#[path = "../tests/it/support/glove.rs"]
mod glove;
#[allow(dead_code)]
#[path = "../tests/it/support/suit.rs"]
mod suit;
use glove::GloveRig;
use suit::VirtualSuit;

#[path = "latency/probes.rs"]
mod probes;
use probes::{foxglove_client, loadavg, ThreadCpu};

/// Suit rate.
const RATE_HZ: u16 = 1000;
/// Samples before this much time after the first write are not measured: the T-pose hold, whose samples are
/// solved in one batch when the calibration completes, and the gloves' start.
const WARMUP: Duration = Duration::from_secs(2);
/// Measured time per run (≥ 10 000 samples at 1000 Hz).
const MEASURE: Duration = Duration::from_secs(12);
/// Samples in the last this-much of a run are not measured (the capture stops before their datagrams could go).
const TAIL: Duration = Duration::from_millis(500);
/// Baseline frames.
const BASELINE_FRAMES: usize = 10_000;

/// The suit's transport, stamping the end of every write of a SAMPLE frame.
struct Stamped {
    inner: SerialTransport,
    dec: StreamDecoder,
    /// (seq, time the write returned), preallocated.
    stamps: Vec<(u16, Instant)>,
}

impl Transport for Stamped {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        self.inner.read(buf, timeout)
    }

    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        // Stamped before the write: once the bytes are in, the threads they wake (the tty's kernel worker, the
        // capture, both with a short slice) may preempt this one, and a stamp taken after the write would then
        // come after the pose. The baseline stamps the same way, so the write's own cost cancels in "added".
        let t = Instant::now();
        let r = self.inner.write(data);
        if r.is_ok() {
            let stamps = &mut self.stamps;
            self.dec.push(data, |m| {
                if let Ok(Message::Sample(s)) = m {
                    stamps.push((s.seq, t));
                }
            });
        }
        r
    }
}

/// Hips position and rotation as the VMC sender encodes them, bit for bit.
type Key = [u32; 7];

fn hips_key(root: glam::Vec3, rot: glam::Quat) -> Key {
    let p = to_unity_position(root);
    let q = to_unity_rotation(rot.normalize());
    let mut k = [0u32; 7];
    for (d, s) in k.iter_mut().zip(p.iter().chain(&q)) {
        *d = s.to_bits();
    }
    k
}

/// A pose as the capture handed it to the sinks.
struct Pushed {
    seq: u64,
    t_us: u64,
    at: Instant,
    key: Key,
}

/// What one datagram carried: its Hips key and `/VMC/Ext/T`, if present.
fn parse_datagram(bytes: &[u8]) -> (Option<Key>, Option<f32>) {
    use rosc::{OscPacket, OscType};
    let Ok((_, packet)) = rosc::decoder::decode_udp(bytes) else {
        return (None, None);
    };
    let (mut key, mut t) = (None, None);
    let mut stack = vec![packet];
    while let Some(p) = stack.pop() {
        match p {
            OscPacket::Bundle(b) => stack.extend(b.content),
            OscPacket::Message(m) if m.addr == "/VMC/Ext/Bone/Pos" => {
                if m.args.first() == Some(&OscType::String("Hips".into())) {
                    let mut k = [0u32; 7];
                    for (d, a) in k.iter_mut().zip(&m.args[1..]) {
                        if let OscType::Float(f) = a {
                            *d = f.to_bits();
                        }
                    }
                    key = Some(k);
                }
            }
            OscPacket::Message(m) if m.addr == "/VMC/Ext/T" => {
                if let Some(OscType::Float(f)) = m.args.first() {
                    t = Some(*f);
                }
            }
            OscPacket::Message(_) => {}
        }
    }
    (key, t)
}

/// Percentiles of durations, in µs.
#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    n: usize,
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    mean: f64,
}

fn stats(mut us: Vec<f64>) -> Stats {
    if us.is_empty() {
        return Stats::default();
    }
    us.sort_by(f64::total_cmp);
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    let q = |p: f64| us[((p * (us.len() - 1) as f64).round() as usize).min(us.len() - 1)];
    Stats {
        n: us.len(),
        p50: q(0.50),
        p99: q(0.99),
        p999: q(0.999),
        max: *us.last().unwrap(),
        mean,
    }
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

/// The bare pty round trip: a SAMPLE frame written on the master at 1000 Hz, read whole on the slave.
fn baseline(sample: mocap_drivers::exo1::Sample) -> Stats {
    let (master, slave) = serialport::TTYPort::pair().expect("a pty pair");
    let mut tx = SerialTransport::from_tty(master);
    let mut rx = SerialTransport::from_tty(slave);
    let mut frame = [0u8; MAX_FRAME];
    let len = encode(&Message::Sample(sample), &mut frame).expect("encodes");
    let frame = frame[..len].to_vec();
    let reader = std::thread::spawn(move || {
        let mut done = Vec::with_capacity(BASELINE_FRAMES);
        let mut buf = [0u8; 4096];
        let mut have = 0usize;
        // A stall of the writer on a loaded machine is not a lost frame: give up only after 5 s without bytes.
        let mut last = Instant::now();
        while done.len() < BASELINE_FRAMES {
            match rx.read(&mut buf, Duration::from_millis(200)) {
                Ok(0) if last.elapsed() < Duration::from_secs(5) => {}
                Ok(0) => break,
                Ok(n) => {
                    last = Instant::now();
                    have += n;
                    while have >= len {
                        have -= len;
                        done.push(Instant::now());
                    }
                }
                Err(_) => break,
            }
        }
        done
    });
    let period = Duration::from_secs(1) / u32::from(RATE_HZ);
    let start = Instant::now();
    let mut written = Vec::with_capacity(BASELINE_FRAMES);
    for k in 0..BASELINE_FRAMES as u32 {
        let due = start + period * k;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t = Instant::now();
        tx.write(&frame).expect("pty write");
        written.push(t);
    }
    let read = reader.join().expect("reader");
    assert_eq!(read.len(), BASELINE_FRAMES, "baseline: frames lost");
    stats(
        written
            .iter()
            .zip(&read)
            .map(|(w, r)| us(r.saturating_duration_since(*w)))
            .collect(),
    )
}

/// A glove emulator on a pty pair (the tests' virtual glove), streaming a slow sine at its nominal rate.
fn glove(
    model: GloveModel,
    stop: Arc<AtomicBool>,
) -> (GloveSpec, Opener, std::thread::JoinHandle<()>) {
    let rig = GloveRig::new(model);
    let full_scale = rig.full_scale;
    let start = Instant::now();
    let source = move |out: &mut [u16]| {
        for (i, o) in out.iter_mut().enumerate() {
            let x = start.elapsed().as_secs_f32() * 0.7 + i as f32 * 0.3;
            *o = ((0.5 + 0.4 * x.sin()) * f32::from(full_scale)) as u16;
        }
        true
    };
    rig.on_pty(source, stop)
}

/// One live run's figures.
struct Run {
    suit_hz: u16,
    vmc_rate: f32,
    /// Every measured sample → the first datagram carrying its pose or a newer one.
    fresh: Stats,
    /// Binary (Foxglove Message Data) frames the reading web client received.
    web_messages: u64,
    /// Samples written in the measured window.
    samples: usize,
    /// Of those, samples whose pose went out in a datagram (timed).
    end_to_end: Stats,
    /// Samples solved into a pose that a newer one replaced before the sender's tick.
    superseded: usize,
    /// Samples that never became a pose.
    no_pose: usize,
    /// Write → pose handed to the sinks (pty, driver, solver, gloves, recorder queue).
    to_pose: Stats,
    /// Pose handed to the sinks → datagram received (queue, tick wait, encode, send, loopback).
    to_datagram: Stats,
    datagrams: usize,
    unmatched_datagrams: usize,
    /// Matched datagrams whose `/VMC/Ext/T` disagrees with their pose's suit time.
    t_mismatch: usize,
    sinks: Vec<String>,
    report: String,
    /// CPU time of each of the process's threads during the run, ms, by thread name (summed), largest first.
    cpu: Vec<(String, u64)>,
}

static NEVER: AtomicBool = AtomicBool::new(false);

fn live_run(
    suit_hz: u16,
    samples: Vec<mocap_drivers::exo1::Sample>,
    desc: mocap_drivers::exo1::Descriptor,
    t0_us: u32,
    vmc_rate: f32,
    dir: &Path,
) -> Run {
    let receiver = UdpSocket::bind("127.0.0.1:0").expect("a UDP socket");
    receiver
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let target = receiver.local_addr().unwrap().to_string();
    let rx_stop = Arc::new(AtomicBool::new(false));
    let rx_thread = {
        let stop = rx_stop.clone();
        std::thread::spawn(move || {
            let mut got: Vec<(Instant, Vec<u8>)> = Vec::with_capacity(20_000);
            let mut buf = vec![0u8; 65_536];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = receiver.recv(&mut buf) {
                    let t = Instant::now();
                    got.push((t, buf[..n].to_vec()));
                }
            }
            got
        })
    };

    // The suit writes on the master (where the device is); the capture reads the slave, as a daemon reads a tty.
    let (master, slave) = serialport::TTYPort::pair().expect("a pty pair");
    let emu_stop = Arc::new(AtomicBool::new(false));
    let cfg = EmulatorConfig {
        descriptor: desc,
        realtime: true,
        boot_log: true,
        t0_us,
        status_every_s: 1.0,
    };
    let t = Stamped {
        inner: SerialTransport::from_tty(master),
        dec: StreamDecoder::new(),
        stamps: Vec::with_capacity(40_000),
    };
    let emulator = VirtualSuit::spawn_keeping(t, samples, true, cfg);
    let mut specs = Vec::new();
    let mut openers = Vec::new();
    let mut glove_threads = Vec::new();
    for model in [GloveModel::CyberGlove22, GloveModel::OpenGloves] {
        let (s, o, t) = glove(model, emu_stop.clone());
        specs.push(s);
        openers.push(o);
        glove_threads.push(t);
    }
    // Every sink start_sinks builds, at its default, with VMC to our socket at the rate under test; the web sink
    // (Foxglove feed and page) on a free loopback port, with a Foxglove client subscribed to every channel and
    // reading, so its encoding and sending run as they do when someone watches.
    let sink_args = SinkArgs {
        vmc: Some(target),
        vmc_rate,
        web: None,
        ..SinkArgs::all_defaults()
    };
    let mut sinks = capture::start_sinks(&sink_args).expect("sinks");
    let web = WebSink::start(&WebConfig::new("127.0.0.1:0", None), sinks.feed_or_new())
        .expect("web sink");
    let web_client = foxglove_client(web.addr(), rx_stop.clone());
    sinks.spawn(web, SINK_QUEUE).expect("web sink thread");
    let take = dir.join(format!("latency-{suit_hz}-{vmc_rate}.mcap"));
    let _ = std::fs::remove_file(&take);
    let opts = CaptureOptions {
        record: Some(take.clone()),
        seconds: Some((WARMUP + MEASURE + TAIL).as_secs_f32() + 0.5),
        quiet: true,
        port: "pty".into(),
        gloves: specs,
        sink_stats: sinks.stats(),
        feed: sinks.feed(),
        ..CaptureOptions::default()
    };
    let mut pushed: Vec<Pushed> = Vec::with_capacity(40_000);
    let cpu_watch = ThreadCpu::start(rx_stop.clone());
    // On a thread of its own, as the daemon's capture thread: the scheduling class the capture sets on its thread
    // stays there, and the baselines (on this thread) run with the defaults.
    let report = std::thread::scope(|sc| {
        std::thread::Builder::new()
            .name("mocapd-capture".into())
            .spawn_scoped(sc, || {
                capture::capture_with_gloves(
                    SerialTransport::from_tty(slave),
                    None,
                    openers,
                    &opts,
                    &NEVER,
                    &mut |p| {
                        pushed.push(Pushed {
                            seq: p.seq,
                            t_us: p.t_us,
                            at: Instant::now(),
                            key: hips_key(p.root, p.local[0]),
                        });
                        sinks.push(p);
                    },
                )
            })
            .expect("the capture thread")
            .join()
            .expect("capture thread")
    })
    .expect("capture");
    let sink_summaries: Vec<String> = sinks.stats().iter().map(|s| s.summary()).collect();
    sinks.finish();
    emu_stop.store(true, Ordering::Relaxed);
    let stamps = emulator.finish_with_transport().1.expect("kept").stamps;
    for t in glove_threads {
        let _ = t.join();
    }
    std::thread::sleep(Duration::from_millis(50));
    rx_stop.store(true, Ordering::Relaxed);
    let grams = rx_thread.join().expect("receiver");
    let web_messages = web_client.join().expect("foxglove client");
    let cpu = cpu_watch.join().expect("cpu watcher");
    let _ = std::fs::remove_file(&take);

    // Poses by key (a key seen twice is ambiguous and dropped) and by seq.
    let mut by_key: HashMap<Key, Option<usize>> = HashMap::new();
    for (i, p) in pushed.iter().enumerate() {
        by_key
            .entry(p.key)
            .and_modify(|v| *v = None)
            .or_insert(Some(i));
    }
    let mut sent_at: HashMap<u64, Instant> = HashMap::new();
    let (mut unmatched, mut t_mismatch) = (0, 0);
    let mut t_anchor: Option<(f32, u64)> = None;
    for (at, bytes) in &grams {
        let (key, t) = parse_datagram(bytes);
        let Some(i) = key.and_then(|k| by_key.get(&k).copied().flatten()) else {
            unmatched += 1;
            continue;
        };
        let p = &pushed[i];
        if let Some(t) = t {
            let (t0, us0) = *t_anchor.get_or_insert((t, p.t_us));
            let want = (p.t_us as f64 - us0 as f64) * 1e-6;
            if ((t - t0) as f64 - want).abs() > 20e-6 {
                t_mismatch += 1;
            }
        }
        sent_at.entry(p.seq).or_insert(*at);
    }
    let pose_at: HashMap<u64, Instant> = pushed.iter().map(|p| (p.seq, p.at)).collect();
    // Datagrams by their pose's seq (sends go in seq order), to find the first one at least as new as a sample.
    let mut sent_seq: Vec<(u64, Instant)> = sent_at.iter().map(|(&s, &a)| (s, a)).collect();
    sent_seq.sort_unstable_by_key(|&(s, _)| s);
    let mut fresh = Vec::new();
    // The capture's seq is the suit's, unwrapped from its first sample (one run is far shorter than a wrap).
    let first_write = stamps.first().map(|s| s.1).expect("the suit wrote samples");
    let last_write = stamps.last().map(|s| s.1).unwrap();
    let (mut e2e, mut to_pose, mut to_dgram) = (Vec::new(), Vec::new(), Vec::new());
    let (mut n, mut superseded, mut no_pose) = (0, 0, 0);
    let mut seq = u64::from(stamps[0].0);
    let mut prev: Option<u16> = None;
    for &(s, w) in &stamps {
        if let Some(q) = prev {
            seq += u64::from(s.wrapping_sub(q));
        }
        prev = Some(s);
        if w < first_write + WARMUP || w + TAIL > last_write {
            continue;
        }
        n += 1;
        let i = sent_seq.partition_point(|&(s, _)| s < seq);
        if let Some(&(_, a)) = sent_seq.get(i) {
            fresh.push(us(a.saturating_duration_since(w)));
        }
        match (pose_at.get(&seq), sent_at.get(&seq)) {
            (None, _) => no_pose += 1,
            (Some(pa), None) => {
                superseded += 1;
                to_pose.push(us(pa.saturating_duration_since(w)));
            }
            (Some(pa), Some(sa)) => {
                to_pose.push(us(pa.saturating_duration_since(w)));
                to_dgram.push(us(sa.saturating_duration_since(*pa)));
                e2e.push(us(sa.saturating_duration_since(w)));
            }
        }
    }
    Run {
        suit_hz,
        vmc_rate,
        fresh: stats(fresh),
        samples: n,
        end_to_end: stats(e2e),
        superseded,
        no_pose,
        to_pose: stats(to_pose),
        to_datagram: stats(to_dgram),
        datagrams: grams.len(),
        unmatched_datagrams: unmatched,
        t_mismatch,
        sinks: sink_summaries,
        web_messages,
        cpu,
        report: format!(
            "capture: {} samples, {} poses, decode errors {}, lost {}, recorder drops {}, gloves {:?}, glove drops {}, take {} kB",
            report.samples,
            report.poses,
            report.decode_errors,
            report.lost_samples,
            report.recorder_drops,
            report.gloves,
            report.glove_drops,
            report.record.as_ref().map_or(0, |r| r.bytes / 1000)
        ),
    }
}

fn row(name: &str, s: &Stats) -> String {
    format!(
        "{name:<52} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
        s.n, s.p50, s.p99, s.p999, s.max, s.mean
    )
}

/// (suit Hz, VMC Hz) of each run.
const RUNS: [(u16, f32); 4] = [(1000, 1000.0), (1000, 120.0), (1000, 60.0), (240, 60.0)];

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bvh = mocapd::formats::bvh::Bvh::from_path(
        &root.join("tests/data/motion/cmu_max_131_01_mj_walk.bvh"),
    )
    .expect("the walk clip in tests/data/motion");
    let session = |hz: u16| {
        let mut descriptor = mocap_drivers::exo1::default_layout();
        descriptor.ident.rate_hz = hz;
        let opts = SynthOptions {
            rate_hz: hz,
            seconds: Some(20.0),
            descriptor,
            ..SynthOptions::default()
        };
        let s = synth::synthesize(&bvh, "walk", &opts).expect("synth");
        let (desc, samples) = capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice()))
            .expect("suit session");
        (desc, samples, s.options.suit_t0_us)
    };
    let sessions: HashMap<u16, _> = [RATE_HZ, 240]
        .into_iter()
        .map(|hz| (hz, session(hz)))
        .collect();
    let dir = std::env::temp_dir().join(format!("mocapd-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // `cargo bench --bench latency -- 1000/1000` runs only the runs named (suit Hz/VMC Hz), e.g. for a profile.
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a.contains('/'))
        .collect();
    let load_before = loadavg();
    let mut runs = Vec::new();
    for (suit_hz, rate) in RUNS {
        if !only.is_empty() && !only.contains(&format!("{suit_hz}/{rate}")) {
            continue;
        }
        let (desc, samples, t0) = &sessions[&suit_hz];
        // A baseline right before each run, so each ratio compares like with like on a shared machine.
        eprintln!(
            "latency: baseline, bare pty round trip, {BASELINE_FRAMES} frames at {RATE_HZ} Hz ..."
        );
        let base = baseline(samples[samples.len() / 2]);
        eprintln!(
            "latency: suit at {suit_hz} Hz + CyberGlove 22 + OpenGloves, recording, sinks on, VMC at {rate} Hz, {:.1} s ...",
            (WARMUP + MEASURE + TAIL).as_secs_f32()
        );
        runs.push((
            base,
            live_run(suit_hz, samples.clone(), desc.clone(), *t0, rate, &dir),
        ));
    }
    let load_after = loadavg();
    let _ = std::fs::remove_dir_all(&dir);

    println!();
    println!("Latency, suit sample's last byte written to the pty → VMC datagram with its pose received on loopback UDP");
    println!(
        "(two gloves, recording on, every sink on; µs; the pacing wait included; warm-up {} s excluded; load average {load_before} before, {load_after} after, on {} cores)",
        WARMUP.as_secs(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    println!();
    println!(
        "{:<52} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "path", "n", "p50", "p99", "p99.9", "max", "mean"
    );
    for (base, r) in &runs {
        let name = format!("suit {} Hz, VMC {} Hz", r.suit_hz, r.vmc_rate);
        println!("{}", row("baseline: bare pty round trip (1000 Hz)", base));
        println!(
            "{}",
            row(&format!("{name}: end to end, sent poses"), &r.end_to_end)
        );
        println!("{}", row("  write → pose handed to the sinks", &r.to_pose));
        println!(
            "{}",
            row(
                "  pose → datagram (queue, pacing wait, send)",
                &r.to_datagram
            )
        );
        println!(
            "{}",
            row("  every sample → first datagram as new", &r.fresh)
        );
    }
    println!();
    println!(
        "{:<52} {:>9} {:>9} {:>9} {:>9}",
        "end to end, sent poses, over the baseline", "p50", "p99", "p99.9", "mean"
    );
    for (base, r) in &runs {
        let e = &r.end_to_end;
        println!(
            "{:<52} {:>9} {:>9} {:>9} {:>9}",
            format!(
                "suit {} Hz, VMC {} Hz: added µs (ratio)",
                r.suit_hz, r.vmc_rate
            ),
            format!("{:.0} ({:.1}x)", e.p50 - base.p50, e.p50 / base.p50),
            format!("{:.0} ({:.1}x)", e.p99 - base.p99, e.p99 / base.p99),
            format!("{:.0} ({:.1}x)", e.p999 - base.p999, e.p999 / base.p999),
            format!("{:.0} ({:.1}x)", e.mean - base.mean, e.mean / base.mean),
        );
    }
    println!();
    for (_, r) in &runs {
        println!(
            "suit {} Hz, VMC {} Hz: {} samples measured: {} sent (timed), {} superseded by a newer pose before the rate allowed a send, {} never solved; {} datagrams, {} unmatched, {} with /VMC/Ext/T off their pose's suit time",
            r.suit_hz,
            r.vmc_rate,
            r.samples,
            r.end_to_end.n,
            r.superseded,
            r.no_pose,
            r.datagrams,
            r.unmatched_datagrams,
            r.t_mismatch
        );
        println!(
            "  {}; sinks: {}; the Foxglove client read {} messages",
            r.report,
            r.sinks.join(", "),
            r.web_messages
        );
        let cpu: Vec<String> = r.cpu.iter().map(|(n, ms)| format!("{n} {ms}")).collect();
        println!(
            "  CPU ms by thread (of the whole run, the bench's own threads included): total {}; {}",
            r.cpu.iter().map(|c| c.1).sum::<u64>(),
            cpu.join(", ")
        );
    }
    for (_, r) in &runs {
        assert!(r.end_to_end.n > 0, "VMC {} Hz: no sample timed", r.vmc_rate);
        assert!(
            r.web_messages > 0,
            "VMC {} Hz: the web client got nothing",
            r.vmc_rate
        );
    }
    assert!(
        runs.iter()
            .all(|(_, r)| r.suit_hz != 1000 || r.samples >= 10_000),
        "fewer than 10 000 samples measured"
    );
}
