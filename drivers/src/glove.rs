//! What every data-glove driver shares: glove models, the raw sample a driver hands out, and the events and errors of its poll loop.
//!
//! A glove driver turns a device's bytes into [`GloveSample`]s: raw sensor counts in the model's own
//! sensor order ([`GloveModel::sensor_names`]), never angles. Calibration and the hand solve live in the
//! daemon. Drivers are generic over [`crate::Transport`] like the suit's; every byte read goes out as
//! [`GloveEvent::Raw`] before decoding, so a recording replays through the same driver.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use crate::transport::TransportError;

/// Most sensors any supported glove reports.
pub const MAX_SENSORS: usize = 24;

/// Which hand a glove is worn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Hand {
    /// The performer's left hand.
    Left,
    /// The performer's right hand.
    Right,
}

impl Hand {
    /// `"left"` or `"right"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Hand::Left => "left",
            Hand::Right => "right",
        }
    }
}

impl fmt::Display for Hand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Hand {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "left" | "l" => Ok(Hand::Left),
            "right" | "r" => Ok(Hand::Right),
            _ => Err(format!("unknown hand {s:?} (left or right)")),
        }
    }
}

/// The glove models mocapd drives, by their command-line names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GloveModel {
    /// 5DT Data Glove 14 Ultra (USB HID): 14 fiber-optic sensors, 12-bit, 75 Hz.
    FiveDt14,
    /// 5DT Data Glove 5 Ultra (USB HID): 5 fiber-optic sensors, one per finger, 12-bit, 75 Hz.
    FiveDt5,
    /// CyberGlove II/III with 22 sensors (serial, 115200 8N1).
    CyberGlove22,
    /// CyberGlove II/III with 18 sensors (serial, 115200 8N1).
    CyberGlove18,
    /// LucidGloves / OpenGloves firmware, alpha encoding (serial, 115200 8N1).
    OpenGloves,
}

/// 5DT 14-sensor order (the SDK's `FD_*` enum, first 14 entries).
pub const FIVEDT14_SENSORS: [&str; 14] = [
    "ThumbNear",
    "ThumbFar",
    "ThumbIndex",
    "IndexNear",
    "IndexFar",
    "IndexMiddle",
    "MiddleNear",
    "MiddleFar",
    "MiddleRing",
    "RingNear",
    "RingFar",
    "RingLittle",
    "LittleNear",
    "LittleFar",
];

/// 5DT 5-sensor order.
pub const FIVEDT5_SENSORS: [&str; 5] = ["Thumb", "Index", "Middle", "Ring", "Little"];

/// CyberGlove 22-sensor raw order (asr_cyberglove_lib's map, inverted).
pub const CYBERGLOVE22_SENSORS: [&str; 22] = [
    "ThumbRoll",
    "ThumbMCP",
    "ThumbIP",
    "ThumbAbduction",
    "IndexMCP",
    "IndexPIP",
    "IndexDIP",
    "MiddleMCP",
    "MiddlePIP",
    "MiddleDIP",
    "IndexMiddleAbduction",
    "RingMCP",
    "RingPIP",
    "RingDIP",
    "MiddleRingAbduction",
    "LittleMCP",
    "LittlePIP",
    "LittleDIP",
    "RingLittleAbduction",
    "PalmArch",
    "WristPitch",
    "WristYaw",
];

/// CyberGlove 18-sensor raw order (toon's layout).
pub const CYBERGLOVE18_SENSORS: [&str; 18] = [
    "ThumbRoll",
    "ThumbMCP",
    "ThumbIP",
    "ThumbAbduction",
    "IndexMCP",
    "IndexPIP",
    "MiddleMCP",
    "MiddlePIP",
    "IndexMiddleAbduction",
    "RingMCP",
    "RingPIP",
    "MiddleRingAbduction",
    "LittleMCP",
    "LittlePIP",
    "RingLittleAbduction",
    "PalmArch",
    "WristPitch",
    "WristYaw",
];

/// OpenGloves channels as mocapd stores them: whole-finger curls `A`..`E`, then splays `(AB)`..`(EB)`.
pub const OPENGLOVES_SENSORS: [&str; 10] = [
    "ThumbCurl",
    "IndexCurl",
    "MiddleCurl",
    "RingCurl",
    "LittleCurl",
    "ThumbSplay",
    "IndexSplay",
    "MiddleSplay",
    "RingSplay",
    "LittleSplay",
];

impl GloveModel {
    /// Every model, in command-line order.
    pub const ALL: [GloveModel; 5] = [
        GloveModel::FiveDt14,
        GloveModel::FiveDt5,
        GloveModel::CyberGlove22,
        GloveModel::CyberGlove18,
        GloveModel::OpenGloves,
    ];

    /// The command-line name: `5dt14`, `5dt5`, `cyberglove22`, `cyberglove18`, `opengloves`.
    pub fn as_str(self) -> &'static str {
        match self {
            GloveModel::FiveDt14 => "5dt14",
            GloveModel::FiveDt5 => "5dt5",
            GloveModel::CyberGlove22 => "cyberglove22",
            GloveModel::CyberGlove18 => "cyberglove18",
            GloveModel::OpenGloves => "opengloves",
        }
    }

    /// The full scale a glove of this model reports when nothing else is known: 254 for a CyberGlove (8-bit
    /// counts), 4095 for the others (an ESP32 OpenGloves board's 12 bits, the 5DT's 12-bit range).
    pub fn default_full_scale(self) -> u16 {
        match self {
            GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => 254,
            _ => 4095,
        }
    }

    /// The names of the sensors, in the order of [`GloveSample::values`].
    pub fn sensor_names(self) -> &'static [&'static str] {
        match self {
            GloveModel::FiveDt14 => &FIVEDT14_SENSORS,
            GloveModel::FiveDt5 => &FIVEDT5_SENSORS,
            GloveModel::CyberGlove22 => &CYBERGLOVE22_SENSORS,
            GloveModel::CyberGlove18 => &CYBERGLOVE18_SENSORS,
            GloveModel::OpenGloves => &OPENGLOVES_SENSORS,
        }
    }

    /// Number of sensors.
    pub fn sensors(self) -> usize {
        self.sensor_names().len()
    }

    /// True for the USB HID gloves (5DT Ultra); false for serial ones.
    pub fn is_hid(self) -> bool {
        matches!(self, GloveModel::FiveDt14 | GloveModel::FiveDt5)
    }

    /// The rate the glove reports at by default, Hz.
    pub fn nominal_rate_hz(self) -> f32 {
        match self {
            GloveModel::FiveDt14 | GloveModel::FiveDt5 => 75.0,
            GloveModel::CyberGlove22 | GloveModel::CyberGlove18 => 100.0,
            GloveModel::OpenGloves => 120.0,
        }
    }
}

impl fmt::Display for GloveModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for GloveModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        GloveModel::ALL
            .into_iter()
            .find(|m| m.as_str().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown glove model {s:?} (one of 5dt14, 5dt5, cyberglove22, cyberglove18, opengloves)")
            })
    }
}

/// One reading of every sensor of a glove, as raw counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GloveSample {
    /// The glove model (fixes the meaning and order of `values`).
    pub model: GloveModel,
    /// Number of valid entries in `values` (the model's sensor count).
    pub n: u8,
    /// Raw sensor counts in the model's sensor order; only `values[..n]` are meaningful.
    pub values: [u16; MAX_SENSORS],
    /// Bit i set when `values[i]` was present in this sample (OpenGloves may omit splay, say).
    pub present: u32,
    /// Largest count a sensor can report (4095 for 12-bit, 254 for CyberGlove 8-bit, and so on).
    pub full_scale: u16,
    /// Samples decoded by this driver so far, starting at 0 (counts every sample, also ones not handed out live).
    pub seq: u64,
    /// The device's own timestamp, µs, when its protocol carries one.
    pub device_t_us: Option<u64>,
}

impl GloveSample {
    /// An all-zero sample of `model` with every sensor marked present.
    pub fn new(model: GloveModel, full_scale: u16) -> Self {
        let n = model.sensors();
        GloveSample {
            model,
            n: n as u8,
            values: [0; MAX_SENSORS],
            present: if n >= 32 { u32::MAX } else { (1u32 << n) - 1 },
            full_scale,
            seq: 0,
            device_t_us: None,
        }
    }

    /// The valid sensor values.
    pub fn values(&self) -> &[u16] {
        &self.values[..self.n as usize]
    }
}

/// What a glove says about itself (from the USB ids, a query, or configuration).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GloveInfo {
    /// The model.
    pub model: GloveModel,
    /// The hand, when the device says (5DT product id, OpenGloves info packet).
    pub hand: Option<Hand>,
    /// Serial number or other identification, when known.
    pub serial: Option<String>,
    /// Firmware or hardware version, when known.
    pub version: Option<String>,
    /// Full-scale count of a sensor.
    pub full_scale: u16,
}

/// What a glove driver tells its caller.
#[derive(Debug)]
pub enum GloveEvent<'a> {
    /// Every byte read (for HID: every report), exactly as read, before decoding (for the recorder).
    Raw {
        /// The bytes.
        bytes: &'a [u8],
        /// Receive time, ns since UNIX epoch (the transport's, or the host clock).
        rx_time_ns: u64,
    },
    /// The glove identified itself (or its identity changed).
    Info(&'a GloveInfo),
    /// A decoded sample.
    Sample {
        /// The sample.
        sample: &'a GloveSample,
        /// Host receive time of the bytes that completed it, ns since UNIX epoch.
        rx_time_ns: u64,
        /// Older samples decoded in the same poll and not handed out (live drain-to-newest); 0 in replay.
        skipped: u64,
    },
    /// Bytes that did not form a valid record were skipped (count of bytes).
    Garbage(usize),
}

/// Why a glove driver's poll failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GloveError {
    /// The transport failed (`Disconnected` means reopen).
    #[error("transport failed")]
    Transport(#[from] TransportError),
    /// The glove did not answer the handshake in time.
    #[error("glove did not answer {what} within {after:?}")]
    NoAnswer {
        /// What was asked.
        what: &'static str,
        /// How long the driver waited.
        after: Duration,
    },
    /// The glove reported something this driver cannot use.
    #[error("unsupported glove: {0}")]
    Unsupported(String),
}

/// The poll loop every glove driver offers, so the daemon can run any of them the same way.
pub trait GloveDriver: Send {
    /// The model this driver reads.
    fn model(&self) -> GloveModel;
    /// What the glove said about itself, once known.
    fn info(&self) -> Option<&GloveInfo>;
    /// Read for at most about `timeout`, decode, and report through `emit`.
    fn poll(
        &mut self,
        timeout: Duration,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), GloveError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_names_round_trip() {
        for m in GloveModel::ALL {
            assert_eq!(m.as_str().parse::<GloveModel>().unwrap(), m);
            assert!(m.sensors() <= MAX_SENSORS);
        }
        assert!("5dt15".parse::<GloveModel>().is_err());
    }
}
