//! ExoDriver over ReplayTransport: the capture, a mid-stream start, seq/clock wrapping, gaps, bad `n`, and a reboot.

use std::time::Duration;

use mocap_drivers::exo1::*;
use mocap_drivers::{ReplayChunk, ReplayTransport, TransportError};

use crate::util::capture;

#[derive(Debug, Clone, PartialEq)]
enum Ev {
    Descriptor(Descriptor),
    Streaming,
    Sample {
        seq: u64,
        t_us: u64,
        lost: u64,
        raw_seq: u16,
    },
    Rebooted,
    Other,
}

/// Polls until the replay is exhausted; returns the events (Raw bytes concatenated separately).
fn run(mut drv: ExoDriver<ReplayTransport>) -> (Vec<Ev>, Vec<u8>, ExoDriver<ReplayTransport>) {
    let mut evs = Vec::new();
    let mut raw = Vec::new();
    loop {
        let r = drv.poll(Duration::from_millis(1), &mut |e| match e {
            DriverEvent::Raw { bytes, .. } => raw.extend_from_slice(bytes),
            DriverEvent::Descriptor(d) => evs.push(Ev::Descriptor(d.clone())),
            DriverEvent::Streaming => evs.push(Ev::Streaming),
            DriverEvent::Sample {
                sample,
                seq,
                t_us,
                lost,
            } => evs.push(Ev::Sample {
                seq,
                t_us,
                lost,
                raw_seq: sample.seq,
            }),
            DriverEvent::Rebooted => evs.push(Ev::Rebooted),
            _ => evs.push(Ev::Other),
        });
        match r {
            Ok(()) => {}
            Err(DriverError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
    }
    (evs, raw, drv)
}

fn frame(m: Message<'_>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = encode(&m, &mut out).unwrap();
    out[..n].to_vec()
}

fn count_frames(writes: &[u8], m: Message<'_>) -> usize {
    let f = frame(m);
    writes.windows(f.len()).filter(|w| *w == &f[..]).count()
}

fn samples(evs: &[Ev]) -> Vec<(u64, u64, u64, u16)> {
    evs.iter()
        .filter_map(|e| match e {
            Ev::Sample {
                seq,
                t_us,
                lost,
                raw_seq,
            } => Some((*seq, *t_us, *lost, *raw_seq)),
            _ => None,
        })
        .collect()
}

#[test]
fn capture_replay_drives_the_handshake() {
    let bytes = capture();
    let drv = ExoDriver::new(
        ReplayTransport::from_bytes(&bytes, 512),
        DriverConfig::default(),
    );
    let (evs, raw, drv) = run(drv);
    assert_eq!(raw, bytes, "Raw events carry every byte exactly as read");
    let descs: Vec<_> = evs
        .iter()
        .filter(|e| matches!(e, Ev::Descriptor(_)))
        .collect();
    assert_eq!(descs.len(), 1);
    let Ev::Descriptor(d) = descs[0] else {
        unreachable!()
    };
    assert_eq!(d.channels, default_layout().channels);
    assert!(d.is_consistent());
    assert_eq!(evs.iter().filter(|e| **e == Ev::Streaming).count(), 1);
    let s = samples(&evs);
    assert_eq!(s.len(), 1800);
    assert!(s.iter().all(|x| x.2 == 0));
    for w in s.windows(2) {
        assert_eq!(w[1].0, w[0].0 + 1);
        assert!(w[1].1 > w[0].1);
    }
    let st = drv.stats();
    assert_eq!(
        (st.samples, st.lost_samples, st.decode.errors, st.reboots),
        (1800, 0, 0, 0)
    );
    assert_eq!(drv.descriptor(), Some(d));
    let writes = drv.into_transport().writes().to_vec();
    assert!(writes.starts_with(&frame(Message::Hello)));
    assert_eq!(count_frames(&writes, Message::Start { rate_hz: 240 }), 1);
    assert!(count_frames(&writes, Message::Ping { token: 1 }) == 1);
}

#[test]
fn mid_stream_open_sends_hello_and_waits_for_descriptor() {
    let bytes = capture();
    // Split the capture into frames to find where the samples start.
    let mut ends = Vec::new();
    let mut first_sample = None;
    let mut at = 0;
    StreamDecoder::new().push(&bytes, |m| {
        let end = bytes[at..].iter().position(|&b| b == 0).unwrap() + at + 1;
        if matches!(m, Ok(Message::Sample(_))) && first_sample.is_none() {
            first_sample = Some(at);
        }
        ends.push(end);
        at = end;
    });
    let first_sample = first_sample.unwrap();
    let cut = first_sample + 500 * 104 + 31; // mid-frame, well inside the stream
                                             // The suit is streaming when we open; it answers our HELLO with IDENT + CHANNELs; we START.
    let mut replay = bytes[cut..].to_vec();
    replay.extend_from_slice(&bytes);
    let cfg = DriverConfig {
        hello_retry: Duration::ZERO,
        ..DriverConfig::default()
    };
    let drv = ExoDriver::new(ReplayTransport::from_bytes(&replay, 333), cfg);
    let (evs, _, drv) = run(drv);
    let first_desc = evs
        .iter()
        .position(|e| matches!(e, Ev::Descriptor(_)))
        .unwrap();
    assert!(evs[..first_desc]
        .iter()
        .all(|e| !matches!(e, Ev::Sample { .. })));
    assert_eq!(
        evs.iter()
            .filter(|e| matches!(e, Ev::Descriptor(_)))
            .count(),
        1
    );
    assert_eq!(samples(&evs).len(), 1800);
    let st = drv.stats();
    assert!(st.no_descriptor > 1000, "{st:?}");
    assert!(st.decode.errors <= 1);
    let writes = drv.into_transport().writes().to_vec();
    // HELLO on open, then again for the samples that arrived without a descriptor.
    assert!(count_frames(&writes, Message::Hello) >= 2);
}

fn small_desc() -> Descriptor {
    let mut d = default_layout();
    d.channels.truncate(3);
    d.ident.channels = 3;
    d
}

fn handshake(d: &Descriptor) -> Vec<u8> {
    let mut v = frame(Message::Ident(d.ident));
    for c in &d.channels {
        v.extend(frame(Message::Channel(*c)));
    }
    v.extend(frame(Message::Ack(Ack {
        command: msg_type::START,
        result: ACK_OK,
    })));
    v
}

fn sample(seq: u16, t_us: u32, n: u8) -> Vec<u8> {
    let mut s = Sample {
        seq,
        t_us,
        n,
        ..Sample::default()
    };
    s.words[0] = seq & 0x3fff;
    s.words[1] = 0x4000;
    s.words[2] = 0x8000;
    frame(Message::Sample(s))
}

#[test]
fn seq_and_clock_wrap_gaps_bad_n_and_reboot() {
    let d = small_desc();
    let mut v = handshake(&d);
    let (mut seq, mut t) = (65_530u16, u32::MAX - 5_000);
    for i in 0..20 {
        if i == 10 {
            // Lose three samples.
            seq = seq.wrapping_add(3);
            t = t.wrapping_add(3 * 2_000);
        }
        v.extend(sample(seq, t, 3));
        if i == 15 {
            v.extend(sample(seq.wrapping_add(1), t, 44)); // wrong n: dropped
        }
        seq = seq.wrapping_add(1);
        t = t.wrapping_add(2_000);
    }
    // Reboot: new IDENT, new clock.
    v.extend(handshake(&d));
    for i in 0..5u16 {
        v.extend(sample(i, 100 + u32::from(i) * 2_000, 3));
    }
    let chunks = vec![ReplayChunk {
        rx_time_ns: 42,
        data: v,
    }];
    let (evs, _, drv) = run(ExoDriver::new(
        ReplayTransport::new(chunks),
        DriverConfig::default(),
    ));
    let s = samples(&evs);
    assert_eq!(s.len(), 25);
    let before: Vec<_> = s[..20].to_vec();
    assert_eq!(before[0], (65_530, u64::from(u32::MAX - 5_000), 0, 65_530));
    for (i, w) in before.windows(2).enumerate() {
        let gap = if i == 9 { 4 } else { 1 };
        assert_eq!(w[1].0, w[0].0 + gap, "seq unwrap at {i}");
        assert_eq!(w[1].1, w[0].1 + 2_000 * gap, "t_us unwrap at {i}");
        assert_eq!(w[1].2, gap - 1);
    }
    assert_eq!(before[19].0, 65_530 + 22);
    assert!(before[19].1 > u64::from(u32::MAX));
    let reboot = evs
        .iter()
        .position(|e| *e == Ev::Rebooted)
        .expect("reboot detected");
    let after_reboot = samples(&evs[reboot..]);
    assert_eq!(after_reboot.len(), 5);
    assert_eq!(after_reboot[0], (0, 100, 0, 0));
    assert_eq!(after_reboot[4], (4, 8_100, 0, 4));
    assert_eq!(
        evs.iter()
            .filter(|e| matches!(e, Ev::Descriptor(_)))
            .count(),
        1,
        "same layout: no new Descriptor"
    );
    assert_eq!(evs.iter().filter(|e| **e == Ev::Streaming).count(), 2);
    let st = drv.stats();
    assert_eq!(
        (st.reboots, st.lost_samples, st.bad_n, st.samples),
        (1, 3, 1, 25)
    );
    assert_eq!((st.mag_words, st.stale_words), (25, 25));
    let writes = drv.into_transport().writes().to_vec();
    assert_eq!(
        count_frames(&writes, Message::Start { rate_hz: 240 }),
        2,
        "re-START after reboot"
    );
}

#[test]
fn lost_channel_triggers_hello_and_descriptor_completes() {
    let d = small_desc();
    let mut first = frame(Message::Ident(d.ident));
    first.extend(frame(Message::Channel(d.channels[0])));
    let mut bad = frame(Message::Channel(d.channels[1]));
    bad[5] ^= 0x10; // CRC error: channel 1 lost
    first.extend(bad);
    first.extend(frame(Message::Channel(d.channels[2])));
    let second = handshake(&d);
    let chunks = vec![
        ReplayChunk {
            rx_time_ns: 1,
            data: first,
        },
        ReplayChunk {
            rx_time_ns: 2,
            data: Vec::new(),
        },
        ReplayChunk {
            rx_time_ns: 3,
            data: second,
        },
        ReplayChunk {
            rx_time_ns: 4,
            data: sample(1, 10, 3),
        },
    ];
    let cfg = DriverConfig {
        hello_retry: Duration::ZERO,
        ..DriverConfig::default()
    };
    let (evs, _, drv) = run(ExoDriver::new(ReplayTransport::new(chunks), cfg));
    assert_eq!(
        evs.iter()
            .filter(|e| matches!(e, Ev::Descriptor(_)))
            .count(),
        1
    );
    assert_eq!(samples(&evs).len(), 1);
    assert_eq!(drv.stats().decode.crc, 1);
    assert!(drv.stats().hello_sent >= 2);
    assert_eq!(drv.descriptor(), Some(&d));
}

#[test]
fn rejected_start_is_an_error() {
    let d = small_desc();
    let mut v = frame(Message::Ident(d.ident));
    for c in &d.channels {
        v.extend(frame(Message::Channel(*c)));
    }
    v.extend(frame(Message::Ack(Ack {
        command: msg_type::START,
        result: ACK_BAD_ARGUMENT,
    })));
    let cfg = DriverConfig {
        rate_hz: Some(5000),
        ..DriverConfig::default()
    };
    let mut drv = ExoDriver::new(ReplayTransport::from_bytes(&v, 1000), cfg);
    let r = drv.poll(Duration::ZERO, &mut |_| {});
    assert!(
        matches!(
            r,
            Err(DriverError::StartRejected {
                rate_hz: 5000,
                result: 1
            })
        ),
        "{r:?}"
    );
}
