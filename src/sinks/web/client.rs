//! One WebSocket client of the web listener: the upgrade handshake, the channels advertised (again when
//! devices appear), the client's subscriptions and the delivery of its queue to its socket.

use super::protocol::{self, client_op, message_data, Channel, ClientOp, SUBPROTOCOL};
use super::{
    http, Lane, Out, Request, Shared, CHANNEL_STATUS, CHANNEL_TF, CLIENT_QUEUE, MAX_DEVICES,
    MAX_WRITE_BUFFER, SENSORS_BASE,
};
use crate::formats::foxglove;
use crate::sinks::feed::LiveFeed;
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError};
use std::io::{ErrorKind, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::{Message, WebSocket};

/// The channels to advertise for the feed's current devices.
fn channels(feed: &LiveFeed) -> Vec<Channel> {
    let mut out = vec![
        Channel {
            id: CHANNEL_TF,
            topic: foxglove::TOPIC_TF.into(),
            schema_name: foxglove::FRAME_TRANSFORMS,
            schema: foxglove::FRAME_TRANSFORMS_SCHEMA,
        },
        Channel {
            id: CHANNEL_STATUS,
            topic: "/status".into(),
            schema_name: foxglove::STATUS,
            schema: foxglove::STATUS_SCHEMA,
        },
    ];
    for (i, d) in feed.devices().iter().enumerate().take(MAX_DEVICES) {
        out.push(Channel {
            id: SENSORS_BASE + i as u32,
            topic: format!("/device/{d}/sensors"),
            schema_name: foxglove::SENSOR_VALUES,
            schema: foxglove::SENSOR_VALUES_SCHEMA,
        });
    }
    out
}

fn would_block(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(io) if io.kind() == ErrorKind::WouldBlock || io.kind() == ErrorKind::TimedOut)
}

pub(super) fn websocket(mut stream: TcpStream, req: &Request, rest: Vec<u8>, sh: &Shared) {
    let json = "application/json";
    if req.header("sec-websocket-version") != Some("13") {
        let _ = http::respond(
            &mut stream,
            426,
            json,
            "Sec-WebSocket-Version: 13\r\n",
            &http::error_body("WebSocket version 13 required"),
        );
        return;
    }
    let Some(key) = req.header("sec-websocket-key") else {
        let _ = http::respond(
            &mut stream,
            400,
            json,
            "",
            &http::error_body("no Sec-WebSocket-Key"),
        );
        return;
    };
    if !req.header_has("sec-websocket-protocol", SUBPROTOCOL) {
        let _ = http::respond(
            &mut stream,
            400,
            json,
            "",
            &http::error_body("subprotocol foxglove.websocket.v1 required"),
        );
        return;
    }
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let head = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
    );
    if stream.write_all(head.as_bytes()).is_err() || stream.set_nonblocking(true).is_err() {
        return;
    }
    let cfg = WebSocketConfig::default()
        .max_message_size(Some(1 << 20))
        .max_frame_size(Some(1 << 20))
        .max_write_buffer_size(MAX_WRITE_BUFFER);
    let mut ws = WebSocket::from_partially_read(stream, rest, Role::Server, Some(cfg));
    let (tx, rx) = bounded(CLIENT_QUEUE);
    let dropped = Arc::new(AtomicU64::new(0));
    let id = sh.next_id.fetch_add(1, Ordering::Relaxed);
    if let Ok(mut c) = sh.clients.lock() {
        c.push((
            id,
            Lane {
                tx,
                oldest: rx.clone(),
                dropped: dropped.clone(),
            },
        ));
    }
    sh.websockets.fetch_add(1, Ordering::Relaxed);
    client_loop(&mut ws, &rx, &dropped, sh, id);
    sh.websockets.fetch_sub(1, Ordering::Relaxed);
    if let Ok(mut c) = sh.clients.lock() {
        c.retain(|(i, _)| *i != id);
    }
}

fn client_loop(
    ws: &mut WebSocket<TcpStream>,
    rx: &Receiver<Out>,
    dropped: &AtomicU64,
    sh: &Shared,
    id: u64,
) {
    let mut chans = channels(&sh.feed);
    let mut devices_seq = sh.feed.devices_seq.load(Ordering::Acquire);
    let session = format!("{}-{id}", std::process::id());
    for text in [protocol::server_info(&session), protocol::advertise(&chans)] {
        match ws.write(Message::text(text)) {
            Ok(()) => {}
            Err(e) if would_block(&e) => {}
            Err(_) => return,
        }
    }
    // (subscription id, channel id)
    let mut subs: Vec<(u32, u32)> = Vec::new();
    let mut frame = Vec::new();
    loop {
        if sh.stop.load(Ordering::Relaxed) {
            let _ = ws.close(None);
            let _ = ws.flush();
            return;
        }
        loop {
            match ws.read() {
                Ok(Message::Text(t)) => match client_op(t.as_str()) {
                    ClientOp::Subscribe(v) => {
                        for (sid, ch) in v {
                            if chans.iter().any(|c| c.id == ch)
                                && !subs.iter().any(|(s, _)| *s == sid)
                                && subs.len() < 64
                            {
                                subs.push((sid, ch));
                            }
                        }
                    }
                    ClientOp::Unsubscribe(ids) => subs.retain(|(s, _)| !ids.contains(s)),
                    ClientOp::Other => {}
                },
                Ok(Message::Close(_)) => {
                    let _ = ws.flush();
                    return;
                }
                Ok(_) => {}
                Err(e) if would_block(&e) => break,
                Err(_) => return,
            }
        }
        let d = sh.feed.devices_seq.load(Ordering::Acquire);
        if d != devices_seq {
            devices_seq = d;
            let now = channels(&sh.feed);
            let added: Vec<Channel> = now.iter().filter(|c| !chans.contains(c)).cloned().collect();
            chans = now;
            if !added.is_empty() {
                match ws.write(Message::text(protocol::advertise(&added))) {
                    Ok(()) => {}
                    Err(e) if would_block(&e) => {}
                    Err(_) => return,
                }
            }
        }
        let mut outs = Vec::new();
        match rx.recv_timeout(Duration::from_millis(10)) {
            Ok(o) => {
                outs.push(o);
                while let Ok(o) = rx.try_recv() {
                    outs.push(o);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        for Out::Data {
            channel,
            time_ns,
            payload,
        } in outs
        {
            for (sid, _) in subs.iter().filter(|(_, c)| *c == channel) {
                message_data(&mut frame, *sid, time_ns, &payload);
                match ws.write(Message::binary(frame.clone())) {
                    Ok(()) => {
                        sh.frames.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(tungstenite::Error::WriteBufferFull(_)) => {
                        dropped.fetch_add(1, Ordering::Relaxed);
                        sh.lagged.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) if would_block(&e) => {
                        sh.frames.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => return,
                }
            }
        }
        match ws.flush() {
            Ok(()) => {}
            Err(e) if would_block(&e) => {}
            Err(_) => return,
        }
    }
}
