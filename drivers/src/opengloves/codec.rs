//! OpenGloves alpha encoding in both directions: the glove→host line grammar ([`parse_line`]), the firmware's line writer ([`encode_line`]) and the host→glove commands ([`encode_command`]).
//!
//! Everything here is a pure function over byte slices: no allocation, no I/O, no panics.
//!
//! Where this parser is stricter or looser than the OpenGloves driver (`alpha_encoding_service.cpp`),
//! it says so:
//! - bytes outside the grammar (a sign, a decimal point, lower case, spaces) reject the line; the
//!   reference driver skips them silently, which turns `A5.5` into `A5`;
//! - a key given twice rejects the line (the reference driver keeps the last). Two lines run
//!   together by a lost `\n` repeat every key, so this catches them;
//! - a value above the full scale is **clamped** to it and counted ([`Frame::clamped`]), not
//!   rejected: the firmware's own trigger `P` reaches `(max − max/2)·2 = max + 1` with the index
//!   finger fully curled (1024 on AVR, 4096 on ESP32), so rejecting would drop exactly the lines
//!   of a closed hand. A glove read with the wrong full scale (an ESP32 read as 1023) shows up as
//!   values pinned at the full scale and a growing clamp count.

use std::fmt::{self, Write as _};

use crate::glove::Hand;

/// Full scale of an AVR board (Arduino Nano/Uno: 10-bit ADC).
pub const ANALOG_MAX_AVR: u16 = 1023;
/// Full scale of an ESP32 board (12-bit ADC), and the OpenGloves driver's default.
pub const ANALOG_MAX_ESP32: u16 = 4095;
/// The full scale the host assumes unless the operator says otherwise.
pub const DEFAULT_FULL_SCALE: u16 = ANALOG_MAX_ESP32;
/// Largest force-feedback value (servo limit) the host sends.
pub const FORCE_FEEDBACK_MAX: u16 = 1000;
/// Largest haptic parameter [`encode_command`] writes; larger (and non-finite) values are clamped.
pub const HAPTIC_MAX: f32 = 100_000.0;
/// Longest line [`encode_line`] writes (every value 65535, every button, splay), `\n` included.
pub const MAX_ENCODED_LINE: usize = 102;
/// Longest line [`encode_command`] writes, `\n` included.
pub const MAX_COMMAND: usize = 32;
/// Longest line [`encode_info`] writes, `\n` included.
pub const MAX_INFO_LINE: usize = 44;

/// Bits of [`Frame::buttons`], one per presence-only key `H`..`O`, in the firmware's order.
pub mod button {
    /// `H`: joystick click.
    pub const JOY_CLICK: u16 = 1 << 0;
    /// `I`: trigger button (or the trigger gesture).
    pub const TRIGGER: u16 = 1 << 1;
    /// `J`: A button.
    pub const A: u16 = 1 << 2;
    /// `K`: B button.
    pub const B: u16 = 1 << 3;
    /// `L`: grab gesture.
    pub const GRAB: u16 = 1 << 4;
    /// `M`: pinch gesture.
    pub const PINCH: u16 = 1 << 5;
    /// `N`: menu / system button.
    pub const MENU: u16 = 1 << 6;
    /// `O`: calibration button.
    pub const CALIBRATE: u16 = 1 << 7;
    /// Every button bit.
    pub const ALL: u16 = 0xff;
}

/// The info packet: `Z` with `(ZV)` firmware version, `(ZG)` device type, `(ZH)` hand.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Info {
    /// `(ZV)`: firmware version.
    pub version: Option<u32>,
    /// `(ZG)`: device type (0 = LucidGloves in the OpenGloves driver's enum).
    pub device_type: Option<u32>,
    /// `(ZH)`: hand as sent (0 = left, 1 = right in the OpenGloves driver's enum).
    pub hand: Option<u32>,
}

impl Info {
    /// The hand `(ZH)` names: 0 is left, 1 is right, anything else unknown.
    pub fn hand_side(&self) -> Option<Hand> {
        match self.hand {
            Some(0) => Some(Hand::Left),
            Some(1) => Some(Hand::Right),
            _ => None,
        }
    }
}

/// One decoded glove→host line. Fixed-size, no heap; `None` = the line did not carry that key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Frame {
    /// `A`..`E`: whole-finger curl, thumb..pinky.
    pub curl: [Option<u16>; 5],
    /// `(AB)`..`(EB)`: splay, thumb..pinky.
    pub splay: [Option<u16>; 5],
    /// `(xAy)`: per-joint curl, `[finger x = A..E][joint y = A..D]`.
    pub joint_curl: [[Option<u16>; 4]; 5],
    /// `F`, `G`: joystick X, Y (an unfitted joystick reports full scale / 2).
    pub joy: [Option<u16>; 2],
    /// `P`: analog trigger.
    pub trigger: Option<u16>,
    /// Presence-only keys `H`..`O`, one bit each (see [`button`]).
    pub buttons: u16,
    /// The info packet, when the line carried `Z` or any of `(ZV)`, `(ZG)`, `(ZH)`.
    pub info: Option<Info>,
    /// Keys outside the grammar's table, ignored (saturating).
    pub unknown_keys: u8,
    /// Values above the full scale that were clamped to it (saturating).
    pub clamped: u8,
}

impl Frame {
    /// True when the line carried any input (curl, splay, joint, joystick, trigger or a button),
    /// as opposed to only an info packet.
    pub fn has_input(&self) -> bool {
        self.buttons != 0
            || self.trigger.is_some()
            || self.joy.iter().any(Option::is_some)
            || self.curl.iter().any(Option::is_some)
            || self.splay.iter().any(Option::is_some)
            || self.joint_curl.iter().flatten().any(Option::is_some)
    }

    /// True when every bit of `button` (see [`button`]) is set.
    pub fn pressed(&self, button: u16) -> bool {
        self.buttons & button == button
    }
}

/// A key of the grammar this parser knows, for error messages (`Display` writes it as on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Key {
    /// `A`..`E` (finger 0..4).
    Curl(u8),
    /// `(AB)`..`(EB)` (finger 0..4).
    Splay(u8),
    /// `(xAy)`.
    Joint {
        /// Finger 0..4 (`x` = `A`..`E`).
        finger: u8,
        /// Joint 0..3 (`y` = `A`..`D`).
        joint: u8,
    },
    /// `F`.
    JoyX,
    /// `G`.
    JoyY,
    /// `P`.
    Trigger,
    /// `H`..`O` (bit 0..7 of [`Frame::buttons`]).
    Button(u8),
    /// `Z`.
    Info,
    /// `(ZV)`.
    InfoVersion,
    /// `(ZG)`.
    InfoDeviceType,
    /// `(ZH)`.
    InfoHand,
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let letter = |i: u8| char::from(b'A' + i);
        match *self {
            Key::Curl(i) => f.write_char(letter(i)),
            Key::Splay(i) => write!(f, "({}B)", letter(i)),
            Key::Joint { finger, joint } => write!(f, "({}A{})", letter(finger), letter(joint)),
            Key::JoyX => f.write_str("F"),
            Key::JoyY => f.write_str("G"),
            Key::Trigger => f.write_str("P"),
            Key::Button(i) => f.write_char(char::from(b'H' + i)),
            Key::Info => f.write_str("Z"),
            Key::InfoVersion => f.write_str("(ZV)"),
            Key::InfoDeviceType => f.write_str("(ZG)"),
            Key::InfoHand => f.write_str("(ZH)"),
        }
    }
}

/// Why a line was rejected. Every variant is counted by [`crate::opengloves::LineDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// Nothing between two `\n` (a lone `\r` counts as nothing).
    #[error("empty line")]
    Empty,
    /// The line parsed but carried no known field (only unknown keys, or a bare `Z`).
    #[error("line carries no known field")]
    NoField,
    /// A byte outside the grammar: a sign, a decimal point, lower case, a digit before any key…
    #[error("unexpected byte 0x{byte:02x} at {at}")]
    UnexpectedByte {
        /// The byte.
        byte: u8,
        /// Its offset in the line.
        at: usize,
    },
    /// A `(` without its `)` before the end of the line.
    #[error("key opened at {at} is not closed")]
    UnterminatedKey {
        /// Offset of the `(`.
        at: usize,
    },
    /// A key that takes a value has no digits.
    #[error("key {key} has no value")]
    MissingValue {
        /// The key.
        key: Key,
    },
    /// A key appears twice in one line (two lines run together?).
    #[error("key {key} appears twice")]
    Duplicate {
        /// The key.
        key: Key,
    },
    /// The line is longer than the decoder's buffer ([`crate::opengloves::MAX_LINE`]).
    #[error("line longer than the decoder's buffer")]
    TooLong,
}

/// What a known key does with its value.
#[derive(Clone, Copy)]
enum Slot {
    Curl(usize),
    Splay(usize),
    Joint(usize, usize),
    Joy(usize),
    Trigger,
    Button(u8),
    Info,
    InfoVersion,
    InfoDeviceType,
    InfoHand,
}

impl Slot {
    fn key(self) -> Key {
        match self {
            Slot::Curl(i) => Key::Curl(i as u8),
            Slot::Splay(i) => Key::Splay(i as u8),
            Slot::Joint(f, j) => Key::Joint {
                finger: f as u8,
                joint: j as u8,
            },
            Slot::Joy(0) => Key::JoyX,
            Slot::Joy(_) => Key::JoyY,
            Slot::Trigger => Key::Trigger,
            Slot::Button(b) => Key::Button(b),
            Slot::Info => Key::Info,
            Slot::InfoVersion => Key::InfoVersion,
            Slot::InfoDeviceType => Key::InfoDeviceType,
            Slot::InfoHand => Key::InfoHand,
        }
    }
}

fn finger(b: u8) -> Option<usize> {
    matches!(b, b'A'..=b'E').then(|| usize::from(b - b'A'))
}

/// The slot of a single-letter key, or of the letters of a parenthesised key.
fn classify(letters: &[u8], grouped: bool) -> Option<Slot> {
    if !grouped {
        return match letters[0] {
            b @ b'A'..=b'E' => Some(Slot::Curl(usize::from(b - b'A'))),
            b'F' => Some(Slot::Joy(0)),
            b'G' => Some(Slot::Joy(1)),
            b @ b'H'..=b'O' => Some(Slot::Button(b - b'H')),
            b'P' => Some(Slot::Trigger),
            b'Z' => Some(Slot::Info),
            _ => None,
        };
    }
    match *letters {
        [f, b'B'] => finger(f).map(Slot::Splay),
        [b'Z', b'V'] => Some(Slot::InfoVersion),
        [b'Z', b'G'] => Some(Slot::InfoDeviceType),
        [b'Z', b'H'] => Some(Slot::InfoHand),
        [f, b'A', j @ b'A'..=b'D'] => finger(f).map(|f| Slot::Joint(f, usize::from(j - b'A'))),
        _ => None,
    }
}

/// Parses one glove→host line (without its `\n`; one trailing `\r` is ignored) into `out`.
///
/// Grammar: a key is one upper-case letter or a parenthesised group of upper-case letters
/// (`(AB)`, `(BAA)`); it is followed by an optional run of decimal digits (no sign, no decimal
/// point). Booleans (`H`..`O`, and the info marker `Z`) are presence-only: digits after them are
/// accepted and ignored, as the OpenGloves driver does. Unknown keys are counted in
/// [`Frame::unknown_keys`] and skipped with their digits. Analog values above `max` are clamped
/// to `max` and counted in [`Frame::clamped`]; info values saturate at `u32::MAX`.
///
/// Errors: an empty line, a line with no known field (a bare `Z` included), a byte outside the
/// grammar, an unclosed `(`, a value key without digits, a key given twice. `out` is reset first;
/// after an error it holds whatever was parsed before it and must not be used.
/// Never panics, never allocates.
pub fn parse_line(line: &[u8], max: u16, out: &mut Frame) -> Result<(), LineError> {
    *out = Frame::default();
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if line.is_empty() {
        return Err(LineError::Empty);
    }
    let mut fields = 0usize;
    let mut info = Info::default();
    let mut info_marker = false;
    let mut i = 0;
    while let Some(&b) = line.get(i) {
        let (letters, grouped) = match b {
            b'(' => {
                let open = i;
                let mut j = i + 1;
                while line.get(j).is_some_and(u8::is_ascii_uppercase) {
                    j += 1;
                }
                match line.get(j) {
                    None => return Err(LineError::UnterminatedKey { at: open }),
                    Some(b')') if j > open + 1 => {}
                    Some(&byte) => return Err(LineError::UnexpectedByte { byte, at: j }),
                }
                i = j + 1;
                (&line[open + 1..j], true)
            }
            b'A'..=b'Z' => {
                i += 1;
                (&line[i - 1..i], false)
            }
            byte => return Err(LineError::UnexpectedByte { byte, at: i }),
        };
        let digits = i;
        let mut value = 0u64;
        while let Some(&d) = line.get(i).filter(|d| d.is_ascii_digit()) {
            value = value.saturating_mul(10).saturating_add(u64::from(d - b'0'));
            i += 1;
        }
        let value = (i > digits).then_some(value);
        // A sign, a decimal point or any other stray byte reads better as itself than as a
        // missing value.
        if let Some(&byte) = line
            .get(i)
            .filter(|&&b| b != b'(' && !b.is_ascii_uppercase())
        {
            return Err(LineError::UnexpectedByte { byte, at: i });
        }
        let Some(slot) = classify(letters, grouped) else {
            out.unknown_keys = out.unknown_keys.saturating_add(1);
            continue;
        };
        let key = slot.key();
        let duplicate = || LineError::Duplicate { key };
        match slot {
            Slot::Button(bit) => {
                if out.buttons & (1 << bit) != 0 {
                    return Err(duplicate());
                }
                out.buttons |= 1 << bit;
                fields += 1;
                continue;
            }
            Slot::Info => {
                if std::mem::replace(&mut info_marker, true) {
                    return Err(duplicate());
                }
                continue;
            }
            _ => {}
        }
        let Some(value) = value else {
            return Err(LineError::MissingValue { key });
        };
        fields += 1;
        let info_field = match slot {
            Slot::InfoVersion => Some(&mut info.version),
            Slot::InfoDeviceType => Some(&mut info.device_type),
            Slot::InfoHand => Some(&mut info.hand),
            _ => None,
        };
        if let Some(field) = info_field {
            if field.is_some() {
                return Err(duplicate());
            }
            if value > u64::from(u32::MAX) {
                out.clamped = out.clamped.saturating_add(1);
            }
            *field = Some(value.min(u64::from(u32::MAX)) as u32);
            continue;
        }
        let field = match slot {
            Slot::Curl(f) => &mut out.curl[f],
            Slot::Splay(f) => &mut out.splay[f],
            Slot::Joint(f, j) => &mut out.joint_curl[f][j],
            Slot::Joy(a) => &mut out.joy[a],
            _ => &mut out.trigger,
        };
        if field.is_some() {
            return Err(duplicate());
        }
        if value > u64::from(max) {
            out.clamped = out.clamped.saturating_add(1);
        }
        *field = Some(value.min(u64::from(max)) as u16);
    }
    if fields == 0 {
        return Err(LineError::NoField);
    }
    if info_marker || info != Info::default() {
        out.info = Some(info);
    }
    Ok(())
}

/// Writes into a fixed buffer; remembers when something did not fit.
struct Cursor<'a> {
    buf: &'a mut [u8],
    len: usize,
    overflow: bool,
}

impl<'a> Cursor<'a> {
    fn new(buf: &'a mut [u8]) -> Self {
        Self {
            buf,
            len: 0,
            overflow: false,
        }
    }

    fn bytes(&mut self, b: &[u8]) {
        match self.buf.get_mut(self.len..self.len + b.len()) {
            Some(dst) if !self.overflow => {
                dst.copy_from_slice(b);
                self.len += b.len();
            }
            _ => self.overflow = true,
        }
    }

    fn num(&mut self, mut v: u32) {
        let mut digits = [0u8; 10];
        let mut k = digits.len();
        loop {
            k -= 1;
            digits[k] = b'0' + (v % 10) as u8;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        self.bytes(&digits[k..]);
    }

    fn key_num(&mut self, key: &[u8], v: u32) {
        self.bytes(key);
        self.num(v);
    }

    /// The length written, or 0 when something did not fit.
    fn finish(self) -> usize {
        if self.overflow {
            0
        } else {
            self.len
        }
    }
}

impl fmt::Write for Cursor<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.bytes(s.as_bytes());
        Ok(())
    }
}

const CURL_KEYS: [&[u8]; 5] = [b"A", b"B", b"C", b"D", b"E"];
const SPLAY_KEYS: [&[u8]; 5] = [b"(AB)", b"(BB)", b"(CB)", b"(DB)", b"(EB)"];

/// Device side, for the synth and the emulator: writes the firmware's line for these values, in
/// the firmware's order (`AlphaEncoding.cpp`): `A<int>B<int>C<int>D<int>E<int>F<joyX>G<joyY>P<trigger>`,
/// then the letters of the pressed buttons (`H`..`O`, see [`button`]), then `(AB)`..`(EB)` when
/// `splay` is given, then `\n`.
///
/// Returns the length, or 0 when `out` is too short ([`MAX_ENCODED_LINE`] always fits). Values
/// are written as given (the firmware clamps to its full scale before encoding).
pub fn encode_line(
    curl: &[u16; 5],
    splay: Option<&[u16; 5]>,
    joy: [u16; 2],
    trigger: u16,
    buttons: u16,
    out: &mut [u8],
) -> usize {
    let mut w = Cursor::new(out);
    for (key, &v) in CURL_KEYS.iter().zip(curl) {
        w.key_num(key, u32::from(v));
    }
    w.key_num(b"F", u32::from(joy[0]));
    w.key_num(b"G", u32::from(joy[1]));
    w.key_num(b"P", u32::from(trigger));
    for bit in 0..8u8 {
        if buttons & (1 << bit) != 0 {
            w.bytes(&[b'H' + bit]);
        }
    }
    if let Some(splay) = splay {
        for (key, &v) in SPLAY_KEYS.iter().zip(splay) {
            w.key_num(key, u32::from(v));
        }
    }
    w.bytes(b"\n");
    w.finish()
}

/// Device side: writes an info packet `Z(ZV)<version>(ZG)<type>(ZH)<hand>\n` (fields that are
/// `None` left out). Returns the length, or 0 when `out` is too short ([`MAX_INFO_LINE`] fits).
pub fn encode_info(info: &Info, out: &mut [u8]) -> usize {
    let mut w = Cursor::new(out);
    w.bytes(b"Z");
    for (key, v) in [
        (&b"(ZV)"[..], info.version),
        (b"(ZG)", info.device_type),
        (b"(ZH)", info.hand),
    ] {
        if let Some(v) = v {
            w.key_num(key, v);
        }
    }
    w.bytes(b"\n");
    w.finish()
}

/// A host→glove command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HostCommand {
    /// Servo limits thumb..pinky, 0..[`FORCE_FEEDBACK_MAX`] (larger values are clamped):
    /// `A<int>B<int>C<int>D<int>E<int>`.
    ForceFeedback([u16; 5]),
    /// Vibration: `F<freq>G<duration>H<amplitude>`, two-decimal floats. The LucidGloves firmware
    /// does not implement it.
    Haptic {
        /// Frequency.
        freq: f32,
        /// Duration.
        duration: f32,
        /// Amplitude.
        amplitude: f32,
    },
    /// `Z`: ask for the info packet (the LucidGloves firmware does not answer).
    InfoRequest,
    /// `(ZA)`: start streaming (the LucidGloves firmware streams from boot and ignores it).
    StartStreaming,
    /// `(ZZ)`: stop streaming (ignored by the LucidGloves firmware).
    StopStreaming,
}

fn haptic_value(v: f32) -> f32 {
    if v.is_finite() {
        v.clamp(0.0, HAPTIC_MAX)
    } else {
        0.0
    }
}

/// Appends the command's keys, without `\n`, to `w`.
fn write_command(cmd: &HostCommand, w: &mut Cursor<'_>) {
    match *cmd {
        HostCommand::ForceFeedback(v) => {
            for (key, &v) in CURL_KEYS.iter().zip(&v) {
                w.key_num(key, u32::from(v.min(FORCE_FEEDBACK_MAX)));
            }
        }
        HostCommand::Haptic {
            freq,
            duration,
            amplitude,
        } => {
            // Writing into a Cursor cannot fail; overflow is tracked by the cursor.
            let _ = write!(
                w,
                "F{:.2}G{:.2}H{:.2}",
                haptic_value(freq),
                haptic_value(duration),
                haptic_value(amplitude)
            );
        }
        HostCommand::InfoRequest => w.bytes(b"Z"),
        HostCommand::StartStreaming => w.bytes(b"(ZA)"),
        HostCommand::StopStreaming => w.bytes(b"(ZZ)"),
    }
}

/// Writes one host→glove line for `cmd`, `\n` included: force feedback `A<int>..E<int>\n`
/// (0..1000), haptic `F<freq>G<dur>H<amp>\n` (two decimals, clamped to 0..[`HAPTIC_MAX`], NaN as
/// 0), `Z\n`, `(ZA)\n`, `(ZZ)\n`. Returns the length, or 0 when `out` is too short
/// ([`MAX_COMMAND`] always fits).
pub fn encode_command(cmd: &HostCommand, out: &mut [u8]) -> usize {
    let mut w = Cursor::new(out);
    write_command(cmd, &mut w);
    w.bytes(b"\n");
    w.finish()
}

/// Appends the keys of several commands to one line, as the OpenGloves driver concatenates its
/// queued output, `\n` included. Returns the length, or 0 when `out` is too short.
pub fn encode_commands(cmds: &[HostCommand], out: &mut [u8]) -> usize {
    let mut w = Cursor::new(out);
    for cmd in cmds {
        write_command(cmd, &mut w);
    }
    w.bytes(b"\n");
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_lengths_hold() {
        let mut out = [0u8; 256];
        let n = encode_line(
            &[u16::MAX; 5],
            Some(&[u16::MAX; 5]),
            [u16::MAX; 2],
            u16::MAX,
            button::ALL,
            &mut out,
        );
        assert_eq!(n, MAX_ENCODED_LINE);
        let n = encode_command(
            &HostCommand::Haptic {
                freq: f32::MAX,
                duration: HAPTIC_MAX,
                amplitude: 1e9,
            },
            &mut out,
        );
        assert!(n > 0 && n <= MAX_COMMAND, "{n}");
        let n = encode_command(&HostCommand::ForceFeedback([u16::MAX; 5]), &mut out);
        assert!(n > 0 && n <= MAX_COMMAND);
        let info = Info {
            version: Some(u32::MAX),
            device_type: Some(u32::MAX),
            hand: Some(u32::MAX),
        };
        assert_eq!(encode_info(&info, &mut out), MAX_INFO_LINE);
        assert_eq!(encode_line(&[0; 5], None, [0; 2], 0, 0, &mut out[..5]), 0);
    }
}
