//! OpenGloves: grammar vectors from `tests/data/opengloves`, encode/parse round trips, host commands, garbage and resynchronisation, the driver over replays, the emulator's firmware behaviour, and emulator ↔ driver over a pty with force-feedback lock-step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mocap_drivers::opengloves::*;
use mocap_drivers::{
    GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand, ReplayChunk,
    ReplayTransport, SerialTransport, Transport, TransportError,
};
use serialport::TTYPort;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/opengloves/");

fn data(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}{name}")).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// 64-bit LCG (Knuth's MMIX constants); hands out the high bits.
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
    fn value(&mut self, max: u16) -> u16 {
        self.below(u32::from(max) + 1) as u16
    }
}

type Line = Result<Frame, LineError>;

/// Every `\n`-terminated line of `bytes` through `parse_line`.
fn parse_all(bytes: &[u8], max: u16) -> Vec<Line> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while let Some(i) = rest.iter().position(|&b| b == b'\n') {
        let mut f = Frame::default();
        out.push(parse_line(&rest[..i], max, &mut f).map(|()| f));
        rest = &rest[i + 1..];
    }
    out
}

fn decode_chunked(bytes: &[u8], max: u16, chunk: usize) -> (Vec<Line>, LineStats) {
    let mut d = LineDecoder::new(max);
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        d.push(c, &mut |r| out.push(r.copied()));
    }
    (out, *d.stats())
}

fn some5(v: [u16; 5]) -> [Option<u16>; 5] {
    v.map(Some)
}

fn the_example(max: u16) -> Frame {
    let c = |v: u16| v.min(max);
    Frame {
        curl: some5([0, 3100, 2900, 120, 0].map(c)),
        joy: [Some(c(2047)); 2],
        trigger: Some(c(2154)),
        buttons: button::TRIGGER | button::GRAB,
        clamped: if max < 3100 { 5 } else { 0 },
        ..Frame::default()
    }
}

/// (file, full scale, expected decode of each line).
fn cases() -> Vec<(&'static str, u16, Vec<Line>)> {
    use LineError::*;
    let f = Frame::default;
    let mut joints = f();
    joints.joint_curl[1] = [Some(10), Some(20), Some(30), Some(40)];
    joints.joint_curl[0][0] = Some(5);
    joints.joint_curl[4][3] = Some(4095);
    let unexpected = |byte: u8, at: usize| Err(UnexpectedByte { byte, at });
    vec![
        ("example.bin", 4095, vec![Ok(the_example(4095))]),
        ("example.bin", 1023, vec![Ok(the_example(1023))]),
        (
            "keys.bin",
            4095,
            vec![
                Ok(Frame {
                    curl: [Some(100), Some(200), Some(300), None, None],
                    unknown_keys: 3,
                    ..f()
                }),
                Ok(Frame {
                    curl: some5([1, 2, 3, 4, 5]),
                    splay: some5([2047, 100, 0, 4095, 1]),
                    ..f()
                }),
                Ok(joints),
                Ok(Frame {
                    buttons: button::ALL,
                    ..f()
                }),
                Ok(Frame {
                    curl: [Some(5), None, None, None, None],
                    buttons: button::A,
                    ..f()
                }),
                Ok(Frame {
                    buttons: button::TRIGGER,
                    ..f()
                }),
                Ok(Frame {
                    curl: [None, Some(6), None, None, None],
                    unknown_keys: 1,
                    ..f()
                }),
            ],
        ),
        (
            "errors.bin",
            4095,
            vec![
                Err(Empty),
                Err(NoField),
                Err(NoField),
                Err(MissingValue { key: Key::Curl(0) }),
                Err(MissingValue { key: Key::Splay(0) }),
                unexpected(b'-', 1),
                unexpected(b'.', 2),
                unexpected(b'+', 1),
                unexpected(b'a', 0),
                unexpected(b'5', 0),
                unexpected(b' ', 2),
                unexpected(b'1', 3),
                Err(UnterminatedKey { at: 2 }),
                unexpected(b')', 1),
                Err(Duplicate { key: Key::Curl(0) }),
                Err(Duplicate {
                    key: Key::Button(1),
                }),
            ],
        ),
        (
            "info.bin",
            4095,
            vec![
                Ok(Frame {
                    info: Some(Info {
                        version: Some(5),
                        device_type: Some(0),
                        hand: Some(1),
                    }),
                    ..f()
                }),
                Ok(Frame {
                    info: Some(Info {
                        hand: Some(0),
                        ..Info::default()
                    }),
                    ..f()
                }),
                Ok(Frame {
                    info: Some(Info {
                        version: Some(7),
                        ..Info::default()
                    }),
                    ..f()
                }),
            ],
        ),
        (
            "avr-1023.bin",
            1023,
            vec![
                Ok(Frame {
                    curl: some5([0, 1023, 512, 100, 1023]),
                    joy: [Some(511); 2],
                    trigger: Some(1023),
                    buttons: button::A | button::B,
                    clamped: 1,
                    ..f()
                }),
                Ok(the_example(1023)),
            ],
        ),
        (
            "avr-1023.bin",
            4095,
            vec![
                Ok(Frame {
                    curl: some5([0, 1023, 512, 100, 1023]),
                    joy: [Some(511); 2],
                    trigger: Some(1024),
                    buttons: button::A | button::B,
                    ..f()
                }),
                Ok(the_example(4095)),
            ],
        ),
        (
            "esp32-4095.bin",
            4095,
            vec![Ok(Frame {
                curl: some5([4095, 4095, 0, 2047, 1]),
                splay: [Some(2047); 5],
                joy: [Some(2047); 2],
                trigger: Some(4095),
                buttons: button::TRIGGER | button::GRAB,
                clamped: 1,
                ..f()
            })],
        ),
        (
            "crlf.bin",
            4095,
            vec![
                Ok(Frame {
                    curl: some5([1, 2, 3, 4, 5]),
                    joy: [Some(6), Some(7)],
                    trigger: Some(0),
                    ..f()
                }),
                Ok(Frame {
                    curl: some5([10, 20, 30, 40, 50]),
                    joy: [Some(60), Some(70)],
                    trigger: Some(80),
                    buttons: button::JOY_CLICK,
                    ..f()
                }),
                Err(Empty),
            ],
        ),
    ]
}

#[test]
fn grammar_vectors_from_files() {
    for (name, max, expected) in cases() {
        let bytes = data(name);
        assert_eq!(parse_all(&bytes, max), expected, "{name} at {max}");
        for chunk in [1, 2, 3, 7, 64, bytes.len()] {
            let (got, stats) = decode_chunked(&bytes, max, chunk);
            assert_eq!(got, expected, "{name} at {max} in chunks of {chunk}");
            assert_eq!(stats.bytes, bytes.len() as u64);
            assert_eq!(stats.lines, expected.len() as u64);
        }
    }
}

#[test]
fn line_stats_count_every_kind_of_rejection() {
    let bytes = data("errors.bin");
    let (got, stats) = decode_chunked(&bytes, 4095, 5);
    assert!(got.iter().all(Result::is_err));
    assert_eq!(
        (stats.lines, stats.frames, stats.errors),
        (16, 0, 16),
        "{stats:?}"
    );
    assert_eq!((stats.empty, stats.no_field, stats.malformed), (1, 2, 13));
    assert_eq!(stats.discarded_bytes, bytes.len() as u64);
    let (_, stats) = decode_chunked(&data("keys.bin"), 4095, 5);
    assert_eq!((stats.frames, stats.unknown_keys, stats.errors), (7, 4, 0));
    let (_, stats) = decode_chunked(&data("avr-1023.bin"), 1023, 5);
    assert_eq!(stats.clamped, 6);
}

#[test]
fn keys_errors_and_info_read_well() {
    assert_eq!(
        Key::Joint {
            finger: 1,
            joint: 0
        }
        .to_string(),
        "(BAA)"
    );
    assert_eq!(Key::Splay(4).to_string(), "(EB)");
    assert_eq!(Key::Button(7).to_string(), "O");
    assert_eq!(Key::InfoHand.to_string(), "(ZH)");
    let e = LineError::MissingValue { key: Key::Splay(0) };
    assert_eq!(e.to_string(), "key (AB) has no value");
    let info = |hand| Info {
        hand,
        ..Info::default()
    };
    assert_eq!(info(Some(0)).hand_side(), Some(Hand::Left));
    assert_eq!(info(Some(1)).hand_side(), Some(Hand::Right));
    assert_eq!(info(Some(2)).hand_side(), None);
    let mut f = Frame::default();
    parse_line(b"Z(ZV)5(ZG)0(ZH)1", 4095, &mut f).unwrap();
    assert!(!f.has_input());
    parse_line(b"(CAB)12", 4095, &mut f).unwrap();
    assert!(f.has_input());
    // Info values are not analog: no full scale, saturating at u32::MAX.
    parse_line(b"Z(ZV)99999999999", 1023, &mut f).unwrap();
    assert_eq!(f.info.unwrap().version, Some(u32::MAX));
    assert_eq!(f.clamped, 1);
}

#[test]
fn encode_line_writes_the_firmware_order() {
    let mut out = [0u8; MAX_ENCODED_LINE];
    let n = encode_line(
        &[0, 3100, 2900, 120, 0],
        None,
        [2047, 2047],
        2154,
        button::TRIGGER | button::GRAB,
        &mut out,
    );
    assert_eq!(&out[..n], data("example.bin"));
    let n = encode_line(
        &[1, 2, 3, 4, 5],
        Some(&[6, 7, 8, 9, 10]),
        [11, 12],
        13,
        button::JOY_CLICK | button::CALIBRATE | button::MENU,
        &mut out,
    );
    assert_eq!(
        &out[..n],
        b"A1B2C3D4E5F11G12P13HNO(AB)6(BB)7(CB)8(DB)9(EB)10\n"
    );
    assert_eq!(encode_line(&[0; 5], None, [0; 2], 0, 0, &mut out[..16]), 0);
}

#[test]
fn encode_line_round_trips_through_parse_line() {
    let mut rng = Lcg(1);
    let mut out = [0u8; MAX_ENCODED_LINE];
    for max in [ANALOG_MAX_AVR, ANALOG_MAX_ESP32] {
        for _ in 0..3000 {
            let curl: [u16; 5] = std::array::from_fn(|_| rng.value(max));
            let splay: [u16; 5] = std::array::from_fn(|_| rng.value(max));
            let joy = [rng.value(max), rng.value(max)];
            let trigger = rng.value(max);
            let buttons = rng.below(256) as u16;
            let with_splay = rng.below(2) == 0;
            let n = encode_line(
                &curl,
                with_splay.then_some(&splay),
                joy,
                trigger,
                buttons,
                &mut out,
            );
            assert!(n > 0 && out[n - 1] == b'\n');
            let mut f = Frame::default();
            parse_line(&out[..n - 1], max, &mut f).unwrap();
            let want = Frame {
                curl: some5(curl),
                splay: if with_splay { some5(splay) } else { [None; 5] },
                joy: joy.map(Some),
                trigger: Some(trigger),
                buttons,
                ..Frame::default()
            };
            assert_eq!(f, want, "{:?}", std::str::from_utf8(&out[..n]));
        }
    }
}

#[test]
fn encode_command_for_every_host_command() {
    use HostCommand::*;
    let cases: [(HostCommand, &[u8]); 8] = [
        (
            ForceFeedback([0, 250, 500, 750, 1000]),
            b"A0B250C500D750E1000\n",
        ),
        (
            ForceFeedback([1001, u16::MAX, 0, 1, 999]),
            b"A1000B1000C0D1E999\n",
        ),
        (
            Haptic {
                freq: 10.0,
                duration: 0.5,
                amplitude: 1.0,
            },
            b"F10.00G0.50H1.00\n",
        ),
        (
            Haptic {
                freq: 123.456,
                duration: 2.0,
                amplitude: 0.126,
            },
            b"F123.46G2.00H0.13\n",
        ),
        (
            Haptic {
                freq: f32::NAN,
                duration: -3.0,
                amplitude: f32::INFINITY,
            },
            b"F0.00G0.00H0.00\n",
        ),
        (InfoRequest, b"Z\n"),
        (StartStreaming, b"(ZA)\n"),
        (StopStreaming, b"(ZZ)\n"),
    ];
    let mut out = [0u8; 64];
    for (cmd, want) in cases {
        let n = encode_command(&cmd, &mut out);
        assert_eq!(&out[..n], want, "{cmd:?}");
        assert!(n <= MAX_COMMAND);
        assert_eq!(
            encode_command(&cmd, &mut out[..n - 1]),
            0,
            "{cmd:?} too small"
        );
    }
    let huge = Haptic {
        freq: 1e30,
        duration: HAPTIC_MAX,
        amplitude: 1e9,
    };
    assert!(encode_command(&huge, &mut [0u8; MAX_COMMAND]) > 0);
    let n = encode_commands(
        &[ForceFeedback([1, 2, 3, 4, 5]), StartStreaming, InfoRequest],
        &mut out,
    );
    assert_eq!(&out[..n], b"A1B2C3D4E5(ZA)Z\n");
    let n = encode_commands(&[], &mut out);
    assert_eq!(&out[..n], b"\n");
    // The device side's info packet parses back.
    let info = Info {
        version: Some(5),
        device_type: Some(0),
        hand: Some(1),
    };
    let n = encode_info(&info, &mut out);
    assert_eq!(&out[..n], b"Z(ZV)5(ZG)0(ZH)1\n");
    let mut f = Frame::default();
    parse_line(&out[..n - 1], 4095, &mut f).unwrap();
    assert_eq!(f.info, Some(info));
}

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

fn random_line(rng: &mut Lcg, max: u16, out: &mut Vec<u8>) -> Frame {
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

/// What a driver handed out.
#[derive(Default)]
struct Seen {
    raw: Vec<u8>,
    samples: Vec<(GloveSample, u64, u64)>,
    garbage: Vec<usize>,
    infos: Vec<GloveInfo>,
}

impl Seen {
    fn record(&mut self, e: GloveEvent<'_>) {
        match e {
            GloveEvent::Raw { bytes, .. } => self.raw.extend_from_slice(bytes),
            GloveEvent::Sample {
                sample,
                rx_time_ns,
                skipped,
            } => self.samples.push((*sample, rx_time_ns, skipped)),
            GloveEvent::Garbage(n) => self.garbage.push(n),
            GloveEvent::Info(i) => self.infos.push(i.clone()),
        }
    }
}

/// Polls until the replay runs out.
fn drain<T: Transport>(drv: &mut OpenGlovesDriver<T>, timeout: Duration) -> Seen {
    let mut seen = Seen::default();
    loop {
        match drv.poll(timeout, &mut |e| seen.record(e)) {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => return seen,
            Err(e) => panic!("{e:?}"),
        }
    }
}

#[test]
fn replay_driver_hands_out_every_line_and_replies_to_each() {
    let mut bytes = data("keys.bin");
    bytes.extend(data("errors.bin"));
    bytes.extend(data("esp32-4095.bin"));
    bytes.extend(data("info.bin"));
    let mut drv = OpenGlovesDriver::new(ReplayTransport::from_bytes(&bytes, 5), 4095, false);
    assert_eq!(drv.model(), GloveModel::OpenGloves);
    assert_eq!(drv.info().unwrap().hand, None);
    assert_eq!(drv.info().unwrap().full_scale, 4095);
    let seen = drain(&mut drv, Duration::ZERO);
    assert_eq!(seen.raw, bytes);
    let samples: Vec<GloveSample> = seen.samples.iter().map(|s| s.0).collect();
    assert_eq!(samples.len(), 8);
    for (k, s) in samples.iter().enumerate() {
        assert_eq!(s.seq, k as u64);
        assert_eq!(
            (s.model, s.n, s.full_scale),
            (GloveModel::OpenGloves, 10, 4095)
        );
        assert_eq!(s.device_t_us, None);
    }
    assert!(seen.samples.iter().all(|s| s.2 == 0));
    assert_eq!(samples[0].values(), [100, 200, 300, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(samples[0].present, 0b111);
    assert_eq!(samples[1].values(), [1, 2, 3, 4, 5, 2047, 100, 0, 4095, 1]);
    assert_eq!(samples[1].present, 0x3ff);
    // Per-joint curls only: a sample with nothing of GloveSample's channels present.
    assert_eq!(samples[2].present, 0);
    assert_eq!(
        samples[7].values(),
        [4095, 4095, 0, 2047, 1, 2047, 2047, 2047, 2047, 2047]
    );
    assert_eq!(samples[7].present, 0x3ff);
    assert_eq!(seen.garbage.len(), 16);
    assert_eq!(seen.garbage.iter().sum::<usize>(), data("errors.bin").len());
    let hands: Vec<Option<Hand>> = seen.infos.iter().map(|i| i.hand).collect();
    assert_eq!(hands, [Some(Hand::Right), Some(Hand::Left), None]);
    assert_eq!(seen.infos[0].version.as_deref(), Some("5"));
    assert_eq!(seen.infos[2].version.as_deref(), Some("7"));
    assert_eq!(drv.info(), seen.infos.last());
    let lines = 7 + 16 + 1 + 3;
    let stats = *drv.stats();
    assert_eq!(
        (stats.replies, stats.samples, stats.handed_out),
        (lines, 8, 8)
    );
    assert_eq!((stats.infos, stats.lines.errors, stats.kicks), (3, 16, 0));
    assert_eq!(drv.into_transport().writes(), vec![b'\n'; lines as usize]);
}

#[test]
fn live_driver_hands_out_the_newest_line_and_still_replies_to_every_line() {
    let mut rng = Lcg(3);
    let mut chunks = Vec::new();
    let mut expected = Vec::new();
    for c in 0..10u64 {
        let mut data = Vec::new();
        for _ in 0..25 {
            expected.push(random_line(&mut rng, 4095, &mut data));
        }
        chunks.push(ReplayChunk {
            rx_time_ns: 1_000_000_000 + c * 30_000_000,
            data,
        });
    }
    let transport = ReplayTransport::new(chunks).realtime();
    let mut drv = OpenGlovesDriver::new(transport, 4095, true);
    assert!(drv.is_live());
    let mut seen = Seen::default();
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        match drv.poll(Duration::from_millis(500), &mut |e| seen.record(e)) {
            Ok(()) => {}
            // The last poll drains into the end of the replay, after handing out its sample.
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
        if seen.samples.len() == 1 && !drv.has_queued() && drv.stats().commands == 0 {
            drv.queue(HostCommand::ForceFeedback([1, 2, 3, 4, 5]));
        }
    }
    assert_eq!(seen.samples.len(), 10);
    for (c, (s, rx, skipped)) in seen.samples.iter().enumerate() {
        let newest = 25 * c as u64 + 24;
        assert_eq!((s.seq, *skipped), (newest, 24));
        assert_eq!(*rx, 1_000_000_000 + c as u64 * 30_000_000);
        let f = &expected[newest as usize];
        let want: Vec<u16> = f.curl.iter().chain(&f.splay).map(|v| v.unwrap()).collect();
        assert_eq!(s.values(), want);
    }
    let stats = *drv.stats();
    assert_eq!(
        (stats.samples, stats.handed_out, stats.skipped),
        (250, 10, 240)
    );
    assert_eq!(stats.replies, 250);
    let writes = drv.into_transport().writes().to_vec();
    let mut want = vec![b'\n'; 25];
    want.extend_from_slice(b"A1B2C3D4E5\n");
    want.extend(vec![b'\n'; 224]);
    assert_eq!(writes, want);
}

#[test]
fn queued_commands_go_out_in_firmware_safe_lines() {
    let line = b"A1B2C3D4E5F0G0P0\n".to_vec();
    let chunks = (0..6)
        .map(|_| ReplayChunk {
            rx_time_ns: 0,
            data: line.clone(),
        })
        .collect();
    let mut drv = OpenGlovesDriver::new(ReplayTransport::new(chunks), 0, false);
    assert_eq!(drv.full_scale(), DEFAULT_FULL_SCALE);
    let poll = |drv: &mut OpenGlovesDriver<ReplayTransport>| {
        drv.poll(Duration::ZERO, &mut |_| {}).unwrap();
    };
    // Nothing received yet: the queue is kicked out at once, `(ZA)` alone (the firmware would
    // read `A)` in `(ZA)Z` as a thumb limit of 0); `Z` follows with the first reply.
    drv.queue(HostCommand::StopStreaming);
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    poll(&mut drv); // kick, line 1
    poll(&mut drv); // line 2
                    // Behind force feedback, everything fits in one line.
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    drv.queue(HostCommand::ForceFeedback([9, 9, 9, 9, 9]));
    drv.queue(HostCommand::ForceFeedback([1, 2, 3, 4, 5]));
    poll(&mut drv); // line 3
                    // Behind a haptic, `(ZA)` waits for the next line.
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::Haptic {
        freq: 1.0,
        duration: 2.0,
        amplitude: 0.5,
    });
    poll(&mut drv); // line 4
    poll(&mut drv); // line 5
    drv.queue(HostCommand::StopStreaming);
    drv.queue(HostCommand::InfoRequest);
    poll(&mut drv); // line 6
    assert!(!drv.has_queued());
    let stats = *drv.stats();
    assert_eq!((stats.kicks, stats.replies), (1, 6));
    let writes = drv.into_transport().writes().to_vec();
    let want: &[u8] = b"(ZA)\nZ\n\nA1B2C3D4E5(ZA)Z\nF1.00G2.00H0.50\n(ZA)\n(ZZ)Z\n";
    assert_eq!(
        String::from_utf8_lossy(&writes),
        String::from_utf8_lossy(want)
    );
    assert_eq!(stats.commands, 9);
}

/// The emulator's source for line `k`: distinct values in range, splay and buttons too.
fn emu_values(k: u64, max: u16) -> EmuFrame {
    let m = u64::from(max) + 1;
    EmuFrame {
        curl: std::array::from_fn(|i| ((k * 37 + i as u64 * 811) % m) as u16),
        splay: std::array::from_fn(|i| ((k * 13 + i as u64 * 97 + 5) % m) as u16),
        joy: [(k % m) as u16, ((k * 3) % m) as u16],
        trigger: None,
        buttons: (k % 256) as u16,
    }
}

fn emu_source(n: u64, max: u16) -> impl FnMut(&mut EmuFrame) -> bool + Send {
    let mut k = 0;
    move |f: &mut EmuFrame| {
        if k >= n {
            return false;
        }
        *f = emu_values(k, max);
        k += 1;
        true
    }
}

#[test]
fn emulator_decodes_replies_like_the_firmware() {
    // 152 bytes: readBytesUntil hands out 100, then the rest.
    let long = [b"A1".as_slice(), &[b'Q'; 147], b"B9\n"].concat();
    let replies: [&[u8]; 10] = [
        b"A100B200C300D400E500\n",
        b"\n",
        b"F10.00G0.50H1.00\n",
        b"(ZA)\n",
        b"Z\n",
        b"ZSaveTravel\n",
        // What the driver never sends: the firmware reads `A)` as a thumb limit of 0.
        b"(ZA)Z\n",
        // A negative limit is ignored.
        b"A-5B7\n",
        &long,
        b"",
    ];
    let chunks = replies
        .iter()
        .map(|r| ReplayChunk {
            rx_time_ns: 0,
            data: r.to_vec(),
        })
        .collect();
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let mut emu = GloveEmulator::new(ReplayTransport::new(chunks), emu_source(10, 4095), cfg);
    let stats = emu.run(&AtomicBool::new(false)).unwrap();
    assert_eq!(stats.lines, 10);
    assert_eq!(stats.replies, 10, "{stats:?}");
    assert_eq!(stats.reply_timeouts, 0);
    assert_eq!(
        stats.force_feedback,
        [Some(1), Some(9), Some(300), Some(400), Some(500)]
    );
    assert_eq!(stats.force_feedback_lines, 5);
    assert_eq!(stats.special_commands, 1);
    assert_eq!(stats.last_special, Some(SpecialCommand::SaveTravel));
    assert_eq!((stats.starts, stats.info_requests), (0, 0));
    let writes = emu.into_transport().writes().to_vec();
    let frames: Vec<Frame> = parse_all(&writes, 4095)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    assert_eq!(frames.len(), 10);
    for (k, f) in frames.iter().enumerate() {
        let v = emu_values(k as u64, 4095);
        assert_eq!(f.curl, some5(v.curl));
        assert_eq!(f.splay, [None; 5]);
        assert_eq!(f.joy, v.joy.map(Some));
        assert_eq!(f.buttons, v.buttons);
        assert_eq!(f.trigger, Some(EmuFrame::firmware_trigger(v.curl[1], 4095)));
    }
}

#[test]
fn emulator_without_force_feedback_never_reads_replies() {
    let mut chunks = vec![ReplayChunk {
        rx_time_ns: 0,
        data: b"A1B2C3D4E5\n".to_vec(),
    }];
    // Empty reads keep the replay alive until the source ends.
    chunks.extend((0..5).map(|_| ReplayChunk {
        rx_time_ns: 0,
        data: Vec::new(),
    }));
    let cfg = EmulatorConfig {
        realtime: false,
        send_splay: true,
        ..EmulatorConfig::default()
    };
    let mut emu = GloveEmulator::new(ReplayTransport::new(chunks), emu_source(3, 4095), cfg);
    let stats = emu.run(&AtomicBool::new(false)).unwrap();
    assert_eq!(
        (stats.lines, stats.replies, stats.ignored_bytes),
        (3, 0, 11)
    );
    assert_eq!(stats.force_feedback, [None; 5]);
    let writes = emu.into_transport().writes().to_vec();
    let frames = parse_all(&writes, 4095);
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[2].unwrap().splay, some5(emu_values(2, 4095).splay));
}

type EmuThread = JoinHandle<(Result<EmulatorStats, TransportError>, SerialTransport)>;

/// Starts an emulator of `n` lines on the slave end of a pty pair; returns it, the master end
/// and the stop flag.
fn spawn_emulator(cfg: EmulatorConfig, n: u64) -> (EmuThread, TTYPort, Arc<AtomicBool>) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let source = emu_source(n, cfg.full_scale);
    let handle = std::thread::Builder::new()
        .name("opengloves-emulator".into())
        .spawn(move || {
            let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
            let r = emu.run(&emu_stop);
            // Hand the slave back so the pty stays open until joined.
            (r, emu.into_transport())
        })
        .unwrap();
    (handle, master, stop)
}

fn join(emu: EmuThread, stop: &AtomicBool) -> EmulatorStats {
    stop.store(true, Ordering::Relaxed);
    let (r, _slave) = emu.join().expect("emulator thread");
    r.expect("emulator ran")
}

/// Polls `drv` until the emulator is done and `done(seen)` holds, or 60 s pass.
fn run_driver<T: Transport>(
    drv: &mut OpenGlovesDriver<T>,
    emu: &EmuThread,
    mut done: impl FnMut(&Seen) -> bool,
    mut each: impl FnMut(&mut OpenGlovesDriver<T>, &Seen),
) -> Seen {
    let mut seen = Seen::default();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !(emu.is_finished() && done(&seen)) && Instant::now() < deadline {
        match drv.poll(Duration::from_millis(20), &mut |e| seen.record(e)) {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
        each(drv, &seen);
    }
    seen
}

fn assert_values(s: &GloveSample, with_splay: bool) {
    let v = emu_values(s.seq, s.full_scale);
    assert_eq!(s.values()[..5], v.curl, "seq {}", s.seq);
    if with_splay {
        assert_eq!(s.values()[5..], v.splay, "seq {}", s.seq);
        assert_eq!(s.present, 0x3ff);
    } else {
        assert_eq!(s.present, 0x1f);
    }
}

#[test]
fn lock_step_over_pty_keeps_the_emulator_streaming() {
    const N: u64 = 400;
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        send_splay: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), 4095, false);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.len() as u64 >= N,
        |drv, seen| {
            if seen.samples.len() >= 100 && drv.stats().commands == 0 && !drv.has_queued() {
                drv.queue(HostCommand::ForceFeedback([100, 200, 300, 400, 500]));
            }
        },
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty(), "{:?}", seen.garbage);
    assert_eq!(seen.samples.len() as u64, N, "emulator {stats:?}");
    for (k, (s, _, skipped)) in seen.samples.iter().enumerate() {
        assert_eq!((s.seq, *skipped), (k as u64, 0));
        assert_values(s, true);
    }
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, 0, "{stats:?}");
    assert_eq!(stats.replies, N);
    assert_eq!(
        stats.force_feedback,
        [Some(100), Some(200), Some(300), Some(400), Some(500)]
    );
    assert_eq!(stats.force_feedback_lines, 1);
    assert_eq!(drv.stats().replies, N);
    assert_eq!(drv.stats().commands, 1);
}

#[test]
fn live_driver_over_pty_in_real_time() {
    const N: u64 = 300;
    let cfg = EmulatorConfig {
        full_scale: ANALOG_MAX_AVR,
        rate_hz: 250.0,
        realtime: true,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), ANALOG_MAX_AVR, true);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.iter().map(|s| 1 + s.2).sum::<u64>() >= N,
        |_, _| {},
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty());
    let mut last = None;
    for (s, _, _) in &seen.samples {
        assert!(last < Some(s.seq), "in order");
        last = Some(s.seq);
        assert_eq!(s.full_scale, 1023);
        assert_values(s, false);
    }
    let handed = seen.samples.len() as u64;
    let skipped: u64 = seen.samples.iter().map(|s| s.2).sum();
    assert_eq!(handed + skipped, N, "emulator {stats:?}");
    assert_eq!(last, Some(N - 1));
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, 0, "{stats:?}");
    assert_eq!(drv.stats().replies, N);
}

#[test]
fn silent_host_throttles_a_force_feedback_glove() {
    const N: u64 = 3;
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut host = SerialTransport::from_tty(master);
    let mut rx = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !emu.is_finished() && Instant::now() < deadline {
        let mut buf = [0u8; 256];
        let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
        rx.extend_from_slice(&buf[..n]);
    }
    let stats = join(emu, &stop);
    // Every line waited the full Stream timeout for a reply that never came.
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, N, "{stats:?}");
    assert_eq!(stats.replies, 0);
    assert_eq!(parse_all(&rx, 4095).len() as u64, N);
}

#[test]
fn silent_host_does_not_slow_a_glove_without_force_feedback() {
    const N: u64 = 50;
    let cfg = EmulatorConfig {
        realtime: false,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut host = SerialTransport::from_tty(master);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut rx = Vec::new();
    while !emu.is_finished() && Instant::now() < deadline {
        let mut buf = [0u8; 4096];
        let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
        rx.extend_from_slice(&buf[..n]);
    }
    let stats = join(emu, &stop);
    assert_eq!((stats.lines, stats.reply_timeouts), (N, 0));
    // Drain what is still in the pty.
    let mut buf = [0u8; 4096];
    while let Ok(n @ 1..) = host.read(&mut buf, Duration::from_millis(100)) {
        rx.extend_from_slice(&buf[..n]);
    }
    assert_eq!(parse_all(&rx, 4095).len() as u64, N);
}

#[test]
fn protocol_firmware_waits_for_start_and_answers_info_over_pty() {
    const N: u64 = 200;
    let cfg = EmulatorConfig {
        rate_hz: 200.0,
        realtime: true,
        protocol_commands: true,
        info: Info {
            version: Some(3),
            device_type: Some(0),
            hand: Some(0),
        },
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), 4095, false);
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.len() as u64 >= N,
        |_, _| {},
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty());
    assert_eq!(seen.samples.len() as u64, N, "emulator {stats:?}");
    for (s, _, _) in &seen.samples {
        assert_values(s, false);
    }
    assert_eq!(seen.infos.len(), 1);
    assert_eq!(seen.infos[0].hand, Some(Hand::Left));
    assert_eq!(seen.infos[0].version.as_deref(), Some("3"));
    assert_eq!(drv.info().unwrap().hand, Some(Hand::Left));
    assert_eq!((stats.starts, stats.info_requests, stats.stops), (1, 1, 0));
    assert_eq!(drv.stats().kicks, 1);
    assert_eq!(drv.stats().infos, 1);
}
