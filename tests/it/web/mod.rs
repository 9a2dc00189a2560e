//! The web sink end to end: a real Foxglove client (@foxglove/ws-protocol) on `demo --web`, its `/tf` checked
//! against @foxglove/schemas with ajv (live and in the take, read with Python `mcap`); the page in headless
//! Chromium (the skeleton's pixels, its record buttons, the mid-stream take replaying); a WebSocket client that
//! stalls while capture runs at 1000 Hz; and the listener's token, origin and bind rules.

use crate::support::suit::VirtualSuit;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::SerialTransport;
use mocapd::capture::{self, CaptureOptions, CaptureReport};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions};
use mocapd::sinks::feed::LiveFeed;
use mocapd::sinks::vmc::{VmcConfig, VmcSender};
use mocapd::sinks::web::{WebConfig, WebSink};
use mocapd::sinks::{SinkStats, Sinks, SINK_QUEUE};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

mod access;
mod calibrate;
mod foxglove;
mod page;
mod stall;

/// Where `.ci/install-checkers` put the checkers. Missing ones fail the test in CI (`CI` set); elsewhere the test
/// says why it skips.
fn checkers(parts: &[&str]) -> Option<PathBuf> {
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    let missing: Vec<&str> = parts
        .iter()
        .copied()
        .filter(|p| !(Path::new(p).is_absolute() && Path::new(p).exists() || dir.join(p).exists()))
        .collect();
    if missing.is_empty() {
        return Some(dir);
    }
    let why = format!(
        "checkers missing in {}: {missing:?}; run .ci/install-checkers",
        dir.display()
    );
    if std::env::var_os("CI").is_some() {
        panic!("{why}");
    }
    eprintln!("skipped: {why}");
    None
}

fn node(dir: &Path, script: &str) -> Command {
    let mut c = Command::new("node");
    c.env("MOCAPD_CHECKERS", dir).arg(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/checkers")
            .join(script),
    );
    c
}

/// A live capture over a pty (emulator at `rate` Hz, paced), with a web sink; ends when `stop` is set or after
/// `expected` poses.
struct Live {
    stop: Arc<AtomicBool>,
    capture: std::thread::JoinHandle<(CaptureReport, u64)>,
    emulator: VirtualSuit,
    stats: Vec<Arc<SinkStats>>,
    addr: std::net::SocketAddr,
    token: String,
    feed: Arc<LiveFeed>,
}

fn live(
    clip: &str,
    rate: u16,
    seconds: f32,
    looping: bool,
    web: WebConfig,
    record: Option<PathBuf>,
    record_dir: Option<PathBuf>,
) -> (Live, usize) {
    live_with_vmc(clip, rate, seconds, looping, web, record, record_dir, None)
}

/// As [`live`], with a VMC sender beside the web sink when `vmc` is given.
#[allow(clippy::too_many_arguments)]
fn live_with_vmc(
    clip: &str,
    rate: u16,
    seconds: f32,
    looping: bool,
    web: WebConfig,
    record: Option<PathBuf>,
    record_dir: Option<PathBuf>,
    vmc: Option<VmcConfig>,
) -> (Live, usize) {
    let bvh = Bvh::from_path(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/motion")
            .join(clip),
    )
    .unwrap();
    let mut descriptor = default_layout();
    descriptor.ident.rate_hz = rate;
    let opts = SynthOptions {
        rate_hz: rate,
        seconds: Some(seconds),
        descriptor,
        ..SynthOptions::default()
    };
    let s = synth::synthesize(&bvh, clip, &opts).unwrap();
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    let expected = samples.len();
    let mut sinks = Sinks::new();
    let feed = sinks.feed_or_new();
    let w = WebSink::start(&web, feed.clone()).unwrap();
    let (addr, token) = (w.addr(), w.token().to_string());
    sinks.spawn(w, SINK_QUEUE).unwrap();
    if let Some(cfg) = vmc {
        sinks
            .spawn(VmcSender::new(cfg).unwrap(), SINK_QUEUE)
            .unwrap();
    }
    let cfg = EmulatorConfig {
        descriptor,
        realtime: true,
        boot_log: true,
        t0_us: s.options.suit_t0_us,
        status_every_s: 1.0,
    };
    let (host, emulator) = VirtualSuit::on_pty(samples, looping, cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let stats = sinks.stats();
    let (st, fd) = (stop.clone(), feed.clone());
    let capture = std::thread::spawn(move || {
        let opts = CaptureOptions {
            record,
            record_dir,
            seconds: Some(300.0),
            quiet: true,
            port: "pty".into(),
            sink_stats: sinks.stats(),
            feed: Some(fd),
            status_interval: Duration::from_millis(250),
            ..CaptureOptions::default()
        };
        let mut poses = 0u64;
        let report = capture::capture(SerialTransport::from_tty(host), &opts, &st, &mut |p| {
            sinks.push(p);
            poses += 1;
            if !looping && poses == expected as u64 {
                st.store(true, Ordering::Relaxed);
            }
        })
        .unwrap();
        sinks.finish();
        (report, poses)
    });
    (
        Live {
            stop,
            capture,
            emulator,
            stats,
            addr,
            token,
            feed,
        },
        expected,
    )
}

impl Live {
    /// Waits for the capture to end by itself (`wait`, up to 120 s) or stops it now.
    fn finish(self, wait: bool) -> (CaptureReport, u64, u64, Vec<Arc<SinkStats>>) {
        let deadline = Instant::now() + Duration::from_secs(if wait { 120 } else { 0 });
        while !self.capture.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.stop.store(true, Ordering::Relaxed);
        let (report, poses) = self.capture.join().unwrap();
        let sent = self.emulator.finish().samples;
        (report, poses, sent, self.stats)
    }
}

fn read_response_head(s: &mut TcpStream) -> String {
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut head = Vec::new();
    let mut b = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") {
        if s.read(&mut b).unwrap() == 0 {
            break;
        }
        head.push(b[0]);
    }
    String::from_utf8_lossy(&head).into_owned()
}

fn request(addr: std::net::SocketAddr, text: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.write_all(text.as_bytes()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let code = out
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, out)
}
