//! Descriptor faults at the driver: a corrupted IDENT with samples behind it, LOG and STATUS between CHANNELs.
//! End-to-end versions (pty, daemon, take) are in the daemon's `tests/faults.rs`.

use std::time::Duration;

use mocap_drivers::exo1::*;
use mocap_drivers::{ReplayChunk, ReplayTransport, TransportError};

fn frame(m: Message<'_>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&m, &mut out).unwrap();
    out[..n].to_vec()
}

fn small() -> Descriptor {
    let mut d = default_layout();
    d.channels.truncate(3);
    d.ident.channels = 3;
    d
}

fn sample(seq: u16) -> Vec<u8> {
    let mut s = Sample {
        seq,
        t_us: 1_000 + u32::from(seq) * 2_000,
        n: 3,
        ..Sample::default()
    };
    s.words[0] = seq;
    frame(Message::Sample(s))
}

/// Polls to the end of the replay: (event names in order, driver).
fn run(chunks: Vec<Vec<u8>>) -> (Vec<String>, ExoDriver<ReplayTransport>) {
    let chunks = chunks
        .into_iter()
        .enumerate()
        .map(|(i, data)| ReplayChunk {
            rx_time_ns: i as u64 + 1,
            data,
        })
        .collect();
    let cfg = DriverConfig {
        hello_retry: Duration::ZERO,
        ..DriverConfig::default()
    };
    let mut drv = ExoDriver::new(ReplayTransport::new(chunks), cfg);
    let mut evs = Vec::new();
    loop {
        let r = drv.poll(Duration::from_millis(1), &mut |e| match e {
            DriverEvent::Descriptor(_) => evs.push("descriptor".to_string()),
            DriverEvent::Sample { seq, .. } => evs.push(format!("sample {seq}")),
            DriverEvent::DecodeError(_) => evs.push("error".into()),
            _ => {}
        });
        match r {
            Ok(()) => {}
            Err(DriverError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
    }
    (evs, drv)
}

#[test]
fn samples_behind_a_corrupted_ident_wait_for_the_descriptor_asked_again() {
    let d = small();
    let mut bad = frame(Message::Ident(d.ident));
    bad[4] ^= 0x01;
    let mut first = bad;
    for c in &d.channels {
        first.extend(frame(Message::Channel(*c)));
    }
    let mut early = Vec::new();
    for k in 0..5 {
        early.extend(sample(k));
    }
    let mut answer = frame(Message::Ident(d.ident));
    for c in &d.channels {
        answer.extend(frame(Message::Channel(*c)));
    }
    answer.extend(frame(Message::Ack(Ack {
        command: msg_type::START,
        result: ACK_OK,
    })));
    let mut late = Vec::new();
    for k in 5..10 {
        late.extend(sample(k));
    }
    let (evs, drv) = run(vec![first, early, answer, late]);
    assert_eq!(
        evs,
        [
            "error",
            "descriptor",
            "sample 5",
            "sample 6",
            "sample 7",
            "sample 8",
            "sample 9"
        ],
        "no sample before the descriptor"
    );
    let st = drv.stats();
    assert_eq!((st.no_descriptor, st.decode.crc, st.samples), (5, 1, 5));
    assert!(st.hello_sent >= 2, "asked again: {st:?}");
}

#[test]
fn log_and_status_between_channels_do_not_break_the_descriptor() {
    let d = small();
    let mut v = frame(Message::Ident(d.ident));
    v.extend(frame(Message::Channel(d.channels[0])));
    v.extend(frame(Message::Log("encoder 1: magnet weak")));
    v.extend(frame(Message::Channel(d.channels[1])));
    v.extend(frame(Message::Status(Status {
        battery_mv: 3900,
        temp_c10: 300,
        dropped: 0,
        rx_errors: 0,
    })));
    v.extend(frame(Message::Channel(d.channels[2])));
    v.extend(frame(Message::Ack(Ack {
        command: msg_type::START,
        result: ACK_OK,
    })));
    v.extend(sample(0));
    v.extend(frame(Message::Log("warm")));
    v.extend(sample(1));
    let (evs, drv) = run(vec![v]);
    assert_eq!(evs, ["descriptor", "sample 0", "sample 1"]);
    assert_eq!(drv.descriptor(), Some(&d));
    assert_eq!(drv.stats().hello_sent, 1, "nothing had to be asked again");
}
