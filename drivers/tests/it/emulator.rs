//! SuitEmulator answers over a scripted ReplayTransport: HELLO, bad START rates, START, PING, STOP.

use std::sync::atomic::AtomicBool;

use mocap_drivers::exo1::*;
use mocap_drivers::{ReplayChunk, ReplayTransport};

fn frame(m: Message<'_>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&m, &mut out).unwrap();
    out[..n].to_vec()
}

#[test]
fn emulator_answers_commands() {
    let cmds = [
        Message::Hello,
        Message::Start { rate_hz: 0 },
        Message::Start { rate_hz: 1001 },
        Message::Ping { token: 77 },
        Message::Start { rate_hz: 100 },
    ];
    let mut chunks: Vec<ReplayChunk> = cmds
        .iter()
        .map(|m| ReplayChunk {
            rx_time_ns: 0,
            data: frame(*m),
        })
        .collect();
    // Let a few samples go out, then STOP.
    chunks.extend((0..3).map(|_| ReplayChunk {
        rx_time_ns: 0,
        data: Vec::new(),
    }));
    chunks.push(ReplayChunk {
        rx_time_ns: 0,
        data: frame(Message::Stop),
    });
    let cfg = EmulatorConfig {
        realtime: false,
        t0_us: 5,
        status_every_s: 0.0,
        ..EmulatorConfig::default()
    };
    let mut k = 0;
    let source = move |s: &mut Sample| {
        k += 1;
        s.n = 44;
        s.words[0] = k;
        true
    };
    let mut emu = SuitEmulator::new(ReplayTransport::new(chunks), source, cfg);
    let stats = emu.run(&AtomicBool::new(false)).unwrap();
    assert_eq!(
        (stats.hellos, stats.starts, stats.pings, stats.stops),
        (1, 3, 1, 1)
    );
    let writes = emu.into_transport().writes().to_vec();
    let mut got = Vec::new();
    StreamDecoder::new().push(&writes, |m| got.push(format!("{:?}", m.unwrap())));
    let d = default_layout();
    let mut want = vec![
        format!("{:?}", Message::Log("boot ok")),
        format!("{:?}", Message::Ident(d.ident)),
    ];
    want.push(format!("{:?}", Message::Ident(d.ident)));
    want.extend(
        d.channels
            .iter()
            .map(|c| format!("{:?}", Message::Channel(*c))),
    );
    let bad = Message::Ack(Ack {
        command: msg_type::START,
        result: ACK_BAD_ARGUMENT,
    });
    want.push(format!("{bad:?}"));
    want.push(format!("{bad:?}"));
    assert_eq!(&got[..want.len()], &want[..]);
    let rest = &got[want.len()..];
    assert!(rest[0].starts_with("Pong(Pong { token: 77"));
    assert_eq!(
        rest[1],
        format!(
            "{:?}",
            Message::Ack(Ack {
                command: msg_type::START,
                result: ACK_OK
            })
        )
    );
    let samples = rest.iter().filter(|s| s.starts_with("Sample")).count();
    assert!(samples >= 3, "{samples}");
    assert!(
        rest[1 + samples + 1].contains("command: 3, result: 0"),
        "STOP acked: {:?}",
        &rest[1..]
    );
    assert_eq!(rest.len(), 1 + 1 + samples + 1);
}
