//! The record-level MCAP parser behind [`Take::open`](super::Take::open) and [`visit_take`](super::visit_take): each record framed and checked, chunks verified by CRC, channels routed to topics and messages decoded for the visitor.

use std::collections::{BTreeMap, HashMap, HashSet};

use anyhow::{bail, ensure, Context, Result};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::{op, TakeMessage, TakeVisitor, Topic, RECORD_PREFIX};
use crate::recording::pose::decode_pose;
use crate::recording::{
    JSON_ENCODING, MAX_DECODED_BYTES, MAX_RECORD_BYTES, POSE_ENCODING, RAW_ENCODING,
    TOPIC_CALIBRATION, TOPIC_EVENTS, TOPIC_HAND_TRUTH, TOPIC_META, TOPIC_POSE_SOLVED,
    TOPIC_POSE_TRUTH, TOPIC_SKELETON,
};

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

/// A record from inside a chunk, as the chunk is decompressed (borrowed from the decompressor).
enum Inner<'a> {
    Schema(u16),
    Channel(u16, ChannelKey),
    Message(u16, u64, &'a [u8]),
    Skipped,
}

pub(super) struct Builder<V> {
    pub(super) out: V,
    /// Device name, driver, port, in the order their channels appear.
    devices: Vec<(String, String, String)>,
    pub(super) header_seen: bool,
    data_end_seen: bool,
    pub(super) footer_seen: bool,
    schemas: HashSet<u16>,
    channels: HashMap<u16, (ChannelKey, Route)>,
    pub(super) messages: u64,
    decoded_bytes: u64,
    pub(super) summary_message_count: Option<u64>,
    /// Check each chunk whole (CRC and records) before applying any of its records: for a take without a
    /// footer, read up to its first damaged chunk, so a damaged chunk applies nothing. In a take with a
    /// footer any damage fails the whole read, so its chunks are applied in one pass.
    pub(super) check_chunks_first: bool,
}

impl<V: TakeVisitor> Builder<V> {
    pub(super) fn new(out: V) -> Self {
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
            check_chunks_first: true,
        }
    }

    /// Reads the record at `pos`, returns the offset after it.
    pub(super) fn record_at(&mut self, file: &[u8], pos: usize) -> Result<usize> {
        let (opcode, body, end) = frame(file, pos)?;
        self.record(opcode, body, &file[pos..end])?;
        Ok(end)
    }

    /// Applies one record: `body` is its body, `whole` the record with its prefix.
    pub(super) fn record(&mut self, opcode: u8, body: &[u8], whole: &[u8]) -> Result<()> {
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
                self.begin_chunk()?;
                // Records are applied as the chunk is decompressed, so memory never holds a decompressed
                // chunk (whatever the take's length, one record at a time); where a damaged chunk must apply
                // nothing, it is read twice, first to check its CRC and every record in it.
                if self.check_chunks_first {
                    chunk(body, whole, &mut |_| Ok(()))?;
                }
                chunk(body, whole, &mut |inner| {
                    match inner {
                        Inner::Schema(id) => {
                            self.schemas.insert(id);
                        }
                        Inner::Channel(id, key) => self.add_channel(id, key)?,
                        Inner::Message(channel, log_time, data) => {
                            self.message(channel, log_time, data)?
                        }
                        Inner::Skipped => {}
                    }
                    Ok(())
                })?;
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

    /// The checks before a chunk record is read.
    pub(super) fn begin_chunk(&mut self) -> Result<()> {
        if !self.header_seen {
            bail!("first record is 0x{:02x}, not a header", op::CHUNK);
        }
        ensure!(!self.data_end_seen, "chunk record in the summary section");
        Ok(())
    }

    /// Applies one record from inside a chunk (streamed: see [`super::stream`]).
    pub(super) fn inner(&mut self, opcode: u8, data: &[u8]) -> Result<()> {
        match inner(opcode, data)? {
            Inner::Schema(id) => {
                self.schemas.insert(id);
            }
            Inner::Channel(id, key) => self.add_channel(id, key)?,
            Inner::Message(channel, log_time, data) => self.message(channel, log_time, data)?,
            Inner::Skipped => {}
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

/// Decompresses one chunk record (`record` is the whole record, `body` its body), handing each of its
/// records to `each` as it comes; the chunk's CRC is checked once it is all decompressed (an error then,
/// after its records were handed on).
fn chunk(body: &[u8], record: &[u8], each: &mut dyn FnMut(Inner<'_>) -> Result<()>) -> Result<()> {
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
    while let Some(event) = reader.next_event() {
        match event.context("chunk")? {
            LinearReadEvent::ReadRequest(want) => {
                let n = want.min(input.len());
                reader.insert(n).copy_from_slice(&input[..n]);
                reader.notify_read(n);
                input = &input[n..];
            }
            LinearReadEvent::Record { opcode, data } => each(inner(opcode, data)?)?,
        }
    }
    Ok(())
}

/// Parses one record from inside a chunk.
fn inner(opcode: u8, data: &[u8]) -> Result<Inner<'_>> {
    Ok(match opcode {
        op::SCHEMA => Inner::Schema(schema(data)?),
        op::CHANNEL => {
            let (id, key) = channel(data)?;
            Inner::Channel(id, key)
        }
        op::MESSAGE => {
            let (channel, log_time, data) = message(data)?;
            Inner::Message(channel, log_time, data)
        }
        0x00 => bail!("invalid opcode 0x00 in chunk"),
        _ => Inner::Skipped,
    })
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
