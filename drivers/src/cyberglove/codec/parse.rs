//! The pure single-item parser the streaming decoder is built on: records, poll errors and replies at the start of a buffer.

use super::{
    get_timestamp, is_echo_cmd, query_value_len, GloveErrorCode, RecordFormat, TimeIndex,
    MAX_ERROR_CODES, MAX_TIME_FIELD, MAX_TIME_PREFIX, TIME_FIELD_LEN,
};
use crate::glove::MAX_SENSORS;

/// Why a candidate record or reply was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Reject {
    /// A sensor value was 0.
    ZeroSensor,
    /// The byte where the terminator belongs was not 0 (or not a valid error code).
    Terminator,
    /// A 16-bit value above 0x0FFF.
    Range,
    /// A 16-bit record's `0D 0A 00` sync or time field was wrong.
    Header,
    /// A query or internal reply of an unknown shape.
    Reply,
    /// A 16-bit record starts inside it.
    Overlap,
}

/// Error codes of one poll reply.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Codes {
    pub(crate) codes: [Option<GloveErrorCode>; MAX_ERROR_CODES],
}

impl Codes {
    fn len(&self) -> usize {
        self.codes.iter().flatten().count()
    }
    fn push(&mut self, c: GloveErrorCode) -> bool {
        match self.codes.iter_mut().find(|x| x.is_none()) {
            Some(slot) => {
                *slot = Some(c);
                true
            }
            None => false,
        }
    }
}

/// What starts at the beginning of a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Parsed {
    /// The first byte cannot start anything.
    NotStart,
    /// Could still become an item; more bytes needed to decide.
    NeedMore,
    /// A plausible start that turned out wrong.
    Reject(Reject),
    /// A record; its values are in the `values` argument.
    Record {
        len: usize,
        status: Option<u8>,
        timestamp: Option<u32>,
        /// Start and length of a 16-bit time field.
        time: Option<(usize, usize)>,
        /// Early `'S'`s that restarted a 16-bit time field.
        restarts: u32,
    },
    /// A poll reply with error codes.
    Errors { len: usize, codes: Codes },
    /// A reply or echo; `value` is a range of the buffer.
    Reply {
        len: usize,
        cmd: u8,
        value: (usize, usize),
    },
}

/// Parses whatever starts at `buf[0]` in format `f`. Pure; never panics; reads at most
/// [`MAX_RECORD`](super::MAX_RECORD) bytes.
pub(crate) fn parse(buf: &[u8], f: &RecordFormat, values: &mut [u16; MAX_SENSORS]) -> Parsed {
    let Some(&b0) = buf.first() else {
        return Parsed::NeedMore;
    };
    let p = parse_any(buf, f, values);
    if !f.sixteen_bit || b0 == 0x0D {
        return p;
    }
    // In the 16-bit stream a reply or 8-bit record made of noise can end in the `0D 0A 00` of
    // a real record (`'^' c` + `CR LF 0` is an internal reply): the record wins.
    let len = match p {
        Parsed::Record { len, .. } | Parsed::Errors { len, .. } | Parsed::Reply { len, .. } => len,
        _ => return p,
    };
    let mut scratch = [0u16; MAX_SENSORS];
    for j in 1..len {
        if buf[j] == 0x0D {
            match parse_16bit(&buf[j..], f, &mut scratch) {
                Parsed::Record { .. } => return Parsed::Reject(Reject::Overlap),
                Parsed::NeedMore => return Parsed::NeedMore,
                _ => {}
            }
        }
    }
    p
}

fn parse_any(buf: &[u8], f: &RecordFormat, values: &mut [u16; MAX_SENSORS]) -> Parsed {
    match buf[0] {
        b'S' if !f.sixteen_bit => parse_8bit(buf, f, values),
        b'G' => match parse_8bit(buf, f, values) {
            Parsed::Reject(r) => match parse_short_error(buf) {
                Parsed::Reject(_) => Parsed::Reject(r),
                p => p,
            },
            p => p,
        },
        0x0D if f.sixteen_bit => parse_16bit(buf, f, values),
        b'?' => parse_query(buf),
        b'^' => parse_internal(buf),
        c if is_echo_cmd(c) => match buf.get(1) {
            None => Parsed::NeedMore,
            Some(0) => Parsed::Reply {
                len: 2,
                cmd: c,
                value: (1, 1),
            },
            Some(_) => Parsed::NotStart,
        },
        _ => Parsed::NotStart,
    }
}

fn parse_8bit(buf: &[u8], f: &RecordFormat, values: &mut [u16; MAX_SENSORS]) -> Parsed {
    let kind = buf[0];
    let n = f.n();
    for (i, v) in values[..n].iter_mut().enumerate() {
        match buf.get(1 + i) {
            None => return Parsed::NeedMore,
            Some(0) => return Parsed::Reject(Reject::ZeroSensor),
            Some(&b) => *v = u16::from(b),
        }
    }
    let mut p = 1 + n;
    let timestamp = if f.timestamp {
        let Some(ts) = buf.get(p..p + 5) else {
            return Parsed::NeedMore;
        };
        p += 5;
        Some(get_timestamp(ts))
    } else {
        None
    };
    let status = if f.status_byte {
        let Some(&s) = buf.get(p) else {
            return Parsed::NeedMore;
        };
        p += 1;
        Some(s)
    } else {
        None
    };
    if kind == b'S' {
        p += f.extra_n();
    }
    let mut codes = Codes::default();
    loop {
        match buf.get(p) {
            None => return Parsed::NeedMore,
            Some(0) => break,
            Some(b'e') if kind == b'G' && codes.len() < MAX_ERROR_CODES => {
                let Some(&c) = buf.get(p + 1) else {
                    return Parsed::NeedMore;
                };
                match GloveErrorCode::from_byte(c) {
                    Some(code) => {
                        codes.push(code);
                        p += 2;
                    }
                    None => return Parsed::Reject(Reject::Terminator),
                }
            }
            Some(_) => return Parsed::Reject(Reject::Terminator),
        }
    }
    let len = p + 1;
    if codes.len() > 0 {
        Parsed::Errors { len, codes }
    } else {
        Parsed::Record {
            len,
            status,
            timestamp,
            time: None,
            restarts: 0,
        }
    }
}

/// `'G'` followed by error codes only.
fn parse_short_error(buf: &[u8]) -> Parsed {
    let mut codes = Codes::default();
    let mut p = 1;
    loop {
        match buf.get(p) {
            None => return Parsed::NeedMore,
            Some(0) if codes.len() > 0 => return Parsed::Errors { len: p + 1, codes },
            Some(b'e') if codes.len() < MAX_ERROR_CODES => {
                let Some(&c) = buf.get(p + 1) else {
                    return Parsed::NeedMore;
                };
                match GloveErrorCode::from_byte(c) {
                    Some(code) => {
                        codes.push(code);
                        p += 2;
                    }
                    None => return Parsed::Reject(Reject::Terminator),
                }
            }
            Some(_) => return Parsed::Reject(Reject::Terminator),
        }
    }
}

pub(super) fn parse_16bit(buf: &[u8], f: &RecordFormat, values: &mut [u16; MAX_SENSORS]) -> Parsed {
    for (i, want) in [0x0Du8, 0x0A, 0x00].into_iter().enumerate() {
        match buf.get(i) {
            None => return Parsed::NeedMore,
            Some(&b) if b != want => return Parsed::Reject(Reject::Header),
            Some(_) => {}
        }
    }
    let mut p = 3;
    let mut count = 0usize;
    let mut restarts = 0u32;
    let field = loop {
        if p - 3 > MAX_TIME_PREFIX + MAX_TIME_FIELD {
            return Parsed::Reject(Reject::Header);
        }
        let Some(&b) = buf.get(p) else {
            return Parsed::NeedMore;
        };
        p += 1;
        if b == b'S' {
            if count >= TIME_FIELD_LEN {
                break (p - 1 - count, count);
            }
            // `n'S'`, `e1S`: an early 'S' restarts the field.
            count = 0;
            restarts += 1;
            continue;
        }
        if count == MAX_TIME_FIELD || !(0x20..=0x7E).contains(&b) {
            return Parsed::Reject(Reject::Header);
        }
        count += 1;
    };
    for v in values[..f.n()].iter_mut() {
        let Some(&hi) = buf.get(p) else {
            return Parsed::NeedMore;
        };
        if hi > 0x0F {
            return Parsed::Reject(Reject::Range);
        }
        let Some(&lo) = buf.get(p + 1) else {
            return Parsed::NeedMore;
        };
        *v = u16::from_be_bytes([hi, lo]);
        if *v == 0 {
            return Parsed::Reject(Reject::ZeroSensor);
        }
        p += 2;
    }
    let timestamp = buf
        .get(field.0..field.0 + field.1)
        .and_then(TimeIndex::parse)
        .map(|t| t.code());
    Parsed::Record {
        len: p,
        status: None,
        timestamp,
        time: Some(field),
        restarts,
    }
}

fn parse_query(buf: &[u8]) -> Parsed {
    let Some(&cmd) = buf.get(1) else {
        return Parsed::NeedMore;
    };
    let Some(vlen) = query_value_len(cmd) else {
        return Parsed::Reject(Reject::Reply);
    };
    if cmd == b'V' {
        // Two version bytes, then up to two more until a 0 (asr's reading).
        if buf.len() < 5 {
            return Parsed::NeedMore;
        }
        let mut end = 4;
        while end < 6 && buf[end] != 0 {
            end += 1;
            if buf.len() <= end {
                return Parsed::NeedMore;
            }
        }
        if buf[end] != 0 {
            return Parsed::Reject(Reject::Reply);
        }
        return Parsed::Reply {
            len: end + 1,
            cmd,
            value: (2, end),
        };
    }
    let end = 2 + vlen;
    match buf.get(end) {
        None => Parsed::NeedMore,
        Some(0) => Parsed::Reply {
            len: end + 1,
            cmd,
            value: (2, end),
        },
        Some(_) => Parsed::Reject(Reject::Reply),
    }
}

fn parse_internal(buf: &[u8]) -> Parsed {
    const TAIL: [u8; 3] = [b'\r', b'\n', 0];
    match buf.get(1) {
        None => return Parsed::NeedMore,
        Some(c) if !c.is_ascii_alphabetic() => return Parsed::Reject(Reject::Reply),
        Some(_) => {}
    }
    for (i, want) in TAIL.into_iter().enumerate() {
        match buf.get(2 + i) {
            None => return Parsed::NeedMore,
            Some(&b) if b != want => return Parsed::Reject(Reject::Reply),
            Some(_) => {}
        }
    }
    Parsed::Reply {
        len: 5,
        cmd: b'^',
        value: (1, 2),
    }
}
