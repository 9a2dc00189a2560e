//! Link faults over the capture: prepended garbage, bit flips, dropped bytes, pure noise; no panics, no corrupted sample accepted.

use std::collections::HashMap;

use mocap_drivers::exo1::*;

use crate::util::{capture, Rng};

fn clean_samples(bytes: &[u8]) -> HashMap<u16, Sample> {
    let mut map = HashMap::new();
    StreamDecoder::new().push(bytes, |m| {
        if let Ok(Message::Sample(s)) = m {
            map.insert(s.seq, s);
        }
    });
    assert_eq!(map.len(), 1800);
    map
}

/// Decodes `bytes` in random chunk sizes; returns (samples decoded, samples that differ from
/// the clean decode of their seq, stats).
fn check(bytes: &[u8], clean: &HashMap<u16, Sample>, rng: &mut Rng) -> (usize, usize, DecodeStats) {
    let mut d = StreamDecoder::new();
    let (mut ok, mut differ) = (0, 0);
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = (1 + rng.below(300) as usize).min(rest.len());
        d.push(&rest[..n], |m| {
            if let Ok(Message::Sample(s)) = m {
                ok += 1;
                if clean.get(&s.seq) != Some(&s) {
                    differ += 1;
                }
            }
        });
        rest = &rest[n..];
    }
    (ok, differ, *d.stats())
}

#[test]
fn prepended_garbage_is_skipped() {
    let bytes = capture();
    let clean = clean_samples(&bytes);
    let mut rng = Rng(0x1234_5678);
    for len in [1usize, 17, 999, 5000] {
        let mut v: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
        v.extend_from_slice(&bytes);
        let (ok, differ, stats) = check(&v, &clean, &mut rng);
        assert_eq!(ok, 1800, "garbage {len}");
        assert_eq!(differ, 0);
        assert_eq!(stats.bytes, v.len() as u64);
    }
}

#[test]
fn opened_mid_frame() {
    let bytes = capture();
    let clean = clean_samples(&bytes);
    let mut rng = Rng(7);
    let cut = bytes.len() / 2 + 13;
    let (ok, differ, stats) = check(&bytes[cut..], &clean, &mut rng);
    assert!(ok > 800 && ok < 1000, "{ok}");
    assert_eq!(differ, 0);
    assert!(stats.errors <= 1);
}

#[test]
fn bit_flips_are_rejected() {
    let bytes = capture();
    let clean = clean_samples(&bytes);
    for seed in 1..=5u64 {
        let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut v = bytes.clone();
        let mut flips = 0;
        for b in v.iter_mut() {
            if rng.below(1000) == 0 {
                *b ^= 1 << rng.below(8);
                flips += 1;
            }
        }
        let (ok, differ, stats) = check(&v, &clean, &mut rng);
        assert_eq!(differ, 0, "seed {seed}");
        assert!(
            stats.errors > 0 && stats.errors <= 2 * flips,
            "seed {seed}: {stats:?}"
        );
        assert!(
            ok >= 1800 - 2 * flips as usize && ok < 1800,
            "seed {seed}: {ok} of 1800, {flips} flips"
        );
        assert_eq!(
            stats.crc
                + stats.cobs
                + stats.too_short
                + stats.too_long
                + stats.unknown
                + stats.bad_length
                + stats.invalid,
            stats.errors
        );
    }
}

#[test]
fn dropped_bytes_are_rejected() {
    let bytes = capture();
    let clean = clean_samples(&bytes);
    let mut rng = Rng(0xD00D);
    let mut drops = 0;
    let v: Vec<u8> = bytes
        .iter()
        .copied()
        .filter(|_| {
            let drop = rng.below(1000) == 0;
            drops += usize::from(drop);
            !drop
        })
        .collect();
    let (ok, differ, stats) = check(&v, &clean, &mut rng);
    assert_eq!(differ, 0);
    assert!(stats.errors > 0);
    assert!(
        ok >= 1800 - 2 * drops && ok < 1800,
        "{ok} of 1800, {drops} drops"
    );
}

#[test]
fn pure_noise_never_panics() {
    let mut rng = Rng(42);
    let mut d = StreamDecoder::new();
    let mut frames = 0;
    for round in 0..200 {
        let len = rng.below(4000) as usize;
        // Some rounds without any zero byte, to exercise the over-long path.
        let v: Vec<u8> = (0..len)
            .map(|_| {
                let b = rng.next() as u8;
                if round % 3 == 0 {
                    b | 1
                } else {
                    b
                }
            })
            .collect();
        d.push(&v, |m| {
            if m.is_ok() {
                frames += 1;
            }
        });
    }
    d.push(&[0], |_| {});
    let s = d.stats();
    assert!(s.too_long > 0 && s.errors > 0);
    assert_eq!(s.frames, frames);
    // Resynchronises: a good frame right after the noise decodes.
    let mut got = None;
    d.push(&[0x04, 0x01, 0xd1, 0xf1, 0x00], |m| {
        got = Some(m.map(|m| m.msg_type()))
    });
    assert_eq!(got, Some(Ok(msg_type::HELLO)));
}

#[test]
fn over_long_frame_then_resync() {
    let mut d = StreamDecoder::new();
    let mut out = Vec::new();
    let long = vec![0x55u8; 3000];
    for c in long.chunks(100) {
        d.push(c, |m| out.push(m.map(|m| m.msg_type())));
    }
    d.push(&[0x00, 0x04, 0x01, 0xd1, 0xf1, 0x00], |m| {
        out.push(m.map(|m| m.msg_type()))
    });
    assert_eq!(out, vec![Err(DecodeError::TooLong), Ok(msg_type::HELLO)]);
    assert_eq!(d.stats().discarded_bytes, 3001);
}
