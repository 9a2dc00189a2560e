//! CyberGlove garbage: resynchronisation after random bytes, truncated and corrupt records, chunking, random inputs.

use super::*;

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
