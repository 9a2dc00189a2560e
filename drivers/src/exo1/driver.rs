//! Host-side EXO-1 driver: the HELLO/IDENT/CHANNEL/START handshake state machine, sample unwrapping and clock probing over any `Transport`.

use crate::transport::wall_ns;
use std::time::{Duration, Instant};

use super::codec::{encode, DecodeError, EncodeError};
use super::decoder::{DecodeStats, StreamDecoder};
use super::messages::*;
use crate::transport::{Transport, TransportError};

/// Driver settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriverConfig {
    /// START rate; `None` = IDENT.rate_hz.
    pub rate_hz: Option<u16>,
    /// Retry interval for HELLO (no or incomplete descriptor) and START (no ACK).
    pub hello_retry: Duration,
    /// PING interval while streaming.
    pub ping_interval: Duration,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            rate_hz: None,
            hello_retry: Duration::from_millis(500),
            ping_interval: Duration::from_secs(1),
        }
    }
}

/// Counters kept by [`ExoDriver`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverStats {
    /// The frame decoder's counters.
    pub decode: DecodeStats,
    /// Transport reads that returned data.
    pub reads: u64,
    /// Samples passed on.
    pub samples: u64,
    /// Samples missing according to sequence gaps.
    pub lost_samples: u64,
    /// Words with the MAG bit, over all samples passed on.
    pub mag_words: u64,
    /// Words with the STALE bit, over all samples passed on.
    pub stale_words: u64,
    /// Samples dropped because no complete descriptor was known.
    pub no_descriptor: u64,
    /// Samples dropped because their `n` did not match the descriptor.
    pub bad_n: u64,
    /// Samples dropped because they repeated the previous sequence number.
    pub duplicates: u64,
    /// HELLOs sent.
    pub hello_sent: u64,
    /// STARTs sent.
    pub start_sent: u64,
    /// PINGs sent.
    pub ping_sent: u64,
    /// PONGs matched to a PING.
    pub pongs: u64,
    /// IDENTs received.
    pub idents: u64,
    /// Reboots detected (IDENT while streaming).
    pub reboots: u64,
    /// Descriptor events emitted.
    pub descriptors: u64,
    /// Streams that went silent and were re-handshaken.
    pub stalls: u64,
    /// IDENTs ignored because they announce more than [`MAX_CHANNELS`] channels.
    pub unsupported: u64,
}

/// What the driver tells its caller.
#[derive(Debug)]
pub enum DriverEvent<'a> {
    /// Every byte read, exactly as read, before decoding (for the recorder).
    Raw {
        /// The bytes.
        bytes: &'a [u8],
        /// Receive time, ns since UNIX epoch (the transport's, or the host clock).
        rx_time_ns: u64,
    },
    /// A complete descriptor (the first, or a changed one after a reboot or re-HELLO).
    Descriptor(&'a Descriptor),
    /// The suit acknowledged START.
    Streaming,
    /// A sample that matches the descriptor.
    Sample {
        /// The sample as decoded.
        sample: &'a Sample,
        /// Sequence number unwrapped to 64 bits (restarts after a reboot).
        seq: u64,
        /// Suit clock unwrapped to 64 bits (restarts after a reboot).
        t_us: u64,
        /// Samples missing since the previous one.
        lost: u64,
    },
    /// A STATUS message.
    Status(&'a Status),
    /// A LOG line.
    Log(&'a str),
    /// Any ACK.
    Ack(Ack),
    /// From PING/PONG: suit clock − host clock (host µs since UNIX epoch, at the midpoint).
    ClockOffset {
        /// Suit µs (unwrapped like `Sample::t_us`) minus host µs.
        offset_us: i64,
        /// Round trip time.
        rtt_us: u64,
    },
    /// IDENT arrived while streaming: the suit booted again with a new clock.
    Rebooted,
    /// A frame was rejected.
    DecodeError(DecodeError),
}

/// Why `poll` failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    /// The transport failed (`Disconnected` means reopen).
    #[error("transport failed")]
    Transport(#[from] TransportError),
    /// The suit refused START.
    #[error("suit refused START {rate_hz} Hz with result {result}")]
    StartRejected {
        /// The requested rate.
        rate_hz: u16,
        /// The ACK result code.
        result: u8,
    },
    /// A command could not be encoded (a bug).
    #[error("cannot encode command")]
    Encode(#[from] EncodeError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// HELLO sent, waiting for IDENT.
    AwaitIdent,
    /// IDENT received, collecting CHANNELs.
    Collecting,
    /// START sent, waiting for its ACK.
    AwaitAck,
    /// Streaming.
    Streaming,
    /// The suit refused START: wait for a new IDENT.
    Rejected,
}

/// 64-bit unwrapping state of sequence number and clock.
#[derive(Debug, Clone, Copy)]
struct Unwrap {
    seq: u64,
    t: u64,
}

/// Everything but the transport, the decoder and the read buffer, so that messages can be
/// handled while the decoder is borrowed.
struct Core {
    config: DriverConfig,
    opened: bool,
    phase: Phase,
    pending_ident: Option<Ident>,
    pending: [Option<ChannelDesc>; MAX_CHANNELS],
    pending_count: usize,
    collect_since: Instant,
    descriptor: Option<Descriptor>,
    valid: bool,
    rate_hz: u16,
    last_hello: Option<Instant>,
    last_start: Option<Instant>,
    last_ping: Option<Instant>,
    last_sample: Instant,
    ping: Option<(u32, u64)>,
    next_token: u32,
    unwrap: Option<Unwrap>,
    stats: DriverStats,
}

fn due(last: Option<Instant>, now: Instant, every: Duration) -> bool {
    last.is_none_or(|t| now.saturating_duration_since(t) >= every)
}

impl Core {
    fn send<T: Transport>(
        &mut self,
        tx: &mut T,
        msg: Message<'_>,
        now: Instant,
    ) -> Result<(), DriverError> {
        let mut out = [0u8; 16];
        let n = encode(&msg, &mut out)?;
        tx.write(&out[..n])?;
        match msg {
            Message::Hello => {
                self.stats.hello_sent += 1;
                self.last_hello = Some(now);
            }
            Message::Start { .. } => {
                self.stats.start_sent += 1;
                self.last_start = Some(now);
            }
            Message::Ping { token } => {
                self.stats.ping_sent += 1;
                self.last_ping = Some(now);
                self.ping = Some((token, wall_ns() / 1000));
            }
            _ => {}
        }
        Ok(())
    }

    fn send_ping<T: Transport>(&mut self, tx: &mut T, now: Instant) -> Result<(), DriverError> {
        self.next_token = self.next_token.wrapping_add(1);
        self.send(
            tx,
            Message::Ping {
                token: self.next_token,
            },
            now,
        )
    }

    /// Timer-driven writes, before each read.
    fn tick<T: Transport>(&mut self, tx: &mut T, now: Instant) -> Result<(), DriverError> {
        let retry = self.config.hello_retry;
        if !self.opened {
            self.opened = true;
            self.phase = Phase::AwaitIdent;
            return self.send(tx, Message::Hello, now);
        }
        match self.phase {
            Phase::AwaitIdent if due(self.last_hello, now, retry) => {
                self.send(tx, Message::Hello, now)?;
            }
            Phase::Collecting
                if now.saturating_duration_since(self.collect_since) >= retry
                    && due(self.last_hello, now, retry) =>
            {
                self.send(tx, Message::Hello, now)?;
            }
            Phase::AwaitAck if due(self.last_start, now, retry) => {
                self.send(
                    tx,
                    Message::Start {
                        rate_hz: self.rate_hz,
                    },
                    now,
                )?;
            }
            Phase::Streaming => {
                let stall = (retry * 4).max(Duration::from_secs(2));
                if now.saturating_duration_since(self.last_sample) >= stall {
                    // Samples stopped: the suit probably rebooted and its IDENT was lost.
                    self.stats.stalls += 1;
                    self.phase = Phase::AwaitIdent;
                    self.send(tx, Message::Hello, now)?;
                } else if due(self.last_ping, now, self.config.ping_interval) {
                    self.send_ping(tx, now)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn handle<T: Transport>(
        &mut self,
        tx: &mut T,
        msg: Result<Message<'_>, DecodeError>,
        rx_ns: u64,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        let now = Instant::now();
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                on_event(DriverEvent::DecodeError(e));
                return Ok(());
            }
        };
        match msg {
            Message::Sample(s) => self.on_sample(tx, &s, now, on_event)?,
            Message::Ident(id) => self.on_ident(tx, id, now, on_event)?,
            Message::Channel(c) => self.on_channel(tx, c, now, on_event)?,
            Message::Ack(a) => {
                on_event(DriverEvent::Ack(a));
                if a.command == msg_type::START && self.phase == Phase::AwaitAck {
                    if a.result == ACK_OK {
                        self.phase = Phase::Streaming;
                        self.last_sample = now;
                        on_event(DriverEvent::Streaming);
                        self.send_ping(tx, now)?;
                    } else {
                        self.phase = Phase::Rejected;
                        return Err(DriverError::StartRejected {
                            rate_hz: self.rate_hz,
                            result: a.result,
                        });
                    }
                }
            }
            Message::Pong(p) => {
                if let Some((token, sent_us)) = self.ping {
                    if token == p.token {
                        self.ping = None;
                        self.stats.pongs += 1;
                        let rx_us = rx_ns / 1000;
                        let rtt_us = rx_us.saturating_sub(sent_us);
                        let host_mid = (sent_us + rtt_us / 2) as i64;
                        let suit = match self.unwrap {
                            // Same 64-bit timeline as the samples (signed distance to the last one).
                            Some(u) => {
                                u.t as i64 + i64::from(p.t_us.wrapping_sub(u.t as u32) as i32)
                            }
                            None => i64::from(p.t_us),
                        };
                        on_event(DriverEvent::ClockOffset {
                            offset_us: suit - host_mid,
                            rtt_us,
                        });
                    }
                }
            }
            Message::Status(s) => on_event(DriverEvent::Status(&s)),
            Message::Log(text) => on_event(DriverEvent::Log(text)),
            // Host → suit messages echoed back: ignore.
            Message::Hello | Message::Start { .. } | Message::Stop | Message::Ping { .. } => {}
        }
        Ok(())
    }

    fn on_ident<T: Transport>(
        &mut self,
        tx: &mut T,
        id: Ident,
        now: Instant,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        self.stats.idents += 1;
        if id.channels as usize > MAX_CHANNELS {
            self.stats.unsupported += 1;
            return Ok(());
        }
        if self.phase == Phase::Streaming {
            self.stats.reboots += 1;
            on_event(DriverEvent::Rebooted);
        }
        // A new IDENT means a (possibly) new layout and a new clock.
        self.unwrap = None;
        self.valid = false;
        self.ping = None;
        let same = self.phase == Phase::Collecting && self.pending_ident == Some(id);
        if !same {
            self.pending = [None; MAX_CHANNELS];
            self.pending_count = 0;
        }
        self.pending_ident = Some(id);
        self.phase = Phase::Collecting;
        self.collect_since = now;
        self.try_complete(tx, now, on_event)
    }

    fn on_channel<T: Transport>(
        &mut self,
        tx: &mut T,
        c: ChannelDesc,
        now: Instant,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        let Some(id) = self.pending_ident else {
            return Ok(());
        };
        if self.phase != Phase::Collecting || c.index >= id.channels {
            return Ok(());
        }
        let slot = &mut self.pending[c.index as usize];
        if slot.is_none() {
            self.pending_count += 1;
        }
        *slot = Some(c);
        self.try_complete(tx, now, on_event)
    }

    fn try_complete<T: Transport>(
        &mut self,
        tx: &mut T,
        now: Instant,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        let Some(ident) = self.pending_ident else {
            return Ok(());
        };
        let n = ident.channels as usize;
        if self.pending_count < n {
            return Ok(());
        }
        let channels: Vec<ChannelDesc> = self.pending[..n].iter().flatten().copied().collect();
        let desc = Descriptor { ident, channels };
        if self.descriptor.as_ref() != Some(&desc) {
            self.descriptor = Some(desc);
            self.stats.descriptors += 1;
            if let Some(d) = &self.descriptor {
                on_event(DriverEvent::Descriptor(d));
            }
        }
        self.valid = true;
        self.rate_hz = match self.config.rate_hz {
            Some(r) if r > 0 => r,
            _ => ident.rate_hz,
        };
        self.phase = Phase::AwaitAck;
        self.send(
            tx,
            Message::Start {
                rate_hz: self.rate_hz,
            },
            now,
        )
    }

    fn on_sample<T: Transport>(
        &mut self,
        tx: &mut T,
        s: &Sample,
        now: Instant,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        let desc = match &self.descriptor {
            Some(d) if self.valid => d,
            _ => {
                self.stats.no_descriptor += 1;
                // Opened mid-stream: ask for the descriptor (rate-limited).
                if matches!(self.phase, Phase::AwaitIdent | Phase::Rejected)
                    && due(self.last_hello, now, self.config.hello_retry)
                {
                    self.send(tx, Message::Hello, now)?;
                }
                return Ok(());
            }
        };
        if s.n as usize != desc.channels.len() {
            self.stats.bad_n += 1;
            return Ok(());
        }
        let (seq, t, lost) = match self.unwrap {
            None => (u64::from(s.seq), u64::from(s.t_us), 0),
            Some(u) => {
                let dseq = s.seq.wrapping_sub(u.seq as u16);
                if dseq == 0 {
                    self.stats.duplicates += 1;
                    return Ok(());
                }
                let dt = s.t_us.wrapping_sub(u.t as u32);
                (
                    u.seq + u64::from(dseq),
                    u.t + u64::from(dt),
                    u64::from(dseq) - 1,
                )
            }
        };
        self.unwrap = Some(Unwrap { seq, t });
        self.last_sample = now;
        self.stats.samples += 1;
        self.stats.lost_samples += lost;
        for &w in s.words() {
            self.stats.mag_words += u64::from(w & WORD_MAG != 0);
            self.stats.stale_words += u64::from(w & WORD_STALE != 0);
        }
        on_event(DriverEvent::Sample {
            sample: s,
            seq,
            t_us: t,
            lost,
        });
        Ok(())
    }
}

/// Size of the driver's read buffer.
pub const READ_BUF: usize = 4096;

/// Host side of an EXO-1 suit: handshake, decoding, unwrapping and clock probing, generic over
/// the transport (no `dyn` on the hot path). Allocates only when a descriptor is built.
pub struct ExoDriver<T: Transport> {
    transport: T,
    decoder: StreamDecoder,
    buf: Box<[u8; READ_BUF]>,
    core: Core,
}

impl<T: Transport> ExoDriver<T> {
    /// A driver over `transport`; the first `poll` sends HELLO.
    pub fn new(transport: T, config: DriverConfig) -> Self {
        let now = Instant::now();
        Self {
            transport,
            decoder: StreamDecoder::new(),
            buf: Box::new([0; READ_BUF]),
            core: Core {
                config,
                opened: false,
                phase: Phase::AwaitIdent,
                pending_ident: None,
                pending: [None; MAX_CHANNELS],
                pending_count: 0,
                collect_since: now,
                descriptor: None,
                valid: false,
                rate_hz: 0,
                last_hello: None,
                last_start: None,
                last_ping: None,
                last_sample: now,
                ping: None,
                next_token: 0,
                unwrap: None,
                stats: DriverStats::default(),
            },
        }
    }

    /// Runs the state machine once: timer writes, at most one transport read (waiting at most
    /// `timeout`), then decoding and events for whatever arrived.
    pub fn poll(
        &mut self,
        timeout: Duration,
        on_event: &mut dyn FnMut(DriverEvent<'_>),
    ) -> Result<(), DriverError> {
        let Self {
            transport,
            decoder,
            buf,
            core,
        } = self;
        core.tick(transport, Instant::now())?;
        let n = transport.read(&mut buf[..], timeout)?;
        if n == 0 {
            return Ok(());
        }
        let rx_ns = transport.rx_time_ns().unwrap_or_else(wall_ns);
        let data = &buf[..n];
        core.stats.reads += 1;
        on_event(DriverEvent::Raw {
            bytes: data,
            rx_time_ns: rx_ns,
        });
        // PONG timing needs the host clock even when replaying with recorded times.
        let live_ns = if transport.rx_time_ns().is_some() {
            wall_ns()
        } else {
            rx_ns
        };
        let mut result = Ok(());
        decoder.push(data, |m| {
            if let Err(e) = core.handle(transport, m, live_ns, on_event) {
                if result.is_ok() {
                    result = Err(e);
                }
            }
        });
        core.stats.decode = *decoder.stats();
        result
    }

    /// The current complete descriptor (`None` before the first, and while re-collecting).
    pub fn descriptor(&self) -> Option<&Descriptor> {
        self.core.descriptor.as_ref().filter(|_| self.core.valid)
    }

    /// True once START was acknowledged (until a reboot or stall).
    pub fn is_streaming(&self) -> bool {
        self.core.phase == Phase::Streaming
    }

    /// The counters so far.
    pub fn stats(&self) -> &DriverStats {
        &self.core.stats
    }

    /// Gives the transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }
}
