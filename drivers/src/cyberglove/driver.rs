//! Host-side CyberGlove driver: the stop/query/start handshake with its one-second fallback, format detection from the records, live drain-to-newest or replay of every record, and `G` polling.
//!
//! Handshake (on the first poll): stop any stream ([`STOP`]), `?S` (sensor count), `?U` (status
//! byte; switched off with `U 0` when on), `?D` (timestamp; switched off with `D 0` when on),
//! `?V` (version), then `S` (or `1eu` `1S` for the 16-bit stream; nothing in poll mode, where every
//! poll sends `G`). A glove that has not answered everything within [`HANDSHAKE_TIMEOUT`] is
//! started anyway, with what it did answer, else the format seen in its records, else the
//! configured model. A live stream that goes silent for [`STALL_RESTART`] is started again.

use crate::transport::wall_ns;
use std::time::{Duration, Instant};

use super::codec::{detect_format, model_for_sensors, RecordFormat};
use super::decoder::{CyberDecoder, CyberItem, CyberStats};
use crate::glove::{GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample};
use crate::transport::{Transport, TransportError};

/// How long the driver waits for the glove to answer the handshake before it starts anyway.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(1);

/// In poll mode, how long a `G` may go unanswered before the driver sends another.
pub const POLL_RETRY: Duration = Duration::from_millis(250);

/// Live and streaming: after this long without a record, the driver sends the start command
/// again (a glove that was power-cycled or reset stops streaming).
pub const STALL_RESTART: Duration = Duration::from_secs(2);

/// Size of the driver's read buffer.
pub const READ_BUF: usize = 4096;

/// What the driver writes to stop a stream: raw `^C` (0x03, as toon stops a CyberGlove III) and
/// then the internal command `'^' 'c'` (as the asr and Shadow drivers stop a CyberGlove II).
/// A glove acts on the one it knows; the `"^c\r\n\0"` reply is recognised and ignored.
pub const STOP: &[u8] = &[0x03, b'^', b'c'];

/// Recent raw bytes kept for [`detect_format`] (two 16-bit records and then some).
const WINDOW: usize = 192;

/// While streaming, garbage bytes without a valid record after which the format is re-detected.
const REDETECT_AFTER: u64 = 256;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    Sensors,
    Status,
    StatusOff,
    Timestamp,
    TimestampOff,
    Version,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Before the first poll.
    Idle,
    /// Waiting for the answer to `Step`.
    Handshake(Step),
    /// Started (streaming, or polling with `G`).
    Running,
}

/// Renders `?V` bytes: as text when all printable, else dotted decimal.
fn version_string(v: &[u8]) -> String {
    if !v.is_empty() && v.iter().all(|b| (0x20..=0x7E).contains(b)) {
        String::from_utf8_lossy(v).into_owned()
    } else {
        v.iter()
            .map(|b| b.to_string())
            .collect::<Vec<_>>()
            .join(".")
    }
}

/// Everything but the transport, the decoder and the read buffer.
struct Core {
    expect: GloveModel,
    live: bool,
    polling: bool,
    sixteen_bit: bool,
    phase: Phase,
    handshake_timeout: Duration,
    deadline: Instant,
    /// What the glove answered so far.
    sensors: Option<u8>,
    status_on: Option<bool>,
    timestamp_on: Option<bool>,
    version: Option<String>,
    /// The format the decoder should switch to before the next byte.
    new_format: Option<RecordFormat>,
    /// The decoder's format (mirrored so items can be interpreted while it is borrowed).
    format: RecordFormat,
    info: Option<GloveInfo>,
    sample: GloveSample,
    /// Samples decoded in this poll and not handed out yet (live).
    pending: u64,
    pending_rx: u64,
    garbage: usize,
    garbage_since_record: u64,
    outstanding: Option<Instant>,
    /// Last record, and last start command (for [`STALL_RESTART`]).
    last_record: Instant,
    last_start: Instant,
    window: [u8; WINDOW],
    window_len: usize,
    stats: CyberStats,
}

impl Core {
    fn write<T: Transport>(&mut self, tx: &mut T, bytes: &[u8]) -> Result<(), TransportError> {
        self.stats.commands_sent += 1;
        tx.write(bytes)
    }

    /// Enters `step` and writes its command.
    fn enter<T: Transport>(&mut self, tx: &mut T, step: Step) -> Result<(), TransportError> {
        self.phase = Phase::Handshake(step);
        let cmd: &[u8] = match step {
            Step::Sensors => b"?S",
            Step::Status => b"?U",
            Step::StatusOff => b"U\x00",
            Step::Timestamp => b"?D",
            Step::TimestampOff => b"D\x00",
            Step::Version => b"?V",
        };
        self.write(tx, cmd)
    }

    /// Timer-driven work before each read.
    fn tick<T: Transport>(
        &mut self,
        tx: &mut T,
        now: Instant,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), TransportError> {
        match self.phase {
            Phase::Idle => {
                self.deadline = now + self.handshake_timeout;
                self.write(tx, STOP)?;
                self.enter(tx, Step::Sensors)
            }
            Phase::Handshake(_) if now >= self.deadline => self.finish(tx, true, emit),
            Phase::Running
                if !self.polling
                    && self.live
                    && now.saturating_duration_since(self.last_record) >= STALL_RESTART
                    && now.saturating_duration_since(self.last_start) >= STALL_RESTART =>
            {
                self.stats.stream_restarts += 1;
                self.start(tx, now)
            }
            Phase::Running if self.polling => {
                let due = self
                    .outstanding
                    .is_none_or(|t| now.saturating_duration_since(t) >= POLL_RETRY);
                if due {
                    self.outstanding = Some(now);
                    self.stats.polls_sent += 1;
                    tx.write(b"G")?;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Ends the handshake (answered, or timed out when `fallback`) and starts the glove.
    fn finish<T: Transport>(
        &mut self,
        tx: &mut T,
        fallback: bool,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), TransportError> {
        let detected = detect_format(&self.window[..self.window_len]);
        let format = match (self.sensors, detected) {
            (None, Some(f)) if fallback => {
                self.stats.identified_from_records += 1;
                f
            }
            (sensors, _) => RecordFormat {
                sensors: sensors.unwrap_or(RecordFormat::cyberglove(self.expect).sensors),
                status_byte: self.status_on.unwrap_or(false),
                extra: 0,
                timestamp: self.timestamp_on.unwrap_or(false),
                sixteen_bit: self.sixteen_bit,
            },
        };
        if fallback {
            self.stats.handshake_fallbacks += 1;
        } else {
            self.stats.handshakes += 1;
        }
        self.phase = Phase::Running;
        self.set_format(format);
        self.identify(emit);
        let now = Instant::now();
        self.last_record = now;
        if self.polling {
            Ok(())
        } else {
            self.start(tx, now)
        }
    }

    /// Writes the start command of the current format.
    fn start<T: Transport>(&mut self, tx: &mut T, now: Instant) -> Result<(), TransportError> {
        self.last_start = now;
        if self.format.sixteen_bit {
            self.write(tx, b"1eu")?;
            self.write(tx, b"1S")
        } else {
            self.write(tx, b"S")
        }
    }

    fn set_format(&mut self, f: RecordFormat) {
        self.format = f;
        self.new_format = Some(f);
    }

    /// Sets (or updates) the glove info from the current format; emits it when it changed.
    fn identify(&mut self, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        let model = self.format.model().unwrap_or(self.expect);
        let info = GloveInfo {
            model,
            hand: None,
            serial: None,
            version: self.version.clone(),
            full_scale: self.format.full_scale(),
        };
        if self.info.as_ref() != Some(&info) {
            self.sample = GloveSample::new(model, info.full_scale);
            self.info = Some(info);
            if let Some(i) = &self.info {
                emit(GloveEvent::Info(i));
            }
        }
    }

    fn on_reply<T: Transport>(
        &mut self,
        tx: &mut T,
        cmd: u8,
        value: &[u8],
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), TransportError> {
        let Phase::Handshake(step) = self.phase else {
            return Ok(());
        };
        match (step, cmd, value) {
            (Step::Sensors, b'S', &[n]) => {
                if model_for_sensors(n).is_some() {
                    self.sensors = Some(n);
                    self.set_format(RecordFormat {
                        sensors: n,
                        ..self.format
                    });
                } else {
                    self.stats.bad_answers += 1;
                }
                self.enter(tx, Step::Status)
            }
            (Step::Status, b'U', &[on]) => {
                self.status_on = Some(on != 0);
                if on != 0 {
                    self.enter(tx, Step::StatusOff)
                } else {
                    self.enter(tx, Step::Timestamp)
                }
            }
            (Step::StatusOff, b'U', &[]) => {
                self.status_on = Some(false);
                self.enter(tx, Step::Timestamp)
            }
            (Step::Timestamp, b'D', &[on]) => {
                self.timestamp_on = Some(on != 0);
                if on != 0 {
                    self.enter(tx, Step::TimestampOff)
                } else {
                    self.enter(tx, Step::Version)
                }
            }
            (Step::TimestampOff, b'D', &[]) => {
                self.timestamp_on = Some(false);
                self.enter(tx, Step::Version)
            }
            (Step::Version, b'V', v) => {
                self.version = Some(version_string(v));
                self.finish(tx, false, emit)
            }
            // The tail of an old stream, or an answer to an earlier question.
            _ => Ok(()),
        }
    }

    fn on_record(&mut self, values: &[u16], rx_ns: u64, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        self.garbage_since_record = 0;
        self.outstanding = None;
        if let Phase::Handshake(_) | Phase::Idle = self.phase {
            if self.live {
                // The tail of a stream the handshake is stopping.
                self.stats.stale_records += 1;
                return;
            }
            // A recording of a streaming glove: it identifies itself by its records.
            self.stats.identified_from_records += 1;
            self.phase = Phase::Running;
            self.identify(emit);
        }
        let s = &mut self.sample;
        let n = values.len().min(s.values.len());
        s.n = n as u8;
        s.values[..n].copy_from_slice(&values[..n]);
        s.present = if n >= 32 { u32::MAX } else { (1u32 << n) - 1 };
        s.seq = self.stats.samples;
        self.stats.samples += 1;
        if self.live {
            self.pending += 1;
            self.pending_rx = rx_ns;
        } else {
            emit(GloveEvent::Sample {
                sample: &self.sample,
                rx_time_ns: rx_ns,
                skipped: 0,
            });
        }
    }

    fn handle<T: Transport>(
        &mut self,
        tx: &mut T,
        item: CyberItem<'_>,
        rx_ns: u64,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), TransportError> {
        match item {
            CyberItem::Record { values, .. } => self.on_record(values, rx_ns, emit),
            CyberItem::Reply { cmd, value } => return self.on_reply(tx, cmd, value, emit),
            CyberItem::Error(_) => self.outstanding = None,
            CyberItem::Garbage(n) => {
                self.garbage += n;
                self.garbage_since_record += n as u64;
            }
        }
        Ok(())
    }

    fn remember(&mut self, data: &[u8]) {
        if data.len() >= WINDOW {
            self.window.copy_from_slice(&data[data.len() - WINDOW..]);
            self.window_len = WINDOW;
            return;
        }
        let keep = (WINDOW - data.len()).min(self.window_len);
        self.window
            .copy_within(self.window_len - keep..self.window_len, 0);
        self.window[keep..keep + data.len()].copy_from_slice(data);
        self.window_len = keep + data.len();
    }

    /// While running: a stream that stopped decoding is re-detected from the raw bytes.
    fn redetect(&mut self, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        if self.phase != Phase::Running || self.garbage_since_record < REDETECT_AFTER {
            return;
        }
        self.garbage_since_record = 0;
        if let Some(f) = detect_format(&self.window[..self.window_len]) {
            if f != self.format {
                self.stats.format_changes += 1;
                self.set_format(f);
                self.identify(emit);
            }
        }
    }
}

/// The host driver of a CyberGlove II/III over any [`Transport`] (no `dyn` on the hot path).
///
/// Allocates only when it identifies the glove; sample polls do not allocate.
pub struct CyberGloveDriver<T: Transport> {
    transport: T,
    decoder: CyberDecoder,
    buf: Box<[u8; READ_BUF]>,
    core: Core,
}

impl<T: Transport> CyberGloveDriver<T> {
    /// A driver for the glove on `transport`.
    ///
    /// `expect`: the model the operator named (18 or 22 sensors). Handshake on the first poll:
    /// stop any stream, query the sensor count (`?S`), query/disable the status byte and the
    /// timestamp as needed, query the version, then start streaming with `S`. If the glove does
    /// not answer within [`HANDSHAKE_TIMEOUT`], it is started anyway with the configured model
    /// (or the format its records show), counted in [`CyberStats::handshake_fallbacks`].
    ///
    /// `live`: drain to the newest record per poll (a `Sample` event only for the newest,
    /// `skipped` counts the rest; records during the handshake are stale and dropped). Not live
    /// (replay): every record becomes a `Sample`, and a record seen during the handshake
    /// identifies the glove at once; handshake writes go to the transport but do not matter.
    pub fn new(transport: T, expect: GloveModel, live: bool) -> Self {
        let format = RecordFormat::cyberglove(expect);
        let model = format.model().unwrap_or(GloveModel::CyberGlove22);
        CyberGloveDriver {
            transport,
            decoder: CyberDecoder::new(format),
            buf: Box::new([0; READ_BUF]),
            core: Core {
                expect: model,
                live,
                polling: false,
                sixteen_bit: false,
                phase: Phase::Idle,
                handshake_timeout: HANDSHAKE_TIMEOUT,
                deadline: Instant::now(),
                sensors: None,
                status_on: None,
                timestamp_on: None,
                version: None,
                new_format: None,
                format,
                info: None,
                sample: GloveSample::new(model, format.full_scale()),
                pending: 0,
                pending_rx: 0,
                garbage: 0,
                garbage_since_record: 0,
                outstanding: None,
                last_record: Instant::now(),
                last_start: Instant::now(),
                window: [0; WINDOW],
                window_len: 0,
                stats: CyberStats::default(),
            },
        }
    }

    /// Poll mode: after the handshake, do not stream; send `G` each poll (again after
    /// [`POLL_RETRY`] without an answer) and hand out the replies.
    pub fn polling(mut self, on: bool) -> Self {
        self.core.polling = on;
        self
    }

    /// Wait `timeout` instead of [`HANDSHAKE_TIMEOUT`] for the handshake answers (tests on a
    /// loaded machine, slow links).
    pub fn handshake_timeout(mut self, timeout: Duration) -> Self {
        self.core.handshake_timeout = timeout;
        self
    }

    /// Ask a CyberGlove III for its 16-bit USB stream (`1eu`, `1S`) instead of `S`.
    pub fn sixteen_bit(mut self, on: bool) -> Self {
        self.core.sixteen_bit = on;
        self
    }

    /// The counters so far (decoder and driver).
    pub fn stats(&self) -> &CyberStats {
        &self.core.stats
    }

    /// The record format the decoder uses now.
    pub fn format(&self) -> RecordFormat {
        self.decoder.format()
    }

    /// True once the handshake is over (answered or fallen back) and the glove was started.
    pub fn is_running(&self) -> bool {
        self.core.phase == Phase::Running
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Gives the transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }
}

impl<T: Transport> GloveDriver for CyberGloveDriver<T> {
    fn model(&self) -> GloveModel {
        self.core
            .info
            .as_ref()
            .map_or(self.core.expect, |i| i.model)
    }

    fn info(&self) -> Option<&GloveInfo> {
        self.core.info.as_ref()
    }

    /// Timer work (handshake step, fallback, `G` in poll mode), at most one read of up to
    /// `timeout`, then events: `Raw` first, then `Info` / `Sample` as decoded, then `Garbage`
    /// (one count for the read) and, live, the newest `Sample`.
    fn poll(
        &mut self,
        timeout: Duration,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) -> Result<(), GloveError> {
        let Self {
            transport,
            decoder,
            buf,
            core,
        } = self;
        core.tick(transport, Instant::now(), emit)?;
        if let Some(f) = core.new_format.take() {
            decoder.set_format(f);
        }
        let n = transport.read(&mut buf[..], timeout)?;
        if n == 0 {
            return Ok(());
        }
        let rx_ns = transport.rx_time_ns().unwrap_or_else(wall_ns);
        let data = &buf[..n];
        core.stats.reads += 1;
        emit(GloveEvent::Raw {
            bytes: data,
            rx_time_ns: rx_ns,
        });
        core.remember(data);
        let records_before = decoder.stats().records;
        let mut result = Ok(());
        let mut i = 0;
        while i < n {
            // During the handshake a reply may change the format: feed byte by byte so the
            // next byte is decoded in the new one.
            let end = if core.phase == Phase::Running {
                n
            } else {
                i + 1
            };
            decoder.push(&data[i..end], &mut |item| {
                if let Err(e) = core.handle(transport, item, rx_ns, emit) {
                    if result.is_ok() {
                        result = Err(e);
                    }
                }
            });
            if let Some(f) = core.new_format.take() {
                decoder.set_format(f);
            }
            i = end;
        }
        core.stats.take_decoder(decoder.stats());
        if core.stats.records != records_before {
            core.last_record = Instant::now();
        }
        if core.garbage > 0 {
            emit(GloveEvent::Garbage(std::mem::take(&mut core.garbage)));
        }
        if core.pending > 0 {
            let skipped = core.pending - 1;
            core.pending = 0;
            core.stats.skipped += skipped;
            emit(GloveEvent::Sample {
                sample: &core.sample,
                rx_time_ns: core.pending_rx,
                skipped,
            });
        }
        core.redetect(emit);
        if let Some(f) = core.new_format.take() {
            decoder.set_format(f);
        }
        result.map_err(GloveError::from)
    }
}
