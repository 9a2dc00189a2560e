//! The live web listener: one TCP port serves the Foxglove WebSocket feed (`foxglove.websocket.v1`: `/tf` as
//! `foxglove.FrameTransforms`, `/status` as `mocap.Status`, `/device/<name>/sensors` as `mocap.SensorValues`),
//! the browser page (`GET /`), its status (`GET /api/status`) and its control actions (`POST /api/calibrate`,
//! `/api/record/start`, `/api/record/stop`).
//!
//! Threads: the sink thread (fed by [`super::Sinks`]) encodes each pose as it arrives, paced to a set rate
//! ([`super::pace`]: the newest waiting pose when the rate allows), the newest sensor frames and each new status once, and hands them to every client's queue; one thread accepts; each client has
//! its own thread, at most [`MAX_CLIENTS`]. **Overflow policy:** each client's queue holds [`CLIENT_QUEUE`]
//! messages and drops the oldest when full; a client whose socket stops taking bytes has its messages dropped
//! once its WebSocket write buffer holds [`MAX_WRITE_BUFFER`] bytes (sockets are non-blocking). Both count into
//! the client's and the sink's `lagged` counters. A slow client never slows capture or the other clients.
//!
//! **Security:** binds to 127.0.0.1 unless told otherwise. Beyond loopback every request and upgrade needs the
//! token (`?token=` or `Authorization: Bearer`); control actions always need it (on loopback without
//! `--web-token` a random one is made at start and printed in the page URL), and a POST whose `Origin` is not
//! this listener is refused. On loopback the `Host` header must be a loopback name with our port (DNS
//! rebinding). Tokens compare in constant time.

mod client;
mod http;
mod protocol;

use client::websocket;

pub use http::{parse_head, read_head, tokens_equal, HeadError, Policy, Request, MAX_HEAD};
pub use protocol::{client_op, message_data, ClientOp, MESSAGE_HEADER, SUBPROTOCOL};

use super::feed::{Control, LiveFeed, SensorFrame};
use super::pace::{recv_paced, Paced, Pacer, STOP_POLL};
use super::{Sink, SinkStats};
use crate::formats::foxglove::TfEncoder;
use anyhow::{bail, Context};
use crossbeam_channel::{Receiver, Sender, TrySendError};
use mocap_drivers::wall_ns;
use mocap_solve::solver::SolvedPose;
use std::io::{ErrorKind, Read};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Where the listener binds by default.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";
/// Connections served at once (page requests and WebSocket clients); more are answered 503.
pub const MAX_CLIENTS: usize = 16;
/// Messages queued per WebSocket client (drop-oldest).
pub const CLIENT_QUEUE: usize = 64;
/// `/tf` messages per second by default (each pose on arrival, paced to this rate).
pub const DEFAULT_RATE_HZ: f32 = 60.0;
/// Bytes a client's WebSocket may hold unsent before its messages are dropped.
pub const MAX_WRITE_BUFFER: usize = 1 << 20;
/// How long a request head may take to arrive.
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// Channel ids: `/tf`, `/status`, then one per device from [`SENSORS_BASE`].
pub const CHANNEL_TF: u32 = 1;
pub const CHANNEL_STATUS: u32 = 2;
pub const SENSORS_BASE: u32 = 16;
/// Devices whose sensors are published.
const MAX_DEVICES: usize = 16;

const PAGE: &str = include_str!("web/page.html");

/// How to serve.
#[derive(Debug, Clone)]
pub struct WebConfig {
    /// HOST:PORT to bind.
    pub listen: String,
    /// The token clients present; made at random when `None` (allowed on loopback only).
    pub token: Option<String>,
    /// `/tf` messages per second.
    pub rate_hz: f32,
    /// If the port is taken, bind a free port on the same address instead of failing.
    pub fallback: bool,
}

impl WebConfig {
    pub fn new(listen: &str, token: Option<String>) -> Self {
        WebConfig {
            listen: listen.to_string(),
            token,
            rate_hz: DEFAULT_RATE_HZ,
            fallback: false,
        }
    }
}

/// A random token: 16 bytes from the OS, hex.
pub fn random_token() -> anyhow::Result<String> {
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .context("reading /dev/urandom for the web token")?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

#[derive(Clone)]
enum Out {
    Data {
        channel: u32,
        time_ns: u64,
        payload: Arc<Vec<u8>>,
    },
}

struct Lane {
    tx: Sender<Out>,
    oldest: Receiver<Out>,
    dropped: Arc<AtomicU64>,
}

struct Shared {
    policy: Policy,
    addr: SocketAddr,
    feed: Arc<LiveFeed>,
    stop: AtomicBool,
    clients: Mutex<Vec<(u64, Lane)>>,
    next_id: AtomicU64,
    websockets: AtomicUsize,
    /// Messages dropped for slow clients, all clients.
    lagged: AtomicU64,
    /// Frames handed to client sockets.
    frames: AtomicU64,
}

/// The web sink: a running listener plus the encoder fed with poses by [`super::Sinks`].
pub struct WebSink {
    shared: Arc<Shared>,
    accept: Option<JoinHandle<()>>,
    rate_hz: f32,
}

impl WebSink {
    /// Binds and starts accepting; poses flow once the sink is spawned into [`super::Sinks`].
    pub fn start(cfg: &WebConfig, feed: Arc<LiveFeed>) -> anyhow::Result<Self> {
        let addr = cfg
            .listen
            .to_socket_addrs()
            .with_context(|| format!("--web {:?}: not HOST:PORT", cfg.listen))?
            .next()
            .with_context(|| format!("--web {:?}: no address", cfg.listen))?;
        let public = !addr.ip().is_loopback();
        if public && cfg.token.as_deref().is_none_or(str::is_empty) {
            bail!(
                "--web {addr} listens beyond loopback: give --web-token TOKEN (clients present it as ?token= or Authorization: Bearer)"
            );
        }
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0 && cfg.rate_hz <= 1000.0) {
            bail!("web rate {}: give 0 < HZ <= 1000", cfg.rate_hz);
        }
        let listener = match TcpListener::bind(addr) {
            Ok(l) => l,
            Err(e) if e.kind() == ErrorKind::AddrInUse && cfg.fallback => {
                TcpListener::bind(SocketAddr::new(addr.ip(), 0))
                    .with_context(|| format!("--web {addr}: port busy, and no free port"))?
            }
            Err(e) if e.kind() == ErrorKind::AddrInUse => {
                bail!("--web {addr}: the port is busy (another mocapd or program listens there); give another HOST:PORT")
            }
            Err(e) => return Err(e).with_context(|| format!("--web {addr}: cannot listen")),
        };
        let addr = listener
            .local_addr()
            .context("the web listener's address")?;
        listener
            .set_nonblocking(true)
            .context("making the web listener non-blocking")?;
        let token = match &cfg.token {
            Some(t) if !t.is_empty() => t.clone(),
            _ => random_token()?,
        };
        let shared = Arc::new(Shared {
            policy: Policy {
                token,
                public,
                port: addr.port(),
            },
            addr,
            feed,
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            next_id: AtomicU64::new(1),
            websockets: AtomicUsize::new(0),
            lagged: AtomicU64::new(0),
            frames: AtomicU64::new(0),
        });
        let sh = shared.clone();
        let accept = std::thread::Builder::new()
            .name("mocapd-web-accept".into())
            .spawn(move || accept_loop(listener, sh))
            .context("starting the web listener thread")?;
        Ok(WebSink {
            shared,
            accept: Some(accept),
            rate_hz: cfg.rate_hz,
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.shared.addr
    }

    /// The token clients present.
    pub fn token(&self) -> &str {
        &self.shared.policy.token
    }

    /// The page's URL, with the token (which the page needs for its buttons).
    pub fn url(&self) -> String {
        format!("http://{}/?token={}", self.addr(), self.token())
    }

    /// What to connect Foxglove or Lichtblick to.
    pub fn ws_url(&self) -> String {
        if self.shared.policy.public {
            format!("ws://{}/?token={}", self.addr(), self.token())
        } else {
            format!("ws://{}", self.addr())
        }
    }

    fn broadcast(&self, channel: u32, time_ns: u64, payload: Vec<u8>) {
        let out = Out::Data {
            channel,
            time_ns,
            payload: Arc::new(payload),
        };
        let Ok(clients) = self.shared.clients.lock() else {
            return;
        };
        for (_, lane) in clients.iter() {
            let mut o = out.clone();
            loop {
                match lane.tx.try_send(o) {
                    Ok(()) => break,
                    Err(TrySendError::Full(back)) => {
                        o = back;
                        if lane.oldest.try_recv().is_ok() {
                            lane.dropped.fetch_add(1, Ordering::Relaxed);
                            self.shared.lagged.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(TrySendError::Disconnected(_)) => break,
                }
            }
        }
    }
}

impl Drop for WebSink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

fn sensors_json(f: &SensorFrame, device: &str, now_ns: u64) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "timestamp": { "sec": now_ns / 1_000_000_000, "nsec": now_ns % 1_000_000_000 },
        "device": device,
        "seq": f.seq,
        "t_us": f.t_us,
        "values": f.values(),
        "quat": f.quat,
        "feet": f.feet,
    }))
    .unwrap_or_default()
}

/// `/status` and `/api/status`: the capture's status plus the listener's own counters.
fn status_json(sh: &Shared, now_ns: u64) -> serde_json::Value {
    let mut v = sh
        .feed
        .status()
        .and_then(|s| serde_json::to_value(s).ok())
        .unwrap_or_else(|| serde_json::json!({}));
    v["timestamp"] =
        serde_json::json!({ "sec": now_ns / 1_000_000_000, "nsec": now_ns % 1_000_000_000 });
    v["web"] = serde_json::json!({
        "clients": sh.websockets.load(Ordering::Relaxed),
        "frames": sh.frames.load(Ordering::Relaxed),
        "lagged": sh.lagged.load(Ordering::Relaxed),
        "sensor_drops": sh.feed.sensor_drops.load(Ordering::Relaxed),
    });
    v
}

impl Sink for WebSink {
    fn name(&self) -> String {
        "web".into()
    }

    fn run(&mut self, rx: &Receiver<SolvedPose>, stop: &AtomicBool, stats: &SinkStats) {
        let feed = self.shared.feed.clone();
        let mut pacer = Pacer::new(self.rate_hz);
        // With no pose coming, sensors and status still go out at the feed's rate.
        let idle = pacer.period().min(STOP_POLL);
        let mut inbox = rx;
        let mut skel_seq = feed.skeleton_seq.load(Ordering::Acquire);
        let mut enc = feed
            .skeleton()
            .map_or_else(TfEncoder::template, |s| TfEncoder::new(&s));
        let mut status_seq = 0;
        let mut sensors: [Option<SensorFrame>; MAX_DEVICES] = [None; MAX_DEVICES];
        let mut devices = feed.devices();
        let mut devices_seq = feed.devices_seq.load(Ordering::Acquire);
        while !stop.load(Ordering::Relaxed) {
            let paced = recv_paced(&mut inbox, &mut pacer, stop, idle);
            let now_ns = wall_ns();
            match paced {
                Paced::Send {
                    item: p,
                    superseded,
                } => {
                    stats.superseded.fetch_add(superseded, Ordering::Relaxed);
                    let s = feed.skeleton_seq.load(Ordering::Acquire);
                    if s != skel_seq {
                        skel_seq = s;
                        if let Some(sk) = feed.skeleton() {
                            enc = TfEncoder::new(&sk);
                        }
                    }
                    let payload = enc.encode(now_ns, p.root, &p.local).to_vec();
                    self.broadcast(CHANNEL_TF, now_ns, payload);
                    stats.sent.fetch_add(1, Ordering::Relaxed);
                }
                Paced::Idle => {}
                Paced::Closed => break,
            }
            let d = feed.devices_seq.load(Ordering::Acquire);
            if d != devices_seq {
                devices_seq = d;
                devices = feed.devices();
            }
            while let Ok(f) = feed.sensors().try_recv() {
                if let Some(slot) = sensors.get_mut(usize::from(f.device)) {
                    *slot = Some(f);
                }
            }
            for (i, slot) in sensors.iter_mut().enumerate() {
                if let (Some(f), Some(name)) = (slot.take(), devices.get(i)) {
                    self.broadcast(
                        SENSORS_BASE + i as u32,
                        now_ns,
                        sensors_json(&f, name, now_ns),
                    );
                }
            }
            let s = feed.status_seq.load(Ordering::Acquire);
            if s != status_seq {
                status_seq = s;
                let v = status_json(&self.shared, now_ns);
                self.broadcast(
                    CHANNEL_STATUS,
                    now_ns,
                    serde_json::to_vec(&v).unwrap_or_default(),
                );
            }
            stats.lagged.store(
                self.shared.lagged.load(Ordering::Relaxed),
                Ordering::Relaxed,
            );
        }
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
        stats.lagged.store(
            self.shared.lagged.load(Ordering::Relaxed),
            Ordering::Relaxed,
        );
    }
}

fn accept_loop(listener: TcpListener, sh: Arc<Shared>) {
    let mut handles: Vec<JoinHandle<()>> = Vec::new();
    while !sh.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, _peer)) => {
                handles.retain(|h| !h.is_finished());
                let _ = stream.set_nonblocking(false);
                if handles.len() >= MAX_CLIENTS {
                    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
                    let _ = http::respond(
                        &mut stream,
                        503,
                        "application/json",
                        "",
                        &http::error_body("too many clients"),
                    );
                    continue;
                }
                let s = sh.clone();
                match std::thread::Builder::new()
                    .name("mocapd-web-client".into())
                    .spawn(move || serve(stream, &s))
                {
                    Ok(h) => handles.push(h),
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    for h in handles {
        let _ = h.join();
    }
}

fn serve(mut stream: TcpStream, sh: &Shared) {
    let _ = stream.set_read_timeout(Some(HEAD_TIMEOUT));
    let _ = stream.set_write_timeout(Some(HEAD_TIMEOUT));
    let _ = stream.set_nodelay(true);
    let json = "application/json";
    let (head, rest) = match read_head(&mut stream) {
        Ok(x) => x,
        Err(HeadError::TooLarge) => {
            let _ = http::respond(
                &mut stream,
                431,
                json,
                "",
                &http::error_body("request head too large"),
            );
            return;
        }
        Err(_) => return,
    };
    let req = match parse_head(&head) {
        Ok(r) => r,
        Err(_) => {
            let _ = http::respond(
                &mut stream,
                400,
                json,
                "",
                &http::error_body("malformed request"),
            );
            return;
        }
    };
    let control = req.method != "GET" && req.method != "HEAD";
    if let Err((code, why)) = sh.policy.check(&req, control) {
        let _ = http::respond(&mut stream, code, json, "", &http::error_body(why));
        return;
    }
    if req.is_websocket_upgrade() {
        websocket(stream, &req, rest, sh);
        return;
    }
    let action = match req.path.as_str() {
        "/api/calibrate" => Some(Control::Calibrate),
        "/api/record/start" => Some(Control::StartRecording),
        "/api/record/stop" => Some(Control::StopRecording),
        _ => None,
    };
    // A failed write means the client went away: nothing more to do for it.
    let _ = match (req.method.as_str(), req.path.as_str(), action) {
        ("GET", "/" | "/index.html", _) => http::respond(
            &mut stream,
            200,
            "text/html; charset=utf-8",
            "Content-Security-Policy: default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self' ws: wss:; img-src 'self' data:; frame-ancestors 'none'\r\nX-Frame-Options: DENY\r\n",
            PAGE.as_bytes(),
        ),
        ("GET", "/favicon.ico", _) => http::respond(&mut stream, 204, "image/x-icon", "", b""),
        ("GET", "/api/status", _) => {
            let body = serde_json::to_vec(&status_json(sh, wall_ns())).unwrap_or_default();
            http::respond(&mut stream, 200, json, "", &body)
        }
        ("POST", _, Some(a)) => {
            discard_body(&mut stream, &req, rest.len());
            if sh.feed.request(a) {
                let body = serde_json::to_vec(&serde_json::json!({ "queued": a.as_str() }))
                    .unwrap_or_default();
                http::respond(&mut stream, 202, json, "", &body)
            } else {
                http::respond(&mut stream, 503, json, "", &http::error_body("control queue full"))
            }
        }
        (_, "/" | "/index.html" | "/api/status", _) | (_, _, Some(_)) => http::respond(
            &mut stream,
            405,
            json,
            "",
            &http::error_body("method not allowed"),
        ),
        _ => http::respond(&mut stream, 404, json, "", &http::error_body("not found")),
    };
}

fn discard_body(stream: &mut TcpStream, req: &Request, already: usize) {
    let len: usize = req
        .header("content-length")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let mut left = len.min(http::MAX_BODY).saturating_sub(already);
    let mut buf = [0u8; 512];
    while left > 0 {
        match stream.read(&mut buf[..left.min(512)]) {
            Ok(0) | Err(_) => break,
            Ok(n) => left -= n,
        }
    }
}
