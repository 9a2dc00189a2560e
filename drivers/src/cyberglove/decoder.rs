//! Streaming CyberGlove decoder: pure and allocation-free; takes arbitrary byte chunks, hands out records, replies and error codes, resynchronises after garbage and counts everything.

use super::codec::{parse, GloveErrorCode, Parsed, RecordFormat, Reject, MAX_TIME_FIELD};
use crate::glove::MAX_SENSORS;

/// Counters of the decoder, and of the driver that owns one ([`super::CyberGloveDriver`]
/// copies its decoder's counters into its own).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CyberStats {
    /// Bytes pushed into the decoder.
    pub bytes: u64,
    /// Valid records decoded (stream and poll).
    pub records: u64,
    /// Command echoes, query and internal replies decoded.
    pub replies: u64,
    /// Error codes (`'e' 's'`, `'e' 'g'`) decoded; their replies yield no record.
    pub error_codes: u64,
    /// `'e' 's'` codes.
    pub sample_errors: u64,
    /// `'e' 'g'` codes.
    pub not_plugged: u64,
    /// Bytes that formed no valid item.
    pub garbage_bytes: u64,
    /// Plausible starts (`'S'`, `'G'`, `0x0D`, `'?'`, `'^'`) that did not form an item (sum of
    /// the next six counters).
    pub rejected: u64,
    /// Rejected because a sensor value was 0.
    pub zero_sensor: u64,
    /// Rejected because the terminator (or an error code) was wrong.
    pub bad_terminator: u64,
    /// Rejected because a 16-bit value exceeded 0x0FFF.
    pub out_of_range: u64,
    /// Rejected because a 16-bit record's sync or time field was wrong.
    pub bad_header: u64,
    /// Rejected replies of an unknown shape.
    pub bad_reply: u64,
    /// Rejected because a valid 16-bit record starts inside (noise plus a record's `0D 0A 00`
    /// that would read as an internal reply or an 8-bit record).
    pub overlapped: u64,
    /// Early `'S'`s that restarted the time field of an accepted 16-bit record (`n'S'`, `e1S`).
    pub time_restarts: u64,
    /// Driver: transport reads that returned data.
    pub reads: u64,
    /// Driver: samples decoded (handed out or skipped).
    pub samples: u64,
    /// Driver: samples not handed out because a newer one arrived in the same poll (live).
    pub skipped: u64,
    /// Driver: records that arrived during a live handshake (the tail of an old stream).
    pub stale_records: u64,
    /// Driver: handshakes the glove answered completely.
    pub handshakes: u64,
    /// Driver: handshakes that timed out and fell back (configured model, or the format seen
    /// in the records).
    pub handshake_fallbacks: u64,
    /// Driver: gloves identified from their records (replay, or a fallback that saw records).
    pub identified_from_records: u64,
    /// Driver: record format switched after the stream stopped decoding.
    pub format_changes: u64,
    /// Driver: query replies it could not use (a sensor count other than 18 or 22, …).
    pub bad_answers: u64,
    /// Driver: commands written (stop, queries, set commands, start).
    pub commands_sent: u64,
    /// Driver: `G` polls written.
    pub polls_sent: u64,
    /// Driver: start commands sent again because a live stream went silent.
    pub stream_restarts: u64,
}

impl CyberStats {
    /// Copies the decoder counters of `d` into `self`, keeping the driver counters.
    pub(crate) fn take_decoder(&mut self, d: &CyberStats) {
        self.bytes = d.bytes;
        self.records = d.records;
        self.replies = d.replies;
        self.error_codes = d.error_codes;
        self.sample_errors = d.sample_errors;
        self.not_plugged = d.not_plugged;
        self.garbage_bytes = d.garbage_bytes;
        self.rejected = d.rejected;
        self.zero_sensor = d.zero_sensor;
        self.bad_terminator = d.bad_terminator;
        self.out_of_range = d.out_of_range;
        self.bad_header = d.bad_header;
        self.bad_reply = d.bad_reply;
        self.overlapped = d.overlapped;
        self.time_restarts = d.time_restarts;
    }

    fn reject(&mut self, r: Reject) {
        self.rejected += 1;
        match r {
            Reject::ZeroSensor => self.zero_sensor += 1,
            Reject::Terminator => self.bad_terminator += 1,
            Reject::Range => self.out_of_range += 1,
            Reject::Header => self.bad_header += 1,
            Reject::Reply => self.bad_reply += 1,
            Reject::Overlap => self.overlapped += 1,
        }
    }
}

/// One thing the decoder found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CyberItem<'a> {
    /// A valid stream (`S`) or poll (`G`) record.
    Record {
        /// Sensor values in the model's raw order: 1..=254 (8-bit) or 1..=4095 (16-bit).
        values: &'a [u16],
        /// The glove status byte, when the format has one.
        status: Option<u8>,
        /// The 5-byte timestamp (`D` on); for a 16-bit record the [`super::TimeIndex::code`] of
        /// its time field, when that parses.
        timestamp: Option<u32>,
    },
    /// A command echo (`cmd 0x00`, `value` empty), a query reply (`'?' cmd value… 0x00`, `value`
    /// non-empty) or an internal reply (`'^' c CR LF 0x00`: `cmd` is `b'^'`, `value` is `[c]`).
    Reply {
        /// The command letter.
        cmd: u8,
        /// The value bytes.
        value: &'a [u8],
    },
    /// An error code of a poll reply (the reply yields no record).
    Error(GloveErrorCode),
    /// This many bytes formed no valid item (reported before the next item and at the end of
    /// every push; the grouping depends on the chunking, the total does not).
    Garbage(usize),
}

/// Decoder buffer: holds at most one undecided item (every item fits in `MAX_RECORD` < CAP).
const CAP: usize = 256;

/// Pure incremental decoder: push any byte slice, get every complete valid record through the
/// callback.
///
/// An item is decided only once its bytes are in, so the items (but for the grouping of
/// [`CyberItem::Garbage`]) do not depend on how the input is chunked. A rejected start (a record
/// whose sensor byte is 0, whose terminator is wrong, …) is counted and scanning resumes at the
/// byte after it. **Invariant:** no allocation, no panics, no I/O.
pub struct CyberDecoder {
    format: RecordFormat,
    buf: [u8; CAP],
    len: usize,
    values: [u16; MAX_SENSORS],
    time: [u8; MAX_TIME_FIELD],
    time_len: usize,
    garbage: usize,
    stats: CyberStats,
}

impl std::fmt::Debug for CyberDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CyberDecoder")
            .field("format", &self.format)
            .field("pending", &self.len)
            .field("stats", &self.stats)
            .finish()
    }
}

impl CyberDecoder {
    /// A decoder for records in `format`.
    pub fn new(format: RecordFormat) -> Self {
        CyberDecoder {
            format,
            buf: [0; CAP],
            len: 0,
            values: [0; MAX_SENSORS],
            time: [0; MAX_TIME_FIELD],
            time_len: 0,
            garbage: 0,
            stats: CyberStats::default(),
        }
    }

    /// Switches to `f`; bytes of an undecided item are kept and decided in the new format.
    pub fn set_format(&mut self, f: RecordFormat) {
        self.format = f;
    }

    /// The current format.
    pub fn format(&self) -> RecordFormat {
        self.format
    }

    /// The counters so far (the driver counters stay 0).
    pub fn stats(&self) -> &CyberStats {
        &self.stats
    }

    /// Bytes of an undecided item held in the buffer.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops any undecided item (after reopening the transport, say). Keeps the stats.
    pub fn reset(&mut self) {
        self.len = 0;
        self.garbage = 0;
    }

    /// The ASCII time/index field of the last 16-bit record (empty before the first).
    pub fn time_field(&self) -> &[u8] {
        &self.time[..self.time_len]
    }

    /// Feeds `bytes`; calls `out` for every item completed by them.
    pub fn push(&mut self, bytes: &[u8], out: &mut dyn FnMut(CyberItem<'_>)) {
        self.stats.bytes += bytes.len() as u64;
        let mut rest = bytes;
        loop {
            let take = (CAP - self.len).min(rest.len());
            self.buf[self.len..self.len + take].copy_from_slice(&rest[..take]);
            self.len += take;
            rest = &rest[take..];
            self.drain(out);
            if rest.is_empty() {
                break;
            }
        }
        self.flush_garbage(out);
    }

    fn flush_garbage(&mut self, out: &mut dyn FnMut(CyberItem<'_>)) {
        if self.garbage > 0 {
            self.stats.garbage_bytes += self.garbage as u64;
            out(CyberItem::Garbage(std::mem::take(&mut self.garbage)));
        }
    }

    /// Decides every item that is complete in the buffer, then keeps the undecided rest.
    fn drain(&mut self, out: &mut dyn FnMut(CyberItem<'_>)) {
        let mut pos = 0;
        while pos < self.len {
            let parsed = parse(&self.buf[pos..self.len], &self.format, &mut self.values);
            match parsed {
                Parsed::NeedMore if pos > 0 || self.len < CAP => break,
                // Cannot happen (every item fits in the buffer); drop a byte rather than stall.
                Parsed::NeedMore | Parsed::NotStart => {
                    self.garbage += 1;
                    pos += 1;
                }
                Parsed::Reject(r) => {
                    self.stats.reject(r);
                    self.garbage += 1;
                    pos += 1;
                }
                Parsed::Record {
                    len,
                    status,
                    timestamp,
                    time,
                    restarts,
                } => {
                    self.flush_garbage(out);
                    self.stats.records += 1;
                    self.stats.time_restarts += u64::from(restarts);
                    if let Some((start, n)) = time {
                        let n = n.min(MAX_TIME_FIELD);
                        self.time[..n].copy_from_slice(&self.buf[pos + start..pos + start + n]);
                        self.time_len = n;
                    }
                    out(CyberItem::Record {
                        values: &self.values[..self.format.n()],
                        status,
                        timestamp,
                    });
                    pos += len;
                }
                Parsed::Errors { len, codes } => {
                    self.flush_garbage(out);
                    for code in codes.codes.into_iter().flatten() {
                        self.stats.error_codes += 1;
                        match code {
                            GloveErrorCode::Sample => self.stats.sample_errors += 1,
                            GloveErrorCode::NotPlugged => self.stats.not_plugged += 1,
                        }
                        out(CyberItem::Error(code));
                    }
                    pos += len;
                }
                Parsed::Reply { len, cmd, value } => {
                    self.flush_garbage(out);
                    self.stats.replies += 1;
                    out(CyberItem::Reply {
                        cmd,
                        value: &self.buf[pos + value.0..pos + value.1],
                    });
                    pos += len;
                }
            }
        }
        self.buf.copy_within(pos..self.len, 0);
        self.len -= pos;
    }
}
