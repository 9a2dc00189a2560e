//! EXO-1 wire codec: pure, allocation-free encoding and decoding of single frames (COBS + CRC-16/CCITT-FALSE).

use super::messages::*;

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0), over `type ‖ payload`; sliced by
/// 16 (a 8 KiB table): a suit's samples are ~100 bytes each, and byte-at-a-time was a tenth of a replay.
pub const CRC16: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_IBM_3740);

/// Longest COBS encoding of a [`MAX_MESSAGE`]-byte message, without the delimiter.
pub const MAX_ENCODED: usize = MAX_MESSAGE + MAX_MESSAGE.div_ceil(254);
/// Longest wire frame, delimiter included: the size of an `encode` buffer that always fits.
pub const MAX_FRAME: usize = MAX_ENCODED + 1;

/// CRC-16/CCITT-FALSE of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    CRC16.checksum(data)
}

/// Why a frame was rejected. Every variant is counted by the stream decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The COBS encoding is invalid.
    #[error("invalid COBS encoding")]
    Cobs,
    /// The frame is longer than the protocol allows.
    #[error("frame longer than {MAX_MESSAGE} bytes")]
    TooLong,
    /// The decoded frame is shorter than type + crc.
    #[error("frame shorter than 3 bytes")]
    TooShort,
    /// CRC mismatch.
    #[error("CRC mismatch")]
    Crc,
    /// A type byte this protocol does not define.
    #[error("unknown message type 0x{0:02x}")]
    UnknownType(u8),
    /// The payload length does not fit the type.
    #[error("message type 0x{msg_type:02x} with bad payload length {len}")]
    BadLength {
        /// The message type.
        msg_type: u8,
        /// The payload length received.
        len: usize,
    },
    /// A field holds a value the protocol does not allow (unknown channel kind, invalid
    /// UTF-8 in LOG, more than [`MAX_CHANNELS`] words).
    #[error("message type 0x{msg_type:02x} with invalid {field}")]
    Invalid {
        /// The message type.
        msg_type: u8,
        /// The offending field.
        field: &'static str,
    },
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// The output buffer is too small (`MAX_FRAME` always fits).
    #[error("output buffer too small")]
    BufferTooSmall,
    /// A SAMPLE with `n` above [`MAX_CHANNELS`].
    #[error("sample with more than {MAX_CHANNELS} channels")]
    TooManyChannels,
    /// A LOG text longer than [`MAX_LOG`] bytes.
    #[error("log text longer than {MAX_LOG} bytes")]
    LogTooLong,
}

/// Little-endian writer over a fixed buffer.
struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        // Callers size the buffer (MAX_MESSAGE) so this never truncates; guard anyway.
        let end = (self.len + b.len()).min(self.buf.len());
        let n = end - self.len;
        self.buf[self.len..end].copy_from_slice(&b[..n]);
        self.len = end;
    }
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
}

/// Writes `type ‖ payload ‖ crc` of `msg` into `raw`, returning its length.
pub fn encode_raw(msg: &Message<'_>, raw: &mut [u8; MAX_MESSAGE]) -> Result<usize, EncodeError> {
    let mut w = Writer { buf: raw, len: 0 };
    w.u8(msg.msg_type());
    match msg {
        Message::Hello | Message::Stop => {}
        Message::Start { rate_hz } => w.u16(*rate_hz),
        Message::Ping { token } => w.u32(*token),
        Message::Ident(id) => {
            w.u8(id.proto);
            w.u8(id.fw_major);
            w.u8(id.fw_minor);
            w.bytes(&id.serial);
            w.u8(id.channels);
            w.u16(id.max_rate_hz);
            w.u16(id.rate_hz);
        }
        Message::Channel(c) => {
            w.u8(c.index);
            w.u8(c.kind as u8);
            w.u8(c.bits);
            w.bytes(&c.bone);
            w.u8(c.stage);
            for a in c.axis {
                w.u8(a as u8);
            }
            w.bytes(&c.range_min.to_le_bytes());
            w.bytes(&c.range_max.to_le_bytes());
        }
        Message::Pong(p) => {
            w.u32(p.token);
            w.u32(p.t_us);
        }
        Message::Log(text) => {
            if text.len() > MAX_LOG {
                return Err(EncodeError::LogTooLong);
            }
            w.bytes(text.as_bytes());
        }
        Message::Ack(a) => {
            w.u8(a.command);
            w.u8(a.result);
        }
        Message::Sample(s) => {
            if s.n as usize > MAX_CHANNELS {
                return Err(EncodeError::TooManyChannels);
            }
            let flags = (s.flags & !(FLAG_QUAT | FLAG_FEET))
                | if s.quat.is_some() { FLAG_QUAT } else { 0 }
                | if s.feet.is_some() { FLAG_FEET } else { 0 };
            w.u16(s.seq);
            w.u32(s.t_us);
            w.u8(flags);
            w.u8(s.n);
            for &word in &s.words[..s.n as usize] {
                w.u16(word);
            }
            if let Some(q) = s.quat {
                for c in q {
                    w.u16(c as u16);
                }
            }
            if let Some(f) = s.feet {
                w.u8(f);
            }
        }
        Message::Status(st) => {
            w.u16(st.battery_mv);
            w.u16(st.temp_c10 as u16);
            w.u16(st.dropped);
            w.u16(st.rx_errors);
        }
    }
    let len = w.len;
    let crc = crc16(&w.buf[..len]);
    w.u16(crc);
    Ok(w.len)
}

/// Encodes `msg` as a whole wire frame, `COBS(type ‖ payload ‖ crc) ‖ 0x00`, into `out`.
/// Returns the frame length. A buffer of [`MAX_FRAME`] bytes always fits.
pub fn encode(msg: &Message<'_>, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_MESSAGE];
    let len = encode_raw(msg, &mut raw)?;
    let n = cobs::try_encode(&raw[..len], out).map_err(|_| EncodeError::BufferTooSmall)?;
    let slot = out.get_mut(n).ok_or(EncodeError::BufferTooSmall)?;
    *slot = 0;
    Ok(n + 1)
}

/// Little-endian reader over a payload whose length has already been checked.
struct Reader<'a> {
    p: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn u8(&mut self) -> u8 {
        let v = self.p.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        v
    }
    fn arr<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        for o in &mut out {
            *o = self.u8();
        }
        out
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.arr())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.arr())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.arr())
    }
}

/// Payload length of IDENT.
pub const IDENT_LEN: usize = 24;
/// Payload length of CHANNEL.
pub const CHANNEL_LEN: usize = 39;

/// Parses a decoded message (`type ‖ payload ‖ crc`, COBS already removed).
pub fn parse_message(raw: &[u8]) -> Result<Message<'_>, DecodeError> {
    if raw.len() > MAX_MESSAGE {
        return Err(DecodeError::TooLong);
    }
    if raw.len() < 3 {
        return Err(DecodeError::TooShort);
    }
    let (body, crc) = raw.split_at(raw.len() - 2);
    if crc16(body) != u16::from_le_bytes([crc[0], crc[1]]) {
        return Err(DecodeError::Crc);
    }
    let t = body[0];
    let p = &body[1..];
    let check = |want: usize| {
        if p.len() == want {
            Ok(())
        } else {
            Err(DecodeError::BadLength {
                msg_type: t,
                len: p.len(),
            })
        }
    };
    let mut r = Reader { p, at: 0 };
    use msg_type::*;
    let msg = match t {
        HELLO => check(0).map(|_| Message::Hello)?,
        STOP => check(0).map(|_| Message::Stop)?,
        START => {
            check(2)?;
            Message::Start { rate_hz: r.u16() }
        }
        PING => {
            check(4)?;
            Message::Ping { token: r.u32() }
        }
        IDENT => {
            check(IDENT_LEN)?;
            Message::Ident(Ident {
                proto: r.u8(),
                fw_major: r.u8(),
                fw_minor: r.u8(),
                serial: r.arr(),
                channels: r.u8(),
                max_rate_hz: r.u16(),
                rate_hz: r.u16(),
            })
        }
        CHANNEL => {
            check(CHANNEL_LEN)?;
            let index = r.u8();
            let kind = ChannelKind::from_u8(r.u8()).ok_or(DecodeError::Invalid {
                msg_type: t,
                field: "channel kind",
            })?;
            Message::Channel(ChannelDesc {
                index,
                kind,
                bits: r.u8(),
                bone: r.arr(),
                stage: r.u8(),
                axis: r.arr::<3>().map(|a| a as i8),
                range_min: r.f32(),
                range_max: r.f32(),
            })
        }
        PONG => {
            check(8)?;
            Message::Pong(Pong {
                token: r.u32(),
                t_us: r.u32(),
            })
        }
        LOG => {
            if p.len() > MAX_LOG {
                return Err(DecodeError::BadLength {
                    msg_type: t,
                    len: p.len(),
                });
            }
            let text = std::str::from_utf8(p).map_err(|_| DecodeError::Invalid {
                msg_type: t,
                field: "UTF-8 text",
            })?;
            Message::Log(text)
        }
        ACK => {
            check(2)?;
            Message::Ack(Ack {
                command: r.u8(),
                result: r.u8(),
            })
        }
        SAMPLE => {
            if p.len() < 8 {
                return Err(DecodeError::BadLength {
                    msg_type: t,
                    len: p.len(),
                });
            }
            let flags = p[6];
            let n = p[7] as usize;
            let quat = flags & FLAG_QUAT != 0;
            let feet = flags & FLAG_FEET != 0;
            check(8 + 2 * n + if quat { 8 } else { 0 } + usize::from(feet))?;
            if n > MAX_CHANNELS {
                return Err(DecodeError::Invalid {
                    msg_type: t,
                    field: "channel count",
                });
            }
            let mut s = Sample {
                seq: r.u16(),
                t_us: r.u32(),
                flags: r.u8(),
                n: r.u8(),
                ..Sample::default()
            };
            for w in &mut s.words[..n] {
                *w = r.u16();
            }
            if quat {
                s.quat = Some([0; 4].map(|_: i16| r.u16() as i16));
            }
            if feet {
                s.feet = Some(r.u8());
            }
            Message::Sample(s)
        }
        STATUS => {
            check(8)?;
            Message::Status(Status {
                battery_mv: r.u16(),
                temp_c10: r.u16() as i16,
                dropped: r.u16(),
                rx_errors: r.u16(),
            })
        }
        other => return Err(DecodeError::UnknownType(other)),
    };
    Ok(msg)
}

/// Decodes one frame's COBS bytes (without the `0x00` delimiter) in place and parses it.
/// The returned message may borrow (LOG text) from `frame`.
pub fn decode_frame_in_place(frame: &mut [u8]) -> Result<Message<'_>, DecodeError> {
    if frame.len() > MAX_ENCODED {
        return Err(DecodeError::TooLong);
    }
    if frame.contains(&0) {
        return Err(DecodeError::Cobs);
    }
    let report = cobs::decode_in_place_report(frame).map_err(|_| DecodeError::Cobs)?;
    if report.parsed_size() != frame.len() {
        return Err(DecodeError::Cobs);
    }
    parse_message(&frame[..report.frame_size()])
}

/// Decodes one frame's COBS bytes (without the `0x00` delimiter) into `scratch` (at least
/// [`MAX_ENCODED`] bytes, or the frame's length) and parses it. No allocation.
pub fn decode_frame<'s>(frame: &[u8], scratch: &'s mut [u8]) -> Result<Message<'s>, DecodeError> {
    if frame.len() > MAX_ENCODED {
        return Err(DecodeError::TooLong);
    }
    let dst = scratch.get_mut(..frame.len()).ok_or(DecodeError::TooLong)?;
    dst.copy_from_slice(frame);
    decode_frame_in_place(dst)
}
