//! [`TakeWriter`]: writes one take as an MCAP file with zstd chunks.
//!
//! Chunks are built in memory and written whole (mcap's buffered chunk mode), so the file on
//! disk only ever holds complete chunks plus, at worst, the torn tail of the one being written.
//! [`TakeWriter::flush`] closes the open chunk and hands it to the OS: a writer killed with
//! SIGKILL loses only what came after its last flush, and [`super::Take::open`] recovers the rest.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, bail, Result};
use glam::{Quat, Vec3};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};

use super::pose::{encode_pose, POSE_HEADER_LEN};
use super::{
    descriptor_topic, raw_topic, JSON_ENCODING, METADATA_NAME, POSE_ENCODING, PROFILE,
    RAW_ENCODING, TOPIC_CALIBRATION, TOPIC_EVENTS, TOPIC_HAND_TRUTH, TOPIC_META, TOPIC_POSE_SOLVED,
    TOPIC_POSE_TRUTH, TOPIC_SKELETON,
};

/// Target uncompressed chunk size: a chunk closes by itself past this, or at [`TakeWriter::flush`].
const CHUNK_SIZE: u64 = 1 << 20;

/// The chunks' zstd level, in the take's `mocapd` metadata as `zstd_level`. 1 rather than zstd's default 3: at
/// 1 kHz with two gloves it takes about a fifth less of the recorder's CPU for a take of the same size (its
/// derived channels, `/tf` and ROS 2, are text and repeated names that compress as well either way).
pub(crate) const ZSTD_LEVEL: u32 = 1;

/// Distinguishes writers, so a [`DeviceChannels`] from one take is refused by another.
static NEXT_WRITER_ID: AtomicU32 = AtomicU32::new(1);

const RAW_LAYOUT: &str = "raw device bytes exactly as read from the port, one message per read; \
     log_time = publish_time = host receive time, ns since the UNIX epoch";
const POSE_LAYOUT: &str = "little-endian: seq u64, t_us u64, flags u32 (bit0 = filled/interpolated, bit1 = the timeline restarts here), \
     root_x f32, root_y f32, root_z f32, n u16, n x (w f32, x f32, y f32, z f32) local joint \
     rotations in skeleton order; log_time = publish_time = host time of the sample, ns since the UNIX epoch";

/// The JSON channels: topic, schema name, description.
const JSON_TOPICS: [(&str, &str, &str); 5] = [
    (
        TOPIC_CALIBRATION,
        "mocapd.Calibration",
        "calibration of the devices in this take",
    ),
    (
        TOPIC_SKELETON,
        "mocapd.Skeleton",
        "skeleton definition (joint order of the pose channels), written once before any pose",
    ),
    (
        TOPIC_META,
        "mocapd.Meta",
        "free-form take information (clip name, synth seed, command line...)",
    ),
    (
        TOPIC_EVENTS,
        "mocapd.Event",
        "recorder events such as {\"kind\":\"gap\"} or {\"kind\":\"dropped\",\"count\":n}",
    ),
    (
        TOPIC_HAND_TRUTH,
        "mocapd.HandTruth",
        "ground-truth finger joint angles (radians) of one glove sample: {hand, device, seq, phase, angles}",
    ),
];
const DESCRIPTOR_SCHEMA: &str = "mocapd.DeviceDescriptor";
const DESCRIPTOR_DESCRIPTION: &str = "device descriptor as reported by the driver";

/// The channels of one device in one take. Only valid with the [`TakeWriter`] that made it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceChannels {
    writer: u32,
    raw: u16,
    descriptor: u16,
}

/// What [`TakeWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TakeSummary {
    /// The take file.
    pub path: PathBuf,
    /// Messages written, all channels.
    pub messages: u64,
    /// File size in bytes.
    pub bytes: u64,
    /// Chunks written.
    pub chunks: u32,
    /// Earliest message log time, ns (0 without messages).
    pub start_ns: u64,
    /// Latest message log time, ns (0 without messages).
    pub end_ns: u64,
}

/// Writes a take. Not thread-safe by itself: owned by the recorder thread.
///
/// Dropping it without [`finish`](Self::finish) still writes the summary (best effort, errors
/// ignored); a killed process leaves a file that [`super::Take::open`] recovers.
pub struct TakeWriter {
    path: PathBuf,
    /// A command's take: put under `path` at finish.
    output: Option<crate::formats::outfile::Output>,
    id: u32,
    mcap: mcap::Writer<BufWriter<File>>,
    /// Next MCAP sequence number, indexed by channel id.
    sequences: Vec<u32>,
    /// Device names, so a name is registered once.
    devices: Vec<String>,
    /// JSON channels opened so far: topic, channel id.
    json_channels: Vec<(&'static str, u16)>,
    solved: Option<u16>,
    truth: Option<u16>,
    /// `/tf` (`foxglove.FrameTransforms`), opened on first use.
    tf: Option<u16>,
    /// ROS 2 (`ros2msg`/`cdr`) channels opened so far: topic, channel id.
    ros2_channels: Vec<(String, u16)>,
    skeleton_written: bool,
    poses_written: bool,
    /// Reused payload buffer (poses, JSON).
    buf: Vec<u8>,
}

impl TakeWriter {
    /// Creates a new take at `path`. Refuses to overwrite an existing file.
    pub fn create(path: &Path) -> Result<Self> {
        Self::create_inner(path)
            .map_err(|e| anyhow!("{}: cannot create take: {e:#}", path.display()))
    }

    /// As [`TakeWriter::create`] for a take a command writes whole (`replay --out`, `synth --out`): written
    /// beside its name and put under it by [`TakeWriter::finish`], so a failure leaves no take
    /// ([`crate::formats::outfile::Output`]). A live recording uses `create`: a crash leaves its take readable.
    pub fn create_output(path: &Path) -> Result<Self> {
        let made = crate::formats::outfile::Output::create_new(path)
            .map_err(anyhow::Error::from)
            .and_then(|(file, output)| {
                let mut w = Self::with_file(path, file)?;
                w.output = Some(output);
                Ok(w)
            });
        made.map_err(|e| anyhow!("{}: cannot create take: {e:#}", path.display()))
    }

    fn create_inner(path: &Path) -> Result<Self> {
        Self::with_file(path, File::create_new(path)?)
    }

    fn with_file(path: &Path, file: File) -> Result<Self> {
        let options = WriteOptions::new()
            .profile(PROFILE)
            .library(concat!(
                "mocapd ",
                env!("CARGO_PKG_VERSION"),
                " (mcap-rs 0.26)"
            ))
            .compression(Some(Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .chunk_size(Some(CHUNK_SIZE))
            // Build each chunk in memory and write it whole (see the module docs).
            .disable_seeking(true)
            .compression_threads(0);
        let mut mcap = options.create(BufWriter::new(file))?;
        let (created, created_ns) = now_rfc3339();
        mcap.write_metadata(&Metadata {
            name: METADATA_NAME.into(),
            metadata: BTreeMap::from([
                ("version".into(), env!("CARGO_PKG_VERSION").into()),
                ("created".into(), created),
                ("created_unix_ns".into(), created_ns.to_string()),
                ("zstd_level".into(), ZSTD_LEVEL.to_string()),
            ]),
        })?;
        mcap.flush()?;
        Ok(Self {
            path: path.to_owned(),
            output: None,
            id: NEXT_WRITER_ID.fetch_add(1, Ordering::Relaxed),
            mcap,
            sequences: Vec::new(),
            devices: Vec::new(),
            json_channels: Vec::new(),
            solved: None,
            truth: None,
            tf: None,
            ros2_channels: Vec::new(),
            skeleton_written: false,
            poses_written: false,
            buf: Vec::with_capacity(4096),
        })
    }

    /// The take file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Registers a device's raw and descriptor channels. `name` becomes part of the topics
    /// (`/device/<name>/raw`): ASCII letters, digits, `_`, `-` and `.` only.
    pub fn add_device(&mut self, name: &str, driver: &str, port: &str) -> Result<DeviceChannels> {
        self.add_device_inner(name, driver, port)
            .map_err(|e| self.error(&format!("add device {name:?}"), e))
    }

    fn add_device_inner(&mut self, name: &str, driver: &str, port: &str) -> Result<DeviceChannels> {
        let valid = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
        if name.is_empty() || name.len() > 64 || !name.chars().all(valid) {
            bail!("device name must be 1..=64 of [A-Za-z0-9_.-]");
        }
        if self.devices.iter().any(|d| d == name) {
            bail!("device already added");
        }
        let raw_meta = BTreeMap::from([
            ("driver".to_string(), driver.to_string()),
            ("port".to_string(), port.to_string()),
            ("layout".to_string(), RAW_LAYOUT.to_string()),
        ]);
        let raw = self
            .mcap
            .add_channel(0, &raw_topic(name), RAW_ENCODING, &raw_meta)?;
        let schema = self.json_schema(DESCRIPTOR_SCHEMA, DESCRIPTOR_DESCRIPTION)?;
        let descriptor_meta = BTreeMap::from([
            ("driver".to_string(), driver.to_string()),
            ("port".to_string(), port.to_string()),
            ("layout".to_string(), json_layout(DESCRIPTOR_DESCRIPTION)),
        ]);
        let descriptor = self.mcap.add_channel(
            schema,
            &descriptor_topic(name),
            JSON_ENCODING,
            &descriptor_meta,
        )?;
        self.devices.push(name.to_owned());
        Ok(DeviceChannels {
            writer: self.id,
            raw,
            descriptor,
        })
    }

    /// Writes one read's bytes, exactly as read, stamped with the host receive time.
    pub fn write_raw(&mut self, dev: &DeviceChannels, rx_time_ns: u64, bytes: &[u8]) -> Result<()> {
        self.check_device(dev)
            .and_then(|()| self.write_message(dev.raw, rx_time_ns, Payload::Bytes(bytes)))
            .map_err(|e| self.error("write raw", e))
    }

    /// Writes a device descriptor (JSON).
    pub fn write_descriptor(
        &mut self,
        dev: &DeviceChannels,
        time_ns: u64,
        value: &serde_json::Value,
    ) -> Result<()> {
        self.check_device(dev)
            .and_then(|()| self.write_message(dev.descriptor, time_ns, Payload::Json(value)))
            .map_err(|e| self.error("write descriptor", e))
    }

    /// Writes JSON to `/calibration`, `/skeleton`, `/meta` or `/events` (channels open on first
    /// use). `/skeleton` is written once, before any pose.
    pub fn write_json(
        &mut self,
        topic: &str,
        time_ns: u64,
        value: &serde_json::Value,
    ) -> Result<()> {
        self.write_json_inner(topic, time_ns, value)
            .map_err(|e| self.error(&format!("write {topic}"), e))
    }

    fn write_json_inner(
        &mut self,
        topic: &str,
        time_ns: u64,
        value: &serde_json::Value,
    ) -> Result<()> {
        if topic == TOPIC_SKELETON {
            if self.skeleton_written {
                bail!("the skeleton is written once per take");
            }
            if self.poses_written {
                bail!("the skeleton must be written before any pose");
            }
        }
        let channel = match self.json_channels.iter().find(|(t, _)| *t == topic) {
            Some(&(_, id)) => id,
            None => {
                let Some(&(topic, schema_name, description)) =
                    JSON_TOPICS.iter().find(|(t, _, _)| *t == topic)
                else {
                    bail!("not a JSON topic of a take (expected one of /calibration, /skeleton, /meta, /events, /hand/truth)");
                };
                let schema = self.json_schema(schema_name, description)?;
                let meta = BTreeMap::from([("layout".to_string(), json_layout(description))]);
                let id = self.mcap.add_channel(schema, topic, JSON_ENCODING, &meta)?;
                self.json_channels.push((topic, id));
                id
            }
        };
        self.write_message(channel, time_ns, Payload::Json(value))?;
        if topic == TOPIC_SKELETON {
            self.skeleton_written = true;
        }
        Ok(())
    }

    /// Writes one pose to `/pose/solved` or `/pose/truth` (see [`super::encode_pose`]).
    #[allow(clippy::too_many_arguments)] // the payload's fields, as the API is specified
    pub fn write_pose(
        &mut self,
        topic: &str,
        time_ns: u64,
        seq: u64,
        t_us: u64,
        flags: u32,
        root: Vec3,
        rotations: &[Quat],
    ) -> Result<()> {
        self.write_pose_inner(topic, time_ns, seq, t_us, flags, root, rotations)
            .map_err(|e| self.error(&format!("write {topic}"), e))
    }

    #[allow(clippy::too_many_arguments)]
    fn write_pose_inner(
        &mut self,
        topic: &str,
        time_ns: u64,
        seq: u64,
        t_us: u64,
        flags: u32,
        root: Vec3,
        rotations: &[Quat],
    ) -> Result<()> {
        if rotations.len() > usize::from(u16::MAX) {
            bail!(
                "{} rotations, at most {} fit a pose",
                rotations.len(),
                u16::MAX
            );
        }
        let slot = match topic {
            TOPIC_POSE_SOLVED => &mut self.solved,
            TOPIC_POSE_TRUTH => &mut self.truth,
            _ => bail!("not a pose topic (expected /pose/solved or /pose/truth)"),
        };
        let channel = match *slot {
            Some(id) => id,
            None => {
                let meta = BTreeMap::from([("layout".to_string(), POSE_LAYOUT.to_string())]);
                let id = self.mcap.add_channel(0, topic, POSE_ENCODING, &meta)?;
                *slot = Some(id);
                id
            }
        };
        let mut buf = std::mem::take(&mut self.buf);
        encode_pose(seq, t_us, flags, root, rotations, &mut buf);
        debug_assert!(buf.len() >= POSE_HEADER_LEN);
        let result = self.write_message(channel, time_ns, Payload::Bytes(&buf));
        self.buf = buf;
        result?;
        self.poses_written = true;
        Ok(())
    }

    /// Writes one pose as `foxglove.FrameTransforms` JSON (see [`crate::formats::foxglove`]) to `/tf`, so Foxglove and
    /// Lichtblick show the take's skeleton.
    pub fn write_tf(&mut self, time_ns: u64, json: &[u8]) -> Result<()> {
        let channel = match self.tf {
            Some(id) => id,
            None => {
                let schema = self
                    .mcap
                    .add_schema(
                        crate::formats::foxglove::FRAME_TRANSFORMS,
                        "jsonschema",
                        crate::formats::foxglove::FRAME_TRANSFORMS_SCHEMA.as_bytes(),
                    )
                    .map_err(|e| self.error("write /tf", e.into()))?;
                let meta = BTreeMap::from([(
                    "layout".to_string(),
                    json_layout("foxglove.FrameTransforms: world > root (Y up) > HumanBodyBones, one per pose"),
                )]);
                let id = self
                    .mcap
                    .add_channel(
                        schema,
                        crate::formats::foxglove::TOPIC_TF,
                        JSON_ENCODING,
                        &meta,
                    )
                    .map_err(|e| self.error("write /tf", e.into()))?;
                self.tf = Some(id);
                id
            }
        };
        self.write_message(channel, time_ns, Payload::Bytes(json))
            .map_err(|e| self.error("write /tf", e))
    }

    /// Writes one CDR-encoded ROS 2 message (encapsulation header included) to `topic`, whose channel (message
    /// encoding `cdr`, schema `type_name` in `ros2msg` with `definition`) opens on first use: ROS 2 bag readers
    /// (`ros2 bag`, Foxglove, mcap-ros2-support, rosbags) decode it without conversion.
    pub fn write_ros2(
        &mut self,
        topic: &str,
        type_name: &str,
        definition: &str,
        time_ns: u64,
        cdr: &[u8],
    ) -> Result<()> {
        let channel = match self.ros2_channels.iter().find(|(t, _)| t == topic) {
            Some((_, id)) => *id,
            None => {
                let schema = self
                    .mcap
                    .add_schema(type_name, "ros2msg", definition.as_bytes())
                    .map_err(|e| self.error("write a ROS 2 channel", e.into()))?;
                let meta = BTreeMap::from([(
                    "layout".to_string(),
                    format!("ROS 2 {type_name}: little-endian CDR with its 4-byte encapsulation header; log_time = publish_time = the header stamp, ns since the UNIX epoch"),
                )]);
                let id = self
                    .mcap
                    .add_channel(schema, topic, "cdr", &meta)
                    .map_err(|e| self.error("write a ROS 2 channel", e.into()))?;
                self.ros2_channels.push((topic.to_string(), id));
                id
            }
        };
        self.write_message(channel, time_ns, Payload::Bytes(cdr))
            .map_err(|e| self.error("write a ROS 2 channel", e))
    }

    /// Closes the open chunk and hands it to the OS (no fsync), so a killed process loses at
    /// most what came after the last flush. The recorder calls it every 500 ms.
    pub fn flush(&mut self) -> Result<()> {
        self.mcap.flush().map_err(|e| self.error("flush", e.into()))
    }

    /// Writes the summary, index and footer, and syncs the file to disk.
    pub fn finish(self) -> Result<TakeSummary> {
        let path = self.path.clone();
        self.finish_inner()
            .map_err(|e| anyhow!("{}: cannot finish take: {e:#}", path.display()))
    }

    fn finish_inner(mut self) -> Result<TakeSummary> {
        let summary = self.mcap.finish()?;
        let stats = summary.stats.unwrap_or_default();
        let file = self
            .mcap
            .into_inner()
            .into_inner()
            .map_err(|e| e.into_error())?;
        file.sync_all()?;
        let bytes = file.metadata()?.len();
        drop(file);
        if let Some(o) = self.output.take() {
            o.commit()?;
        }
        Ok(TakeSummary {
            path: self.path,
            messages: stats.message_count,
            bytes,
            chunks: stats.chunk_count,
            start_ns: stats.message_start_time,
            end_ns: stats.message_end_time,
        })
    }

    fn json_schema(&mut self, name: &str, description: &str) -> Result<u16> {
        let schema = serde_json::json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": name,
            "description": description,
        });
        Ok(self
            .mcap
            .add_schema(name, "jsonschema", schema.to_string().as_bytes())?)
    }

    fn check_device(&self, dev: &DeviceChannels) -> Result<()> {
        if dev.writer != self.id {
            bail!("device channels belong to another take");
        }
        Ok(())
    }

    fn write_message(&mut self, channel: u16, time_ns: u64, payload: Payload<'_>) -> Result<()> {
        let index = usize::from(channel);
        if self.sequences.len() <= index {
            self.sequences.resize(index + 1, 0);
        }
        let sequence = self.sequences[index];
        let header = MessageHeader {
            channel_id: channel,
            sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        match payload {
            Payload::Bytes(bytes) => self.mcap.write_to_known_channel(&header, bytes)?,
            Payload::Json(value) => {
                let mut buf = std::mem::take(&mut self.buf);
                buf.clear();
                let result = serde_json::to_writer(&mut buf, value)
                    .map_err(anyhow::Error::from)
                    .and_then(|()| Ok(self.mcap.write_to_known_channel(&header, &buf)?));
                self.buf = buf;
                result?;
            }
        }
        self.sequences[index] = sequence.wrapping_add(1);
        Ok(())
    }

    fn error(&self, what: &str, e: anyhow::Error) -> anyhow::Error {
        anyhow!("{}: {what}: {e:#}", self.path.display())
    }
}

enum Payload<'a> {
    Bytes(&'a [u8]),
    Json(&'a serde_json::Value),
}

fn json_layout(description: &str) -> String {
    format!("JSON (UTF-8), one document per message: {description}")
}

/// Now as RFC 3339 UTC (to the second) and as ns since the UNIX epoch.
fn now_rfc3339() -> (String, u128) {
    let since = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    let [year, month, day, h, m, s] = civil_utc(since.as_secs());
    let text = format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}Z");
    (text, since.as_nanos())
}

/// Seconds since the UNIX epoch as UTC `[year, month, day, hour, minute, second]` (proleptic Gregorian).
pub(super) fn civil_utc(secs: u64) -> [i64; 6] {
    let (days, rem) = ((secs / 86_400) as i64, (secs % 86_400) as i64);
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    [year, month, day, rem / 3600, rem / 60 % 60, rem % 60]
}

/// The file name of a take started at `at`: `take-YYYYMMDD-HHMMSS.mcap` (UTC).
pub fn take_file_name(at: SystemTime) -> String {
    let secs = at.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let [y, mo, d, h, mi, s] = civil_utc(secs);
    format!("take-{y:04}{mo:02}{d:02}-{h:02}{mi:02}{s:02}.mcap")
}
