//! The listener's rules: the token beyond loopback, the token and our origin for control actions, the default bind and a busy port.

use super::*;
use mocapd::capture::{self};
use mocapd::sinks::feed::{Control, LiveFeed};
use mocapd::sinks::web::{WebConfig, WebSink};
use std::io::Write;
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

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
