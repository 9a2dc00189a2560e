//! The gloves of a take solved as [`crate::recording::visit_take`] hands their reads on, each solved hand set
//! aside in a temporary file, then joined to the streamed body poses as [`pipeline::join_hands`] joins them
//! (each pose gets the newest hand sample received at or before its host time on the suit's final clock).
//! Each solved hand can also be handed on as it is solved (`eval` measures it against the take's truth).

use super::export::TimedPose;
use super::replay::SUIT_DEVICE;
use crate::formats::scratch::Scratch;
use crate::recording::{TakeMessage, TakeVisitor, Topic};
use anyhow::Context;
use glam::Quat;
use mocap_drivers::{GloveDriver, GloveError, GloveEvent, Hand, Transport, TransportError};
use mocap_solve::gloves::GloveCalibration;
use mocap_solve::hand::finger_bone;
use mocap_solve::pipeline::{self, GloveDevice, GlovePipeline, HandSolved, HostClock};
use mocap_solve::solver::{SolverConfig, BONES};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::FileExt;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Finger bones a hand's angles write (five fingers, three segments).
const FINGER_BONES: usize = 15;
/// One solved hand in a [`HandSpill`]: receive time, then the finger bones' local rotations.
const RECORD: usize = 8 + FINGER_BONES * 16;
/// Records read from a [`HandSpill`] at a time.
const BLOCK: u64 = 512;

/// The reads of one device handed to its driver one at a time (shared with the boxed driver).
#[derive(Default)]
struct Feed {
    data: Vec<u8>,
    offset: usize,
    rx_ns: u64,
    done: bool,
}

#[derive(Clone, Default)]
struct FeedTransport(Arc<Mutex<Feed>>);

impl Transport for FeedTransport {
    fn read(&mut self, buf: &mut [u8], _timeout: Duration) -> Result<usize, TransportError> {
        let mut f = self.0.lock().map_err(|_| TransportError::Disconnected)?;
        if f.offset >= f.data.len() {
            return if f.done {
                Err(TransportError::Disconnected)
            } else {
                Ok(0)
            };
        }
        let n = (f.data.len() - f.offset).min(buf.len());
        buf[..n].copy_from_slice(&f.data[f.offset..f.offset + n]);
        f.offset += n;
        Ok(n)
    }

    fn write(&mut self, _data: &[u8]) -> Result<(), TransportError> {
        Ok(())
    }

    fn rx_time_ns(&self) -> Option<u64> {
        self.0.lock().ok().map(|f| f.rx_ns)
    }
}

/// One glove's hands solved so far, in a temporary file (removed when dropped).
pub(super) struct HandSpill {
    hand: Hand,
    out: Option<BufWriter<File>>,
    file: Option<File>,
    len: u64,
    /// The block last read: its first record's index and its bytes.
    block: (u64, Vec<u8>),
    /// Records at or before the last looked-up host time, and that time.
    cursor: (u64, u64),
    /// Last: the file is removed after its handles are closed.
    _scratch: Scratch,
}

impl HandSpill {
    fn new(hand: Hand) -> anyhow::Result<Self> {
        let (f, scratch) = Scratch::create("hands")?;
        Ok(HandSpill {
            hand,
            out: Some(BufWriter::with_capacity(1 << 16, f)),
            file: None,
            len: 0,
            block: (u64::MAX, Vec::new()),
            cursor: (0, 0),
            _scratch: scratch,
        })
    }

    fn push(&mut self, h: &pipeline::HandSolved) -> anyhow::Result<()> {
        let mut local = [Quat::IDENTITY; BONES];
        h.angles.write_local(self.hand, &mut local);
        let mut rec = [0u8; RECORD];
        rec[..8].copy_from_slice(&h.rx_ns.to_le_bytes());
        for f in 0..5 {
            for s in 0..3 {
                let q = local[finger_bone(self.hand, f, s)].to_array();
                for (k, v) in q.iter().enumerate() {
                    let o = 8 + ((f * 3 + s) * 4 + k) * 4;
                    rec[o..o + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
        self.out
            .as_mut()
            .context("hands already read")?
            .write_all(&rec)
            .context("writing the hands' temporary file")?;
        self.len += 1;
        Ok(())
    }

    /// Record `i` (read through a block cache).
    fn record(&mut self, i: u64) -> anyhow::Result<&[u8]> {
        if let Some(out) = self.out.take() {
            self.file = Some(out.into_inner().map_err(|e| e.into_error())?);
        }
        let first = i / BLOCK * BLOCK;
        if self.block.0 != first {
            let n = (self.len - first).min(BLOCK) as usize;
            self.block.1.resize(n * RECORD, 0);
            self.file
                .as_ref()
                .context("hands not written")?
                .read_exact_at(&mut self.block.1, first * RECORD as u64)
                .context("reading the hands' temporary file")?;
            self.block.0 = first;
        }
        let o = (i - first) as usize * RECORD;
        Ok(&self.block.1[o..o + RECORD])
    }

    fn rx_of(&mut self, i: u64) -> anyhow::Result<u64> {
        let r = self.record(i)?;
        Ok(u64::from_le_bytes(r[..8].try_into().expect("8")))
    }

    /// How many hands were received at or before `host` (hands are in receive order): forward from the last
    /// look-up when time moved on, a binary search when it went back.
    fn count_at(&mut self, host: u64) -> anyhow::Result<u64> {
        let (mut i, last) = self.cursor;
        if host < last {
            let (mut lo, mut hi) = (0, i);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if self.rx_of(mid)? <= host {
                    lo = mid + 1;
                } else {
                    hi = mid;
                }
            }
            i = lo;
        } else {
            while i < self.len && self.rx_of(i)? <= host {
                i += 1;
            }
        }
        self.cursor = (i, host);
        Ok(i)
    }

    /// Puts the newest hand received at or before `host` on the pose's finger bones (none: unchanged).
    fn apply(&mut self, host: u64, p: &mut TimedPose) -> anyhow::Result<()> {
        let i = self.count_at(host)?;
        if i == 0 {
            return Ok(());
        }
        let hand = self.hand;
        let r = self.record(i - 1)?;
        let f32_at = |o: usize| f32::from_le_bytes(r[o..o + 4].try_into().expect("4"));
        for f in 0..5 {
            for s in 0..3 {
                let o = 8 + (f * 3 + s) * 16;
                p.local[finger_bone(hand, f, s)] =
                    Quat::from_xyzw(f32_at(o), f32_at(o + 4), f32_at(o + 8), f32_at(o + 12));
            }
        }
        Ok(())
    }
}

/// One glove of a take, solved: its device, its calibration at the end of the take (with the glove's serial,
/// as [`pipeline::replay_glove`] gives it) and its hands set aside.
pub(super) struct SolvedGlove {
    pub device: GloveDevice,
    pub calibration: Option<GloveCalibration>,
    spill: HandSpill,
}

/// The gloves of a take, solved and set aside (none for a suit-only take).
#[derive(Default)]
pub(super) struct Hands(Vec<SolvedGlove>);

impl Hands {
    /// The gloves, in the take's device order.
    pub(super) fn gloves(&self) -> &[SolvedGlove] {
        &self.0
    }

    /// Puts each glove's hand on a body pose (`clock`: the suit's clock at the end of the take, as
    /// [`pipeline::join_hands`] maps poses; gloves in the take's device order).
    pub(super) fn join(&mut self, clock: &HostClock, p: &mut TimedPose) -> anyhow::Result<()> {
        let Some(host) = clock.host_ns(p.t_us) else {
            return Ok(());
        };
        for g in &mut self.0 {
            g.spill.apply(host, p)?;
        }
        Ok(())
    }
}

/// One glove being solved.
struct Glove {
    device: GloveDevice,
    index: Option<usize>,
    feed: FeedTransport,
    driver: Box<dyn GloveDriver>,
    pipe: GlovePipeline,
    spill: HandSpill,
}

impl Glove {
    /// Polls the driver until the fed read is used up (or, once `done`, until the reads are over); each hand
    /// solved is set aside and handed to `on_hand`.
    fn drain(&mut self, on_hand: &mut OnHand<'_>) -> anyhow::Result<()> {
        loop {
            let left = {
                let f = self
                    .feed
                    .0
                    .lock()
                    .map_err(|_| anyhow::anyhow!("feed poisoned"))?;
                f.done || f.offset < f.data.len()
            };
            if !left {
                return Ok(());
            }
            let Glove {
                driver,
                pipe,
                spill,
                ..
            } = self;
            let mut failed = Ok(());
            let r = driver.poll(Duration::from_millis(1), &mut |ev| {
                if let GloveEvent::Sample {
                    sample, rx_time_ns, ..
                } = ev
                {
                    pipe.on_sample(rx_time_ns, sample, &mut |h| {
                        if failed.is_ok() {
                            failed = spill.push(h).and_then(|()| on_hand(h));
                        }
                    });
                }
            });
            failed?;
            match r {
                Ok(()) => {}
                Err(GloveError::Transport(TransportError::Disconnected)) => return Ok(()),
                Err(e) => {
                    return Err(e)
                        .with_context(|| format!("replaying glove {}", self.device.device))
                }
            }
        }
    }
}

/// What each solved hand of a glove is handed to.
pub(super) type OnHand<'a> = dyn FnMut(&HandSolved) -> anyhow::Result<()> + 'a;

/// Solves every glove of the take at `path` (`devices`: its glove devices) in one streaming pass, with a
/// stored calibration's gloves where they match, as [`pipeline::replay_take`] does; each hand solved goes to
/// `on_hand` with its glove's index in `devices`.
pub(super) fn stream_gloves(
    path: &Path,
    devices: Vec<GloveDevice>,
    cfg: &SolverConfig,
    on_hand: &mut dyn FnMut(usize, &HandSolved) -> anyhow::Result<()>,
) -> anyhow::Result<Hands> {
    struct Pass<'a>(
        Vec<Glove>,
        &'a mut dyn FnMut(usize, &HandSolved) -> anyhow::Result<()>,
    );
    impl TakeVisitor for Pass<'_> {
        fn wants(&self, topic: Topic) -> bool {
            topic == Topic::Raw
        }
        fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
            match m {
                TakeMessage::Device { index, name, .. } if name != SUIT_DEVICE => {
                    for g in self.0.iter_mut().filter(|g| g.device.device == name) {
                        g.index = Some(index);
                    }
                }
                TakeMessage::Raw {
                    device,
                    log_ns,
                    data,
                } => {
                    let on_hand = &mut *self.1;
                    for (i, g) in self.0.iter_mut().enumerate() {
                        if g.index != Some(device) {
                            continue;
                        }
                        {
                            let mut f = g
                                .feed
                                .0
                                .lock()
                                .map_err(|_| anyhow::anyhow!("feed poisoned"))?;
                            f.data.clear();
                            f.data.extend_from_slice(data);
                            f.offset = 0;
                            f.rx_ns = log_ns;
                        }
                        g.drain(&mut |h| on_hand(i, h))?;
                    }
                }
                _ => {}
            }
            Ok(())
        }
    }
    let mut gloves = Vec::new();
    for dev in devices {
        let cal = cfg
            .gloves
            .iter()
            .find(|c| c.hand_side() == Some(dev.hand) && c.glove_model() == Some(dev.model))
            .cloned()
            .map(|mut c| {
                c.source = "stored".into();
                c
            });
        let feed = FeedTransport::default();
        gloves.push(Glove {
            driver: pipeline::glove_driver(
                dev.model,
                feed.clone(),
                dev.full_scale,
                Some(dev.hand),
                false,
            ),
            pipe: GlovePipeline::new(dev.model, dev.hand, dev.full_scale, cal, cfg.hold_s),
            spill: HandSpill::new(dev.hand)?,
            feed,
            index: None,
            device: dev,
        });
    }
    let mut pass = Pass(gloves, on_hand);
    crate::recording::visit_take(path, &mut pass)?;
    let mut out = Vec::new();
    for (i, mut g) in pass.0.into_iter().enumerate() {
        g.feed
            .0
            .lock()
            .map_err(|_| anyhow::anyhow!("feed poisoned"))?
            .done = true;
        g.drain(&mut |h| (pass.1)(i, h))?;
        let mut calibration = g.pipe.calibration().cloned();
        if let Some(c) = calibration.as_mut() {
            c.serial = g.device.serial.clone();
        }
        out.push(SolvedGlove {
            device: g.device,
            calibration,
            spill: g.spill,
        });
    }
    Ok(Hands(out))
}
