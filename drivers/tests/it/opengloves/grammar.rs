//! OpenGloves grammar: vectors from `tests/data/opengloves`, line statistics, encode/parse round trips, host commands.

use super::*;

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
