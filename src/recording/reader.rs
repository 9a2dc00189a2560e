//! [`Take::open`]: reads a whole take into memory, or recovers a take whose writer was killed; [`visit_take`]
//! reads one record at a time and hands each message on (the offline commands stream takes through it).
//!
//! The file is read in one pass, record by record, with every length checked against what is
//! actually there before anything is allocated. A finished take (footer and end magic present) must
//! parse cleanly, and its summary's message count must match the data section. A take without a
//! footer is read up to the first incomplete or damaged record: every complete chunk before it
//! (each checked against its CRC) is kept, and the result says `recovered`.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use anyhow::{anyhow, bail, ensure, Result};
use mcap::MAGIC;

use super::pose::PoseRecord;
use super::MAX_TAKE_FILE_BYTES;

mod records;
mod stream;
pub use stream::release_readers;

use records::Builder;

mod op {
    pub(super) const HEADER: u8 = 0x01;
    pub(super) const FOOTER: u8 = 0x02;
    pub(super) const SCHEMA: u8 = 0x03;
    pub(super) const CHANNEL: u8 = 0x04;
    pub(super) const MESSAGE: u8 = 0x05;
    pub(super) const CHUNK: u8 = 0x06;
    pub(super) const STATISTICS: u8 = 0x0B;
    pub(super) const METADATA: u8 = 0x0C;
    pub(super) const DATA_END: u8 = 0x0F;
}

/// Opcode byte plus u64 length.
const RECORD_PREFIX: usize = 9;
/// Footer record: prefix + summary_start u64 + summary_offset_start u64 + summary_crc u32.
const FOOTER_RECORD: usize = RECORD_PREFIX + 20;

/// A whole take in memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Take {
    /// Devices, in the order their channels appear.
    pub devices: Vec<DeviceTake>,
    /// The last `/calibration` message.
    pub calibration: Option<serde_json::Value>,
    /// The first `/skeleton` message.
    pub skeleton: Option<serde_json::Value>,
    /// The last `/meta` message.
    pub meta: Option<serde_json::Value>,
    /// `/pose/solved`, in file order.
    pub solved: Vec<PoseRecord>,
    /// Each `/pose/solved` message's log time (host time of the sample, ns since the UNIX epoch; 0 when the
    /// writer did not know it), at the same index as in `solved`.
    pub solved_log_ns: Vec<u64>,
    /// `/pose/truth`, in file order.
    pub truth: Vec<PoseRecord>,
    /// `/events`, in file order.
    pub events: Vec<serde_json::Value>,
    /// `/hand/truth`, in file order.
    pub hand_truth: Vec<serde_json::Value>,
    /// The file had no footer (a killed writer): this is what its complete chunks held.
    pub recovered: bool,
}

// One device's channels: the type moved down into the solve crate, which replays them (see
// `mocap_solve::pipeline::RecordedTake`).
pub use mocap_solve::pipeline::DeviceTake;

impl mocap_solve::pipeline::RecordedTake for Take {
    fn devices(&self) -> &[DeviceTake] {
        &self.devices
    }
}

impl Take {
    /// Reads the take at `path` (see the module docs). Errors are one line naming the file; a
    /// take without a footer whose records end before anything usable (nothing was recovered) is
    /// an error here, while [`Take::from_bytes`] returns it empty and `recovered`.
    pub fn open(path: &Path) -> Result<Take> {
        let result = read_file(path).and_then(|bytes| parse(&bytes));
        match result {
            Ok((take, Some(reason))) if take == (Take { recovered: true, ..Take::default() }) => {
                Err(anyhow!(
                    "{}: cannot read take: no complete record after its header (stopped at {reason:#})",
                    path.display()
                ))
            }
            Ok((take, stop)) => {
                if let Some(reason) = stop {
                    tracing::warn!(
                        "{}: take has no footer (writer killed?); recovered its complete chunks, stopped at {reason:#}",
                        path.display()
                    );
                }
                Ok(take)
            }
            Err(e) => Err(anyhow!("{}: cannot read take: {e:#}", path.display())),
        }
    }

    /// Parses a take held in memory, like [`Take::open`] without the file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Take> {
        parse(bytes).map(|(take, _)| take)
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    let file = File::open(path)?;
    let len = file.metadata()?.len();
    ensure!(
        len <= MAX_TAKE_FILE_BYTES,
        "file is {len} bytes, more than the {MAX_TAKE_FILE_BYTES} a take may have"
    );
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(MAX_TAKE_FILE_BYTES + 1).read_to_end(&mut bytes)?;
    ensure!(
        bytes.len() as u64 <= MAX_TAKE_FILE_BYTES,
        "file grew past {MAX_TAKE_FILE_BYTES} bytes while being read"
    );
    Ok(bytes)
}

/// Returns the take and, for a recovered one, why reading stopped.
fn parse(file: &[u8]) -> Result<(Take, Option<anyhow::Error>)> {
    ensure!(
        file.len() >= MAGIC.len() && file[..MAGIC.len()] == *MAGIC,
        "not an MCAP file (bad magic)"
    );
    let complete = is_complete(file);
    // A finished file's records end before its end magic.
    let records = if complete {
        &file[..file.len() - MAGIC.len()]
    } else {
        file
    };
    let mut b = Builder::new(Take::default());
    b.check_chunks_first = !complete;
    let mut pos = MAGIC.len();
    let mut stop = None;
    while pos < records.len() && !b.footer_seen {
        match b.record_at(records, pos) {
            Ok(next) => pos = next,
            Err(e) => {
                stop = Some(e.context(format!("offset {pos}")));
                break;
            }
        }
    }
    if complete {
        if let Some(e) = stop {
            return Err(e);
        }
        ensure!(
            b.footer_seen && pos == records.len(),
            "footer is not the last record"
        );
        if let Some(count) = b.summary_message_count {
            ensure!(
                count == b.messages,
                "summary says {count} messages but the data section holds {}",
                b.messages
            );
        }
        Ok((b.out, None))
    } else {
        if !b.header_seen {
            return Err(stop.unwrap_or_else(|| anyhow!("no header record")));
        }
        b.out.recovered = true;
        let reason = stop.unwrap_or_else(|| anyhow!("offset {pos}: end of file"));
        Ok((b.out, Some(reason)))
    }
}

/// Reads the take at `path` record by record, handing each message to `visitor` as it is read (see
/// [`TakeVisitor`]): memory holds one record at a time, whatever the take's length. The same checks as
/// [`Take::open`]: a finished take must parse cleanly; one without a footer is read up to its first
/// incomplete or damaged record and the result says where it stopped (`None`: the take is complete). An
/// error found late comes after the messages before it were handed on.
pub fn visit_take(path: &Path, visitor: &mut impl TakeVisitor) -> Result<Option<String>> {
    visit_file(path, visitor).map_err(|e| anyhow!("{}: cannot read take: {e:#}", path.display()))
}

fn visit_file(path: &Path, visitor: &mut impl TakeVisitor) -> Result<Option<String>> {
    use std::io::{BufReader, Seek, SeekFrom};
    let mut file = File::open(path)?;
    let len = file.metadata()?.len();
    ensure!(
        len <= MAX_TAKE_FILE_BYTES,
        "file is {len} bytes, more than the {MAX_TAKE_FILE_BYTES} a take may have"
    );
    let tail_len = (MAGIC.len() * 2 + FOOTER_RECORD) as u64;
    let complete = len >= tail_len && {
        let mut tail = vec![0u8; tail_len as usize];
        file.seek(SeekFrom::End(-(tail_len as i64)))?;
        file.read_exact(&mut tail)?;
        is_complete(&tail)
    };
    file.seek(SeekFrom::Start(0))?;
    let mut r = BufReader::with_capacity(1 << 16, file);
    let mut magic = [0u8; MAGIC.len()];
    ensure!(
        len >= MAGIC.len() as u64 && r.read_exact(&mut magic).is_ok() && magic == *MAGIC,
        "not an MCAP file (bad magic)"
    );
    let records_end = if complete {
        len - MAGIC.len() as u64
    } else {
        len
    };
    let mut b = Builder::new(visitor);
    b.check_chunks_first = !complete;
    let mut pos = MAGIC.len() as u64;
    let mut stop = None;
    let mut record = Vec::new();
    // A finished take's zstd chunks are decompressed as they are read from the file (see `stream`).
    let mut chunks = stream::Lease::default();
    while pos < records_end && !b.footer_seen {
        let step = if complete {
            next_streamed(&mut r, records_end - pos, &mut record, &mut b, &mut chunks)
        } else {
            next_record(&mut r, records_end - pos, &mut record)
                .and_then(|()| b.record(record[0], &record[RECORD_PREFIX..], &record))
                .map(|()| record.len() as u64)
        };
        match step {
            Ok(n) => pos += n,
            Err(e) => {
                stop = Some(e.context(format!("offset {pos}")));
                break;
            }
        }
    }
    if complete {
        if let Some(e) = stop {
            return Err(e);
        }
        ensure!(
            b.footer_seen && pos == records_end,
            "footer is not the last record"
        );
        if let Some(count) = b.summary_message_count {
            ensure!(
                count == b.messages,
                "summary says {count} messages but the data section holds {}",
                b.messages
            );
        }
        Ok(None)
    } else {
        if !b.header_seen {
            return Err(stop.unwrap_or_else(|| anyhow!("no header record")));
        }
        let reason = stop.unwrap_or_else(|| anyhow!("offset {pos}: end of file"));
        Ok(Some(format!("{reason:#}")))
    }
}

/// Reads and applies the next record, `left` bytes being left before the records end: a zstd chunk is
/// decompressed as it is read ([`stream::ChunkStream`]), any other record is read whole into `record`.
/// Returns the record's length.
fn next_streamed<V: TakeVisitor>(
    r: &mut impl std::io::BufRead,
    left: u64,
    record: &mut Vec<u8>,
    b: &mut Builder<V>,
    chunks: &mut stream::Lease,
) -> Result<u64> {
    let (opcode, len) = read_prefix(r, left, record)?;
    let total = RECORD_PREFIX as u64 + len;
    if !matches!(
        opcode,
        op::HEADER
            | op::FOOTER
            | op::SCHEMA
            | op::CHANNEL
            | op::MESSAGE
            | op::CHUNK
            | op::STATISTICS
            | op::METADATA
            | op::DATA_END
            | 0x00
    ) {
        // A record the builder ignores whatever it holds (indexes: as long as a take is long): skipped, not read
        // into memory.
        std::io::copy(&mut std::io::Read::take(&mut *r, len), &mut std::io::sink())?;
        b.record(opcode, &[], &record[..RECORD_PREFIX])?;
        return Ok(total);
    }
    if opcode == op::CHUNK {
        // The header: its fixed fields, then the compression's name (at most a few bytes) and the records'
        // length; read a bounded head and parse it.
        let head = len.min(32 + 64 + 8) as usize;
        record.resize(RECORD_PREFIX + head, 0);
        r.read_exact(&mut record[RECORD_PREFIX..])?;
        if let Some((h, "zstd", at)) = stream::chunk_header(&record[RECORD_PREFIX..]) {
            ensure!(
                h.records <= len - at as u64,
                "chunk record: records say {} bytes but {} are left",
                h.records,
                len - at as u64
            );
            b.begin_chunk()?;
            let extra = (head - at) as u64;
            let chunk = chunks.get()?;
            // The bytes of the records already read with the header come first.
            let first = (h.records).min(extra) as usize;
            let first = &record[RECORD_PREFIX + at..RECORD_PREFIX + at + first];
            let from_file = h.records - first.len() as u64;
            let mut input = std::io::Read::chain(first, std::io::Read::take(&mut *r, from_file));
            chunk.chunk(&mut input, &h, b)?;
            // Past the records: whatever the record holds after them.
            let rest = len - at as u64 - h.records.max(extra);
            std::io::copy(
                &mut std::io::Read::take(&mut *r, rest),
                &mut std::io::sink(),
            )?;
            return Ok(total);
        }
        record.resize(RECORD_PREFIX + len as usize, 0);
        r.read_exact(&mut record[RECORD_PREFIX + head..])?;
    } else {
        record.resize(RECORD_PREFIX + len as usize, 0);
        r.read_exact(&mut record[RECORD_PREFIX..])?;
    }
    b.record(record[0], &record[RECORD_PREFIX..], record)?;
    Ok(total)
}

/// Reads a record's prefix into `out` (resized to it), `left` bytes being left before the records end; its
/// opcode and body length, checked to fit in what is left.
fn read_prefix(r: &mut impl Read, left: u64, out: &mut Vec<u8>) -> Result<(u8, u64)> {
    if left < RECORD_PREFIX as u64 {
        bail!("record prefix cut off ({left} bytes left)");
    }
    out.resize(RECORD_PREFIX, 0);
    r.read_exact(out)?;
    let opcode = out[0];
    let len = u64::from_le_bytes(out[1..RECORD_PREFIX].try_into().expect("8 bytes"));
    let available = left - RECORD_PREFIX as u64;
    ensure!(
        len <= available,
        "record 0x{opcode:02x} says {len} bytes but {available} are left"
    );
    Ok((opcode, len))
}

/// Reads the next record (prefix and body) into `out`, `left` bytes being left before the records end.
fn next_record(r: &mut impl Read, left: u64, out: &mut Vec<u8>) -> Result<()> {
    let (_, len) = read_prefix(r, left, out)?;
    out.resize(RECORD_PREFIX + len as usize, 0);
    r.read_exact(&mut out[RECORD_PREFIX..])?;
    Ok(())
}

/// What a take's messages are about (see [`TakeMessage`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    Raw,
    Descriptor,
    Calibration,
    Skeleton,
    Meta,
    Events,
    HandTruth,
    Solved,
    Truth,
    Other,
}

/// One message of a take as [`visit_take`] reads it, decoded.
#[derive(Debug)]
pub enum TakeMessage<'a> {
    /// A device's channel: its index (in the order devices appear), name, driver and port (from the channel
    /// metadata; sent again when a later channel of the device fills in a driver or port).
    Device {
        index: usize,
        name: &'a str,
        driver: &'a str,
        port: &'a str,
    },
    /// One read of a device: host receive time and the bytes as read.
    Raw {
        device: usize,
        log_ns: u64,
        data: &'a [u8],
    },
    Descriptor {
        device: usize,
        value: serde_json::Value,
    },
    Calibration(serde_json::Value),
    Skeleton(serde_json::Value),
    Meta(serde_json::Value),
    Event(serde_json::Value),
    HandTruth(serde_json::Value),
    /// A `/pose/solved` message and its log time.
    Solved {
        log_ns: u64,
        pose: PoseRecord,
    },
    Truth(PoseRecord),
    /// A message of a topic the visitor does not want ([`TakeVisitor::wants`]).
    Skipped {
        topic: Topic,
        log_ns: u64,
    },
}

/// Receives a take's messages in file order ([`visit_take`]).
pub trait TakeVisitor {
    /// Whether messages of `topic` should be handed on decoded (default: all); others arrive as
    /// [`TakeMessage::Skipped`] (they are decoded and checked all the same).
    fn wants(&self, topic: Topic) -> bool {
        let _ = topic;
        true
    }
    /// One message; an error stops the reading.
    fn message(&mut self, m: TakeMessage<'_>) -> Result<()>;
}

impl<V: TakeVisitor + ?Sized> TakeVisitor for &mut V {
    fn wants(&self, topic: Topic) -> bool {
        (**self).wants(topic)
    }
    fn message(&mut self, m: TakeMessage<'_>) -> Result<()> {
        (**self).message(m)
    }
}

/// A whole take in memory is one visitor of its messages.
impl TakeVisitor for Take {
    fn message(&mut self, m: TakeMessage<'_>) -> Result<()> {
        fn at(devices: &mut Vec<DeviceTake>, i: usize) -> &mut DeviceTake {
            if devices.len() <= i {
                devices.resize_with(i + 1, DeviceTake::default);
            }
            &mut devices[i]
        }
        match m {
            TakeMessage::Device {
                index,
                name,
                driver,
                port,
            } => {
                let d = at(&mut self.devices, index);
                d.name = name.to_owned();
                d.driver = driver.to_owned();
                d.port = port.to_owned();
            }
            TakeMessage::Raw {
                device: d,
                log_ns,
                data,
            } => at(&mut self.devices, d).raw.push((log_ns, data.to_vec())),
            TakeMessage::Descriptor { device: d, value } => {
                at(&mut self.devices, d).descriptors.push(value)
            }
            TakeMessage::Calibration(v) => self.calibration = Some(v),
            TakeMessage::Skeleton(v) => {
                self.skeleton.get_or_insert(v);
            }
            TakeMessage::Meta(v) => self.meta = Some(v),
            TakeMessage::Event(v) => self.events.push(v),
            TakeMessage::HandTruth(v) => self.hand_truth.push(v),
            TakeMessage::Solved { log_ns, pose } => {
                self.solved.push(pose);
                self.solved_log_ns.push(log_ns);
            }
            TakeMessage::Truth(p) => self.truth.push(p),
            TakeMessage::Skipped { .. } => {}
        }
        Ok(())
    }
}

/// Ends with a footer record followed by the end magic.
fn is_complete(file: &[u8]) -> bool {
    let n = file.len();
    if n < MAGIC.len() * 2 + FOOTER_RECORD || file[n - MAGIC.len()..] != *MAGIC {
        return false;
    }
    let footer = &file[n - MAGIC.len() - FOOTER_RECORD..];
    footer[0] == op::FOOTER && footer[1..RECORD_PREFIX] == 20u64.to_le_bytes()
}
