//! CyberGlove vectors: every record variant decoded and re-encoded, poll error codes, 16-bit oddities, replies and echoes, format detection.

use super::*;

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
