//! Typed EXO-1 messages, exactly the fields of `exo1.md`, plus the descriptor they add up to.

/// Most channel words a SAMPLE may carry (and a descriptor may describe).
pub const MAX_CHANNELS: usize = 64;
/// Longest decoded message (type + payload + crc) in bytes.
pub const MAX_MESSAGE: usize = 1024;
/// Longest LOG text in bytes.
pub const MAX_LOG: usize = 200;

/// Message type bytes.
pub mod msg_type {
    /// Host → suit: ask for IDENT and the CHANNELs.
    pub const HELLO: u8 = 0x01;
    /// Host → suit: start streaming.
    pub const START: u8 = 0x02;
    /// Host → suit: stop streaming.
    pub const STOP: u8 = 0x03;
    /// Host → suit: clock probe.
    pub const PING: u8 = 0x04;
    /// Suit identity.
    pub const IDENT: u8 = 0x81;
    /// One channel description.
    pub const CHANNEL: u8 = 0x82;
    /// Answer to PING.
    pub const PONG: u8 = 0x84;
    /// Text line.
    pub const LOG: u8 = 0x8E;
    /// Command acknowledgement.
    pub const ACK: u8 = 0x8F;
    /// One sample of every channel.
    pub const SAMPLE: u8 = 0x90;
    /// Battery, temperature and counters.
    pub const STATUS: u8 = 0x91;
}

/// SAMPLE flags bit 0: the pelvis quaternion follows the words.
pub const FLAG_QUAT: u8 = 0x01;
/// SAMPLE flags bit 1: the foot byte follows.
pub const FLAG_FEET: u8 = 0x02;
/// Channel word bits 0..13: the value.
pub const WORD_VALUE: u16 = 0x3FFF;
/// Channel word bit 14: magnet out of range, value unreliable.
pub const WORD_MAG: u16 = 0x4000;
/// Channel word bit 15: channel not read this cycle, keep the last good value.
pub const WORD_STALE: u16 = 0x8000;

/// ACK result: ok.
pub const ACK_OK: u8 = 0;
/// ACK result: bad argument.
pub const ACK_BAD_ARGUMENT: u8 = 1;
/// ACK result: unsupported.
pub const ACK_UNSUPPORTED: u8 = 2;
/// ACK result: busy.
pub const ACK_BUSY: u8 = 3;

/// The text of a NUL-padded ASCII field: up to the first NUL, or its longest valid UTF-8 prefix.
pub(crate) fn nul_str(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let b = &bytes[..end];
    match std::str::from_utf8(b) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
    }
}

/// Copies `s` into a NUL-padded field (truncated to fit).
pub fn nul_pad<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let n = s.len().min(N);
    out[..n].copy_from_slice(&s.as_bytes()[..n]);
    out
}

/// IDENT: who the suit is and how it streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ident {
    /// Protocol version (1).
    pub proto: u8,
    /// Firmware major version.
    pub fw_major: u8,
    /// Firmware minor version.
    pub fw_minor: u8,
    /// Serial number, ASCII, NUL-padded.
    pub serial: [u8; 16],
    /// Number of channels (CHANNEL messages and SAMPLE words).
    pub channels: u8,
    /// Highest START rate accepted.
    pub max_rate_hz: u16,
    /// Current (default) rate.
    pub rate_hz: u16,
}

impl Ident {
    /// The serial number without padding.
    pub fn serial_str(&self) -> &str {
        nul_str(&self.serial)
    }
}

/// What a channel measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ChannelKind {
    /// A rotary encoder: one stage of a joint.
    Rotary = 1,
    /// A linear potentiometer: the length of a bone.
    Linear = 2,
}

impl ChannelKind {
    /// The wire value, if known.
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Rotary),
            2 => Some(Self::Linear),
            _ => None,
        }
    }
}

/// CHANNEL: the description of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelDesc {
    /// Channel index (word position in SAMPLE).
    pub index: u8,
    /// Rotary or linear.
    pub kind: ChannelKind,
    /// Resolution of the value in bits.
    pub bits: u8,
    /// Unity HumanBodyBones name, ASCII, NUL-padded.
    pub bone: [u8; 24],
    /// Stage of the joint (0 outermost).
    pub stage: u8,
    /// Rotation axis in the bone's T-pose frame (not normalised).
    pub axis: [i8; 3],
    /// Length at value 0 (linear channels; 0 for rotary).
    pub range_min: f32,
    /// Length at full scale (linear channels; 0 for rotary).
    pub range_max: f32,
}

impl ChannelDesc {
    /// The bone name without padding.
    pub fn bone_str(&self) -> &str {
        nul_str(&self.bone)
    }
}

/// SAMPLE: one reading of every channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Sequence number, +1 per sample, wraps.
    pub seq: u16,
    /// Suit clock in µs when the encoders were latched, wraps.
    pub t_us: u32,
    /// Flags as on the wire. When encoding, bits 0 and 1 are taken from `quat` and `feet`.
    pub flags: u8,
    /// Number of valid words.
    pub n: u8,
    /// Channel words; only `words[..n]` are meaningful.
    pub words: [u16; MAX_CHANNELS],
    /// Pelvis orientation `w, x, y, z`, Q14.
    pub quat: Option<[i16; 4]>,
    /// Foot contacts: bit0 left heel, bit1 left toe, bit2 right heel, bit3 right toe.
    pub feet: Option<u8>,
}

impl Default for Sample {
    fn default() -> Self {
        Self {
            seq: 0,
            t_us: 0,
            flags: 0,
            n: 0,
            words: [0; MAX_CHANNELS],
            quat: None,
            feet: None,
        }
    }
}

impl Sample {
    /// The meaningful words (`words[..n]`).
    pub fn words(&self) -> &[u16] {
        &self.words[..(self.n as usize).min(MAX_CHANNELS)]
    }
    /// Value bits 0..13 of channel `i` (0 if out of range).
    pub fn value(&self, i: usize) -> u16 {
        self.words.get(i).map_or(0, |w| w & WORD_VALUE)
    }
    /// Channel `i` has its MAG bit set (value unreliable).
    pub fn is_mag(&self, i: usize) -> bool {
        self.words.get(i).is_some_and(|w| w & WORD_MAG != 0)
    }
    /// Channel `i` has its STALE bit set (keep the last good value).
    pub fn is_stale(&self, i: usize) -> bool {
        self.words.get(i).is_some_and(|w| w & WORD_STALE != 0)
    }
}

/// STATUS: sent once a second while streaming.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status {
    /// Battery voltage in mV.
    pub battery_mv: u16,
    /// Temperature in 0.1 °C.
    pub temp_c10: i16,
    /// Samples the suit could not send.
    pub dropped: u16,
    /// Frames the suit could not decode.
    pub rx_errors: u16,
}

/// ACK of a host command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// The acknowledged command type.
    pub command: u8,
    /// 0 ok, 1 bad argument, 2 unsupported, 3 busy.
    pub result: u8,
}

/// PONG: the answer to PING.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pong {
    /// The PING's token.
    pub token: u32,
    /// Suit clock when the PING arrived.
    pub t_us: u32,
}

/// Any EXO-1 message, either direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message<'a> {
    /// Host → suit: send IDENT and CHANNELs.
    Hello,
    /// Host → suit: stream at `rate_hz`.
    Start {
        /// Sample rate in Hz.
        rate_hz: u16,
    },
    /// Host → suit: stop streaming.
    Stop,
    /// Host → suit: clock probe.
    Ping {
        /// Echoed in PONG.
        token: u32,
    },
    /// Suit identity.
    Ident(Ident),
    /// One channel description.
    Channel(ChannelDesc),
    /// PING answer.
    Pong(Pong),
    /// Text line. Invalid UTF-8 is rejected by the decoder (`DecodeError::Invalid`).
    Log(&'a str),
    /// Command acknowledgement.
    Ack(Ack),
    /// A sample.
    Sample(Sample),
    /// Suit status.
    Status(Status),
}

impl Message<'_> {
    /// The wire type byte.
    pub fn msg_type(&self) -> u8 {
        use msg_type::*;
        match self {
            Message::Hello => HELLO,
            Message::Start { .. } => START,
            Message::Stop => STOP,
            Message::Ping { .. } => PING,
            Message::Ident(_) => IDENT,
            Message::Channel(_) => CHANNEL,
            Message::Pong(_) => PONG,
            Message::Log(_) => LOG,
            Message::Ack(_) => ACK,
            Message::Sample(_) => SAMPLE,
            Message::Status(_) => STATUS,
        }
    }
}

/// The suit's descriptor: IDENT plus every CHANNEL, complete and consistent
/// (`channels.len() == ident.channels` and `channels[i].index == i`).
#[derive(Clone, Debug, PartialEq)]
pub struct Descriptor {
    /// The IDENT.
    pub ident: Ident,
    /// Every CHANNEL, in index order.
    pub channels: Vec<ChannelDesc>,
}

impl Descriptor {
    /// True if the channel list matches the IDENT and every index equals its position.
    pub fn is_consistent(&self) -> bool {
        self.channels.len() == self.ident.channels as usize
            && self.channels.len() <= MAX_CHANNELS
            && self
                .channels
                .iter()
                .enumerate()
                .all(|(i, c)| c.index as usize == i)
    }
}
