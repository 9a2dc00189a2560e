//! [`Take::open`]: reads a whole take into memory, or recovers a take whose writer was killed; [`visit_take`]
//! reads one record at a time and hands each message on (the offline commands stream takes through it).
//!
//! The file is read in one pass, record by record, with every length checked against what is
//! actually there before anything is allocated. A finished take (footer and end magic present) must
//! parse cleanly, and its summary's message count must match the data section. A take without a
//! footer is read up to the first incomplete or damaged record: every complete chunk before it
//! (each checked against its CRC) is kept, and the result says `recovered`.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::Read;
use std::path::Path;

use anyhow::{anyhow, bail, ensure, Context, Result};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::MAGIC;

use super::pose::{decode_pose, PoseRecord};
use super::{
    JSON_ENCODING, MAX_DECODED_BYTES, MAX_RECORD_BYTES, MAX_TAKE_FILE_BYTES, POSE_ENCODING,
    RAW_ENCODING, TOPIC_CALIBRATION, TOPIC_EVENTS, TOPIC_HAND_TRUTH, TOPIC_META, TOPIC_POSE_SOLVED,
    TOPIC_POSE_TRUTH, TOPIC_SKELETON,
};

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
    let mut pos = MAGIC.len() as u64;
    let mut stop = None;
    let mut record = Vec::new();
    while pos < records_end && !b.footer_seen {
        let step = next_record(&mut r, records_end - pos, &mut record)
            .and_then(|()| b.record(record[0], &record[RECORD_PREFIX..], &record));
        match step {
            Ok(()) => pos += record.len() as u64,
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

/// Reads the next record (prefix and body) into `out`, `left` bytes being left before the records end.
fn next_record(r: &mut impl Read, left: u64, out: &mut Vec<u8>) -> Result<()> {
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

/// Where a channel's messages go.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Route {
    Raw(usize),
    Descriptor(usize),
    Calibration,
    Skeleton,
    Meta,
    Events,
    HandTruth,
    Solved,
    Truth,
    /// A topic a take does not define: read and ignored.
    Other,
}

impl Route {
    fn topic(self) -> Topic {
        match self {
            Route::Raw(_) => Topic::Raw,
            Route::Descriptor(_) => Topic::Descriptor,
            Route::Calibration => Topic::Calibration,
            Route::Skeleton => Topic::Skeleton,
            Route::Meta => Topic::Meta,
            Route::Events => Topic::Events,
            Route::HandTruth => Topic::HandTruth,
            Route::Solved => Topic::Solved,
            Route::Truth => Topic::Truth,
            Route::Other => Topic::Other,
        }
    }
}

#[derive(Debug, PartialEq)]
struct ChannelKey {
    schema_id: u16,
    topic: String,
    encoding: String,
    metadata: BTreeMap<String, String>,
}

/// A record from inside a chunk, owned, applied only once the whole chunk checked out.
enum Inner {
    Schema(u16),
    Channel(u16, ChannelKey),
    Message(u16, u64, Vec<u8>),
    Skipped,
}

struct Builder<V> {
    out: V,
    /// Device name, driver, port, in the order their channels appear.
    devices: Vec<(String, String, String)>,
    header_seen: bool,
    data_end_seen: bool,
    footer_seen: bool,
    schemas: HashSet<u16>,
    channels: HashMap<u16, (ChannelKey, Route)>,
    messages: u64,
    decoded_bytes: u64,
    summary_message_count: Option<u64>,
}

impl<V: TakeVisitor> Builder<V> {
    fn new(out: V) -> Self {
        Builder {
            out,
            devices: Vec::new(),
            header_seen: false,
            data_end_seen: false,
            footer_seen: false,
            schemas: HashSet::new(),
            channels: HashMap::new(),
            messages: 0,
            decoded_bytes: 0,
            summary_message_count: None,
        }
    }

    /// Reads the record at `pos`, returns the offset after it.
    fn record_at(&mut self, file: &[u8], pos: usize) -> Result<usize> {
        let (opcode, body, end) = frame(file, pos)?;
        self.record(opcode, body, &file[pos..end])?;
        Ok(end)
    }

    /// Applies one record: `body` is its body, `whole` the record with its prefix.
    fn record(&mut self, opcode: u8, body: &[u8], whole: &[u8]) -> Result<()> {
        if !self.header_seen {
            ensure!(
                opcode == op::HEADER,
                "first record is 0x{opcode:02x}, not a header"
            );
        }
        match opcode {
            op::HEADER => {
                ensure!(!self.header_seen, "second header record");
                let mut f = Fields::new(body, "header");
                f.str()?; // profile: any, takes are recognised by their topics
                f.str()?; // library
                self.header_seen = true;
            }
            op::SCHEMA => {
                let id = schema(body)?;
                self.schemas.insert(id);
            }
            op::CHANNEL => {
                let (id, key) = channel(body)?;
                self.add_channel(id, key)?;
            }
            op::MESSAGE => {
                ensure!(!self.data_end_seen, "message record in the summary section");
                let (channel, log_time, data) = message(body)?;
                self.message(channel, log_time, data)?;
            }
            op::CHUNK => {
                ensure!(!self.data_end_seen, "chunk record in the summary section");
                for inner in chunk(body, whole)? {
                    match inner {
                        Inner::Schema(id) => {
                            self.schemas.insert(id);
                        }
                        Inner::Channel(id, key) => self.add_channel(id, key)?,
                        Inner::Message(channel, log_time, data) => {
                            self.message(channel, log_time, &data)?
                        }
                        Inner::Skipped => {}
                    }
                }
            }
            op::METADATA => {
                let mut f = Fields::new(body, "metadata");
                f.str()?;
                f.map()?;
            }
            op::STATISTICS => {
                self.summary_message_count = Some(Fields::new(body, "statistics").u64()?);
            }
            op::DATA_END => {
                ensure!(!self.data_end_seen, "second data end record");
                self.data_end_seen = true;
            }
            op::FOOTER => {
                ensure!(self.data_end_seen, "footer without a data end record");
                self.footer_seen = true;
            }
            0x00 => bail!("invalid opcode 0x00"),
            // Indexes, attachments, summary offsets, private and future records.
            _ => {}
        }
        Ok(())
    }

    fn add_channel(&mut self, id: u16, key: ChannelKey) -> Result<()> {
        if let Some((known, _)) = self.channels.get(&id) {
            ensure!(
                *known == key,
                "channel {id} redefined ({} then {})",
                known.topic,
                key.topic
            );
            return Ok(());
        }
        ensure!(
            key.schema_id == 0 || self.schemas.contains(&key.schema_id),
            "channel {id} ({}) uses unknown schema {}",
            key.topic,
            key.schema_id
        );
        let route = self.route(&key)?;
        self.channels.insert(id, (key, route));
        Ok(())
    }

    fn route(&mut self, key: &ChannelKey) -> Result<Route> {
        let topic = key.topic.as_str();
        let (route, encoding) = if let Some(rest) = topic.strip_prefix("/device/") {
            let (name, kind) = rest.rsplit_once('/').unwrap_or((rest, ""));
            if name.is_empty() || !matches!(kind, "raw" | "descriptor") {
                return Ok(Route::Other);
            }
            let device = self.device(name);
            let d = &mut self.devices[device];
            for (field, k) in [(&mut d.1, "driver"), (&mut d.2, "port")] {
                if field.is_empty() {
                    field.clone_from(key.metadata.get(k).unwrap_or(&String::new()));
                }
            }
            let (name, driver, port) = &self.devices[device];
            self.out.message(TakeMessage::Device {
                index: device,
                name,
                driver,
                port,
            })?;
            if kind == "raw" {
                (Route::Raw(device), RAW_ENCODING)
            } else {
                (Route::Descriptor(device), JSON_ENCODING)
            }
        } else {
            match topic {
                TOPIC_CALIBRATION => (Route::Calibration, JSON_ENCODING),
                TOPIC_SKELETON => (Route::Skeleton, JSON_ENCODING),
                TOPIC_META => (Route::Meta, JSON_ENCODING),
                TOPIC_EVENTS => (Route::Events, JSON_ENCODING),
                TOPIC_HAND_TRUTH => (Route::HandTruth, JSON_ENCODING),
                TOPIC_POSE_SOLVED => (Route::Solved, POSE_ENCODING),
                TOPIC_POSE_TRUTH => (Route::Truth, POSE_ENCODING),
                _ => return Ok(Route::Other),
            }
        };
        ensure!(
            key.encoding == encoding,
            "channel {topic} has message encoding {:?}, expected {encoding:?}",
            key.encoding
        );
        Ok(route)
    }

    fn device(&mut self, name: &str) -> usize {
        if let Some(i) = self.devices.iter().position(|d| d.0 == name) {
            return i;
        }
        self.devices
            .push((name.to_owned(), String::new(), String::new()));
        self.devices.len() - 1
    }

    fn message(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<()> {
        let Some((key, route)) = self.channels.get(&channel) else {
            bail!("message on unknown channel {channel}");
        };
        self.messages += 1;
        self.decoded_bytes += data.len() as u64;
        ensure!(
            self.decoded_bytes <= MAX_DECODED_BYTES,
            "messages hold more than {MAX_DECODED_BYTES} bytes"
        );
        let topic = route.topic();
        let json = || {
            serde_json::from_slice::<serde_json::Value>(data)
                .with_context(|| format!("{} message at {log_time} ns: bad JSON", key.topic))
        };
        let pose =
            || decode_pose(data).with_context(|| format!("{} message at {log_time} ns", key.topic));
        let m = match *route {
            Route::Raw(device) => TakeMessage::Raw {
                device,
                log_ns: log_time,
                data,
            },
            Route::Descriptor(device) => TakeMessage::Descriptor {
                device,
                value: json()?,
            },
            Route::Calibration => TakeMessage::Calibration(json()?),
            Route::Skeleton => TakeMessage::Skeleton(json()?),
            Route::Meta => TakeMessage::Meta(json()?),
            Route::Events => TakeMessage::Event(json()?),
            Route::HandTruth => TakeMessage::HandTruth(json()?),
            Route::Solved => TakeMessage::Solved {
                log_ns: log_time,
                pose: pose()?,
            },
            Route::Truth => TakeMessage::Truth(pose()?),
            Route::Other => return Ok(()),
        };
        // Decoded either way, so every reader of a take stops at the same damaged record.
        if !self.out.wants(topic) {
            return self.out.message(TakeMessage::Skipped {
                topic,
                log_ns: log_time,
            });
        }
        self.out.message(m)
    }
}

/// Frames the record at `pos`: opcode, body, offset after it.
fn frame(file: &[u8], pos: usize) -> Result<(u8, &[u8], usize)> {
    let Some(prefix) = file.get(pos..pos + RECORD_PREFIX) else {
        bail!(
            "record prefix cut off ({} bytes left)",
            file.len().saturating_sub(pos)
        );
    };
    let opcode = prefix[0];
    let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
    let start = pos + RECORD_PREFIX;
    let available = (file.len() - start) as u64;
    ensure!(
        len <= available,
        "record 0x{opcode:02x} says {len} bytes but {available} are left"
    );
    let end = start + len as usize;
    Ok((opcode, &file[start..end], end))
}

fn schema(body: &[u8]) -> Result<u16> {
    let mut f = Fields::new(body, "schema");
    let id = f.u16()?;
    ensure!(id != 0, "schema id 0 is reserved");
    f.str()?; // name
    f.str()?; // encoding
    f.bytes_u32()?; // data
    Ok(id)
}

fn channel(body: &[u8]) -> Result<(u16, ChannelKey)> {
    let mut f = Fields::new(body, "channel");
    let id = f.u16()?;
    let schema_id = f.u16()?;
    let topic = f.str()?.to_owned();
    let encoding = f.str()?.to_owned();
    let metadata = f.map()?;
    Ok((
        id,
        ChannelKey {
            schema_id,
            topic,
            encoding,
            metadata,
        },
    ))
}

/// Channel id, log time, data.
fn message(body: &[u8]) -> Result<(u16, u64, &[u8])> {
    let mut f = Fields::new(body, "message");
    let channel = f.u16()?;
    f.u32()?; // sequence
    let log_time = f.u64()?;
    f.u64()?; // publish time
    Ok((channel, log_time, f.rest()))
}

/// Decompresses one chunk record (`record` is the whole record, `body` its body) and returns
/// its records, after the chunk's CRC checked out.
fn chunk(body: &[u8], record: &[u8]) -> Result<Vec<Inner>> {
    let mut f = Fields::new(body, "chunk header");
    f.u64()?; // message start time
    f.u64()?; // message end time
    let uncompressed = f.u64()?;
    f.u32()?; // uncompressed crc
    let compression = f.str()?;
    ensure!(
        matches!(compression, "" | "zstd" | "lz4"),
        "chunk compression {compression:?} is not supported"
    );
    ensure!(
        uncompressed <= MAX_RECORD_BYTES as u64,
        "chunk says it holds {uncompressed} bytes, more than {MAX_RECORD_BYTES}"
    );
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut input = record;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.context("chunk")? {
            LinearReadEvent::ReadRequest(want) => {
                let n = want.min(input.len());
                reader.insert(n).copy_from_slice(&input[..n]);
                reader.notify_read(n);
                input = &input[n..];
            }
            LinearReadEvent::Record { opcode, data } => out.push(match opcode {
                op::SCHEMA => Inner::Schema(schema(data)?),
                op::CHANNEL => {
                    let (id, key) = channel(data)?;
                    Inner::Channel(id, key)
                }
                op::MESSAGE => {
                    let (channel, log_time, data) = message(data)?;
                    Inner::Message(channel, log_time, data.to_vec())
                }
                0x00 => bail!("invalid opcode 0x00 in chunk"),
                _ => Inner::Skipped,
            }),
        }
    }
    Ok(out)
}

/// Little-endian fields of one record body; every read is checked against what is left.
struct Fields<'a> {
    buf: &'a [u8],
    what: &'static str,
}

impl<'a> Fields<'a> {
    fn new(buf: &'a [u8], what: &'static str) -> Self {
        Self { buf, what }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        ensure!(
            n <= self.buf.len(),
            "{} record cut short: needs {n} more bytes, has {}",
            self.what,
            self.buf.len()
        );
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        Ok(self.take(N)?.try_into().expect("N bytes"))
    }

    fn u16(&mut self) -> Result<u16> {
        self.array().map(u16::from_le_bytes)
    }

    fn u32(&mut self) -> Result<u32> {
        self.array().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64> {
        self.array().map(u64::from_le_bytes)
    }

    fn bytes_u32(&mut self) -> Result<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    fn str(&mut self) -> Result<&'a str> {
        let bytes = self.bytes_u32()?;
        std::str::from_utf8(bytes)
            .with_context(|| format!("{} record: string is not UTF-8", self.what))
    }

    fn map(&mut self) -> Result<BTreeMap<String, String>> {
        let mut entries = Fields::new(self.bytes_u32()?, self.what);
        let mut map = BTreeMap::new();
        while !entries.buf.is_empty() {
            let key = entries.str()?;
            let value = entries.str()?;
            ensure!(
                map.insert(key.to_owned(), value.to_owned()).is_none(),
                "{} record: duplicate key {key:?}",
                self.what
            );
        }
        Ok(map)
    }

    fn rest(self) -> &'a [u8] {
        self.buf
    }
}
