//! Every test vector of exo1.md: decodes to the stated values and re-encodes byte for byte; the CRC check value.

use mocap_drivers::exo1::*;

use crate::util::hex;

fn ident() -> Ident {
    Ident {
        proto: 1,
        fw_major: 1,
        fw_minor: 4,
        serial: nul_pad("EXO1-000042"),
        channels: 3,
        max_rate_hz: 1000,
        rate_hz: 500,
    }
}

fn words(w: &[u16]) -> [u16; MAX_CHANNELS] {
    let mut out = [0; MAX_CHANNELS];
    out[..w.len()].copy_from_slice(w);
    out
}

fn vectors() -> Vec<(&'static str, Message<'static>, &'static str)> {
    vec![
        ("HELLO", Message::Hello, "04 01 d1 f1 00"),
        ("START 500", Message::Start { rate_hz: 500 }, "06 02 f4 01 d8 6d 00"),
        ("STOP", Message::Stop, "04 03 93 d1 00"),
        ("PING", Message::Ping { token: 0xDEAD_BEEF }, "08 04 ef be ad de 61 6c 00"),
        ("ACK START", Message::Ack(Ack { command: 2, result: 0 }), "03 8f 02 03 95 bd 00"),
        (
            "IDENT",
            Message::Ident(ident()),
            "10 81 01 01 04 45 58 4f 31 2d 30 30 30 30 34 32 01 01 01 01 08 03 e8 03 f4 01 a7 fa 00",
        ),
        (
            "CHANNEL 0",
            Message::Channel(ChannelDesc {
                index: 0,
                kind: ChannelKind::Rotary,
                bits: 14,
                bone: nul_pad("LeftUpperArm"),
                stage: 0,
                axis: [1, 1, -1],
                range_min: 0.0,
                range_max: 0.0,
            }),
            "02 82 0f 01 0e 4c 65 66 74 55 70 70 65 72 41 72 6d 01 01 01 01 01 01 01 01 01 01 01 01 04 01 01 ff 01 01 01 01 01 01 01 03 8a a8 00",
        ),
        (
            "CHANNEL 1",
            Message::Channel(ChannelDesc {
                index: 1,
                kind: ChannelKind::Rotary,
                bits: 14,
                bone: nul_pad("LeftLowerArm"),
                stage: 0,
                axis: [0, -1, 0],
                range_min: 0.0,
                range_max: 0.0,
            }),
            "11 82 01 01 0e 4c 65 66 74 4c 6f 77 65 72 41 72 6d 01 01 01 01 01 01 01 01 01 01 01 01 01 02 ff 01 01 01 01 01 01 01 01 03 51 58 00",
        ),
        (
            "CHANNEL 2",
            Message::Channel(ChannelDesc {
                index: 2,
                kind: ChannelKind::Linear,
                bits: 12,
                bone: nul_pad("LeftLowerArm"),
                stage: 0,
                axis: [1, 0, 0],
                range_min: 0.22,
                range_max: 0.32,
            }),
            "11 82 02 02 0c 4c 65 66 74 4c 6f 77 65 72 41 72 6d 01 01 01 01 01 01 01 01 01 01 01 01 02 01 01 0b ae 47 61 3e 0a d7 a3 3e 68 51 00",
        ),
        (
            "SAMPLE 7",
            Message::Sample(Sample {
                seq: 7,
                t_us: 1_000_000,
                flags: 0,
                n: 3,
                words: words(&[0x2000, 0x0000, 0x0800]),
                quat: None,
                feet: None,
            }),
            "03 90 07 04 40 42 0f 01 02 03 02 20 01 01 04 08 f4 1a 00",
        ),
        (
            "SAMPLE 8",
            Message::Sample(Sample {
                seq: 8,
                t_us: 1_002_000,
                flags: 3,
                n: 3,
                words: words(&[0x6001, 0x3fff, 0x8000]),
                quat: Some([16384, 0, 0, 0]),
                feet: Some(0b0101),
            }),
            "03 90 08 04 10 4a 0f 07 03 03 01 60 ff 3f 02 80 02 40 01 01 01 01 01 04 05 2d 06 00",
        ),
        (
            "STATUS",
            Message::Status(Status { battery_mv: 3900, temp_c10: 312, dropped: 2, rx_errors: 0 }),
            "07 91 3c 0f 38 01 02 01 01 03 68 a7 00",
        ),
        ("LOG", Message::Log("boot ok"), "0b 8e 62 6f 6f 74 20 6f 6b f2 af 00"),
    ]
}

#[test]
fn crc_check_value() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
}

#[test]
fn vectors_decode_to_stated_values() {
    for (name, want, wire) in vectors() {
        let wire = hex(wire);
        assert_eq!(wire.last(), Some(&0), "{name}");
        let mut scratch = [0u8; MAX_ENCODED];
        let got = decode_frame(&wire[..wire.len() - 1], &mut scratch);
        assert_eq!(got, Ok(want), "{name}");
    }
}

#[test]
fn vectors_reencode_byte_for_byte() {
    for (name, msg, wire) in vectors() {
        let mut out = [0u8; MAX_FRAME];
        let n = encode(&msg, &mut out).unwrap();
        assert_eq!(&out[..n], &hex(wire)[..], "{name}");
    }
}

#[test]
fn vectors_through_stream_decoder() {
    let all: Vec<u8> = vectors().iter().flat_map(|(_, _, w)| hex(w)).collect();
    let mut d = StreamDecoder::new();
    let mut got = Vec::new();
    d.push(&all, |m| got.push(format!("{:?}", m)));
    let want: Vec<String> = vectors()
        .iter()
        .map(|(_, m, _)| format!("{:?}", Ok::<_, DecodeError>(*m)))
        .collect();
    assert_eq!(got, want);
    assert_eq!(d.stats().errors, 0);
    assert_eq!(d.stats().frames, vectors().len() as u64);
}

#[test]
fn accessors() {
    let mut scratch = [0u8; MAX_ENCODED];
    let w = hex("03 90 08 04 10 4a 0f 07 03 03 01 60 ff 3f 02 80 02 40 01 01 01 01 01 04 05 2d 06");
    let Ok(Message::Sample(s)) = decode_frame(&w, &mut scratch) else {
        panic!("not a sample")
    };
    assert_eq!(
        (s.value(0), s.is_mag(0), s.is_stale(0)),
        (0x2001, true, false)
    );
    assert_eq!(
        (s.value(1), s.is_mag(1), s.is_stale(1)),
        (0x3fff, false, false)
    );
    assert_eq!((s.value(2), s.is_mag(2), s.is_stale(2)), (0, false, true));
    assert_eq!(s.words(), &[0x6001, 0x3fff, 0x8000]);
    assert_eq!(ident().serial_str(), "EXO1-000042");
}

#[test]
fn rejects_malformed_frames() {
    let mut scratch = [0u8; MAX_ENCODED];
    // CRC flipped.
    assert_eq!(
        decode_frame(&hex("04 01 d1 f0"), &mut scratch),
        Err(DecodeError::Crc)
    );
    // COBS code points past the end.
    assert_eq!(
        decode_frame(&hex("05 01 d1 f1"), &mut scratch),
        Err(DecodeError::Cobs)
    );
    // Too short.
    assert_eq!(
        decode_frame(&hex("02 01"), &mut scratch),
        Err(DecodeError::TooShort)
    );
    // Unknown type 0x42 with a valid CRC.
    let mut out = [0u8; 8];
    let body = [0x42u8];
    let crc = crc16(&body).to_le_bytes();
    let raw = [0x42, crc[0], crc[1]];
    let n = cobs::encode(&raw, &mut out);
    assert_eq!(
        decode_frame(&out[..n], &mut scratch),
        Err(DecodeError::UnknownType(0x42))
    );
    // HELLO with a payload byte.
    let body = [0x01u8, 0x07];
    let crc = crc16(&body).to_le_bytes();
    let raw = [0x01, 0x07, crc[0], crc[1]];
    let n = cobs::encode(&raw, &mut out);
    assert_eq!(
        decode_frame(&out[..n], &mut scratch),
        Err(DecodeError::BadLength {
            msg_type: 1,
            len: 1
        })
    );
    // Over-long frame.
    assert_eq!(
        decode_frame(&[1u8; 2000], &mut scratch),
        Err(DecodeError::TooLong)
    );
}
