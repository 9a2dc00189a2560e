//! A stalled WebSocket client and a deaf VMC receiver slow nothing, and the take keeps every sample.

use super::*;
use crate::support::temp_dir;
use mocapd::capture::{self};
use mocapd::recording::Take;
use mocapd::sinks::vmc::VmcConfig;
use mocapd::sinks::web::WebConfig;
use serde_json::Value;
use std::io::Write;
use std::net::TcpStream;
use std::sync::atomic::Ordering;
use std::time::Duration;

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
