//! Takes: one MCAP file per recording, holding raw device bytes, descriptors, calibration,
//! the skeleton and the solved/ground-truth poses, so a session can be replayed or re-solved
//! later and read by third-party MCAP tools.
//!
//! [`TakeWriter`] writes a take (owned by the recorder thread), [`Take::open`] reads one back,
//! recovering what it can from a take whose writer was killed. The layout of every channel's
//! payload is also written into that channel's `layout` metadata key, so a take documents itself.
//!
//! | topic | message encoding | payload |
//! |---|---|---|
//! | `/device/<name>/raw` | `mocapd.raw` (no schema) | bytes exactly as read from the port, one message per read |
//! | `/device/<name>/descriptor` | `json` (`jsonschema`) | device descriptor |
//! | `/calibration`, `/skeleton`, `/meta`, `/events` | `json` (`jsonschema`) | caller-supplied JSON |
//! | `/hand/truth` | `json` (`jsonschema`) | synthetic takes: `{hand, device, seq, phase, angles}` per glove sample |
//! | `/pose/solved`, `/pose/truth` | `mocapd.pose.v1` (no schema) | see [`encode_pose`] |
//! | `/tf` | `json` (`jsonschema` `foxglove.FrameTransforms`) | live takes: each solved pose for Foxglove/Lichtblick (see [`crate::formats::foxglove`]) |

mod pose;
mod reader;
pub mod recorder;
mod writer;

pub use pose::{
    decode_pose, encode_pose, PoseRecord, POSE_FLAG_FILLED, POSE_FLAG_GAP, POSE_HEADER_LEN,
};
pub use reader::{release_readers, visit_take, DeviceTake, Take, TakeMessage, TakeVisitor, Topic};
pub use writer::{take_file_name, DeviceChannels, TakeSummary, TakeWriter};

/// MCAP header profile written into every take.
pub const PROFILE: &str = "mocapd";
/// Name of the MCAP Metadata record holding `version` and `created`.
pub const METADATA_NAME: &str = "mocapd";
/// Message encoding of `/device/<name>/raw`.
pub const RAW_ENCODING: &str = "mocapd.raw";
/// Message encoding of `/pose/solved` and `/pose/truth`.
pub const POSE_ENCODING: &str = "mocapd.pose.v1";
/// Message encoding of the JSON channels.
pub const JSON_ENCODING: &str = "json";

/// `/calibration`: calibration as JSON.
pub const TOPIC_CALIBRATION: &str = "/calibration";
/// `/skeleton`: the skeleton definition as JSON, written once before any pose.
pub const TOPIC_SKELETON: &str = "/skeleton";
/// `/meta`: free-form take information as JSON.
pub const TOPIC_META: &str = "/meta";
/// `/events`: gaps, drops and other events as JSON.
pub const TOPIC_EVENTS: &str = "/events";
/// `/hand/truth`: ground-truth finger joint angles per glove sample (synthetic takes), JSON.
pub const TOPIC_HAND_TRUTH: &str = "/hand/truth";
/// `/pose/solved`: poses from the solver.
pub const TOPIC_POSE_SOLVED: &str = "/pose/solved";
/// `/pose/truth`: ground-truth poses (synthetic takes).
pub const TOPIC_POSE_TRUTH: &str = "/pose/truth";

/// Largest take file [`Take::open`] reads (it reads the whole file into memory).
pub const MAX_TAKE_FILE_BYTES: u64 = 4 << 30;
/// Largest single record (and decompressed chunk) [`Take::open`] accepts.
pub const MAX_RECORD_BYTES: usize = 256 << 20;
/// Largest total of decoded message payloads [`Take::open`] keeps in memory.
pub const MAX_DECODED_BYTES: u64 = 8 << 30;

/// Topic of a device's raw channel.
pub fn raw_topic(device: &str) -> String {
    format!("/device/{device}/raw")
}

/// Topic of a device's descriptor channel.
pub fn descriptor_topic(device: &str) -> String {
    format!("/device/{device}/descriptor")
}

/// Host clock, ns since the UNIX epoch.
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A new take's path in `dir` (created if missing): `take-YYYYMMDD-HHMMSS.mcap` (UTC), with `-2`, `-3`, ... when
/// a take of that second is already there.
pub fn new_take_in(dir: &std::path::Path) -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the recording folder {}", dir.display()))?;
    let name = take_file_name(std::time::SystemTime::now());
    let mut path = dir.join(&name);
    let stem = name.trim_end_matches(".mcap");
    let mut n = 2;
    while path.exists() {
        path = dir.join(format!("{stem}-{n}.mcap"));
        n += 1;
    }
    Ok(path)
}
