//! CyberGlove wire codec: record formats, device-side encoding of records and replies, and the pure single-item parser the streaming decoder is built on.
//!
//! Layouts (`docs/cyberglove.md`):
//!
//! | Item | Bytes |
//! |---|---|
//! | 8-bit stream record | `'S'`, n sensor bytes (1..=254), [5-byte timestamp], [status byte], [extra bytes], `0x00` |
//! | poll reply | `'G'`, n sensor bytes, [5-byte timestamp], [status byte], [`'e' 's'` / `'e' 'g'`…], `0x00` |
//! | poll error, short form | `'G'`, `'e' 's'` / `'e' 'g'`…, `0x00` |
//! | 16-bit (CGIII USB) record | `0D 0A 00`, 13 ASCII bytes `HH:MM:SS:ss:n`, `'S'`, n × u16 big-endian (1..=0x0FFF) |
//! | set echo | `<cmd> 0x00` |
//! | query reply | `'?' <cmd> <value…> 0x00` |
//! | internal reply | `'^' <c> CR LF 0x00` |
//!
//! Where the sources leave a detail open, this codec picks one and says so:
//! - The 5-byte timestamp is a flags byte (bit i set: byte i of the stamp is really 0) and then
//!   the 4 stamp bytes, least significant first (asr_cyberglove_lib's `timeStamp_t`, read on a
//!   little-endian host). A zero byte goes out as `0x01`. The encoder sets bit 7 of the flags byte
//!   so the record holds no `0x00` before its terminator; the decoder ignores bits 4..=7.
//! - The timestamp sits before the status byte in `S` records too (documented for `G` only).
//! - The `extra` bytes (the current Shadow CyberGlove II variant) appear in `S` records only;
//!   the encoder writes them as `0x01`.
//! - The 16-bit time/index field: the reference calls it 14 bytes, but its form `HH:MM:SS:ss:n` is
//!   13 characters and the Shadow parser counts the `'S'` as the 14th byte. The encoder writes 13,
//!   the decoder accepts 13 or 14. An `'S'` after fewer than 13 field bytes restarts the field
//!   (the `n'S'` and `e1S` oddities).
//! - The `T` period words are sent least significant byte first (asr's host order).

mod parse;

use parse::parse_16bit;
pub(crate) use parse::{parse, Parsed, Reject};

use crate::glove::{GloveModel, MAX_SENSORS};

/// The CyberGlove serial link rate (8N1).
pub const BAUD: u32 = 115_200;

/// Largest item this codec encodes or parses; an `encode_*` buffer of this size always fits.
pub const MAX_RECORD: usize = 96;

/// Length of the ASCII time/index field the encoder writes in 16-bit records (`HH:MM:SS:ss:n`).
pub const TIME_FIELD_LEN: usize = 13;

/// Longest time/index field the decoder accepts (the reference's "14-byte" reading).
pub const MAX_TIME_FIELD: usize = 14;

/// Bytes of oddities (`n'S'`, `e1S`, …) the decoder skips before the time field of a 16-bit
/// record.
const MAX_TIME_PREFIX: usize = 6;

/// Most `extra` bytes a format may declare (larger values are clamped).
pub const MAX_EXTRA: usize = 8;

/// Most `'e' <code>` pairs accepted in one poll reply.
pub const MAX_ERROR_CODES: usize = 2;

/// Status byte bit: the glove is plugged into its box.
pub const STATUS_PLUGGED: u8 = 0x01;
/// Status byte bit: the wrist switch is pressed.
pub const STATUS_SWITCH: u8 = 0x02;
/// Status byte bit: the wrist light is on.
pub const STATUS_LIGHT: u8 = 0x04;

/// How records are framed on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RecordFormat {
    /// Sensors per record: 18 or 22 (clamped to 1..=[`MAX_SENSORS`]).
    pub sensors: u8,
    /// A glove status byte follows the sensors (`U` on).
    pub status_byte: bool,
    /// 0, or 2 for the current CyberGlove II Shadow variant with 2 unknown bytes before the
    /// terminator (`S` records only; clamped to [`MAX_EXTRA`]).
    pub extra: u8,
    /// `D` on: a 5-byte timestamp follows the sensors.
    pub timestamp: bool,
    /// CGIII 16-bit USB stream (`1eu`, `1S`) instead of 8-bit records.
    pub sixteen_bit: bool,
}

impl RecordFormat {
    /// The plain 8-bit format of `model`, status byte and timestamp off. Models other than
    /// [`GloveModel::CyberGlove18`] get 22 sensors.
    pub fn cyberglove(model: GloveModel) -> Self {
        RecordFormat {
            sensors: if model == GloveModel::CyberGlove18 {
                18
            } else {
                22
            },
            status_byte: false,
            extra: 0,
            timestamp: false,
            sixteen_bit: false,
        }
    }

    /// The CGIII 16-bit USB stream format of `model`.
    pub fn cyberglove_16bit(model: GloveModel) -> Self {
        RecordFormat {
            sixteen_bit: true,
            ..Self::cyberglove(model)
        }
    }

    /// Sensors per record, clamped to 1..=[`MAX_SENSORS`].
    pub fn n(&self) -> usize {
        usize::from(self.sensors).clamp(1, MAX_SENSORS)
    }

    fn extra_n(&self) -> usize {
        usize::from(self.extra).min(MAX_EXTRA)
    }

    /// Length in bytes of one stream (`S`) record in this format (16-bit: with the 13-byte time
    /// field and no oddities).
    pub fn record_len(&self) -> usize {
        if self.sixteen_bit {
            3 + TIME_FIELD_LEN + 1 + 2 * self.n()
        } else {
            self.poll_len() + self.extra_n()
        }
    }

    /// Length of a poll (`G`) reply without error codes (always 8-bit).
    pub fn poll_len(&self) -> usize {
        1 + self.n() + if self.timestamp { 5 } else { 0 } + usize::from(self.status_byte) + 1
    }

    /// Largest sensor value: 254 for 8-bit records, 4094 for the 16-bit stream.
    pub fn full_scale(&self) -> u16 {
        if self.sixteen_bit {
            4094
        } else {
            254
        }
    }

    /// The glove model with this many sensors, if there is one.
    pub fn model(&self) -> Option<GloveModel> {
        model_for_sensors(self.sensors)
    }
}

/// The CyberGlove model with `n` sensors (18 or 22).
pub fn model_for_sensors(n: u8) -> Option<GloveModel> {
    match n {
        18 => Some(GloveModel::CyberGlove18),
        22 => Some(GloveModel::CyberGlove22),
        _ => None,
    }
}

/// An error code a glove puts into a poll reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum GloveErrorCode {
    /// `'e' 's'`: the glove could not take the sample.
    #[error("sample error ('e' 's')")]
    Sample,
    /// `'e' 'g'`: the glove is not plugged into its box.
    #[error("glove not plugged in ('e' 'g')")]
    NotPlugged,
}

impl GloveErrorCode {
    /// The code byte after `'e'`.
    pub fn byte(self) -> u8 {
        match self {
            GloveErrorCode::Sample => b's',
            GloveErrorCode::NotPlugged => b'g',
        }
    }

    /// The code for the byte after `'e'`, if it is one.
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            b's' => Some(GloveErrorCode::Sample),
            b'g' => Some(GloveErrorCode::NotPlugged),
            _ => None,
        }
    }
}

/// The ASCII time/index field of a 16-bit record, `HH:MM:SS:ss:n` (`ss`: index of the sample in
/// its second, `n`: multiplier index).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct TimeIndex {
    /// Hours, 0..=99.
    pub hours: u8,
    /// Minutes, 0..=99.
    pub minutes: u8,
    /// Seconds, 0..=99.
    pub seconds: u8,
    /// Sample index within the second, 0..=99.
    pub sample: u8,
    /// Multiplier index, 0..=9 (0..=99 in a 14-byte field).
    pub multiplier: u8,
}

impl TimeIndex {
    /// Packs the field into the `timestamp` of a decoded 16-bit record:
    /// `((hours·3600 + minutes·60 + seconds)·100 + sample)·100 + multiplier`.
    pub fn code(&self) -> u32 {
        let secs =
            u32::from(self.hours) * 3600 + u32::from(self.minutes) * 60 + u32::from(self.seconds);
        (secs * 100 + u32::from(self.sample)) * 100 + u32::from(self.multiplier)
    }

    /// Unpacks [`TimeIndex::code`] (fields out of range wrap into range).
    pub fn from_code(code: u32) -> Self {
        let multiplier = (code % 100) as u8;
        let sample = (code / 100 % 100) as u8;
        let secs = code / 10_000;
        TimeIndex {
            hours: (secs / 3600 % 100) as u8,
            minutes: (secs / 60 % 60) as u8,
            seconds: (secs % 60) as u8,
            sample,
            multiplier,
        }
    }

    /// Parses a 13-byte `HH:MM:SS:ss:n` or 14-byte `HH:MM:SS:ss:nn` field.
    pub fn parse(field: &[u8]) -> Option<Self> {
        if !(TIME_FIELD_LEN..=MAX_TIME_FIELD).contains(&field.len()) {
            return None;
        }
        let two = |i: usize| -> Option<u8> {
            let (a, b) = (field[i], field[i + 1]);
            (a.is_ascii_digit() && b.is_ascii_digit()).then(|| (a - b'0') * 10 + (b - b'0'))
        };
        if [2, 5, 8, 11].iter().any(|&i| field[i] != b':') {
            return None;
        }
        let multiplier = if field.len() == TIME_FIELD_LEN {
            let c = field[12];
            c.is_ascii_digit().then(|| c - b'0')?
        } else {
            two(12)?
        };
        Some(TimeIndex {
            hours: two(0)?,
            minutes: two(3)?,
            seconds: two(6)?,
            sample: two(9)?,
            multiplier,
        })
    }

    /// The 13-byte field (each number taken modulo its width).
    pub fn field(&self) -> [u8; TIME_FIELD_LEN] {
        let d = |v: u8| [b'0' + v / 10 % 10, b'0' + v % 10];
        let mut out = [b':'; TIME_FIELD_LEN];
        out[0..2].copy_from_slice(&d(self.hours));
        out[3..5].copy_from_slice(&d(self.minutes));
        out[6..8].copy_from_slice(&d(self.seconds));
        out[9..11].copy_from_slice(&d(self.sample));
        out[12] = b'0' + self.multiplier % 10;
        out
    }
}

/// Writes the 5-byte timestamp of `t` (see the module docs).
fn put_timestamp(t: u32, out: &mut [u8]) {
    let bytes = t.to_le_bytes();
    let mut flags = 0x80u8;
    for (i, &b) in bytes.iter().enumerate() {
        if b == 0 {
            flags |= 1 << i;
            out[1 + i] = 0x01;
        } else {
            out[1 + i] = b;
        }
    }
    out[0] = flags;
}

/// Reads a 5-byte timestamp.
fn get_timestamp(b: &[u8]) -> u32 {
    let mut v = [0u8; 4];
    for (i, x) in v.iter_mut().enumerate() {
        if b[0] & (1 << i) == 0 {
            *x = b[1 + i];
        }
    }
    u32::from_le_bytes(v)
}

/// Device side, for the synth and emulator: encodes one stream (`b'S'`) or poll (`b'G'`) record
/// for `values` (raw order of the model) into `out` and returns its length.
///
/// 8-bit values are clamped to 1..=254 (0 is never valid), 16-bit ones to 1..=4094; missing
/// values encode as 1, values past `format.sensors` are ignored. `status` is written when the
/// format has a status byte, `timestamp` (default 0) when it has a timestamp; in a 16-bit record
/// `timestamp` is a [`TimeIndex::code`] for the time field. Poll replies are always 8-bit.
/// Returns 0, writing nothing useful, for any other `kind`, or when `out` is too short
/// ([`MAX_RECORD`] always fits).
pub fn encode_record(
    format: &RecordFormat,
    kind: u8,
    values: &[u16],
    status: u8,
    timestamp: Option<u32>,
    out: &mut [u8],
) -> usize {
    match kind {
        b'S' if format.sixteen_bit => encode_16bit(format, values, timestamp, out),
        b'S' | b'G' => encode_8bit(format, kind, Some(values), status, timestamp, &[], out),
        _ => 0,
    }
}

/// Device side: encodes a poll reply carrying error codes. With `values` it is the full form
/// (`'G'`, sensors, optional timestamp and status byte, codes, `0x00`); without, the short
/// form (`'G'`, codes, `0x00`). Returns the length, or 0 when `errors` is empty or longer than
/// [`MAX_ERROR_CODES`], or `out` is too short.
pub fn encode_poll_error(
    format: &RecordFormat,
    values: Option<&[u16]>,
    status: u8,
    timestamp: Option<u32>,
    errors: &[GloveErrorCode],
    out: &mut [u8],
) -> usize {
    if errors.is_empty() || errors.len() > MAX_ERROR_CODES {
        return 0;
    }
    encode_8bit(format, b'G', values, status, timestamp, errors, out)
}

fn encode_8bit(
    f: &RecordFormat,
    kind: u8,
    values: Option<&[u16]>,
    status: u8,
    timestamp: Option<u32>,
    errors: &[GloveErrorCode],
    out: &mut [u8],
) -> usize {
    let body = match values {
        Some(_) => f.poll_len() - 1 + if kind == b'S' { f.extra_n() } else { 0 },
        None => 1,
    };
    let len = body + 2 * errors.len() + 1;
    if out.len() < len {
        return 0;
    }
    out[0] = kind;
    let mut p = 1;
    if let Some(values) = values {
        for i in 0..f.n() {
            out[p] = values.get(i).map_or(1, |&v| v.clamp(1, 254) as u8);
            p += 1;
        }
        if f.timestamp {
            put_timestamp(timestamp.unwrap_or(0), &mut out[p..p + 5]);
            p += 5;
        }
        if f.status_byte {
            out[p] = status;
            p += 1;
        }
        if kind == b'S' {
            out[p..p + f.extra_n()].fill(0x01);
            p += f.extra_n();
        }
    }
    for e in errors {
        out[p] = b'e';
        out[p + 1] = e.byte();
        p += 2;
    }
    out[p] = 0;
    p + 1
}

fn encode_16bit(f: &RecordFormat, values: &[u16], timestamp: Option<u32>, out: &mut [u8]) -> usize {
    let len = f.record_len();
    if out.len() < len {
        return 0;
    }
    out[..3].copy_from_slice(&[0x0D, 0x0A, 0x00]);
    let field = TimeIndex::from_code(timestamp.unwrap_or(0)).field();
    out[3..3 + TIME_FIELD_LEN].copy_from_slice(&field);
    let mut p = 3 + TIME_FIELD_LEN;
    out[p] = b'S';
    p += 1;
    for i in 0..f.n() {
        let v = values.get(i).map_or(1, |&v| v.clamp(1, 4094));
        out[p..p + 2].copy_from_slice(&v.to_be_bytes());
        p += 2;
    }
    p
}

/// Device side: a query reply `'?' cmd value… 0x00`; returns its length (0 if `out` is short).
pub fn encode_query_reply(cmd: u8, value: &[u8], out: &mut [u8]) -> usize {
    let len = 2 + value.len() + 1;
    if out.len() < len {
        return 0;
    }
    out[0] = b'?';
    out[1] = cmd;
    out[2..2 + value.len()].copy_from_slice(value);
    out[len - 1] = 0;
    len
}

/// Device side: the echo of a set command, `cmd 0x00`; returns 2 (0 if `out` is short).
pub fn encode_echo(cmd: u8, out: &mut [u8]) -> usize {
    if out.len() < 2 {
        return 0;
    }
    out[0] = cmd;
    out[1] = 0;
    2
}

/// Device side: the reply to internal command `'^' c`, `'^' c CR LF 0x00`; returns 5 (0 if
/// `out` is short).
pub fn encode_internal_reply(c: u8, out: &mut [u8]) -> usize {
    if out.len() < 5 {
        return 0;
    }
    out[..5].copy_from_slice(&[b'^', c, b'\r', b'\n', 0]);
    5
}

/// Set commands whose echo (`cmd 0x00`) the decoder recognises.
pub(crate) fn is_echo_cmd(c: u8) -> bool {
    matches!(
        c,
        b'A' | b'B' | b'D' | b'F' | b'J' | b'L' | b'M' | b'N' | b'P' | b'Q' | b'T' | b'U' | b'W'
    )
}

/// Value length of the reply to query `'?' cmd`; `None` for queries this codec does not know.
/// `?V` is variable (2 to 4 bytes) and reported as 2.
pub fn query_value_len(cmd: u8) -> Option<usize> {
    match cmd {
        b'S' | b'U' | b'D' | b'N' | b'B' | b'F' | b'J' | b'L' | b'Q' | b'W' | b'G' => Some(1),
        b'K' | b'M' | b'P' => Some(3),
        b'T' => Some(4),
        b'A' => Some(6),
        b'V' => Some(2),
        _ => None,
    }
}

/// Guesses the record format of a stream from raw bytes: two consecutive records of the same
/// shape. Recognises the 16-bit stream (22 or 18 sensors) and the 8-bit `S`/`G` variants of
/// `docs/cyberglove.md` ("Variants seen in the sources") without timestamp: 20/24 bytes (plain), 21/25 (status byte) and, for
/// `S`, 23/27 (status byte and 2 extra bytes). Pure.
pub fn detect_format(bytes: &[u8]) -> Option<RecordFormat> {
    let mut values = [0u16; MAX_SENSORS];
    for sensors in [22u8, 18] {
        let f = RecordFormat {
            sensors,
            status_byte: false,
            extra: 0,
            timestamp: false,
            sixteen_bit: true,
        };
        for i in 0..bytes.len() {
            if bytes[i] != 0x0D {
                continue;
            }
            if let Parsed::Record { len, .. } = parse_16bit(&bytes[i..], &f, &mut values) {
                if let Some(rest) = bytes.get(i + len..) {
                    if matches!(parse_16bit(rest, &f, &mut values), Parsed::Record { .. }) {
                        return Some(f);
                    }
                }
            }
        }
    }
    for i in 0..bytes.len() {
        let kind = bytes[i];
        if kind != b'S' && kind != b'G' {
            continue;
        }
        let Some(z) = bytes[i + 1..].iter().position(|&b| b == 0) else {
            break;
        };
        let len = z + 2;
        let next = i + len;
        if bytes.get(next) != Some(&kind) {
            continue;
        }
        let Some(z2) = bytes[next + 1..].iter().position(|&b| b == 0) else {
            continue;
        };
        if z2 + 2 != len {
            continue;
        }
        if let Some(f) = format_for_len(kind, len) {
            return Some(f);
        }
    }
    None
}

fn format_for_len(kind: u8, len: usize) -> Option<RecordFormat> {
    let (sensors, status_byte, extra) = match (kind, len) {
        (_, 20) => (18, false, 0),
        (_, 24) => (22, false, 0),
        (_, 21) => (18, true, 0),
        (_, 25) => (22, true, 0),
        (b'S', 23) => (18, true, 2),
        (b'S', 27) => (22, true, 2),
        _ => return None,
    };
    Some(RecordFormat {
        sensors,
        status_byte,
        extra,
        timestamp: false,
        sixteen_bit: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamp_flags_mark_zero_bytes() {
        let mut b = [0u8; 5];
        put_timestamp(0x0001_2C00, &mut b);
        assert_eq!(b, [0x89, 0x01, 0x2C, 0x01, 0x01]);
        assert_eq!(get_timestamp(&b), 0x0001_2C00);
    }

    #[test]
    fn time_index_round_trips() {
        let t = TimeIndex {
            hours: 12,
            minutes: 34,
            seconds: 56,
            sample: 7,
            multiplier: 0,
        };
        assert_eq!(&t.field(), b"12:34:56:07:0");
        assert_eq!(TimeIndex::parse(&t.field()), Some(t));
        assert_eq!(TimeIndex::from_code(t.code()), t);
        assert_eq!(
            TimeIndex::parse(b"12:34:56:07:12").map(|t| t.multiplier),
            Some(12)
        );
        assert_eq!(TimeIndex::parse(b"12:34:56:07-0"), None);
    }

    #[test]
    fn record_lengths() {
        let f = RecordFormat::cyberglove(GloveModel::CyberGlove18);
        assert_eq!(f.record_len(), 20);
        let mut f = RecordFormat::cyberglove(GloveModel::CyberGlove22);
        assert_eq!(f.record_len(), 24);
        f.status_byte = true;
        assert_eq!(f.record_len(), 25);
        f.extra = 2;
        assert_eq!(f.record_len(), 27);
        assert_eq!(f.poll_len(), 25);
        assert_eq!(
            RecordFormat::cyberglove_16bit(GloveModel::CyberGlove22).record_len(),
            61
        );
    }
}
