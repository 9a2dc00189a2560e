//! CyberGlove emulator (device side) over any `Transport`: answers polls, queries and set commands and streams 8-bit or 16-bit records from a source, for tests, the synth and demos.
//!
//! Commands understood: `G` (poll), `S` (stream at the configured period), 0x03 and `'^' 'c'`
//! (stop; `^c` answers `"^c\r\n\0"`), other `'^' c` (answered), `?S` `?N` (sensor count), `?U`
//! `U b` (status byte), `?D` `D b` (timestamp), `?V` (version), `?T` `T w1 w2` (period
//! w1·w2/115200 s, w2 = 0: as fast as possible), `1eu` (enable the 16-bit USB stream) and `1S`
//! (start it). Other one-byte set commands (`B F J L N Q W`, `M P` with 3 bytes) are echoed and
//! otherwise ignored; unknown bytes are counted and dropped.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::codec::{
    encode_echo, encode_internal_reply, encode_query_reply, encode_record, RecordFormat, TimeIndex,
    BAUD, MAX_RECORD, STATUS_LIGHT, STATUS_PLUGGED,
};
use crate::glove::{GloveModel, MAX_SENSORS};
use crate::transport::{Transport, TransportError};

/// Most stream records sent between two reads of the command link.
const MAX_BURST: usize = 64;

/// The status byte the emulated glove sends: plugged in, light on.
pub const EMULATOR_STATUS: u8 = STATUS_PLUGGED | STATUS_LIGHT;

/// Emulator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The emulated glove: [`GloveModel::CyberGlove18`] has 18 sensors, anything else 22.
    pub model: GloveModel,
    /// Pace records by the wall clock; otherwise stream as fast as the link takes them.
    pub realtime: bool,
    /// Stream rate at power-up, Hz (sets the `T` words to 115200/rate × 1; 0 or less: as fast
    /// as possible).
    pub rate_hz: f32,
    /// Status byte on at power-up (`U 1`).
    pub status_byte: bool,
    /// Timestamp on at power-up (`D 1`); the stamp counts milliseconds since `run` started.
    pub timestamp: bool,
    /// Extra bytes in `S` records while the status byte is on (2 = the current Shadow
    /// CyberGlove II variant).
    pub extra: u8,
    /// `?V` answer: 2 to 4 bytes, ending at the first 0 after the second.
    pub version: [u8; 4],
    /// Answer queries and set commands; `false` emulates a firmware that ignores them (the
    /// driver must fall back).
    pub answer_queries: bool,
    /// Stream from power-up, as a glove left streaming by an earlier program.
    pub streaming: bool,
    /// The 16-bit USB stream is enabled from power-up (as after `1eu`); streaming from
    /// power-up is then 16-bit.
    pub sixteen_bit: bool,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            model: GloveModel::CyberGlove22,
            realtime: true,
            rate_hz: 100.0,
            status_byte: false,
            timestamp: false,
            extra: 0,
            version: [2, 1, 0, 0],
            answer_queries: true,
            streaming: false,
            sixteen_bit: false,
        }
    }
}

/// What an emulator run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Stream records sent.
    pub records: u64,
    /// Records whose write timed out.
    pub dropped: u64,
    /// `G` polls answered.
    pub polls: u64,
    /// Streams started (`S`, `1S`).
    pub starts: u64,
    /// Stop commands received (0x03, `^c`).
    pub stops: u64,
    /// Queries answered.
    pub queries: u64,
    /// Set commands applied and echoed.
    pub sets: u64,
    /// Commands ignored (unknown bytes, or everything when `answer_queries` is off).
    pub ignored: u64,
}

/// A parsed host command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cmd {
    Poll,
    Start,
    Start16,
    Enable16,
    Stop,
    Internal(u8),
    Query(u8),
    Set(u8, u8),
    Period(u16, u16),
    /// A set command with a multi-byte value, echoed and ignored.
    SetOther(u8),
    Unknown,
}

/// The command at the start of `b` and its length; `None` until it is complete.
fn command(b: &[u8]) -> Option<(usize, Cmd)> {
    let at = |i: usize| b.get(i).copied();
    Some(match b[0] {
        0x03 => (1, Cmd::Stop),
        b'G' => (1, Cmd::Poll),
        b'S' => (1, Cmd::Start),
        b'?' => (2, Cmd::Query(at(1)?)),
        b'^' => (2, Cmd::Internal(at(1)?)),
        b'1' => match at(1)? {
            b'S' => (2, Cmd::Start16),
            b'e' if at(2)? == b'u' => (3, Cmd::Enable16),
            _ => (1, Cmd::Unknown),
        },
        c @ (b'U' | b'D' | b'F' | b'J' | b'L' | b'Q' | b'W' | b'B' | b'N') => {
            (2, Cmd::Set(c, at(1)?))
        }
        b'T' => {
            let w = b.get(1..5)?;
            (
                5,
                Cmd::Period(
                    u16::from_le_bytes([w[0], w[1]]),
                    u16::from_le_bytes([w[2], w[3]]),
                ),
            )
        }
        c @ (b'M' | b'P') => {
            b.get(1..4)?;
            (4, Cmd::SetOther(c))
        }
        _ => (1, Cmd::Unknown),
    })
}

struct Stream {
    start: Instant,
    /// Records sent since it started.
    k: u64,
    sixteen_bit: bool,
}

/// Device side of a CyberGlove: speaks the protocol from the glove's end over any
/// [`Transport`] (tests use a pty pair). Values come from `source`, an
/// `FnMut(&mut [u16]) -> bool` that fills one record's values in the model's raw order (8-bit
/// 1..=254, or 16-bit 1..=4094 for the 16-bit stream; out-of-range values are clamped) and
/// returns `false` at the end of the data.
pub struct GloveEmulator<T: Transport, S> {
    transport: T,
    source: S,
    cfg: EmulatorConfig,
    sensors: u8,
    status_on: bool,
    timestamp_on: bool,
    usb16: bool,
    period: (u16, u16),
    stream: Option<Stream>,
    cmd: [u8; 8],
    cmd_len: usize,
    values: [u16; MAX_SENSORS],
    out: [u8; MAX_RECORD],
    rx: [u8; 512],
    begun: Instant,
    ended: bool,
    stats: EmulatorStats,
}

impl<T: Transport, S: FnMut(&mut [u16]) -> bool> GloveEmulator<T, S> {
    /// An emulator talking over `transport`.
    pub fn new(transport: T, source: S, cfg: EmulatorConfig) -> Self {
        let sensors = RecordFormat::cyberglove(cfg.model).sensors;
        let period = if cfg.rate_hz > 0.0 {
            let w1 = (BAUD as f32 / cfg.rate_hz).round().clamp(1.0, 65535.0) as u16;
            (w1, 1)
        } else {
            (1152, 0)
        };
        GloveEmulator {
            transport,
            source,
            sensors,
            status_on: cfg.status_byte,
            timestamp_on: cfg.timestamp,
            usb16: cfg.sixteen_bit,
            period,
            stream: None,
            cmd: [0; 8],
            cmd_len: 0,
            values: [1; MAX_SENSORS],
            out: [0; MAX_RECORD],
            rx: [0; 512],
            begun: Instant::now(),
            ended: false,
            stats: EmulatorStats::default(),
            cfg,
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
        self.begun = Instant::now();
        if self.cfg.streaming {
            self.start(self.usb16);
        }
        while !stop.load(Ordering::Relaxed) && !self.ended {
            let timeout = match &self.stream {
                None => Duration::from_millis(20),
                Some(_) if !self.cfg.realtime => Duration::ZERO,
                Some(st) => (st.start + self.offset(st.k))
                    .saturating_duration_since(Instant::now())
                    .min(Duration::from_millis(20)),
            };
            let n = self.transport.read(&mut self.rx, timeout)?;
            for i in 0..n {
                let b = self.rx[i];
                self.on_byte(b)?;
                if self.ended {
                    return Ok(());
                }
            }
            self.stream_due()?;
        }
        Ok(())
    }

    /// Time of record `k` after the stream started.
    fn offset(&self, k: u64) -> Duration {
        let (w1, w2) = self.period;
        let per_ns = u64::from(w1) * u64::from(w2) * 1_000_000_000 / u64::from(BAUD);
        Duration::from_nanos(per_ns.saturating_mul(k))
    }

    fn start(&mut self, sixteen_bit: bool) {
        self.stats.starts += 1;
        self.stream = Some(Stream {
            start: Instant::now(),
            k: 0,
            sixteen_bit,
        });
    }

    fn format(&self, sixteen_bit: bool) -> RecordFormat {
        RecordFormat {
            sensors: self.sensors,
            status_byte: self.status_on && !sixteen_bit,
            extra: if self.status_on { self.cfg.extra } else { 0 },
            timestamp: self.timestamp_on && !sixteen_bit,
            sixteen_bit,
        }
    }

    /// The record timestamp: ms since `run` (realtime) or record time (not), or the 16-bit
    /// time/index code.
    fn stamp(&self, sixteen_bit: bool, k: u64) -> u32 {
        let elapsed = match &self.stream {
            Some(st) if !self.cfg.realtime => st.start.duration_since(self.begun) + self.offset(k),
            _ => self.begun.elapsed(),
        };
        if !sixteen_bit {
            return elapsed.as_millis() as u32;
        }
        let secs = elapsed.as_secs();
        let per_s = self.offset(1).as_secs_f64();
        let sample = if per_s > 0.0 {
            (f64::from(elapsed.subsec_nanos()) / 1e9 / per_s) as u64 + 1
        } else {
            1
        };
        TimeIndex {
            hours: (secs / 3600 % 100) as u8,
            minutes: (secs / 60 % 60) as u8,
            seconds: (secs % 60) as u8,
            sample: (sample % 100) as u8,
            multiplier: 0,
        }
        .code()
    }

    fn send(&mut self, len: usize) -> Result<(), TransportError> {
        if len == 0 {
            return Ok(());
        }
        self.transport.write(&self.out[..len])
    }

    /// Sends the stream records that are due (at most [`MAX_BURST`] at a time, so that commands
    /// are still read at the fastest period).
    fn stream_due(&mut self) -> Result<(), TransportError> {
        for _ in 0..MAX_BURST {
            let Some(st) = &self.stream else {
                return Ok(());
            };
            let (k, sixteen_bit) = (st.k, st.sixteen_bit);
            if self.cfg.realtime && st.start + self.offset(k) > Instant::now() {
                return Ok(());
            }
            let n = usize::from(self.sensors);
            if !(self.source)(&mut self.values[..n]) {
                self.ended = true;
                return Ok(());
            }
            let f = self.format(sixteen_bit);
            let stamp = self.stamp(sixteen_bit, k);
            let len = encode_record(
                &f,
                b'S',
                &self.values[..n],
                EMULATOR_STATUS,
                Some(stamp),
                &mut self.out,
            );
            match self.send(len) {
                Ok(()) => self.stats.records += 1,
                Err(TransportError::WriteTimeout) => self.stats.dropped += 1,
                Err(e) => return Err(e),
            }
            if let Some(st) = &mut self.stream {
                st.k += 1;
            }
            if !self.cfg.realtime {
                // One record per loop turn, so commands are read in between.
                return Ok(());
            }
        }
        Ok(())
    }

    fn on_byte(&mut self, b: u8) -> Result<(), TransportError> {
        if self.cmd_len == self.cmd.len() {
            self.cmd_len = 0;
        }
        self.cmd[self.cmd_len] = b;
        self.cmd_len += 1;
        while self.cmd_len > 0 {
            let Some((len, cmd)) = command(&self.cmd[..self.cmd_len]) else {
                return Ok(());
            };
            self.cmd.copy_within(len..self.cmd_len, 0);
            self.cmd_len -= len;
            self.execute(cmd)?;
            if self.ended {
                return Ok(());
            }
        }
        Ok(())
    }

    fn execute(&mut self, cmd: Cmd) -> Result<(), TransportError> {
        let answer = self.cfg.answer_queries;
        match cmd {
            Cmd::Poll => {
                let n = usize::from(self.sensors);
                if !(self.source)(&mut self.values[..n]) {
                    self.ended = true;
                    return Ok(());
                }
                let f = self.format(false);
                let stamp = self.stamp(false, 0);
                let len = encode_record(
                    &f,
                    b'G',
                    &self.values[..n],
                    EMULATOR_STATUS,
                    Some(stamp),
                    &mut self.out,
                );
                self.stats.polls += 1;
                self.send(len)
            }
            Cmd::Start => {
                self.start(false);
                Ok(())
            }
            Cmd::Start16 if self.usb16 => {
                self.start(true);
                Ok(())
            }
            Cmd::Enable16 => {
                self.usb16 = true;
                Ok(())
            }
            Cmd::Stop => {
                self.stats.stops += 1;
                self.stream = None;
                Ok(())
            }
            Cmd::Internal(c) => {
                if c.eq_ignore_ascii_case(&b'c') {
                    self.stats.stops += 1;
                    self.stream = None;
                }
                if !answer {
                    self.stats.ignored += 1;
                    return Ok(());
                }
                let len = encode_internal_reply(c, &mut self.out);
                self.send(len)
            }
            Cmd::Query(q) if answer => {
                let mut v = [0u8; 4];
                let value: &[u8] = match q {
                    b'S' | b'N' => {
                        v[0] = self.sensors;
                        &v[..1]
                    }
                    b'U' => {
                        v[0] = u8::from(self.status_on);
                        &v[..1]
                    }
                    b'D' => {
                        v[0] = u8::from(self.timestamp_on);
                        &v[..1]
                    }
                    b'V' => {
                        let ver = self.cfg.version;
                        let len = 2 + ver[2..].iter().take_while(|&&b| b != 0).count();
                        v = ver;
                        &v[..len]
                    }
                    b'T' => {
                        v[..2].copy_from_slice(&self.period.0.to_le_bytes());
                        v[2..].copy_from_slice(&self.period.1.to_le_bytes());
                        &v
                    }
                    _ => {
                        self.stats.ignored += 1;
                        return Ok(());
                    }
                };
                self.stats.queries += 1;
                let mut out = [0u8; 8];
                let len = encode_query_reply(q, value, &mut out);
                self.transport.write(&out[..len])
            }
            Cmd::Set(c, v) if answer => {
                match c {
                    b'U' => self.status_on = v != 0,
                    b'D' => self.timestamp_on = v != 0,
                    _ => {}
                }
                self.echo(c)
            }
            Cmd::Period(w1, w2) if answer => {
                self.period = (w1, w2);
                self.echo(b'T')
            }
            Cmd::SetOther(c) if answer => self.echo(c),
            _ => {
                self.stats.ignored += 1;
                Ok(())
            }
        }
    }

    fn echo(&mut self, c: u8) -> Result<(), TransportError> {
        self.stats.sets += 1;
        let len = encode_echo(c, &mut self.out);
        self.send(len)
    }
}
