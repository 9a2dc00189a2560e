//! The ROS 2 messages mocapd publishes and records, as serde structs laid out field for field as their `.msg`
//! definitions (CDR is positional: serde's field order is the wire order), with their DDS type names and the
//! `ros2msg` definition texts an MCAP channel's schema carries.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From ns since the UNIX epoch.
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    pub fn as_ns(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `std_msgs/String`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// `sensor_msgs/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `diagnostic_msgs/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/DiagnosticStatus` (`level`: 0 OK, 1 WARN, 2 ERROR, 3 STALE).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// DDS type names (ROS 2's `pkg::msg::dds_::Type_` mangling).
pub const TYPE_STRING: &str = "std_msgs::msg::dds_::String_";
pub const TYPE_JOINT_STATE: &str = "sensor_msgs::msg::dds_::JointState_";
pub const TYPE_TF: &str = "tf2_msgs::msg::dds_::TFMessage_";
pub const TYPE_DIAGNOSTICS: &str = "diagnostic_msgs::msg::dds_::DiagnosticArray_";

const SEP: &str =
    "================================================================================\n";
const HEADER_DEF: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEF: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// `sensor_msgs/JointState`'s definition with its dependencies, as ROS 2 bags store it (`ros2msg`).
pub fn joint_state_definition() -> String {
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
         {SEP}{HEADER_DEF}{SEP}{TIME_DEF}"
    )
}

/// `tf2_msgs/TFMessage`'s definition with its dependencies (`ros2msg`).
pub fn tf_definition() -> String {
    format!(
        "geometry_msgs/TransformStamped[] transforms\n\
         {SEP}MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n\
         {SEP}{HEADER_DEF}{SEP}{TIME_DEF}\
         {SEP}MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n\
         {SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n\
         {SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    )
}

/// A message as a CDR payload with its encapsulation header (little-endian CDR), as DDS sends it and MCAP's
/// `cdr` message encoding stores it. Appends to `out` (cleared first).
pub fn to_cdr<T: Serialize>(msg: &T, out: &mut Vec<u8>) -> anyhow::Result<()> {
    out.clear();
    out.extend_from_slice(&[0, 1, 0, 0]);
    let body = rustdds::cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)
        .map_err(|e| anyhow::anyhow!("CDR encoding: {e}"))?;
    out.extend_from_slice(&body);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_cdr_is_laid_out_as_the_ros_definition() {
        let m = JointState {
            header: Header {
                stamp: Time { sec: 7, nanosec: 9 },
                frame_id: "w".into(),
            },
            name: vec!["ab".into()],
            position: vec![1.5],
            ..JointState::default()
        };
        let mut b = Vec::new();
        to_cdr(&m, &mut b).unwrap();
        let p = &b[4..];
        assert_eq!(&p[0..4], &7i32.to_le_bytes());
        assert_eq!(&p[4..8], &9u32.to_le_bytes());
        // frame_id: length with the NUL, bytes, NUL.
        assert_eq!(&p[8..12], &2u32.to_le_bytes());
        assert_eq!(&p[12..14], b"w\0");
        // name[]: padded to 4, count 1, "ab\0".
        assert_eq!(&p[16..20], &1u32.to_le_bytes());
        assert_eq!(&p[20..24], &3u32.to_le_bytes());
        assert_eq!(&p[24..27], b"ab\0");
        // position[]: count at 28, the f64 aligned to 8 (32).
        assert_eq!(&p[28..32], &1u32.to_le_bytes());
        assert_eq!(&p[32..40], &1.5f64.to_le_bytes());
        assert_eq!(p.len(), 48, "velocity and effort: empty sequences");
    }

    #[test]
    fn time_round_trips_ns() {
        let t = Time::from_ns(1_766_000_000_123_456_789);
        assert_eq!(t.as_ns(), 1_766_000_000_123_456_789);
        assert_eq!(t.nanosec, 123_456_789);
    }
}
