//! Streaming EXO-1 decoder: splits arbitrary byte chunks at `0x00`, decodes each frame, resynchronises after garbage, counts everything.

use super::codec::{decode_frame_in_place, DecodeError, MAX_ENCODED};
use super::messages::Message;

/// Counters kept by [`StreamDecoder`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames decoded successfully.
    pub frames: u64,
    /// Frames rejected (sum of the counters below).
    pub errors: u64,
    /// CRC mismatches.
    pub crc: u64,
    /// Invalid COBS encodings.
    pub cobs: u64,
    /// Frames longer than the protocol allows.
    pub too_long: u64,
    /// Frames shorter than type + crc.
    pub too_short: u64,
    /// Unknown type bytes.
    pub unknown: u64,
    /// Payloads of the wrong length.
    pub bad_length: u64,
    /// Fields with values the protocol does not allow.
    pub invalid: u64,
    /// Bytes pushed.
    pub bytes: u64,
    /// Bytes thrown away (rejected frames and their delimiters).
    pub discarded_bytes: u64,
}

impl DecodeStats {
    fn count(&mut self, e: DecodeError) {
        self.errors += 1;
        match e {
            DecodeError::Cobs => self.cobs += 1,
            DecodeError::TooLong => self.too_long += 1,
            DecodeError::TooShort => self.too_short += 1,
            DecodeError::Crc => self.crc += 1,
            DecodeError::UnknownType(_) => self.unknown += 1,
            DecodeError::BadLength { .. } => self.bad_length += 1,
            DecodeError::Invalid { .. } => self.invalid += 1,
        }
    }
}

/// Streaming decoder over a fixed internal buffer.
///
/// Push arbitrary chunks; the callback runs once per complete frame, with the message or the
/// reason it was rejected. It resynchronises at the next `0x00` after garbage or an over-long
/// frame. Empty frames (consecutive `0x00`) are skipped silently. The output does not depend on
/// how the input is chunked. **Invariant:** no allocation, no panics, no I/O.
pub struct StreamDecoder {
    buf: [u8; MAX_ENCODED],
    len: usize,
    /// The current frame overflowed `buf`; discard until the next `0x00`.
    overflow: bool,
    stats: DecodeStats,
}

impl Default for StreamDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for StreamDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamDecoder")
            .field("pending", &self.len)
            .field("overflow", &self.overflow)
            .field("stats", &self.stats)
            .finish()
    }
}

impl StreamDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_ENCODED],
            len: 0,
            overflow: false,
            stats: DecodeStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &DecodeStats {
        &self.stats
    }

    /// Bytes of an unfinished frame held in the buffer.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops any unfinished frame (for example after the transport was reopened). Keeps the stats.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Feeds `bytes`; calls `f` once per complete frame.
    pub fn push(&mut self, bytes: &[u8], mut f: impl FnMut(Result<Message<'_>, DecodeError>)) {
        self.stats.bytes += bytes.len() as u64;
        let mut rest = bytes;
        while !rest.is_empty() {
            match rest.iter().position(|&b| b == 0) {
                Some(i) => {
                    self.append(&rest[..i]);
                    self.finish(&mut f);
                    rest = &rest[i + 1..];
                }
                None => {
                    self.append(rest);
                    break;
                }
            }
        }
    }

    fn append(&mut self, part: &[u8]) {
        if self.overflow {
            self.stats.discarded_bytes += part.len() as u64;
        } else if let Some(dst) = self.buf.get_mut(self.len..self.len + part.len()) {
            dst.copy_from_slice(part);
            self.len += part.len();
        } else {
            self.stats.discarded_bytes += (self.len + part.len()) as u64;
            self.len = 0;
            self.overflow = true;
        }
    }

    fn finish(&mut self, f: &mut impl FnMut(Result<Message<'_>, DecodeError>)) {
        let len = std::mem::take(&mut self.len);
        if std::mem::take(&mut self.overflow) {
            self.stats.discarded_bytes += 1;
            self.stats.count(DecodeError::TooLong);
            f(Err(DecodeError::TooLong));
            return;
        }
        if len == 0 {
            return;
        }
        let frame = &mut self.buf[..len];
        match decode_frame_in_place(frame) {
            Ok(m) => {
                self.stats.frames += 1;
                f(Ok(m));
            }
            Err(e) => {
                self.stats.discarded_bytes += len as u64 + 1;
                self.stats.count(e);
                f(Err(e));
            }
        }
    }
}
