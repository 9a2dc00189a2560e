//! Incremental line splitter for an OpenGloves serial stream: push arbitrary chunks, get every complete line parsed; bounded buffer, resynchronises at the next `\n`.

use super::codec::{parse_line, Frame, LineError};

/// Longest line the decoder holds, `\n` excluded. The firmware's own buffers are 75–100 bytes;
/// a line with every key of the grammar (20 joints, info packet) stays below 320.
pub const MAX_LINE: usize = 512;

/// Counters kept by [`LineDecoder`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LineStats {
    /// Bytes pushed.
    pub bytes: u64,
    /// Lines terminated by `\n` (good and bad).
    pub lines: u64,
    /// Lines parsed successfully.
    pub frames: u64,
    /// Lines rejected (sum of the counters below).
    pub errors: u64,
    /// Empty lines.
    pub empty: u64,
    /// Lines with no known field.
    pub no_field: u64,
    /// Lines with a byte outside the grammar, an unclosed key, a missing value or a repeated key.
    pub malformed: u64,
    /// Lines longer than [`MAX_LINE`].
    pub too_long: u64,
    /// Unknown keys skipped in good lines.
    pub unknown_keys: u64,
    /// Values clamped to the full scale in good lines.
    pub clamped: u64,
    /// Bytes of rejected lines, terminators included.
    pub discarded_bytes: u64,
}

impl LineStats {
    fn count(&mut self, e: LineError, len: usize) {
        self.errors += 1;
        self.discarded_bytes += len as u64;
        match e {
            LineError::Empty => self.empty += 1,
            LineError::NoField => self.no_field += 1,
            LineError::TooLong => self.too_long += 1,
            LineError::UnexpectedByte { .. }
            | LineError::UnterminatedKey { .. }
            | LineError::MissingValue { .. }
            | LineError::Duplicate { .. } => self.malformed += 1,
        }
    }
}

/// Splits a byte stream at `\n` and parses each line with [`parse_line`].
///
/// Push arbitrary chunks; the callback runs once per `\n`, with the frame or the reason the line
/// was rejected. A `\r` before the `\n` is ignored. A line longer than [`MAX_LINE`] is dropped
/// as [`LineError::TooLong`] when its `\n` arrives, and decoding resumes with the next line. The
/// output does not depend on how the input is chunked. **Invariant:** no allocation, no panics,
/// no I/O.
pub struct LineDecoder {
    max: u16,
    buf: [u8; MAX_LINE],
    len: usize,
    /// Bytes of the current line seen so far, including any dropped by an overflow.
    line_bytes: usize,
    /// The current line overflowed `buf`; discard until the next `\n`.
    overflow: bool,
    frame: Frame,
    stats: LineStats,
}

impl std::fmt::Debug for LineDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LineDecoder")
            .field("max", &self.max)
            .field("pending", &self.line_bytes)
            .field("overflow", &self.overflow)
            .field("stats", &self.stats)
            .finish()
    }
}

impl LineDecoder {
    /// An empty decoder for a glove whose full scale is `max` (1023 AVR, 4095 ESP32).
    pub fn new(max: u16) -> Self {
        Self {
            max,
            buf: [0; MAX_LINE],
            len: 0,
            line_bytes: 0,
            overflow: false,
            frame: Frame::default(),
            stats: LineStats::default(),
        }
    }

    /// The full scale values are clamped to.
    pub fn max(&self) -> u16 {
        self.max
    }

    /// The counters so far.
    pub fn stats(&self) -> &LineStats {
        &self.stats
    }

    /// Bytes of an unfinished line seen so far.
    pub fn pending(&self) -> usize {
        self.line_bytes
    }

    /// Drops any unfinished line (for example after the transport was reopened). Keeps the stats.
    pub fn reset(&mut self) {
        self.len = 0;
        self.line_bytes = 0;
        self.overflow = false;
    }

    /// Feeds `bytes`; calls `out` once per complete line.
    pub fn push(&mut self, bytes: &[u8], out: &mut dyn FnMut(Result<&Frame, LineError>)) {
        self.push_with_len(bytes, &mut |r, _| out(r));
    }

    /// Like [`push`](Self::push), and also hands out the line's length on the wire (`\r` and
    /// `\n` included), for garbage accounting.
    pub fn push_with_len(
        &mut self,
        bytes: &[u8],
        out: &mut dyn FnMut(Result<&Frame, LineError>, usize),
    ) {
        self.stats.bytes += bytes.len() as u64;
        let mut rest = bytes;
        while !rest.is_empty() {
            match rest.iter().position(|&b| b == b'\n') {
                Some(i) => {
                    self.append(&rest[..i]);
                    self.finish(out);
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
        self.line_bytes += part.len();
        if self.overflow {
            return;
        }
        match self.buf.get_mut(self.len..self.len + part.len()) {
            Some(dst) => {
                dst.copy_from_slice(part);
                self.len += part.len();
            }
            None => {
                self.len = 0;
                self.overflow = true;
            }
        }
    }

    fn finish(&mut self, out: &mut dyn FnMut(Result<&Frame, LineError>, usize)) {
        let len = std::mem::take(&mut self.len);
        let wire = std::mem::take(&mut self.line_bytes) + 1;
        self.stats.lines += 1;
        let result = if std::mem::take(&mut self.overflow) {
            Err(LineError::TooLong)
        } else {
            parse_line(&self.buf[..len], self.max, &mut self.frame)
        };
        match result {
            Ok(()) => {
                self.stats.frames += 1;
                self.stats.unknown_keys += u64::from(self.frame.unknown_keys);
                self.stats.clamped += u64::from(self.frame.clamped);
                out(Ok(&self.frame), wire);
            }
            Err(e) => {
                self.stats.count(e, wire);
                out(Err(e), wire);
            }
        }
    }
}
