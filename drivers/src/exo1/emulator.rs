//! EXO-1 suit emulator (device side) over any `Transport`, and the default full-body layout, for tests and demos.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::codec::{encode, MAX_FRAME};
use super::decoder::StreamDecoder;
use super::messages::*;
use crate::transport::{Transport, TransportError};

/// Where the emulator's samples come from.
pub trait SampleSource: Send {
    /// Fill `out` with the next sample to send (`seq` and `t_us` are set by the emulator);
    /// `false` = end of take.
    fn next_sample(&mut self, out: &mut Sample) -> bool;
}

impl<F: FnMut(&mut Sample) -> bool + Send> SampleSource for F {
    fn next_sample(&mut self, out: &mut Sample) -> bool {
        self(out)
    }
}

/// A source that plays a list of samples (once, or looping forever).
#[derive(Debug, Clone)]
pub struct VecSource {
    samples: Vec<Sample>,
    next: usize,
    looping: bool,
}

impl VecSource {
    /// Plays `samples` in order; with `looping` starts over at the end.
    pub fn new(samples: Vec<Sample>, looping: bool) -> Self {
        Self {
            samples,
            next: 0,
            looping,
        }
    }
}

impl SampleSource for VecSource {
    fn next_sample(&mut self, out: &mut Sample) -> bool {
        if self.next >= self.samples.len() {
            if !self.looping || self.samples.is_empty() {
                return false;
            }
            self.next = 0;
        }
        *out = self.samples[self.next];
        self.next += 1;
        true
    }
}

/// Emulator settings.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// The layout the emulated suit announces.
    pub descriptor: Descriptor,
    /// Pace samples by the wall clock; otherwise as fast as possible.
    pub realtime: bool,
    /// Send LOG "boot ok" and IDENT on start, as a suit does when plugged in.
    pub boot_log: bool,
    /// Suit clock at start, µs (set near `u32::MAX` to test wrapping).
    pub t0_us: u32,
    /// STATUS interval while streaming, seconds (0 = never).
    pub status_every_s: f32,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            descriptor: default_layout(),
            realtime: true,
            boot_log: true,
            t0_us: 0,
            status_every_s: 1.0,
        }
    }
}

/// What an emulator run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Samples sent.
    pub samples: u64,
    /// Samples whose write failed (counted in STATUS.dropped).
    pub dropped: u64,
    /// HELLOs answered.
    pub hellos: u64,
    /// STARTs received.
    pub starts: u64,
    /// STOPs received.
    pub stops: u64,
    /// PINGs answered.
    pub pings: u64,
    /// STATUS messages sent.
    pub statuses: u64,
    /// Frames the emulator could not decode.
    pub rx_errors: u64,
}

struct Stream {
    rate_hz: u16,
    /// Wall clock and suit clock when streaming started.
    start: Instant,
    start_us: u64,
    /// Samples sent since START.
    k: u64,
    last_status_us: u64,
}

/// Device side of EXO-1: answers HELLO, START, STOP and PING and streams samples from a source.
pub struct SuitEmulator<T: Transport, S: SampleSource> {
    transport: T,
    source: S,
    cfg: EmulatorConfig,
    decoder: StreamDecoder,
    out: [u8; MAX_FRAME],
    rx: [u8; 1024],
    begun: Instant,
    /// Suit clock (µs since t0, before wrapping) in non-realtime mode.
    virtual_us: u64,
    stream: Option<Stream>,
    seq: u16,
    sample: Sample,
    stats: EmulatorStats,
}

impl<T: Transport, S: SampleSource> SuitEmulator<T, S> {
    /// An emulator talking over `transport`.
    pub fn new(transport: T, source: S, cfg: EmulatorConfig) -> Self {
        Self {
            transport,
            source,
            cfg,
            decoder: StreamDecoder::new(),
            out: [0; MAX_FRAME],
            rx: [0; 1024],
            begun: Instant::now(),
            virtual_us: 0,
            stream: None,
            seq: 0,
            sample: Sample::default(),
            stats: EmulatorStats::default(),
        }
    }

    /// Gives the transport back (keeping it alive keeps a pty pair open).
    pub fn into_transport(self) -> T {
        self.transport
    }

    /// The counters so far.
    pub fn stats(&self) -> &EmulatorStats {
        &self.stats
    }

    /// Suit clock in µs since t0, not yet wrapped to 32 bits.
    fn clock_us(&self) -> u64 {
        if self.cfg.realtime {
            self.begun.elapsed().as_micros() as u64
        } else {
            self.virtual_us
        }
    }

    fn suit_t(&self, us: u64) -> u32 {
        self.cfg.t0_us.wrapping_add(us as u32)
    }

    /// Runs until the source ends (after START), the transport disconnects or `stop` is set.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<EmulatorStats, TransportError> {
        match self.run_inner(stop) {
            Ok(()) | Err(TransportError::Disconnected) => Ok(self.stats),
            Err(e) => Err(e),
        }
    }

    fn run_inner(&mut self, stop: &AtomicBool) -> Result<(), TransportError> {
        self.begun = Instant::now();
        if self.cfg.boot_log {
            send(&mut self.transport, &mut self.out, &Message::Log("boot ok"))?;
            let ident = Message::Ident(self.cfg.descriptor.ident);
            send(&mut self.transport, &mut self.out, &ident)?;
        }
        while !stop.load(Ordering::Relaxed) {
            let timeout = match &self.stream {
                None => Duration::from_millis(20),
                Some(_) if !self.cfg.realtime => Duration::ZERO,
                Some(st) => {
                    let due = st.start + period(st.rate_hz, st.k);
                    due.saturating_duration_since(Instant::now())
                        .min(Duration::from_millis(20))
                }
            };
            let n = self.transport.read(&mut self.rx, timeout)?;
            if n > 0 {
                self.handle_rx(n)?;
            }
            if !self.stream_due()? {
                return Ok(());
            }
        }
        Ok(())
    }

    /// Sends the samples that are due; `false` when the source ended.
    fn stream_due(&mut self) -> Result<bool, TransportError> {
        loop {
            let Some(st) = &self.stream else {
                return Ok(true);
            };
            let offset = period(st.rate_hz, st.k);
            if self.cfg.realtime && st.start + offset > Instant::now() {
                return Ok(true);
            }
            let t = st.start_us + offset.as_micros() as u64;
            self.sample.seq = self.seq;
            if !self.source.next_sample(&mut self.sample) {
                return Ok(false);
            }
            self.sample.seq = self.seq;
            self.sample.t_us = self.suit_t(t);
            if !self.cfg.realtime {
                self.virtual_us = t;
            }
            match send(
                &mut self.transport,
                &mut self.out,
                &Message::Sample(self.sample),
            ) {
                Ok(()) => self.stats.samples += 1,
                Err(TransportError::WriteTimeout) => self.stats.dropped += 1,
                Err(e) => return Err(e),
            }
            self.seq = self.seq.wrapping_add(1);
            let every_us = (self.cfg.status_every_s * 1e6) as u64;
            let Some(st) = &mut self.stream else {
                return Ok(true);
            };
            st.k += 1;
            let status_due = every_us > 0 && t.saturating_sub(st.last_status_us) >= every_us;
            if status_due {
                st.last_status_us = t;
            }
            if status_due {
                let status = Status {
                    battery_mv: 3900,
                    temp_c10: 312,
                    dropped: self.stats.dropped.min(u64::from(u16::MAX)) as u16,
                    rx_errors: self.stats.rx_errors.min(u64::from(u16::MAX)) as u16,
                };
                send(&mut self.transport, &mut self.out, &Message::Status(status))?;
                self.stats.statuses += 1;
            }
            if !self.cfg.realtime {
                return Ok(true);
            }
        }
    }

    fn handle_rx(&mut self, n: usize) -> Result<(), TransportError> {
        let now_us = self.clock_us();
        let Self {
            transport,
            decoder,
            out,
            rx,
            cfg,
            stream,
            stats,
            ..
        } = self;
        let now_t = cfg.t0_us.wrapping_add(now_us as u32);
        let mut result = Ok(());
        decoder.push(&rx[..n], |m| {
            if result.is_err() {
                return;
            }
            let r = match m {
                Err(_) => {
                    stats.rx_errors += 1;
                    Ok(())
                }
                Ok(Message::Hello) => {
                    stats.hellos += 1;
                    answer_hello(transport, out, &cfg.descriptor)
                }
                Ok(Message::Start { rate_hz }) => {
                    stats.starts += 1;
                    let ok = rate_hz >= 1 && rate_hz <= cfg.descriptor.ident.max_rate_hz;
                    let ack = Ack {
                        command: msg_type::START,
                        result: if ok { ACK_OK } else { ACK_BAD_ARGUMENT },
                    };
                    let r = send(transport, out, &Message::Ack(ack));
                    if ok {
                        *stream = Some(Stream {
                            rate_hz,
                            start: Instant::now(),
                            start_us: now_us,
                            k: 0,
                            last_status_us: now_us,
                        });
                    }
                    r
                }
                Ok(Message::Stop) => {
                    stats.stops += 1;
                    *stream = None;
                    let ack = Ack {
                        command: msg_type::STOP,
                        result: ACK_OK,
                    };
                    send(transport, out, &Message::Ack(ack))
                }
                Ok(Message::Ping { token }) => {
                    stats.pings += 1;
                    let pong = Pong { token, t_us: now_t };
                    send(transport, out, &Message::Pong(pong))
                }
                // Suit → host messages sent to the suit: ignore.
                Ok(_) => Ok(()),
            };
            if r.is_err() {
                result = r;
            }
        });
        result
    }
}

/// Time of sample `k` after START at `rate_hz`, computed from `k` so that no drift accumulates.
fn period(rate_hz: u16, k: u64) -> Duration {
    let rate = u64::from(rate_hz.max(1));
    Duration::from_nanos(k.saturating_mul(1_000_000_000) / rate)
}

fn send<T: Transport>(tx: &mut T, out: &mut [u8], msg: &Message<'_>) -> Result<(), TransportError> {
    // `out` is MAX_FRAME bytes and messages come from valid structs, so this cannot fail; a
    // message that does not encode is skipped rather than sent broken.
    match encode(msg, out) {
        Ok(n) => tx.write(&out[..n]),
        Err(_) => Ok(()),
    }
}

fn answer_hello<T: Transport>(
    tx: &mut T,
    out: &mut [u8],
    d: &Descriptor,
) -> Result<(), TransportError> {
    send(tx, out, &Message::Ident(d.ident))?;
    for c in &d.channels {
        send(tx, out, &Message::Channel(*c))?;
    }
    Ok(())
}

/// A rotary 14-bit channel description.
pub fn rotary(index: u8, bone: &str, stage: u8, axis: [i8; 3]) -> ChannelDesc {
    ChannelDesc {
        index,
        kind: ChannelKind::Rotary,
        bits: 14,
        bone: nul_pad(bone),
        stage,
        axis,
        range_min: 0.0,
        range_max: 0.0,
    }
}

/// A linear channel description.
pub fn linear(index: u8, bone: &str, bits: u8, range_min: f32, range_max: f32) -> ChannelDesc {
    ChannelDesc {
        index,
        kind: ChannelKind::Linear,
        bits,
        bone: nul_pad(bone),
        stage: 0,
        axis: [1, 0, 0],
        range_min,
        range_max,
    }
}

/// The default full-body layout of firmware 1.x (44 channels), serial "EXO1-000001", firmware
/// 1.4, 240 Hz of at most 1000 Hz. The channels equal those of `captures/exo1-walk.bin`.
pub fn default_layout() -> Descriptor {
    const X: [i8; 3] = [1, 0, 0];
    const Y: [i8; 3] = [0, 1, 0];
    const Z: [i8; 3] = [0, 0, 1];
    let joints: &[(&str, &[[i8; 3]])] = &[
        ("Spine", &[X, Z, Y]),
        ("Neck", &[X, Z, Y]),
        ("LeftShoulder", &[Y, Z]),
        ("LeftUpperArm", &[[1, 1, -1], [0, -1, -1], X]),
        ("LeftLowerArm", &[[0, -1, 0], X]),
        ("LeftHand", &[Z, Y]),
        ("RightShoulder", &[Y, Z]),
        ("RightUpperArm", &[[-1, 1, -1], [0, 1, 1], [-1, 0, 0]]),
        ("RightLowerArm", &[Y, [-1, 0, 0]]),
        ("RightHand", &[Z, Y]),
        ("LeftUpperLeg", &[X, Z, Y]),
        ("LeftLowerLeg", &[X]),
        ("LeftFoot", &[X, Z]),
        ("RightUpperLeg", &[X, Z, Y]),
        ("RightLowerLeg", &[X]),
        ("RightFoot", &[X, Z]),
    ];
    let mut channels = Vec::with_capacity(44);
    for (bone, axes) in joints {
        for (stage, axis) in axes.iter().enumerate() {
            channels.push(rotary(channels.len() as u8, bone, stage as u8, *axis));
        }
    }
    for bone in [
        "LeftUpperArm",
        "LeftLowerArm",
        "RightUpperArm",
        "RightLowerArm",
        "LeftUpperLeg",
        "LeftLowerLeg",
        "RightUpperLeg",
        "RightLowerLeg",
    ] {
        channels.push(linear(channels.len() as u8, bone, 12, 0.20, 0.55));
    }
    Descriptor {
        ident: Ident {
            proto: 1,
            fw_major: 1,
            fw_minor: 4,
            serial: nul_pad("EXO1-000001"),
            channels: channels.len() as u8,
            max_rate_hz: 1000,
            rate_hz: 240,
        },
        channels,
    }
}
