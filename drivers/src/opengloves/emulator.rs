//! OpenGloves glove emulator (device side) over any `Transport`: streams the LucidGloves firmware's lines from a source and, with force feedback, waits for the host's reply after each line exactly as the firmware does.
//!
//! Firmware behaviour reproduced (LG-fw `Main.cpp`, `SerialCommunication.cpp`, `AlphaEncoding.cpp`):
//! - it streams from boot and ignores `Z`, `(ZA)` and `(ZZ)` (unless
//!   [`EmulatorConfig::protocol_commands`] asks for a firmware that obeys them);
//! - curls, splays and joystick are clamped to the full scale (`CLAMP_ANALOG_MAP`), and the
//!   trigger `P` is derived from the index curl as `(index − max/2)·2`, which reaches `max + 1`;
//! - with force feedback it blocks after every line in `readBytesUntil('\n', buf, 100)`: at most
//!   100 bytes, the `\n` consumed, and a timeout (1 s) that restarts with every byte received;
//! - a reply shorter than 5 bytes is ignored; a reply containing `Z` and one of `ClearData`,
//!   `SaveInter`, `SaveTravel` is a special command; otherwise each of `A`..`E` found anywhere in
//!   the reply sets that finger's servo limit to the `atoi` of what follows; negative limits are
//!   ignored;
//! - without force feedback it never reads: host bytes are drained and dropped, as the UART
//!   buffer of a board that does not read overflows.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::codec::{button, encode_info, encode_line, Info, DEFAULT_FULL_SCALE, MAX_ENCODED_LINE};
use crate::transport::{Transport, TransportError};

/// What the source sets for one line. Values above the full scale are clamped when sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmuFrame {
    /// Whole-finger curl, thumb..pinky.
    pub curl: [u16; 5],
    /// Splay, thumb..pinky (sent when [`EmulatorConfig::send_splay`]).
    pub splay: [u16; 5],
    /// Joystick X, Y (full scale / 2 when no joystick is fitted).
    pub joy: [u16; 2],
    /// Analog trigger; `None` derives it from the index curl as the firmware does.
    pub trigger: Option<u16>,
    /// Pressed buttons (see [`button`]).
    pub buttons: u16,
}

impl EmuFrame {
    /// Open hand, splay and joystick centred, nothing pressed, trigger derived.
    pub fn neutral(full_scale: u16) -> Self {
        let half = full_scale / 2;
        Self {
            curl: [0; 5],
            splay: [half; 5],
            joy: [half; 2],
            trigger: None,
            buttons: 0,
        }
    }

    /// The firmware's trigger: `(index − max/2)·2` above half curl, else 0 (integer division, so a
    /// fully curled index gives `max + 1`).
    pub fn firmware_trigger(index_curl: u16, full_scale: u16) -> u16 {
        let half = u32::from(full_scale / 2);
        let index = u32::from(index_curl);
        if index > half {
            ((index - half) * 2).min(u32::from(u16::MAX)) as u16
        } else {
            0
        }
    }
}

/// Special commands the firmware recognises in a reply that contains `Z`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecialCommand {
    /// `ClearData`: forget the saved calibration.
    ClearData,
    /// `SaveInter`: save the intermediate (sin/cos) calibration.
    SaveInter,
    /// `SaveTravel`: save the finger travel.
    SaveTravel,
}

const SPECIAL_COMMANDS: [(&[u8], SpecialCommand); 3] = [
    (b"ClearData", SpecialCommand::ClearData),
    (b"SaveInter", SpecialCommand::SaveInter),
    (b"SaveTravel", SpecialCommand::SaveTravel),
];

/// Emulator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The firmware's `ANALOG_MAX` (1023 AVR, 4095 ESP32).
    pub full_scale: u16,
    /// Lines per second when `realtime` (0 or less = as fast as possible).
    pub rate_hz: f32,
    /// Pace lines by the wall clock; otherwise send as fast as possible.
    pub realtime: bool,
    /// Firmware built with `USING_FORCE_FEEDBACK`: wait for the host's reply after every line.
    pub force_feedback: bool,
    /// Firmware built with `USING_SPLAY`: append `(AB)`..`(EB)`.
    pub send_splay: bool,
    /// How long the reply wait lasts after the last byte received (the Arduino Stream timeout).
    pub reply_timeout: Duration,
    /// Emulate a firmware that obeys the host's commands (the LucidGloves firmware does not):
    /// wait for `(ZA)` before streaming, stop on `(ZZ)`, answer `Z` with [`info`](Self::info).
    pub protocol_commands: bool,
    /// The info packet sent in answer to `Z` when `protocol_commands`.
    pub info: Info,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            full_scale: DEFAULT_FULL_SCALE,
            rate_hz: 120.0,
            realtime: true,
            force_feedback: false,
            send_splay: false,
            reply_timeout: Duration::from_secs(1),
            protocol_commands: false,
            info: Info {
                version: Some(1),
                device_type: Some(0),
                hand: Some(1),
            },
        }
    }
}

/// What an emulator run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Lines sent.
    pub lines: u64,
    /// Lines whose write timed out.
    pub dropped: u64,
    /// Host lines received (`\n`-terminated, or cut at 100 bytes).
    pub replies: u64,
    /// Lines after which the reply wait ran into the full timeout.
    pub reply_timeouts: u64,
    /// Replies decoded as force feedback (at least one of `A`..`E`).
    pub force_feedback_lines: u64,
    /// The servo limit each finger last received (thumb..pinky), `None` = never.
    pub force_feedback: [Option<i32>; 5],
    /// Special commands received.
    pub special_commands: u64,
    /// The last special command.
    pub last_special: Option<SpecialCommand>,
    /// `Z` requests answered (only with `protocol_commands`).
    pub info_requests: u64,
    /// `(ZA)` received (only with `protocol_commands`).
    pub starts: u64,
    /// `(ZZ)` received (only with `protocol_commands`).
    pub stops: u64,
    /// Bytes received from the host.
    pub rx_bytes: u64,
    /// Bytes received and dropped unread (no force feedback, or overlong garbage).
    pub ignored_bytes: u64,
}

/// Size of the receive buffer.
const RX_BUF: usize = 256;
/// `readBytesUntil`'s length limit in the firmware.
const READ_LIMIT: usize = 100;
/// Longest sleep or read between checks of the stop flag.
const SLICE: Duration = Duration::from_millis(20);

/// Device side of an OpenGloves glove: streams lines from `source` (`false` = end of take).
pub struct GloveEmulator<T: Transport, S> {
    transport: T,
    source: S,
    cfg: EmulatorConfig,
    frame: EmuFrame,
    out: [u8; MAX_ENCODED_LINE],
    rx: [u8; RX_BUF],
    rx_len: usize,
    streaming: bool,
    stats: EmulatorStats,
}

impl<T: Transport, S: FnMut(&mut EmuFrame) -> bool> GloveEmulator<T, S> {
    /// An emulator talking over `transport`. The source sees the previous line's values (at
    /// first [`EmuFrame::neutral`]) and changes what it wants.
    pub fn new(transport: T, source: S, cfg: EmulatorConfig) -> Self {
        Self {
            transport,
            source,
            frame: EmuFrame::neutral(cfg.full_scale),
            cfg,
            out: [0; MAX_ENCODED_LINE],
            rx: [0; RX_BUF],
            rx_len: 0,
            streaming: false,
            stats: EmulatorStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &EmulatorStats {
        &self.stats
    }

    /// Gives the transport back (keeping it alive keeps a pty pair open).
    pub fn into_transport(self) -> T {
        self.transport
    }

    /// Runs until the source ends, the transport disconnects or `stop` is set.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<EmulatorStats, TransportError> {
        match self.run_inner(stop) {
            Ok(()) | Err(TransportError::Disconnected) => Ok(self.stats),
            Err(e) => Err(e),
        }
    }

    fn run_inner(&mut self, stop: &AtomicBool) -> Result<(), TransportError> {
        self.streaming = !self.cfg.protocol_commands;
        let period = if self.cfg.rate_hz > 0.0 && self.cfg.rate_hz.is_finite() {
            Duration::from_secs_f64(1.0 / f64::from(self.cfg.rate_hz))
        } else {
            Duration::ZERO
        };
        let mut due = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if !self.streaming {
                self.service(SLICE)?;
                due = Instant::now();
                continue;
            }
            if self.cfg.realtime && !self.wait_until(due, stop)? {
                return Ok(());
            }
            if !(self.source)(&mut self.frame) {
                return Ok(());
            }
            let sent = self.send_line()?;
            if !self.cfg.force_feedback {
                self.service(Duration::ZERO)?;
            } else if sent {
                self.await_reply(stop)?;
            }
            due += period;
            let now = Instant::now();
            if due + period < now {
                // Late by more than a line (a reply wait timed out): no burst to catch up, the
                // firmware has no schedule either.
                due = now;
            }
        }
        Ok(())
    }

    /// Sleeps (force feedback: the firmware does not read between lines) or drains host bytes
    /// until `due`; `false` when stopped.
    fn wait_until(&mut self, due: Instant, stop: &AtomicBool) -> Result<bool, TransportError> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            let left = due.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(true);
            }
            if self.cfg.force_feedback {
                std::thread::sleep(left.min(SLICE));
            } else {
                self.service(left.min(SLICE))?;
            }
        }
    }

    /// Sends the firmware's line for the current frame; `false` when the write timed out.
    fn send_line(&mut self) -> Result<bool, TransportError> {
        let max = self.cfg.full_scale;
        let f = &self.frame;
        let clamp = |v: u16| v.min(max);
        let curl = f.curl.map(clamp);
        let splay = f.splay.map(clamp);
        let trigger = f
            .trigger
            .unwrap_or_else(|| EmuFrame::firmware_trigger(curl[1], max));
        let n = encode_line(
            &curl,
            self.cfg.send_splay.then_some(&splay),
            f.joy.map(clamp),
            trigger,
            f.buttons & button::ALL,
            &mut self.out,
        );
        match self.transport.write(&self.out[..n]) {
            Ok(()) => {
                self.stats.lines += 1;
                Ok(true)
            }
            Err(TransportError::WriteTimeout) => {
                self.stats.dropped += 1;
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }

    /// One read (waiting at most `wait`), then every complete host line is handled; without
    /// force feedback or protocol commands the bytes are dropped unread.
    fn service(&mut self, wait: Duration) -> Result<(), TransportError> {
        let n = self.transport.read(&mut self.rx[self.rx_len..], wait)?;
        self.stats.rx_bytes += n as u64;
        self.rx_len += n;
        if !self.cfg.force_feedback && !self.cfg.protocol_commands {
            self.stats.ignored_bytes += self.rx_len as u64;
            self.rx_len = 0;
            return Ok(());
        }
        while let Some(i) = self.rx[..self.rx_len].iter().position(|&b| b == b'\n') {
            self.take_line(i, i + 1, true)?;
        }
        if self.rx_len == RX_BUF {
            self.stats.ignored_bytes += RX_BUF as u64;
            self.rx_len = 0;
        }
        Ok(())
    }

    /// `Serial.readBytesUntil('\n', buf, 100)` with the Stream timeout restarting at every byte.
    fn await_reply(&mut self, stop: &AtomicBool) -> Result<(), TransportError> {
        let mut last_byte = Instant::now();
        loop {
            let limit = self.rx_len.min(READ_LIMIT);
            if let Some(i) = self.rx[..limit].iter().position(|&b| b == b'\n') {
                return self.take_line(i, i + 1, true);
            }
            if self.rx_len >= READ_LIMIT {
                return self.take_line(READ_LIMIT, READ_LIMIT, true);
            }
            let idle = last_byte.elapsed();
            if idle >= self.cfg.reply_timeout {
                self.stats.reply_timeouts += 1;
                if self.rx_len > 0 {
                    // What arrived before the timeout is handed over, as readBytesUntil does.
                    return self.take_line(self.rx_len, self.rx_len, false);
                }
                return Ok(());
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let wait = (self.cfg.reply_timeout - idle).min(SLICE);
            let n = self.transport.read(&mut self.rx[self.rx_len..], wait)?;
            if n > 0 {
                self.rx_len += n;
                self.stats.rx_bytes += n as u64;
                last_byte = Instant::now();
            }
        }
    }

    /// Handles the first `len` buffered bytes as one host line and drops `consume` bytes;
    /// `reply` counts it in [`EmulatorStats::replies`] (not a fragment cut by the timeout).
    fn take_line(&mut self, len: usize, consume: usize, reply: bool) -> Result<(), TransportError> {
        let mut line = [0u8; RX_BUF];
        line[..len].copy_from_slice(&self.rx[..len]);
        self.rx.copy_within(consume..self.rx_len, 0);
        self.rx_len -= consume;
        self.stats.replies += u64::from(reply);
        // The firmware handles the buffer as a C string.
        let text = &line[..len];
        let text = &text[..text.iter().position(|&b| b == 0).unwrap_or(len)];
        if self.cfg.protocol_commands {
            self.protocol_line(text)?;
        }
        if self.cfg.force_feedback && text.len() >= 5 {
            self.firmware_decode(text);
        }
        Ok(())
    }

    /// `(ZA)`, `(ZZ)` and `Z` for a firmware that obeys them.
    fn protocol_line(&mut self, text: &[u8]) -> Result<(), TransportError> {
        let mut i = 0;
        while let Some(&b) = text.get(i) {
            if b == b'(' {
                let close = text[i..].iter().position(|&c| c == b')').map(|p| i + p);
                let Some(close) = close else { break };
                match &text[i + 1..close] {
                    b"ZA" => {
                        self.stats.starts += 1;
                        self.streaming = true;
                    }
                    b"ZZ" => {
                        self.stats.stops += 1;
                        self.streaming = false;
                    }
                    _ => {}
                }
                i = close + 1;
            } else {
                if b == b'Z' {
                    self.stats.info_requests += 1;
                    let n = encode_info(&self.cfg.info, &mut self.out);
                    self.transport.write(&self.out[..n])?;
                }
                i += 1;
            }
        }
        Ok(())
    }

    /// The firmware's `AlphaEncoding::decodeData`.
    fn firmware_decode(&mut self, text: &[u8]) {
        if text.contains(&b'Z') {
            for (name, cmd) in SPECIAL_COMMANDS {
                if text.windows(name.len()).any(|w| w == name) {
                    self.stats.special_commands += 1;
                    self.stats.last_special = Some(cmd);
                    return;
                }
            }
        }
        let mut any = false;
        for (f, slot) in self.stats.force_feedback.iter_mut().enumerate() {
            if let Some(p) = text.iter().position(|&b| b == b'A' + f as u8) {
                any = true;
                let v = atoi(&text[p + 1..]);
                if v >= 0 {
                    *slot = Some(v);
                }
            }
        }
        self.stats.force_feedback_lines += u64::from(any);
    }
}

/// C `atoi`: leading white space, an optional sign, digits; 0 when there are none. Saturates
/// where C's is undefined.
fn atoi(s: &[u8]) -> i32 {
    let mut i = 0;
    while s
        .get(i)
        .is_some_and(|&b| matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c))
    {
        i += 1;
    }
    let negative = match s.get(i) {
        Some(b'-') => {
            i += 1;
            true
        }
        Some(b'+') => {
            i += 1;
            false
        }
        _ => false,
    };
    let mut v: i64 = 0;
    while let Some(&d) = s.get(i).filter(|d| d.is_ascii_digit()) {
        v = (v * 10 + i64::from(d - b'0')).min(i64::from(i32::MAX) + 1);
        i += 1;
    }
    let v = if negative { -v } else { v };
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atoi_is_c_like() {
        assert_eq!(atoi(b"500B"), 500);
        assert_eq!(atoi(b")B7"), 0);
        assert_eq!(atoi(b" -12"), -12);
        assert_eq!(atoi(b"99999999999"), i32::MAX);
        assert_eq!(atoi(b"-99999999999"), i32::MIN);
        assert_eq!(atoi(b""), 0);
    }

    #[test]
    fn firmware_trigger_overshoots_by_one() {
        assert_eq!(EmuFrame::firmware_trigger(4095, 4095), 4096);
        assert_eq!(EmuFrame::firmware_trigger(1023, 1023), 1024);
        assert_eq!(EmuFrame::firmware_trigger(2047, 4095), 0);
        assert_eq!(EmuFrame::firmware_trigger(3100, 4095), 2106);
    }
}
