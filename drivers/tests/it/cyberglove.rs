//! CyberGlove: hand-written vectors of every record variant (decode, re-encode), garbage and resynchronisation, and emulator ↔ driver over a pty (18/22 sensors, handshake, fallbacks, 16-bit, polling, replay).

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

/// A tiny LCG (Knuth's MMIX constants), for fuzzing.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u32 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 33) as u32
    }
    fn below(&mut self, n: u32) -> u32 {
        self.next() % n
    }
}

// ---------------------------------------------------------------------------------------------
// 1. Vectors

/// File, format, kind, values, status byte, timestamp.
type Vector = (
    &'static str,
    RecordFormat,
    u8,
    &'static [u16],
    Option<u8>,
    Option<u32>,
);

#[test]
fn vectors_8bit_records_decode_and_reencode() {
    let cases: [Vector; 7] = [
        ("s18.bin", fmt(18, false, 0, false), b'S', &V18, None, None),
        ("s22.bin", fmt(22, false, 0, false), b'S', &V22, None, None),
        (
            "s22_status.bin",
            fmt(22, true, 0, false),
            b'S',
            &V22,
            Some(0x07),
            None,
        ),
        (
            "s22_status_extra.bin",
            fmt(22, true, 2, false),
            b'S',
            &V22,
            Some(0x05),
            None,
        ),
        ("g18.bin", fmt(18, false, 0, false), b'G', &V18, None, None),
        (
            "g22_ts.bin",
            fmt(22, false, 0, true),
            b'G',
            &V22,
            None,
            Some(0x1234_5678),
        ),
        (
            "g22_ts_status.bin",
            fmt(22, true, 0, true),
            b'G',
            &V22,
            Some(0x05),
            Some(0x0001_2C00),
        ),
    ];
    for (name, f, kind, values, status, ts) in cases {
        let bytes = data(name);
        let expect_len = if kind == b'S' {
            f.record_len()
        } else {
            f.poll_len()
        };
        assert_eq!(bytes.len(), expect_len, "{name}");
        for chunk in [1, 3, bytes.len()] {
            let (items, garbage, d) = decode(f, &bytes, chunk);
            assert_eq!(items, vec![rec(values, status, ts)], "{name} chunk {chunk}");
            assert_eq!(garbage, 0, "{name}");
            assert_eq!(d.stats().records, 1);
            assert_eq!(d.stats().rejected, 0);
        }
        let mut out = [0u8; MAX_RECORD];
        let n = encode_record(&f, kind, values, status.unwrap_or(0), ts, &mut out);
        assert_eq!(&out[..n], &bytes[..], "{name} re-encodes");
    }
    // Record lengths of the reference: 20, 24, 25, 27.
    assert_eq!(fmt(18, false, 0, false).record_len(), 20);
    assert_eq!(fmt(22, false, 0, false).record_len(), 24);
    assert_eq!(fmt(22, true, 0, false).record_len(), 25);
    assert_eq!(fmt(22, true, 2, false).record_len(), 27);
}

#[test]
fn vectors_poll_error_codes() {
    let f18 = fmt(18, true, 0, false);
    let f22 = fmt(22, false, 0, false);
    let mut out = [0u8; MAX_RECORD];

    let bytes = data("g18_status_err_s.bin");
    let (items, garbage, d) = decode(f18, &bytes, 1);
    assert_eq!(items, vec![Item::Err(GloveErrorCode::Sample)]);
    assert_eq!(
        (garbage, d.stats().records, d.stats().sample_errors),
        (0, 0, 1)
    );
    let n = encode_poll_error(
        &f18,
        Some(&V18),
        0x05,
        None,
        &[GloveErrorCode::Sample],
        &mut out,
    );
    assert_eq!(&out[..n], &bytes[..]);

    let bytes = data("g22_err_s_g.bin");
    let (items, garbage, d) = decode(f22, &bytes, 5);
    assert_eq!(
        items,
        vec![
            Item::Err(GloveErrorCode::Sample),
            Item::Err(GloveErrorCode::NotPlugged)
        ]
    );
    assert_eq!(
        (garbage, d.stats().error_codes, d.stats().not_plugged),
        (0, 2, 1)
    );
    let codes = [GloveErrorCode::Sample, GloveErrorCode::NotPlugged];
    let n = encode_poll_error(&f22, Some(&V22), 0, None, &codes, &mut out);
    assert_eq!(&out[..n], &bytes[..]);

    // Short form, in any format.
    let bytes = data("g_err_g.bin");
    for f in [f18, f22, fmt16()] {
        let (items, garbage, _) = decode(f, &bytes, 1);
        assert_eq!(items, vec![Item::Err(GloveErrorCode::NotPlugged)], "{f:?}");
        assert_eq!(garbage, 0);
    }
    let n = encode_poll_error(&f22, None, 0, None, &[GloveErrorCode::NotPlugged], &mut out);
    assert_eq!(&out[..n], &bytes[..]);
    assert_eq!(encode_poll_error(&f22, None, 0, None, &[], &mut out), 0);
}

#[test]
fn vectors_16bit_stream_with_oddities() {
    let bytes = data("cg3_16bit.bin");
    let f = fmt16();
    let t = |sample: u8, multiplier: u8| {
        TimeIndex {
            hours: 12,
            minutes: 34,
            seconds: 56,
            sample,
            multiplier,
        }
        .code()
    };
    let expect = vec![
        rec(&V16, None, Some(t(7, 0))),
        rec(&V16, None, Some(t(8, 0))),
        rec(&V16, None, Some(t(9, 1))),
    ];
    for chunk in [1, 2, 7, 61, bytes.len()] {
        let (items, garbage, d) = decode(f, &bytes, chunk);
        assert_eq!(items, expect, "chunk {chunk}");
        assert_eq!(garbage, 0);
        assert_eq!(d.stats().time_restarts, 2, "n'S' and e1S restart the field");
        assert_eq!(d.time_field(), b"12:34:56:09:1");
    }
    // Re-encode: the encoder writes no oddities, so records 2 and 3 lose theirs.
    let mut out = [0u8; MAX_RECORD];
    let (a, b, c) = (&bytes[..61], &bytes[61..124], &bytes[124..]);
    assert_eq!(f.record_len(), 61);
    let n = encode_record(&f, b'S', &V16, 0, Some(t(7, 0)), &mut out);
    assert_eq!(&out[..n], a);
    let n = encode_record(&f, b'S', &V16, 0, Some(t(8, 0)), &mut out);
    assert_eq!(&out[..3], &b[..3]);
    assert_eq!(&out[3..n], &b[5..], "after 'n' 'S'");
    let n = encode_record(&f, b'S', &V16, 0, Some(t(9, 1)), &mut out);
    assert_eq!(&out[3..n], &c[6..], "after 'e' '1' 'S'");

    // `^c CR LF 0` is an internal reply, but `^c` + a record's `0D 0A 00` is not.
    let mut v = b"^c".to_vec();
    v.extend_from_slice(a);
    let (items, garbage, d) = decode(f, &v, 1);
    assert_eq!(items, vec![expect[0].clone()]);
    assert_eq!((garbage, d.stats().overlapped), (2, 1));
    let mut v = b"^c\r\n\0".to_vec();
    v.extend_from_slice(a);
    let (items, garbage, _) = decode(f, &v, 1);
    assert_eq!(
        items,
        vec![Item::Reply(b'^', vec![b'c']), expect[0].clone()]
    );
    assert_eq!(garbage, 0);

    // A 14-byte field (the reference's reading) is accepted too; an 'S' after 15 is not.
    let mut v = vec![0x0D, 0x0A, 0x00];
    v.extend_from_slice(b"12:34:56:07:10S");
    v.extend_from_slice(&a[17..]);
    let (items, _, _) = decode(f, &v, 1);
    assert_eq!(items, vec![rec(&V16, None, Some(t(7, 10)))]);
    let mut v = vec![0x0D, 0x0A, 0x00];
    v.extend_from_slice(b"12:34:56:07:100S");
    v.extend_from_slice(&a[17..]);
    let (items, _, d) = decode(f, &v, 1);
    assert!(records(&items).is_empty());
    assert!(d.stats().bad_header >= 1);
}

#[test]
fn vectors_replies_and_echoes() {
    let bytes = data("replies.bin");
    let expect = vec![
        Item::Reply(b'^', vec![b'c']),
        Item::Reply(b'S', vec![22]),
        Item::Reply(b'U', vec![1]),
        Item::Reply(b'U', vec![]),
        Item::Reply(b'D', vec![0]),
        Item::Reply(b'V', vec![2, 1]),
        Item::Reply(b'T', vec![0x80, 0x04, 0x01, 0x00]),
        Item::Reply(b'T', vec![]),
    ];
    for f in [fmt(22, false, 0, false), fmt(18, true, 2, true), fmt16()] {
        for chunk in [1, 4, bytes.len()] {
            let (items, garbage, d) = decode(f, &bytes, chunk);
            assert_eq!(items, expect, "{f:?} chunk {chunk}");
            assert_eq!(garbage, 0);
            assert_eq!(d.stats().replies, 8);
        }
    }
    let mut out = Vec::new();
    let mut b = [0u8; 16];
    let n = encode_internal_reply(b'c', &mut b);
    out.extend_from_slice(&b[..n]);
    for (cmd, value) in [
        (b'S', &[22u8][..]),
        (b'U', &[1]),
        (b'U', &[]),
        (b'D', &[0]),
        (b'V', &[2, 1]),
        (b'T', &[0x80, 0x04, 0x01, 0x00]),
        (b'T', &[]),
    ] {
        let n = if value.is_empty() {
            encode_echo(cmd, &mut b)
        } else {
            encode_query_reply(cmd, value, &mut b)
        };
        out.extend_from_slice(&b[..n]);
    }
    assert_eq!(out, bytes);
    // 3- and 4-byte versions.
    let (items, _, _) = decode(
        fmt(22, false, 0, false),
        b"?V\x01\x02\x03\x00?V\x01\x02\x03\x04\x00",
        1,
    );
    assert_eq!(
        items,
        vec![
            Item::Reply(b'V', vec![1, 2, 3]),
            Item::Reply(b'V', vec![1, 2, 3, 4])
        ]
    );
}

#[test]
fn encoder_clamps_values_and_extra_bytes_are_ignored() {
    let f = fmt(18, false, 0, false);
    let mut out = [0u8; MAX_RECORD];
    let mut v = [100u16; 18];
    v[0] = 0;
    v[1] = 255;
    v[2] = 4000;
    let n = encode_record(&f, b'S', &v, 0, None, &mut out);
    assert_eq!(&out[..4], &[b'S', 1, 254, 254]);
    assert!(out[1..n - 1].iter().all(|&b| b != 0));
    assert_eq!(encode_record(&f, b'X', &v, 0, None, &mut out), 0);
    assert_eq!(encode_record(&f, b'S', &v, 0, None, &mut out[..19]), 0);
    // Short value slices pad with the minimum.
    let n = encode_record(&f, b'G', &v[..3], 0, None, &mut out);
    assert_eq!(
        &out[..n],
        &[&[b'G', 1, 254, 254][..], &[1; 15], &[0]].concat()[..]
    );
    // 16-bit clamps to 1..=4094.
    let f16 = fmt16();
    let n = encode_record(&f16, b'S', &[0, 5000, 4095], 0, None, &mut out);
    assert_eq!(&out[17..23], &[0x00, 0x01, 0x0f, 0xfe, 0x0f, 0xfe]);
    assert_eq!(n, 61);
    // The Shadow variant's 2 unknown bytes may hold anything.
    let mut bytes = data("s22_status_extra.bin");
    bytes[24] = 0x3f;
    bytes[25] = 0x80;
    let (items, _, _) = decode(fmt(22, true, 2, false), &bytes, 1);
    assert_eq!(items, vec![rec(&V22, Some(0x05), None)]);
}

#[test]
fn formats_are_detected_from_two_records() {
    let mut out = [0u8; MAX_RECORD];
    for f in [
        fmt(18, false, 0, false),
        fmt(22, false, 0, false),
        fmt(18, true, 0, false),
        fmt(22, true, 0, false),
        fmt(18, true, 2, false),
        fmt(22, true, 2, false),
        fmt16(),
    ] {
        let mut stream = vec![0x42, 0x99, 0x00, 0x17];
        for k in 0..3u64 {
            let v = values_for(k, f.n(), f.full_scale());
            let n = encode_record(&f, b'S', &v, 0x05, None, &mut out);
            stream.extend_from_slice(&out[..n]);
        }
        assert_eq!(detect_format(&stream), Some(f), "{f:?}");
        // One record is not enough.
        let one = f.record_len() + 4;
        assert_eq!(detect_format(&stream[..one]), None, "{f:?}");
    }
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

#[test]
fn random_garbage_then_stream_resynchronises() {
    let mut rng = Lcg(0xC1BE_5EED);
    for f in all_formats() {
        let (clean, vals, _) = stream(&f, 0, 40);
        for len in [1usize, 7, 23, 100, 1000] {
            let mut v: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            v.extend_from_slice(&clean);
            let chunk = 1 + rng.below(70) as usize;
            let (items, garbage, d) = decode(f, &v, chunk);
            let recs = records(&items);
            assert!(recs.len() >= 40, "{f:?} garbage {len}");
            assert_eq!(&recs[recs.len() - 40..], &vals[..], "{f:?} garbage {len}");
            assert!(garbage <= len);
            assert_eq!(d.stats().bytes, v.len() as u64);
            assert_eq!(d.pending(), 0);
        }
    }
}

#[test]
fn truncated_and_corrupt_records_are_dropped_and_the_rest_decode() {
    for f in all_formats() {
        let (clean, vals, starts) = stream(&f, 0, 60);
        let len = f.record_len();
        let mut v = Vec::new();
        let mut expect = Vec::new();
        for k in 0..60 {
            let r = &clean[starts[k]..starts[k] + len];
            match k {
                // Truncated: the tail is lost.
                10 => v.extend_from_slice(&r[..len - 5]),
                // Only the start byte survives.
                20 => v.extend_from_slice(&r[..1]),
                // A 0 sensor value.
                30 => {
                    let mut r = r.to_vec();
                    if f.sixteen_bit {
                        r[17 + 6] = 0;
                        r[17 + 7] = 0;
                    } else {
                        r[3] = 0;
                    }
                    v.extend_from_slice(&r);
                }
                // A wrong terminator (8-bit), a value over 0x0FFF (16-bit).
                40 => {
                    let mut r = r.to_vec();
                    if f.sixteen_bit {
                        r[17 + 10] = 0x10;
                    } else {
                        r[len - 1] = 0x42;
                    }
                    v.extend_from_slice(&r);
                }
                _ => {
                    v.extend_from_slice(r);
                    expect.push(vals[k].clone());
                }
            }
        }
        for chunk in [1, 5, 64, v.len()] {
            let (items, garbage, d) = decode(f, &v, chunk);
            assert_eq!(records(&items), expect, "{f:?} chunk {chunk}");
            assert!(garbage > 0);
            let s = d.stats();
            assert!(s.zero_sensor >= 1, "{f:?} {s:?}");
            if f.sixteen_bit {
                assert!(s.out_of_range >= 1, "{s:?}");
            } else {
                assert!(s.bad_terminator >= 1, "{s:?}");
            }
            assert_eq!(
                s.rejected,
                s.zero_sensor
                    + s.bad_terminator
                    + s.out_of_range
                    + s.bad_header
                    + s.bad_reply
                    + s.overlapped
            );
        }
    }
}

#[test]
fn byte_at_a_time_equals_whole_buffer() {
    let mut rng = Lcg(77);
    let mut inputs: Vec<(RecordFormat, Vec<u8>)> = Vec::new();
    for name in ["s18.bin", "g18.bin"] {
        inputs.push((fmt(18, false, 0, false), data(name)));
    }
    inputs.push((fmt(22, true, 2, false), data("s22_status_extra.bin")));
    inputs.push((fmt(22, true, 0, true), data("g22_ts_status.bin")));
    inputs.push((fmt16(), data("cg3_16bit.bin")));
    for f in all_formats() {
        // Records, replies and garbage interleaved.
        let (clean, _, starts) = stream(&f, 100, 30);
        let mut v = data("replies.bin");
        for (i, &s) in starts.iter().enumerate() {
            let end = starts.get(i + 1).copied().unwrap_or(clean.len());
            v.extend_from_slice(&clean[s..end]);
            if i % 4 == 0 {
                v.extend((0..rng.below(40)).map(|_| rng.next() as u8));
            }
            if i % 7 == 0 {
                v.extend_from_slice(b"G\x65\x67\x00U\x00");
            }
        }
        inputs.push((f, v));
    }
    for (f, v) in inputs {
        let whole = decode(f, &v, v.len());
        let single = decode(f, &v, 1);
        assert_eq!(single.0, whole.0, "{f:?}");
        assert_eq!(single.1, whole.1, "{f:?}");
        assert_eq!(single.2.stats(), whole.2.stats(), "{f:?}");
        for _ in 0..5 {
            let chunk = 1 + rng.below(100) as usize;
            let some = decode(f, &v, chunk);
            assert_eq!(some.0, whole.0, "{f:?} chunk {chunk}");
            assert_eq!(some.1, whole.1);
        }
    }
}

#[test]
fn random_inputs_never_panic_and_resynchronise() {
    let mut rng = Lcg(0x5EED);
    let formats = all_formats();
    // Bytes that start or end items, so that the parser's paths are all taken.
    const HOT: [u8; 10] = [b'S', b'G', b'?', b'^', 0x0D, 0x0A, 0x00, b'e', b'U', b'V'];
    let mut out = [0u8; MAX_RECORD];
    for round in 0..3000u32 {
        let f = formats[(round as usize) % formats.len()];
        let len = rng.below(400) as usize;
        let noise: Vec<u8> = (0..len)
            .map(|_| {
                if rng.below(3) == 0 {
                    HOT[rng.below(HOT.len() as u32) as usize]
                } else {
                    rng.next() as u8
                }
            })
            .collect();
        let mut d = CyberDecoder::new(f);
        let mut rest = &noise[..];
        while !rest.is_empty() {
            let n = (1 + rng.below(50) as usize).min(rest.len());
            d.push(&rest[..n], &mut |_| {});
            rest = &rest[n..];
        }
        // A valid record after the noise always comes out (its last value is not an error
        // code, so noise + 'G' cannot read its tail as `'e' 's'`).
        let mut v = values_for(u64::from(round), f.n(), 200);
        v[f.n() - 1] = 200;
        let n = encode_record(&f, b'S', &v, 0x05, None, &mut out);
        let mut last = None;
        for b in &out[..n] {
            d.push(std::slice::from_ref(b), &mut |i| {
                if let CyberItem::Record { values, .. } = i {
                    last = Some(values.to_vec());
                }
            });
        }
        assert_eq!(last, Some(v), "round {round} {f:?}");
        assert_eq!(d.pending(), 0);
        let s = d.stats();
        assert_eq!(s.bytes, (len + n) as u64);
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Emulator ↔ driver over a pty

#[derive(Debug, Default)]
struct Run {
    infos: Vec<GloveInfo>,
    /// (seq, values, skipped, full_scale)
    samples: Vec<(u64, Vec<u16>, u64, u16)>,
    raw: Vec<u8>,
    garbage: usize,
    stats: CyberStats,
    emu: EmulatorStats,
    format: Option<RecordFormat>,
}

/// Runs an emulator with `cfg` producing `n` records against a driver until the driver hands
/// out record `n - 1` (or 60 s pass). `wait_first`: records the emulator must have produced
/// before the driver opens (a glove left streaming).
fn run_pty(
    cfg: EmulatorConfig,
    n: u64,
    expect: GloveModel,
    live: bool,
    wait_first: u64,
    setup: impl FnOnce(CyberGloveDriver<SerialTransport>) -> CyberGloveDriver<SerialTransport>,
) -> Run {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let produced = Arc::new(AtomicU64::new(0));
    let counter = produced.clone();
    let full = if cfg.sixteen_bit { 4094 } else { 254 };
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        if k >= n {
            return false;
        }
        out.copy_from_slice(&values_for(k, out.len(), full));
        k += 1;
        counter.store(k, Ordering::Relaxed);
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::Builder::new()
        .name("cyberglove-emulator".into())
        .spawn(move || {
            let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
            let r = emu.run(&emu_stop);
            // Return the emulator so the pty slave stays open until joined.
            (r, emu)
        })
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while produced.load(Ordering::Relaxed) < wait_first && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }

    let mut drv = setup(CyberGloveDriver::new(
        SerialTransport::from_tty(master),
        expect,
        live,
    ));
    let mut run = Run::default();
    let mut done = false;
    while !done && Instant::now() < deadline {
        let r = drv.poll(Duration::from_millis(50), &mut |e| match e {
            GloveEvent::Raw { bytes, .. } => run.raw.extend_from_slice(bytes),
            GloveEvent::Info(i) => run.infos.push(i.clone()),
            GloveEvent::Sample {
                sample, skipped, ..
            } => {
                let v = sample.values().to_vec();
                done |= k_of(&v) == n - 1;
                run.samples
                    .push((sample.seq, v, skipped, sample.full_scale));
            }
            GloveEvent::Garbage(g) => run.garbage += g,
        });
        match r {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
    }
    stop.store(true, Ordering::Relaxed);
    let (r, emu) = emu.join().unwrap();
    run.emu = r.expect("emulator ran");
    drop(emu);
    run.stats = *drv.stats();
    run.format = Some(drv.format());
    assert!(
        done,
        "record {} never arrived: driver {:?}, emulator {:?}, {} samples",
        n - 1,
        run.stats,
        run.emu,
        run.samples.len()
    );
    run
}

/// A driver that waits long for the handshake answers, so a loaded machine cannot make an
/// answering glove look mute.
fn patient(d: CyberGloveDriver<SerialTransport>) -> CyberGloveDriver<SerialTransport> {
    d.handshake_timeout(Duration::from_secs(20))
}

/// Every sample carries the source's values for its record; the records are in order.
fn check_values(run: &Run, sensors: usize, full: u16, consecutive: bool) -> Vec<u64> {
    let ks: Vec<u64> = run.samples.iter().map(|s| k_of(&s.1)).collect();
    for (s, &k) in run.samples.iter().zip(&ks) {
        assert_eq!(s.1.len(), sensors);
        assert_eq!(s.1, values_for(k, sensors, full), "record {k}");
        assert_eq!(s.3, full);
    }
    for w in ks.windows(2) {
        if consecutive {
            assert_eq!(w[1], w[0] + 1, "records in order, none missing");
        } else {
            assert!(w[1] > w[0], "records in order");
        }
    }
    ks
}

#[test]
fn pty_stream_22_handshake_then_every_record_in_order() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        realtime: true,
        rate_hz: 200.0,
        // The handshake switches both off.
        status_byte: true,
        timestamp: true,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 300, GloveModel::CyberGlove22, false, 0, patient);
    let ks = check_values(&run, 22, 254, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.samples.len(), 300);
    assert_eq!(run.infos.len(), 1, "{:?}", run.infos);
    let info = &run.infos[0];
    assert_eq!(info.model, GloveModel::CyberGlove22);
    assert_eq!(info.version.as_deref(), Some("2.1"));
    assert_eq!(info.full_scale, 254);
    assert_eq!(run.stats.handshakes, 1);
    assert_eq!(run.stats.handshake_fallbacks, 0);
    assert_eq!(run.garbage, 0);
    assert_eq!(run.stats.rejected, 0);
    assert_eq!(run.format, Some(fmt(22, false, 0, false)));
    assert!(run.emu.sets >= 2, "U 0 and D 0: {:?}", run.emu);
    assert_eq!(run.emu.starts, 1);
    for (i, s) in run.samples.iter().enumerate() {
        assert_eq!((s.0, s.2), (i as u64, 0));
    }

    // The recording replays through a fresh driver to the same samples and info.
    let mut drv = CyberGloveDriver::new(
        ReplayTransport::from_bytes(&run.raw, 97),
        GloveModel::CyberGlove18,
        false,
    );
    let (mut infos, mut samples) = (Vec::new(), Vec::new());
    while drv
        .poll(Duration::ZERO, &mut |e| match e {
            GloveEvent::Info(i) => infos.push(i.clone()),
            GloveEvent::Sample { sample, .. } => samples.push(sample.values().to_vec()),
            _ => {}
        })
        .is_ok()
    {}
    assert_eq!(infos, run.infos);
    let live: Vec<Vec<u16>> = run.samples.iter().map(|s| s.1.clone()).collect();
    assert_eq!(samples, live);
    assert!(drv.into_transport().writes().starts_with(STOP));
}

#[test]
fn pty_stream_fast_every_record_in_order() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        realtime: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 3000, GloveModel::CyberGlove18, false, 0, patient);
    let ks = check_values(&run, 18, 254, true);
    assert_eq!((ks.first(), run.samples.len()), (Some(&0), 3000));
    assert_eq!(run.emu.dropped, 0);
    assert_eq!(run.stats.rejected, 0);
}

#[test]
fn pty_stream_18_live_drains_to_newest() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        realtime: true,
        rate_hz: 250.0,
        ..EmulatorConfig::default()
    };
    // The operator named the wrong model: the glove's `?S` answer wins.
    let run = run_pty(cfg, 400, GloveModel::CyberGlove22, true, 0, patient);
    let ks = check_values(&run, 18, 254, false);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove18);
    // seq counts every record; `skipped` the ones not handed out.
    for (s, &k) in run.samples.iter().zip(&ks) {
        assert_eq!(s.0, k);
    }
    let skipped: u64 = run.samples.iter().map(|s| s.2).sum();
    assert_eq!(run.samples.len() as u64 + skipped, 400);
    assert_eq!(run.stats.skipped, skipped);
    assert_eq!(run.stats.samples, 400);
    let mut prev = None;
    for s in &run.samples {
        if let Some(p) = prev {
            assert_eq!(s.0, p + 1 + s.2, "skipped counts the gap");
        }
        prev = Some(s.0);
    }
}

#[test]
fn pty_poll_mode_round_trip() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        realtime: true,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 60, GloveModel::CyberGlove22, false, 0, |d| {
        patient(d).polling(true)
    });
    let ks = check_values(&run, 22, 254, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.samples.len(), 60);
    assert_eq!(run.emu.starts, 0, "never streamed");
    assert!(run.emu.polls >= 60);
    assert!(run.stats.polls_sent >= 60);
    assert_eq!(run.stats.handshakes, 1);
}

#[test]
fn pty_raw_poll_query_and_set_round_trip() {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        status_byte: true,
        timestamp: true,
        version: [1, 2, 3, 0],
        ..EmulatorConfig::default()
    };
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        out.copy_from_slice(&values_for(k, out.len(), 254));
        k += 1;
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
        let r = emu.run(&emu_stop);
        (r, emu)
    });
    let mut host = SerialTransport::from_tty(master);
    let mut dec = CyberDecoder::new(fmt(18, true, 0, true));
    let mut items = Vec::new();
    let mut exchange = |host: &mut SerialTransport, cmd: &[u8], want: usize| {
        host.write(cmd).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        while got.len() < want && Instant::now() < deadline {
            let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
            dec.push(&buf[..n], &mut |i| match i {
                CyberItem::Record {
                    values,
                    status,
                    timestamp,
                } => got.push(rec(values, status, timestamp.map(|_| 0))),
                CyberItem::Reply { cmd, value } => got.push(Item::Reply(cmd, value.to_vec())),
                CyberItem::Error(e) => got.push(Item::Err(e)),
                CyberItem::Garbage(n) => panic!("{n} garbage bytes"),
            });
        }
        items.push(got);
    };
    exchange(&mut host, b"G", 1);
    exchange(&mut host, b"?S?U?D?V", 4);
    exchange(&mut host, b"T\x00\x09\x02\x00?T", 2);
    exchange(&mut host, b"G", 1);
    exchange(&mut host, b"U\x00?U", 2);
    stop.store(true, Ordering::Relaxed);
    let (r, _emu) = emu.join().unwrap();
    let stats = r.unwrap();
    assert_eq!(
        items[0],
        vec![rec(&values_for(0, 18, 254), Some(EMULATOR_STATUS), Some(0))]
    );
    assert_eq!(
        items[1],
        vec![
            Item::Reply(b'S', vec![18]),
            Item::Reply(b'U', vec![1]),
            Item::Reply(b'D', vec![1]),
            Item::Reply(b'V', vec![1, 2, 3]),
        ]
    );
    assert_eq!(
        items[2],
        vec![
            Item::Reply(b'T', vec![]),
            Item::Reply(b'T', vec![0, 9, 2, 0])
        ]
    );
    assert_eq!(
        items[3],
        vec![rec(&values_for(1, 18, 254), Some(EMULATOR_STATUS), Some(0))]
    );
    assert_eq!(
        items[4],
        vec![Item::Reply(b'U', vec![]), Item::Reply(b'U', vec![0])]
    );
    assert_eq!((stats.polls, stats.queries, stats.sets), (2, 6, 2));
}

#[test]
fn pty_mute_glove_falls_back_to_configured_model() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        rate_hz: 200.0,
        answer_queries: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 150, GloveModel::CyberGlove18, true, 0, |d| d);
    check_values(&run, 18, 254, false);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.handshakes, 0);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove18);
    assert_eq!(run.infos[0].version, None);
    assert!(run.emu.ignored >= 1);
}

#[test]
fn pty_streaming_mute_glove_is_identified_from_its_records() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 200.0,
        answer_queries: false,
        streaming: true,
        ..EmulatorConfig::default()
    };
    // Configured as an 18-sensor glove, the stream says 22.
    let run = run_pty(cfg, 400, GloveModel::CyberGlove18, true, 5, |d| d);
    check_values(&run, 22, 254, false);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.identified_from_records, 1);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove22);
    // Streaming at power-up, then the driver's S (and more, should a loaded machine stall it).
    assert!(run.emu.starts >= 2, "{:?}", run.emu);
}

#[test]
fn pty_shadow_variant_is_redetected_after_fallback() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 250.0,
        status_byte: true,
        extra: 2,
        answer_queries: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 300, GloveModel::CyberGlove22, false, 0, |d| d);
    check_values(&run, 22, 254, true);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.format_changes, 1);
    assert_eq!(run.format, Some(fmt(22, true, 2, false)));
    assert_eq!(run.format.unwrap().record_len(), 27);
    assert!(run.garbage > 0);
}

#[test]
fn pty_sixteen_bit_stream() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 200.0,
        ..EmulatorConfig::default()
    };
    // `values_for` with the 16-bit full scale: the source is told through `sixteen_bit` only
    // for the run helper, so build it by hand here.
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let n = 200u64;
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        if k >= n {
            return false;
        }
        out.copy_from_slice(&values_for(k, out.len(), 4094));
        k += 1;
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
        let r = emu.run(&emu_stop);
        (r, emu)
    });
    let mut drv = CyberGloveDriver::new(
        SerialTransport::from_tty(master),
        GloveModel::CyberGlove22,
        false,
    )
    .handshake_timeout(Duration::from_secs(20))
    .sixteen_bit(true);
    let mut run = Run::default();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut done = false;
    while !done && Instant::now() < deadline {
        drv.poll(Duration::from_millis(50), &mut |e| match e {
            GloveEvent::Info(i) => run.infos.push(i.clone()),
            GloveEvent::Sample {
                sample, skipped, ..
            } => {
                let v = sample.values().to_vec();
                done |= k_of(&v) == n - 1;
                run.samples
                    .push((sample.seq, v, skipped, sample.full_scale));
            }
            GloveEvent::Garbage(g) => run.garbage += g,
            GloveEvent::Raw { .. } => {}
        })
        .unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    let (r, _emu) = emu.join().unwrap();
    r.unwrap();
    assert!(done, "{:?}", drv.stats());
    let ks = check_values(&run, 22, 4094, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].full_scale, 4094);
    assert!(drv.format().sixteen_bit);
    assert_eq!(run.garbage, 0);
    assert!(run.samples.iter().any(|s| s.1.iter().any(|&v| v > 254)));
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
