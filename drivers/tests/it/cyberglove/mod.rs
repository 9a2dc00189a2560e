//! CyberGlove: hand-written vectors of every record variant (decode, re-encode), garbage and resynchronisation, and emulator ↔ driver over a pty (18/22 sensors, handshake, fallbacks, 16-bit, polling, replay).

mod garbage;
mod pty;
mod vectors;

use crate::util::Lcg;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mocap_drivers::cyberglove::*;
use mocap_drivers::{
    GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, ReplayTransport, SerialTransport,
    Transport, TransportError,
};
use serialport::TTYPort;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/cyberglove/");

fn data(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}{name}")).unwrap_or_else(|e| panic!("read {name}: {e}"))
}

const V18: [u16; 18] = [
    0x01, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88, 0x99, 0xaa, 0xbb, 0xcc, 0xdd, 0xee, 0xfe,
    0x80, 0x40,
];
const V22: [u16; 22] = [
    10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150, 160, 170, 180, 190, 200, 210,
    220,
];
const V16: [u16; 22] = [
    0x0001, 0x0ffe, 0x0123, 0x0456, 0x0789, 0x0abc, 0x0def, 0x0100, 0x0200, 0x0300, 0x0400, 0x0500,
    0x0600, 0x0700, 0x0800, 0x0900, 0x0a00, 0x0b00, 0x0c00, 0x0d00, 0x0e00, 0x0f00,
];

/// A decoded item, owned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Item {
    Rec {
        values: Vec<u16>,
        status: Option<u8>,
        timestamp: Option<u32>,
    },
    Reply(u8, Vec<u8>),
    Err(GloveErrorCode),
}

fn rec(values: &[u16], status: Option<u8>, timestamp: Option<u32>) -> Item {
    Item::Rec {
        values: values.to_vec(),
        status,
        timestamp,
    }
}

/// Decodes `bytes` pushed in chunks of `chunk`: the items without garbage, the garbage total
/// and the decoder.
fn decode(format: RecordFormat, bytes: &[u8], chunk: usize) -> (Vec<Item>, usize, CyberDecoder) {
    let mut d = CyberDecoder::new(format);
    let (mut items, mut garbage) = (Vec::new(), 0);
    for c in bytes.chunks(chunk.max(1)) {
        d.push(c, &mut |i| match i {
            CyberItem::Record {
                values,
                status,
                timestamp,
            } => items.push(rec(values, status, timestamp)),
            CyberItem::Reply { cmd, value } => items.push(Item::Reply(cmd, value.to_vec())),
            CyberItem::Error(e) => items.push(Item::Err(e)),
            CyberItem::Garbage(n) => garbage += n,
        });
    }
    (items, garbage, d)
}

fn records(items: &[Item]) -> Vec<Vec<u16>> {
    items
        .iter()
        .filter_map(|i| match i {
            Item::Rec { values, .. } => Some(values.clone()),
            _ => None,
        })
        .collect()
}

fn fmt(sensors: u8, status_byte: bool, extra: u8, timestamp: bool) -> RecordFormat {
    RecordFormat {
        sensors,
        status_byte,
        extra,
        timestamp,
        sixteen_bit: false,
    }
}

fn fmt16() -> RecordFormat {
    RecordFormat::cyberglove_16bit(GloveModel::CyberGlove22)
}

// ---------------------------------------------------------------------------------------------
// 2. Garbage

/// The values the test sources produce for record `k` (`k` is recoverable with [`k_of`]).
fn values_for(k: u64, n: usize, full_scale: u16) -> Vec<u16> {
    (0..n)
        .map(|i| match i {
            0 => 1 + (k % 250) as u16,
            1 => 1 + (k / 250 % 250) as u16,
            _ => 1 + ((k * 7 + i as u64 * 31) % u64::from(full_scale)) as u16,
        })
        .collect()
}

fn k_of(values: &[u16]) -> u64 {
    u64::from(values[0] - 1) + 250 * u64::from(values[1] - 1)
}

/// `count` records in `f` starting at record `k0`, and their values.
fn stream(f: &RecordFormat, k0: u64, count: u64) -> (Vec<u8>, Vec<Vec<u16>>, Vec<usize>) {
    let (mut bytes, mut vals, mut starts) = (Vec::new(), Vec::new(), Vec::new());
    let mut out = [0u8; MAX_RECORD];
    for k in k0..k0 + count {
        let v = values_for(k, f.n(), f.full_scale());
        let n = encode_record(f, b'S', &v, 0x05, Some(k as u32 * 10), &mut out);
        starts.push(bytes.len());
        bytes.extend_from_slice(&out[..n]);
        vals.push(v);
    }
    (bytes, vals, starts)
}

fn all_formats() -> Vec<RecordFormat> {
    vec![
        fmt(18, false, 0, false),
        fmt(22, false, 0, false),
        fmt(22, true, 0, false),
        fmt(22, true, 2, false),
        fmt(22, true, 0, true),
        fmt16(),
    ]
}

// ---------------------------------------------------------------------------------------------
// Shared with alloc.rs

/// A replayable session: the handshake replies of a 22-sensor glove, then `count` stream
/// records.
pub(crate) fn replay_session(count: u64) -> Vec<u8> {
    let mut v = data("replies.bin");
    // The replies file answers ?U with 1 and echoes U 0: the driver follows it; drop the
    // trailing ?T / T so the session ends in ?V then records.
    v.truncate(24);
    let (records, _, _) = stream(&fmt(22, false, 0, false), 0, count);
    v.extend_from_slice(&records);
    v
}

/// A 16-bit stream of `count` records.
pub(crate) fn sixteen_bit_stream(count: u64) -> Vec<u8> {
    stream(&fmt16(), 0, count).0
}

#[test]
fn pty_scripted_glove_silent_stream_is_restarted() {
    // A glove scripted byte by byte (not the emulator): answers the handshake, sends three
    // records per `S`, then falls silent.
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let mut glove = SerialTransport::from_tty(slave);
    let mut drv = CyberGloveDriver::new(
        SerialTransport::from_tty(master),
        GloveModel::CyberGlove22,
        true,
    )
    .handshake_timeout(Duration::from_secs(20));
    let f = fmt(18, false, 0, false);
    let (mut host, mut seen, mut k) = (Vec::new(), 0usize, 0u64);
    let mut got = Vec::new();
    let mut infos = Vec::new();
    let mut buf = [0u8; 64];
    let deadline = Instant::now() + Duration::from_secs(30);
    while drv.stats().samples < 6 && Instant::now() < deadline {
        drv.poll(Duration::from_millis(20), &mut |e| match e {
            GloveEvent::Sample { sample, .. } => got.push(sample.values().to_vec()),
            GloveEvent::Info(i) => infos.push(i.clone()),
            _ => {}
        })
        .unwrap();
        let n = glove.read(&mut buf, Duration::ZERO).unwrap();
        host.extend_from_slice(&buf[..n]);
        while seen < host.len() {
            let rest = &host[seen..];
            let (used, reply): (usize, Vec<u8>) = match rest {
                [0x03, ..] => (1, vec![]),
                [b'^', b'c', ..] => (2, b"^c\r\n\0".to_vec()),
                [b'?', b'S', ..] => (2, vec![b'?', b'S', 18, 0]),
                [b'?', q @ (b'U' | b'D'), ..] => (2, vec![b'?', *q, 0, 0]),
                [b'?', b'V', ..] => (2, vec![b'?', b'V', 3, 7, 0]),
                [b'S', ..] => {
                    let (bytes, _, _) = stream(&f, k, 3);
                    k += 3;
                    (1, bytes)
                }
                [b'?'] | [b'^'] => break,
                [other, ..] => panic!("unexpected host byte {other:#04x} in {host:02x?}"),
                [] => unreachable!(),
            };
            seen += used;
            if !reply.is_empty() {
                glove.write(&reply).unwrap();
            }
        }
    }
    // Live: the newest of each burst of three is handed out.
    assert_eq!(drv.stats().samples, 6, "driver {:?}", drv.stats());
    let ks: Vec<u64> = got.iter().map(|v| k_of(v)).collect();
    assert!(ks.contains(&2) && ks.last() == Some(&5), "{ks:?}");
    assert!(ks.windows(2).all(|w| w[0] < w[1]));
    for (v, &k) in got.iter().zip(&ks) {
        assert_eq!(v, &values_for(k, 18, 254));
    }
    assert_eq!(drv.stats().skipped + got.len() as u64, 6);
    assert_eq!(infos.len(), 1);
    assert_eq!(infos[0].model, GloveModel::CyberGlove18);
    assert_eq!(infos[0].version.as_deref(), Some("3.7"));
    assert_eq!(drv.stats().stream_restarts, 1);
    assert_eq!(drv.stats().handshakes, 1);
}
