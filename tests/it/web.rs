//! The web sink end to end: a real Foxglove client (@foxglove/ws-protocol) on `demo --web`, its `/tf` checked
//! against @foxglove/schemas with ajv (live and in the take, read with Python `mcap`); the page in headless
//! Chromium (the skeleton's pixels, its record buttons, the mid-stream take replaying); a WebSocket client that
//! stalls while capture runs at 1000 Hz; and the listener's token, origin and bind rules.

use crate::support::suit::VirtualSuit;
use crate::support::temp_dir;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::SerialTransport;
use mocap_solve::humanoid::BONES;
use mocapd::capture::{self, CaptureOptions, CaptureReport};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions};
use mocapd::recording::Take;
use mocapd::sinks::feed::{Control, LiveFeed};
use mocapd::sinks::vmc::{VmcConfig, VmcSender};
use mocapd::sinks::web::{WebConfig, WebSink};
use mocapd::sinks::{SinkStats, Sinks, SINK_QUEUE};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// Validates JSON documents against @foxglove/schemas' FrameTransforms with ajv: (valid, invalid).
fn ajv_frame_transforms(dir: &Path, docs: &[Value]) -> (u64, u64, Value) {
    let mut child = node(dir, "ajv_validate.mjs")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = String::new();
    for d in docs {
        input += &d.to_string();
        input.push('\n');
    }
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    (
        v["valid"].as_u64().unwrap(),
        v["invalid"].as_u64().unwrap(),
        v["errors"].clone(),
    )
}

fn bones_with_root() -> Vec<String> {
    std::iter::once("root".to_string())
        .chain(BONES.iter().map(|b| b.to_string()))
        .collect()
}

#[test]
fn a_foxglove_client_gets_schema_valid_frame_transforms_from_the_demo_and_the_take_has_them_too() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers(&[
        "foxglove-node/node_modules/@foxglove/ws-protocol",
        "foxglove-node/node_modules/@foxglove/schemas",
        "foxglove-node/node_modules/ajv",
        "py/mcap",
    ]) else {
        return;
    };
    let tmp = temp_dir("web", "demo");
    let take = tmp.join("d.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "8", "--web", "127.0.0.1:0", "--record"])
        .arg(&take)
        .current_dir(&tmp)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut log = String::new();
    let ws = loop {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "no web URL:\n{log}");
        log += &line;
        if let Some(i) = line.find("ws://") {
            break line[i..].trim().to_string();
        }
    };
    let rest = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let out = node(&dir, "foxglove_client.mjs")
        .args([&ws, "20", "3"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let status = child.wait().unwrap();
    let stderr = log + &rest.join().unwrap();
    assert!(status.success(), "{stderr}");

    assert_eq!(r["serverInfo"]["supportedEncodings"][0], "json", "{r}");
    let topics: Vec<&str> = r["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    for t in [
        "/tf",
        "/status",
        "/device/exo/sensors",
        "/device/glove-left/sensors",
    ] {
        assert!(topics.contains(&t), "{t} not advertised: {topics:?}");
    }
    for c in r["channels"].as_array().unwrap() {
        assert_eq!(
            (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
            (Some("json"), Some("jsonschema"))
        );
    }
    assert_eq!(r["tfSchemaName"], "foxglove.FrameTransforms");
    assert!(r["tf"].as_u64().unwrap() >= 20, "{r}");
    assert_eq!(r["tfInvalid"], 0, "{}", r["tfErrors"]);
    assert_eq!(r["badFrames"], 0);
    let kids: Vec<String> = r["tfChildren"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap().to_string())
        .collect();
    assert_eq!(kids, bones_with_root(), "every bone in every /tf message");
    assert_eq!(r["tfParents"]["root"], "world");
    assert_eq!(r["tfParents"]["LeftLowerArm"], "LeftUpperArm");
    let st = &r["lastStatus"];
    let exo = &st["devices"][0];
    assert_eq!(exo["name"], "exo");
    assert!(exo["rate_hz"].as_f64().unwrap() > 100.0, "{st}");
    assert_eq!(exo["battery_mv"], 3900, "{st}");
    assert!(st["sinks"][0]["name"] == "web", "{st}");
    let sensors = &r["lastSensors"];
    assert!(
        !sensors["values"].as_array().unwrap().is_empty(),
        "{sensors}"
    );
    assert!(
        stderr.contains("| web sent "),
        "no web counters on the status line:\n{stderr}"
    );

    // The take: /tf beside every pose, read by the official Python reader, valid FrameTransforms.
    let py = Command::new(std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into()))
        .env("PYTHONPATH", dir.join("py"))
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/mcap_tf.py"))
        .arg(&take)
        .arg("40")
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let m: Value = serde_json::from_slice(&py.stdout).unwrap();
    assert!(m["poses"].as_u64().unwrap() > 100, "{}", m["poses"]);
    assert_eq!(m["tf"], m["poses"], "one /tf per pose");
    assert_eq!(
        (
            m["schema"].as_str(),
            m["schema_encoding"].as_str(),
            m["encoding"].as_str()
        ),
        (
            Some("foxglove.FrameTransforms"),
            Some("jsonschema"),
            Some("json")
        )
    );
    let docs = m["samples"].as_array().unwrap();
    let (valid, invalid, errors) = ajv_frame_transforms(&dir, docs);
    assert_eq!((valid, invalid), (docs.len() as u64, 0), "{errors}");
    let _ = std::fs::remove_dir_all(&tmp);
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

/// Counts the skeleton's orange pixels (#ff9f1a, anti-aliasing aside) in the canvas region of a screenshot.
fn skeleton_pixels(png_path: &Path, width: u32) -> (usize, Vec<bool>) {
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(png_path).unwrap(),
    ));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let mut mask = Vec::with_capacity((info.width * info.height) as usize);
    for y in 0..info.height {
        for x in 0..info.width {
            let i = ((y * info.width + x) as usize) * ch;
            let (r, g, b) = (buf[i], buf[i + 1], buf[i + 2]);
            let orange = x < width && r > 220 && (130..=185).contains(&g) && b < 70;
            mask.push(orange);
        }
    }
    (mask.iter().filter(|m| **m).count(), mask)
}

#[test]
fn the_page_in_headless_chromium_shows_a_moving_skeleton_and_its_buttons_record_a_take_that_replays(
) {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers(&[
        "page-node/node_modules/playwright-core",
        "/usr/bin/chromium",
    ]) else {
        return;
    };
    let tmp = temp_dir("web", "page");
    let takes = tmp.join("takes");
    std::fs::create_dir_all(&takes).unwrap();
    let (l, _) = live(
        "cmu_max_131_01_mj_walk.bvh",
        240,
        6.0,
        true,
        WebConfig::new("127.0.0.1:0", None),
        None,
        Some(takes.clone()),
    );
    let url = format!("http://{}/?token={}", l.addr, l.token);
    let out = node(&dir, "web_page.mjs")
        .arg(&url)
        .arg(&tmp)
        .output()
        .unwrap();
    let (report, ..) = l.finish(false);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(r["errors"], serde_json::json!([]), "{r}");
    assert!(r["frames"].as_u64().unwrap() > 5, "{r}");
    let width = r["canvas"]["width"].as_f64().unwrap() as u32;
    let (n1, m1) = skeleton_pixels(&tmp.join("shot1.png"), width);
    let (n2, m2) = skeleton_pixels(&tmp.join("shot2.png"), width);
    let (n3, m3) = skeleton_pixels(&tmp.join("shot3.png"), width);
    assert!(
        n1 > 400 && n2 > 400 && n3 > 400,
        "skeleton pixels: {n1} {n2} {n3}"
    );
    let moved = m1.iter().zip(&m2).filter(|(a, b)| a != b).count();
    assert!(
        moved > 50,
        "the skeleton did not move between screenshots ({moved} pixels changed)"
    );
    let orbited = m2.iter().zip(&m3).filter(|(a, b)| a != b).count();
    assert!(
        orbited > 50,
        "dragging did not orbit the view ({orbited} pixels changed)"
    );
    // The device table: the suit at its rate with its battery and latency; the web sink's
    // counters in the sink table.
    let devices = r["tables"]["devices"].as_array().expect("device rows");
    let row = |name: &str| {
        devices
            .iter()
            .find(|d| d[0].as_str() == Some(name))
            .unwrap_or_else(|| panic!("no {name} row: {r}"))
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let exo = row("exo");
    let rate: f64 = exo[1].split_whitespace().next().unwrap().parse().unwrap();
    assert!((200.0..=260.0).contains(&rate), "suit rate {exo:?}");
    assert!(
        exo[3].contains('V') && exo[4].contains("ms"),
        "battery and latency: {exo:?}"
    );
    let sinks = r["tables"]["sinks"].to_string();
    assert!(sinks.contains("web"), "{sinks}");
    let msgs = r["messages"].to_string();
    assert!(
        msgs.contains("not recording") && msgs.contains("recording: "),
        "{msgs}"
    );
    // The take the buttons made, started mid-stream: it replays with the live decoder and solver into the poses
    // it recorded (the calibration it carries, no T-pose hold).
    let files: Vec<PathBuf> = std::fs::read_dir(&takes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("take-")
        })
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        report.takes.iter().any(|t| t.path == files[0]),
        "{:?}",
        report.takes
    );
    let take = Take::open(&files[0]).unwrap();
    assert!(take.solved.len() > 100, "{}", take.solved.len());
    assert_eq!(take.meta.as_ref().unwrap()["mid_stream"], true);
    let replayed = mocapd::offline::resolve(&take, None).unwrap();
    assert!(
        replayed.poses.len() >= take.solved.len() - 2,
        "{} of {}",
        replayed.poses.len(),
        take.solved.len()
    );
    let mut compared = 0;
    for rec in &take.solved {
        if let Some(p) = replayed.poses.iter().find(|p| p.seq == rec.seq) {
            for (a, b) in rec.rotations.iter().zip(&p.local) {
                assert!(
                    (glam::Vec4::from(*a) - glam::Vec4::from(*b))
                        .abs()
                        .max_element()
                        < 1e-5,
                    "seq {}",
                    rec.seq
                );
            }
            compared += 1;
        }
    }
    assert!(
        compared > take.solved.len() / 2,
        "{compared} poses compared"
    );
    let cli = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("replay")
        .arg(&files[0])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&cli.stderr);
    assert!(
        cli.status.success() && text.contains(" poses from "),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
}

/// Completes a WebSocket upgrade by hand and subscribes to `channels`; the caller then never reads.
fn raw_ws_client(addr: std::net::SocketAddr, query: &str, channels: &[u32]) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "GET /{query} HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n"
    )
    .unwrap();
    let head = read_response_head(&mut s);
    assert!(head.starts_with("HTTP/1.1 101"), "{head}");
    assert!(
        head.contains("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo="),
        "{head}"
    );
    let subs: Vec<Value> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({ "id": i, "channelId": c }))
        .collect();
    let text = serde_json::json!({ "op": "subscribe", "subscriptions": subs }).to_string();
    let payload = text.as_bytes();
    assert!(payload.len() < 126);
    let mask = [0x12u8, 0x34, 0x56, 0x78];
    let mut frame = vec![0x81, 0x80 | payload.len() as u8];
    frame.extend_from_slice(&mask);
    frame.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    s.write_all(&frame).unwrap();
    s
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

#[test]
fn a_stalled_websocket_client_and_a_deaf_vmc_receiver_slow_nothing_and_the_take_keeps_every_sample()
{
    let tmp = temp_dir("web", "stall");
    let take_path = tmp.join("stall.mcap");
    // Every pose goes out (1000 /tf messages a second, about 10 MB/s) to a client that never reads.
    let web = WebConfig {
        rate_hz: 1000.0,
        ..WebConfig::new("127.0.0.1:0", None)
    };
    // And a VMC receiver that takes a few datagrams, then stops reading (its socket buffer fills; the kernel
    // drops the rest), with the sender at the full rate.
    let deaf = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    deaf.set_read_timeout(Some(Duration::from_secs(60)))
        .unwrap();
    let vmc = VmcConfig::new(&deaf.local_addr().unwrap().to_string(), 1000.0).unwrap();
    let (l, expected) = live_with_vmc(
        "cmu_max_jumping_jacks.bvh",
        1000,
        4.0,
        false,
        web,
        Some(take_path.clone()),
        None,
        Some(vmc),
    );
    let stalled = raw_ws_client(l.addr, "", &[1, 2, 16]);
    let mut buf = [0u8; 9000];
    for _ in 0..5 {
        deaf.recv(&mut buf)
            .expect("the VMC receiver got datagrams before it stopped reading");
    }
    let (report, poses, sent, stats) = l.finish(true);
    assert_eq!(sent, expected as u64);
    assert_eq!(report.samples, expected as u64, "{report:?}");
    assert_eq!(poses, expected as u64);
    assert_eq!(
        (report.lost_samples, report.recorder_drops),
        (0, 0),
        "{report:?}"
    );
    let vmc = stats.iter().find(|s| s.name == "vmc").unwrap();
    assert!(
        vmc.sent.load(Ordering::Relaxed) > 1000,
        "the VMC sender kept sending to the deaf receiver: {}",
        vmc.summary()
    );
    let web = stats.iter().find(|s| s.name == "web").unwrap();
    assert!(
        web.lagged.load(Ordering::Relaxed) > 0,
        "the stalled client's queue never dropped: {}",
        web.summary()
    );
    // The full rate: the take's suit clock spans the samples at 1 ms each, and every sample is there.
    let take = Take::open(&take_path).unwrap();
    assert_eq!(take.solved.len(), expected);
    assert!(take.solved.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    let span_us = take.solved.last().unwrap().t_us - take.solved[0].t_us;
    assert!(
        (span_us as f64 - (expected as f64 - 1.0) * 1000.0).abs() < 2000.0,
        "{span_us}"
    );
    assert!(
        !take.events.iter().any(|e| e["kind"] == "dropped"),
        "{:?}",
        take.events
    );
    let (_, samples) =
        capture::suit_session(take.devices[0].raw.iter().map(|(_, b)| b.as_slice())).unwrap();
    assert_eq!(
        samples.len(),
        expected,
        "the take's raw bytes hold every sample"
    );
    eprintln!(
        "stalled client: {}; deaf VMC receiver: {} ({} poses, {} samples)",
        web.summary(),
        vmc.summary(),
        poses,
        report.samples
    );
    drop(stalled);
    let _ = std::fs::remove_dir_all(&tmp);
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

#[test]
fn beyond_loopback_every_request_needs_the_token() {
    let feed = LiveFeed::new();
    let e = WebSink::start(&WebConfig::new("0.0.0.0:0", None), feed.clone())
        .err()
        .expect("no token beyond loopback");
    assert!(format!("{e:#}").contains("--web-token"), "{e:#}");
    let w = WebSink::start(
        &WebConfig::new("0.0.0.0:0", Some("tok-42".into())),
        feed.clone(),
    )
    .unwrap();
    assert!(w.addr().ip().is_unspecified());
    // Traffic stays on loopback: the listener is bound beyond it, the client connects over it.
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], w.addr().port()));
    let h = format!("Host: {addr}\r\n");
    for path in ["/", "/api/status", "/?token=tok-41", "/?token="] {
        let (code, text) = request(addr, &format!("GET {path} HTTP/1.1\r\n{h}\r\n"));
        assert_eq!(code, 401, "{path}: {text}");
    }
    let (code, _) = request(addr, &format!("GET /?token=tok-42 HTTP/1.1\r\n{h}\r\n"));
    assert_eq!(code, 200);
    let (code, _) = request(
        addr,
        &format!("GET /api/status HTTP/1.1\r\n{h}Authorization: Bearer tok-42\r\n\r\n"),
    );
    assert_eq!(code, 200);
    let upgrade = "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n";
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET / HTTP/1.1\r\n{h}{upgrade}\r\n").unwrap();
    assert!(read_response_head(&mut s).starts_with("HTTP/1.1 401"));
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /?token=tok-42 HTTP/1.1\r\n{h}{upgrade}\r\n").unwrap();
    assert!(read_response_head(&mut s).starts_with("HTTP/1.1 101"));
    let (code, _) = request(
        addr,
        &format!("POST /api/calibrate HTTP/1.1\r\n{h}Content-Length: 0\r\n\r\n"),
    );
    assert_eq!(code, 401);
    assert_eq!(feed.next_control(), None);
    let (code, _) = request(
        addr,
        &format!("POST /api/calibrate?token=tok-42 HTTP/1.1\r\n{h}Content-Length: 0\r\n\r\n"),
    );
    assert_eq!(code, 202);
    assert_eq!(feed.next_control(), Some(Control::Calibrate));
}

#[test]
fn on_loopback_control_actions_need_the_token_and_our_origin() {
    let feed = LiveFeed::new();
    let w = WebSink::start(&WebConfig::new("127.0.0.1:0", None), feed.clone()).unwrap();
    let addr = w.addr();
    assert!(addr.ip().is_loopback());
    let token = w.token().to_string();
    assert!(token.len() >= 32, "a random token: {token}");
    assert!(w.url().ends_with(&format!("?token={token}")));
    let h = format!("Host: {addr}\r\n");
    let (code, page) = request(addr, &format!("GET / HTTP/1.1\r\n{h}\r\n"));
    assert_eq!(code, 200);
    assert!(
        page.contains("<canvas") && !page.contains("https://") && !page.contains("<script src"),
        "self-contained"
    );
    let (code, _) = request(addr, &format!("GET /api/status HTTP/1.1\r\n{h}\r\n"));
    assert_eq!(code, 200);
    for path in ["/api/calibrate", "/api/record/start", "/api/record/stop"] {
        for auth in ["", "?token=nope"] {
            let (code, text) = request(
                addr,
                &format!("POST {path}{auth} HTTP/1.1\r\n{h}Content-Length: 0\r\n\r\n"),
            );
            assert_eq!(code, 401, "{path}{auth}: {text}");
        }
        let (code, _) = request(
            addr,
            &format!("POST {path} HTTP/1.1\r\n{h}Authorization: Bearer {token}\r\nOrigin: http://evil.example\r\nContent-Length: 0\r\n\r\n"),
        );
        assert_eq!(code, 403, "{path}: a foreign Origin");
    }
    assert_eq!(
        feed.next_control(),
        None,
        "nothing refused reached the capture"
    );
    let (code, _) = request(
        addr,
        &format!(
            "GET / HTTP/1.1\r\nHost: evil.example:{}\r\n\r\n",
            addr.port()
        ),
    );
    assert_eq!(code, 403, "DNS rebinding: a foreign Host");
    for (path, want) in [
        ("/api/calibrate", Control::Calibrate),
        ("/api/record/start", Control::StartRecording),
        ("/api/record/stop", Control::StopRecording),
    ] {
        let (code, _) = request(
            addr,
            &format!("POST {path} HTTP/1.1\r\n{h}Authorization: Bearer {token}\r\nOrigin: http://{addr}\r\nContent-Length: 2\r\n\r\n{{}}"),
        );
        assert_eq!(code, 202, "{path}");
        assert_eq!(feed.next_control(), Some(want));
    }
    // Hostile heads: oversized is refused (431), garbage 400, and the listener keeps serving.
    let big = format!("GET / HTTP/1.1\r\n{h}X-Pad: {}\r\n\r\n", "a".repeat(20_000));
    let mut s = TcpStream::connect(addr).unwrap();
    let _ = s.write_all(big.as_bytes());
    assert!(read_response_head(&mut s).starts_with("HTTP/1.1 431"));
    let (code, _) = request(addr, "\x16\x03\x01 junk\r\n\r\n");
    assert_eq!(code, 400);
    // A WebSocket without the Foxglove subprotocol is refused.
    let (code, _) = request(
        addr,
        &format!("GET / HTTP/1.1\r\n{h}Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"),
    );
    assert_eq!(code, 400);
    // At most MAX_CLIENTS connections at once; the next is told so.
    let idle: Vec<TcpStream> = (0..mocapd::sinks::web::MAX_CLIENTS)
        .map(|_| TcpStream::connect(addr).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let (code, _) = request(addr, &format!("GET / HTTP/1.1\r\n{h}\r\n"));
    assert_eq!(code, 503);
    drop(idle);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (code, _) = request(addr, &format!("GET /api/status HTTP/1.1\r\n{h}\r\n"));
        if code == 200 || Instant::now() > deadline {
            assert_eq!(code, 200, "serving again after the idle clients left");
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn web_flags_default_to_loopback_and_a_busy_port_fails_run_but_not_demo() {
    use clap::Parser;
    let cli =
        mocapd::cli::Cli::try_parse_from(["mocapd", "demo", "--web", "--seconds", "1"]).unwrap();
    let mocapd::cli::Command::Demo { sinks, .. } = cli.command else {
        panic!("not demo")
    };
    assert_eq!(sinks.web.as_deref(), Some("127.0.0.1:8765"));
    let cli = mocapd::cli::Cli::try_parse_from([
        "mocapd",
        "run",
        "--exo",
        "/dev/null",
        "--web",
        "0.0.0.0:9000",
        "--web-token",
        "t",
        "--record-dir",
        "/tmp",
    ])
    .unwrap();
    let mocapd::cli::Command::Run(args) = cli.command else {
        panic!("not run")
    };
    assert_eq!(args.sinks.web.as_deref(), Some("0.0.0.0:9000"));
    assert_eq!(args.sinks.web_token.as_deref(), Some("t"));
    assert_eq!(args.record_dir.as_deref(), Some(Path::new("/tmp")));
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let taken = busy.local_addr().unwrap().to_string();
    let args = mocapd::cli::SinkArgs {
        web: Some(taken.clone()),
        ..mocapd::cli::SinkArgs::default()
    };
    let e = capture::start_sinks(&args)
        .err()
        .expect("a busy port fails");
    assert!(format!("{e:#}").contains("busy"), "{e:#}");
    let sinks = capture::start_sinks_with_fallback(&args).unwrap();
    assert!(sinks.feed().is_some());
    sinks.finish();
    let args = mocapd::cli::SinkArgs {
        web: Some("0.0.0.0:0".into()),
        ..mocapd::cli::SinkArgs::default()
    };
    let e = capture::start_sinks(&args)
        .err()
        .expect("beyond loopback without a token");
    assert!(format!("{e:#}").contains("--web-token"), "{e:#}");
}

#[test]
fn a_calibrate_action_retakes_the_suit_zeros_from_the_next_half_second() {
    let tmp = temp_dir("web", "recal");
    let take_path = tmp.join("recal.mcap");
    let (l, expected) = live(
        "cmu_max_jumping_jacks.bvh",
        250,
        4.0,
        false,
        WebConfig::new("127.0.0.1:0", None),
        Some(take_path.clone()),
        None,
    );
    // After the opening T-pose hold calibrated the suit, mid-jump: the new zeros are not the hold's.
    let deadline = Instant::now() + Duration::from_secs(60);
    while l.feed.status().and_then(|s| s.calibration).is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(800));
    assert!(l.feed.request(Control::Calibrate));
    let feed = l.feed.clone();
    let (report, poses, ..) = l.finish(true);
    assert_eq!(
        poses, expected as u64,
        "capture went on while recalibrating"
    );
    let c = report.calibration.expect("calibrated");
    assert_eq!(c.source, "recalibrated (t-pose)");
    let take = Take::open(&take_path).unwrap();
    assert!(
        take.events.iter().any(|e| e["kind"] == "recalibrate"),
        "{:?}",
        take.events
    );
    let last =
        mocap_solve::solver::Calibration::from_json(take.calibration.as_ref().unwrap()).unwrap();
    assert_eq!(
        (&last.zeros, last.source.as_str()),
        (&c.zeros, "recalibrated (t-pose)"),
        "the take has it"
    );
    // Replay calibrates from the take's opening hold: the zeros that were replaced.
    let hold = mocapd::offline::resolve(&take, None)
        .unwrap()
        .calibration
        .unwrap();
    assert_eq!(hold.source, "t-pose hold");
    assert_ne!(hold.zeros, c.zeros, "new zeros");
    assert_eq!(hold.lengths, c.lengths, "limb lengths kept");
    assert!(feed.status().unwrap().message.contains("hold the T-pose"));
    let _ = std::fs::remove_dir_all(&tmp);
}
