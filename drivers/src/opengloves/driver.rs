//! Host-side OpenGloves driver: line decoding, the lock-step reply after every received line, queued force feedback and commands, drain-to-newest for live use.
//!
//! Why the reply matters: a LucidGloves firmware built with force feedback blocks after every
//! line it sends in `Serial.readBytesUntil('\n')`, whose Arduino Stream timeout is 1 s. The
//! OpenGloves driver therefore writes its queued output plus `"\n"` after *every* line it
//! receives, even when nothing is queued; a host that stays silent throttles the glove to about
//! one line per second. This driver does the same, once per received line, also when it drains
//! several lines in one poll.
//!
//! Opening a serial port asserts DTR, which resets most Arduino-class boards (the OpenGloves
//! driver relies on it): expect a second of silence and boot-loader noise first. The noise does
//! not parse (lower case, spaces) and comes out as [`GloveEvent::Garbage`]. The reset also
//! restarts the firmware's running min/max calibration (values sit at full scale / 2 until the
//! fingers have moved), so reopen the port only when it is gone.

use crate::transport::wall_ns;
use std::time::{Duration, Instant};

use super::codec::{encode_commands, Frame, HostCommand, Info, LineError, DEFAULT_FULL_SCALE};
use super::decoder::{LineDecoder, LineStats};
use crate::glove::{GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample};
use crate::transport::{SerialTransport, Transport, TransportError};

/// Size of the driver's read buffer.
pub const READ_BUF: usize = 1024;
/// Most transport reads one live poll makes while draining to the newest line.
pub const MAX_DRAIN_READS: usize = 32;
/// When no line has arrived for this long, queued output is written without waiting for one
/// (at most once per interval), so a glove that waits for `(ZA)` before streaming can be started.
pub const KICK_INTERVAL: Duration = Duration::from_secs(1);

/// Counters kept by [`OpenGlovesDriver`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OpenGlovesStats {
    /// The line decoder's counters.
    pub lines: LineStats,
    /// Transport reads that returned data.
    pub reads: u64,
    /// Samples decoded (lines with input), handed out or not.
    pub samples: u64,
    /// Samples handed out as [`GloveEvent::Sample`].
    pub handed_out: u64,
    /// Samples decoded but not handed out (live drain-to-newest).
    pub skipped: u64,
    /// Info packets received.
    pub infos: u64,
    /// Reply lines written (one per received line).
    pub replies: u64,
    /// Queued commands written.
    pub commands: u64,
    /// Writes of queued output while no lines arrived (see [`KICK_INTERVAL`]).
    pub kicks: u64,
}

/// Output waiting for the next reply. Force feedback and haptics are states: the newest wins.
#[derive(Debug, Clone, Copy, Default)]
struct Queue {
    force_feedback: Option<[u16; 5]>,
    haptic: Option<HostCommand>,
    /// `Some(true)` = `(ZA)`, `Some(false)` = `(ZZ)`; the newest wins.
    streaming: Option<bool>,
    info: bool,
}

impl Queue {
    fn push(&mut self, cmd: HostCommand) {
        match cmd {
            HostCommand::ForceFeedback(v) => self.force_feedback = Some(v),
            HostCommand::Haptic { .. } => self.haptic = Some(cmd),
            HostCommand::InfoRequest => self.info = true,
            HostCommand::StartStreaming => self.streaming = Some(true),
            HostCommand::StopStreaming => self.streaming = Some(false),
        }
    }

    fn is_empty(&self) -> bool {
        self.force_feedback.is_none()
            && self.haptic.is_none()
            && self.streaming.is_none()
            && !self.info
    }

    /// Writes the next reply line (`\n` included) into `out`; returns its length and the number
    /// of commands it carries.
    ///
    /// The LucidGloves firmware decodes any reply of 5 bytes or more by looking up the first
    /// `A`..`E` anywhere in it, so `(ZA)` in a longer line without force feedback in front would
    /// set the thumb's servo to 0. `(ZA)` therefore goes alone or behind force feedback; what does
    /// not fit that rule waits for the next reply.
    fn take(&mut self, out: &mut [u8]) -> (usize, u64) {
        let mut cmds = [HostCommand::InfoRequest; 5];
        let mut k = 0;
        let lead_ff = self.force_feedback.is_some();
        if let Some(v) = self.force_feedback.take() {
            cmds[k] = HostCommand::ForceFeedback(v);
            k += 1;
        }
        if let Some(h) = self.haptic.take() {
            cmds[k] = h;
            k += 1;
        }
        let mut za_alone = false;
        match self.streaming {
            Some(false) => {
                cmds[k] = HostCommand::StopStreaming;
                k += 1;
                self.streaming = None;
            }
            Some(true) if lead_ff || k == 0 => {
                za_alone = k == 0;
                cmds[k] = HostCommand::StartStreaming;
                k += 1;
                self.streaming = None;
            }
            _ => {}
        }
        if self.info && !za_alone {
            cmds[k] = HostCommand::InfoRequest;
            k += 1;
            self.info = false;
        }
        (encode_commands(&cmds[..k], out), k as u64)
    }
}

/// Size of the reply buffer: the longest queued line (force feedback, haptic, `(ZZ)`, `Z`, 61
/// bytes) plus room for the bare `\n` replies of a drained burst.
const REPLY_BUF: usize = 128;

/// Everything but the transport, the decoder and the read buffer, so lines can be handled while
/// the decoder is borrowed.
struct Core {
    full_scale: u16,
    live: bool,
    info: GloveInfo,
    last_info: Option<Info>,
    queue: Queue,
    sample: GloveSample,
    last_frame: Option<Frame>,
    /// Live mode: the newest sample of this poll, its receive time and sequence number.
    newest: Option<(Frame, u64, u64)>,
    /// Live mode: samples of this poll replaced by a newer one.
    skipped: u64,
    last_line_at: Option<Instant>,
    last_kick: Option<Instant>,
    stats: OpenGlovesStats,
}

impl Core {
    fn on_line(
        &mut self,
        line: Result<&Frame, LineError>,
        len: usize,
        rx_ns: u64,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) {
        let frame = match line {
            Ok(f) => f,
            Err(_) => {
                emit(GloveEvent::Garbage(len));
                return;
            }
        };
        if let Some(info) = frame.info {
            self.on_info(info, emit);
        }
        if !frame.has_input() {
            return;
        }
        let seq = self.stats.samples;
        self.stats.samples += 1;
        self.last_frame = Some(*frame);
        if self.live {
            if self.newest.replace((*frame, rx_ns, seq)).is_some() {
                self.skipped += 1;
            }
        } else {
            self.hand_out(frame, seq, rx_ns, 0, emit);
        }
    }

    fn on_info(&mut self, info: Info, emit: &mut dyn FnMut(GloveEvent<'_>)) {
        self.stats.infos += 1;
        if self.last_info != Some(info) {
            self.last_info = Some(info);
            self.info.hand = info.hand_side();
            self.info.version = info.version.map(|v| v.to_string());
        }
        emit(GloveEvent::Info(&self.info));
    }

    fn hand_out(
        &mut self,
        frame: &Frame,
        seq: u64,
        rx_ns: u64,
        skipped: u64,
        emit: &mut dyn FnMut(GloveEvent<'_>),
    ) {
        let s = &mut self.sample;
        s.present = 0;
        for (i, v) in frame.curl.iter().chain(&frame.splay).enumerate() {
            s.values[i] = v.unwrap_or(0);
            if v.is_some() {
                s.present |= 1 << i;
            }
        }
        s.seq = seq;
        self.stats.handed_out += 1;
        self.stats.skipped += skipped;
        emit(GloveEvent::Sample {
            sample: &self.sample,
            rx_time_ns: rx_ns,
            skipped,
        });
    }

    /// Writes one reply per received line: the queued output on the first, a bare `\n` on the
    /// others.
    fn reply<T: Transport>(&mut self, tx: &mut T, lines: usize) -> Result<(), TransportError> {
        if lines == 0 {
            return Ok(());
        }
        let mut out = [0u8; REPLY_BUF];
        let (mut n, cmds) = self.queue.take(&mut out);
        let mut left = lines - 1;
        loop {
            let extra = left.min(REPLY_BUF - n);
            out[n..n + extra].fill(b'\n');
            n += extra;
            left -= extra;
            tx.write(&out[..n])?;
            if left == 0 {
                break;
            }
            n = 0;
        }
        self.stats.replies += lines as u64;
        self.stats.commands += cmds;
        Ok(())
    }

    /// Writes queued output when the glove has been quiet for [`KICK_INTERVAL`].
    fn kick<T: Transport>(&mut self, tx: &mut T, now: Instant) -> Result<(), TransportError> {
        let quiet = |t: Option<Instant>| t.is_none_or(|t| now.duration_since(t) >= KICK_INTERVAL);
        if self.queue.is_empty() || !quiet(self.last_line_at) || !quiet(self.last_kick) {
            return Ok(());
        }
        self.last_kick = Some(now);
        let mut out = [0u8; REPLY_BUF];
        let (n, cmds) = self.queue.take(&mut out);
        tx.write(&out[..n])?;
        self.stats.kicks += 1;
        self.stats.commands += cmds;
        Ok(())
    }
}

/// Host side of an OpenGloves (alpha encoding) glove over any [`Transport`]: decodes lines into
/// [`GloveSample`]s (`values[0..5]` curls `A`..`E`, `[5..10]` splays `(AB)`..`(EB)`, `present`
/// bits for what each line carried) and keeps the firmware's lock-step going. Allocates only when
/// an info packet changes the glove's identity.
///
/// The full scale (1023 on AVR boards, 4095 on ESP32) is not negotiated: the operator sets it.
/// Per-joint curls, joystick, trigger and buttons are not part of [`GloveSample`]; read them from
/// [`last_frame`](Self::last_frame).
pub struct OpenGlovesDriver<T: Transport> {
    transport: T,
    decoder: Box<LineDecoder>,
    buf: Box<[u8; READ_BUF]>,
    core: Core,
}

impl<T: Transport> OpenGlovesDriver<T> {
    /// A driver over `transport` for a glove with full scale `full_scale` (0 means
    /// [`DEFAULT_FULL_SCALE`], 4095).
    ///
    /// `live`: each poll drains whatever the transport holds and hands out only the newest
    /// sample (`skipped` counts the others), still replying once per line received. Otherwise
    /// (replay) every line becomes a sample and each poll makes one read.
    pub fn new(transport: T, full_scale: u16, live: bool) -> Self {
        let full_scale = if full_scale == 0 {
            DEFAULT_FULL_SCALE
        } else {
            full_scale
        };
        Self {
            transport,
            decoder: Box::new(LineDecoder::new(full_scale)),
            buf: Box::new([0; READ_BUF]),
            core: Core {
                full_scale,
                live,
                info: GloveInfo {
                    model: GloveModel::OpenGloves,
                    hand: None,
                    serial: None,
                    version: None,
                    full_scale,
                },
                last_info: None,
                queue: Queue::default(),
                sample: GloveSample::new(GloveModel::OpenGloves, full_scale),
                last_frame: None,
                newest: None,
                skipped: 0,
                last_line_at: None,
                last_kick: None,
                stats: OpenGlovesStats::default(),
            },
        }
    }

    /// Queues a command for the next reply. Force feedback and haptics are states (the newest
    /// queued wins), `(ZA)`/`(ZZ)` replace each other, `Z` is sent once.
    pub fn queue(&mut self, cmd: HostCommand) {
        self.core.queue.push(cmd);
    }

    /// True while queued output waits for a reply.
    pub fn has_queued(&self) -> bool {
        !self.core.queue.is_empty()
    }

    /// The counters so far.
    pub fn stats(&self) -> &OpenGlovesStats {
        &self.core.stats
    }

    /// The newest line that carried input, with everything it carried.
    pub fn last_frame(&self) -> Option<&Frame> {
        self.core.last_frame.as_ref()
    }

    /// The configured full scale.
    pub fn full_scale(&self) -> u16 {
        self.core.full_scale
    }

    /// True when draining to the newest line (live), false when every line is handed out (replay).
    pub fn is_live(&self) -> bool {
        self.core.live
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

impl OpenGlovesDriver<SerialTransport> {
    /// Opens the glove's serial port at [`super::BAUD`] 8N1 (which resets an Arduino-class
    /// board, see the module docs) and wraps it in a driver.
    pub fn open(path: &str, full_scale: u16, live: bool) -> Result<Self, TransportError> {
        Ok(Self::new(
            SerialTransport::open(path, super::BAUD)?,
            full_scale,
            live,
        ))
    }
}

impl<T: Transport> GloveDriver for OpenGlovesDriver<T> {
    fn model(&self) -> GloveModel {
        GloveModel::OpenGloves
    }

    /// Always known: model and full scale come from the configuration; hand and version are
    /// filled in by an info packet (the LucidGloves firmware sends none).
    fn info(&self) -> Option<&GloveInfo> {
        Some(&self.core.info)
    }

    /// Writes queued output if the glove has been quiet, then reads (waiting at most `timeout`
    /// for the first byte; live mode then drains without waiting), emitting `Raw` for every read,
    /// `Info` for info packets, `Garbage` for rejected lines and `Sample`s, and replies once per
    /// received line. Samples decoded before a transport error are handed out before it is
    /// returned.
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
        core.kick(transport, Instant::now())?;
        core.newest = None;
        core.skipped = 0;
        let reads = if core.live { MAX_DRAIN_READS } else { 1 };
        let mut result = Ok(());
        for k in 0..reads {
            let wait = if k == 0 { timeout } else { Duration::ZERO };
            let n = match transport.read(&mut buf[..], wait) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) => {
                    result = Err(e.into());
                    break;
                }
            };
            let rx_ns = transport.rx_time_ns().unwrap_or_else(wall_ns);
            let data = &buf[..n];
            core.stats.reads += 1;
            emit(GloveEvent::Raw {
                bytes: data,
                rx_time_ns: rx_ns,
            });
            let mut lines = 0;
            decoder.push_with_len(data, &mut |line, len| {
                lines += 1;
                core.on_line(line, len, rx_ns, emit);
            });
            core.stats.lines = *decoder.stats();
            if lines > 0 {
                core.last_line_at = Some(Instant::now());
            }
            if let Err(e) = core.reply(transport, lines) {
                result = Err(e.into());
                break;
            }
        }
        if let Some((frame, rx_ns, seq)) = core.newest.take() {
            let skipped = std::mem::take(&mut core.skipped);
            core.hand_out(&frame, seq, rx_ns, skipped, emit);
        }
        result
    }
}
