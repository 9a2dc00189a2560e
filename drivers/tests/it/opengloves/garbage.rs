//! OpenGloves garbage: random input, resynchronisation after garbage, every split point, overlong lines.

use super::*;

/// Random bytes drawn mostly from the grammar's own alphabet, so that the parser's deeper
/// branches are reached.
fn grammar_noise(rng: &mut Lcg, len: usize) -> Vec<u8> {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZ()0123456789\r-.+ a";
    (0..len)
        .map(|_| match rng.below(10) {
            0 => rng.next() as u8,
            1 => b'\n',
            _ => ALPHABET[rng.below(ALPHABET.len() as u32) as usize],
        })
        .collect()
}

#[test]
fn random_input_never_panics_and_chunking_does_not_matter() {
    let mut rng = Lcg(0x5eed);
    for i in 0..4000 {
        let len = rng.below(if i % 10 == 0 { 2000 } else { 200 }) as usize;
        let bytes = if i % 3 == 0 {
            (0..len).map(|_| rng.next() as u8).collect()
        } else {
            grammar_noise(&mut rng, len)
        };
        let max = if i % 2 == 0 { 1023 } else { 4095 };
        let whole = decode_chunked(&bytes, max, bytes.len().max(1));
        assert_eq!(whole.0, parse_lines_bounded(&bytes, max), "input {i}");
        // Random chunk sizes.
        let mut d = LineDecoder::new(max);
        let mut got = Vec::new();
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let n = (1 + rng.below(40) as usize).min(rest.len());
            d.push(&rest[..n], &mut |r| got.push(r.copied()));
            rest = &rest[n..];
        }
        assert_eq!(got, whole.0, "input {i}");
        assert_eq!(*d.stats(), whole.1);
        for f in got.iter().flatten() {
            let in_range = |v: &Option<u16>| v.is_none_or(|v| v <= max);
            assert!(f.curl.iter().chain(&f.splay).chain(&f.joy).all(in_range));
            assert!(in_range(&f.trigger));
        }
    }
}

/// `parse_all`, with lines longer than [`MAX_LINE`] reported as `TooLong`.
fn parse_lines_bounded(bytes: &[u8], max: u16) -> Vec<Line> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while let Some(i) = rest.iter().position(|&b| b == b'\n') {
        let mut f = Frame::default();
        out.push(if i > MAX_LINE {
            Err(LineError::TooLong)
        } else {
            parse_line(&rest[..i], max, &mut f).map(|()| f)
        });
        rest = &rest[i + 1..];
    }
    out
}

pub(super) fn random_line(rng: &mut Lcg, max: u16, out: &mut Vec<u8>) -> Frame {
    let curl: [u16; 5] = std::array::from_fn(|_| rng.value(max));
    let splay: [u16; 5] = std::array::from_fn(|_| rng.value(max));
    let joy = [rng.value(max), rng.value(max)];
    let trigger = rng.value(max);
    let buttons = rng.below(256) as u16;
    let mut line = [0u8; MAX_ENCODED_LINE];
    let n = encode_line(&curl, Some(&splay), joy, trigger, buttons, &mut line);
    out.extend_from_slice(&line[..n]);
    Frame {
        curl: some5(curl),
        splay: some5(splay),
        joy: joy.map(Some),
        trigger: Some(trigger),
        buttons,
        ..Frame::default()
    }
}

#[test]
fn garbage_is_dropped_and_every_valid_line_after_it_comes_out() {
    let mut rng = Lcg(42);
    for round in 0..2000 {
        let mut bytes = Vec::new();
        let mut expected = Vec::new();
        let mut segments = 0;
        for _ in 0..1 + rng.below(4) {
            // Garbage without `\n` (0xff first, so it never parses), short or over-long, then
            // the `\n` the decoder resynchronises at.
            let len = match rng.below(4) {
                0 => 0,
                1 => rng.below(20) as usize,
                2 => rng.below(400) as usize,
                _ => MAX_LINE + rng.below(3000) as usize,
            };
            if len > 0 {
                bytes.push(0xff);
                bytes.extend((1..len).map(|_| match rng.next() as u8 {
                    b'\n' => b'x',
                    b => b,
                }));
            }
            bytes.push(b'\n');
            segments += 1;
            for _ in 0..rng.below(5) {
                expected.push(random_line(&mut rng, 4095, &mut bytes));
            }
        }
        let mut d = LineDecoder::new(4095);
        let (mut good, mut bad) = (Vec::new(), 0);
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let n = (1 + rng.below(300) as usize).min(rest.len());
            d.push(&rest[..n], &mut |r| match r {
                Ok(f) => good.push(*f),
                Err(_) => bad += 1,
            });
            rest = &rest[n..];
        }
        assert_eq!(good, expected, "round {round}");
        assert_eq!(bad, segments, "round {round}");
        assert_eq!(d.stats().frames, expected.len() as u64);
    }
}

#[test]
fn valid_lines_survive_fully_random_garbage() {
    // Garbage with `\n` inside may form a valid line by chance; the real lines must still come
    // out, in order, right after the resynchronising `\n`.
    let mut rng = Lcg(7);
    for round in 0..1000 {
        let mut bytes: Vec<u8> = (0..rng.below(600)).map(|_| rng.next() as u8).collect();
        bytes.push(b'\n');
        let mut expected = Vec::new();
        for _ in 0..1 + rng.below(6) {
            expected.push(random_line(&mut rng, 4095, &mut bytes));
        }
        let (got, _) = decode_chunked(&bytes, 4095, 1 + rng.below(50) as usize);
        let good: Vec<Frame> = got.iter().filter_map(|r| r.ok()).collect();
        assert!(good.ends_with(&expected), "round {round}");
    }
}

#[test]
fn split_at_every_byte_boundary() {
    let mut bytes = Vec::new();
    for name in [
        "example.bin",
        "keys.bin",
        "errors.bin",
        "info.bin",
        "crlf.bin",
        "esp32-4095.bin",
    ] {
        bytes.extend(data(name));
    }
    let (whole, stats) = decode_chunked(&bytes, 4095, bytes.len());
    assert_eq!(whole.len(), 1 + 7 + 16 + 3 + 3 + 1);
    for s in 0..=bytes.len() {
        let mut d = LineDecoder::new(4095);
        let mut got = Vec::new();
        d.push(&bytes[..s], &mut |r| got.push(r.copied()));
        d.push(&bytes[s..], &mut |r| got.push(r.copied()));
        assert_eq!(got, whole, "split at {s}");
        assert_eq!(*d.stats(), stats);
    }
    assert_eq!(decode_chunked(&bytes, 4095, 1), (whole, stats));
}

#[test]
fn overlong_lines_are_dropped_at_their_newline() {
    // Exactly MAX_LINE bytes still parse (unknown keys as padding); one more is too long.
    let mut line = b"A1".to_vec();
    while line.len() < MAX_LINE {
        line.push(b'Q');
    }
    let mut bytes = line.clone();
    bytes.push(b'\n');
    bytes.extend_from_slice(&line);
    bytes.extend_from_slice(b"Q\r\nB2\n");
    let (got, stats) = decode_chunked(&bytes, 4095, 100);
    let mut a1 = Frame {
        curl: [Some(1), None, None, None, None],
        unknown_keys: u8::MAX,
        ..Frame::default()
    };
    assert_eq!(got[0], Ok(a1));
    assert_eq!(got[1], Err(LineError::TooLong));
    a1 = Frame {
        curl: [None, Some(2), None, None, None],
        ..Frame::default()
    };
    assert_eq!(got[2], Ok(a1));
    assert_eq!(stats.too_long, 1);
    assert_eq!(stats.discarded_bytes, MAX_LINE as u64 + 3);
    // A megabyte without a newline stays bounded and resynchronises.
    let mut d = LineDecoder::new(4095);
    let mut got = Vec::new();
    for _ in 0..1024 {
        d.push(&[b'7'; 1024], &mut |r| got.push(r.copied()));
    }
    assert!(got.is_empty());
    d.push(b"\nC3\n", &mut |r| got.push(r.copied()));
    assert_eq!(got.len(), 2);
    assert_eq!(got[0], Err(LineError::TooLong));
    assert_eq!(got[1].unwrap().curl[2], Some(3));
}
