//! BVH written as the frames come: the header with the frame count known up front (from the [`Plan`]), then
//! one line per frame. Each frame's channel values (Euler angles) are computed part on the caller's thread,
//! part on a thread of its own, which then formats each value by a fixed-precision formatter that prints
//! exactly what `format!("{v:.6}")` prints (integer arithmetic on the float's bits, correctly rounded, ties
//! to even) and writes the text from one buffer: byte for byte [`Bvh::write`]'s text at a
//! fraction of the cost.
//!
//! [`Plan`]: super::export::Plan
//! [`Bvh::write`]: crate::formats::bvh::Bvh::write

use super::export::{BvhLayout, TimedPose};
use crate::formats::bvh::{quat_to_euler, Channel};
use anyhow::Context;
use glam::Quat;
use mocap_solve::solver::BONES;
use std::io::Write;
use std::path::Path;

/// Frames handed to the writing thread at a time.
const BATCH: usize = 64;
/// The text is written once this many bytes of it wait (a few batches: fewer, larger writes).
const WRITE_BYTES: usize = 256 << 10;
/// Batches waiting for the writing thread at most: the producer blocks while the queue is full, so memory
/// stays bounded (`QUEUE + 2` batches exist at most, about 70 kB each for the humanoid) and no frame is
/// dropped. Written batches go back to the producer for reuse.
const QUEUE: usize = 4;
/// Of the joints' Euler angles, the share (in fifths) the caller's thread computes; the writing thread
/// computes the others, then formats: the two threads then take about as long in an export's writing pass.
const CALLER_FIFTHS: usize = 3;
/// The rotation order of every joint in the file.
const ORDER: [Channel; 3] = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];

/// Frames on their way to the writing thread: each frame's row of channel values, the caller's joints filled
/// in, and the rotations of the writer's joints.
#[derive(Default)]
struct Batch {
    rows: Vec<f32>,
    rotations: Vec<Quat>,
}

/// A joint's last Euler conversion: its inputs' bits and its result. [`quat_to_euler`] is a pure function, so
/// the same bits in give the same angles out: a joint that does not move (the fingers of a suit without
/// gloves) is converted once, not every frame.
#[derive(Clone, Copy, Default)]
struct Memo {
    input: Option<([u32; 4], Option<[u32; 3]>)>,
    out: [f32; 3],
}

/// Each joint's Euler angles into `row` at its channel (continuous with `prev`, the previous frame's row);
/// `memo` holds one [`Memo`] per joint.
fn euler_into(
    joints: &[(usize, usize)],
    rotation: impl Fn(usize, usize) -> Quat,
    prev: Option<&[f32]>,
    row: &mut [f32],
    memo: &mut [Memo],
) {
    for ((n, &(ji, o)), m) in joints.iter().enumerate().zip(memo) {
        let p3 = prev.map(|p| [p[o], p[o + 1], p[o + 2]]);
        let q = rotation(n, ji);
        let input = Some((
            q.to_array().map(f32::to_bits),
            p3.map(|p| p.map(f32::to_bits)),
        ));
        if m.input != input {
            m.out = quat_to_euler(q, ORDER, p3);
            m.input = input;
        }
        row[o..o + 3].copy_from_slice(&m.out);
    }
}

/// A BVH file being written frame by frame: each frame's channel values are computed (part on the caller's
/// thread), then go in batches through a bounded queue to a thread of its own that computes the rest,
/// formats and writes them.
pub struct BvhStream {
    tx: Option<crossbeam_channel::Sender<Batch>>,
    free: crossbeam_channel::Receiver<Batch>,
    worker: Option<std::thread::JoinHandle<anyhow::Result<usize>>>,
    /// The caller's joints and the writer's: (bone, first channel).
    mine: Vec<(usize, usize)>,
    theirs: Vec<(usize, usize)>,
    /// The caller's joints' last conversions.
    memo: Vec<Memo>,
    batch: Batch,
    prev: Vec<f32>,
    channels: usize,
    frames: usize,
    queued: usize,
    /// The file under its name once finished ([`crate::formats::outfile::Output`]).
    output: Option<crate::formats::outfile::Output>,
}

impl BvhStream {
    /// Creates `path` and writes the header of a file of `frames` frames (on the writing thread).
    pub fn create(path: &Path, layout: &BvhLayout, frames: usize) -> anyhow::Result<Self> {
        let (f, output) = crate::formats::outfile::Output::create(path)?;
        let head = layout.header.write();
        let (hierarchy, rest) = head
            .rsplit_once("MOTION\nFrames: 0\n")
            .context("BVH header without a MOTION section")?;
        let header = format!("{hierarchy}MOTION\nFrames: {frames}\n{rest}");
        let ch = layout.channels();
        let mut mine = layout.rotations();
        mine.retain(|&(ji, _)| ji < BONES);
        let theirs = mine.split_off((mine.len() * CALLER_FIFTHS).div_ceil(5));
        let joints = theirs.clone();
        let (tx, rx) = crossbeam_channel::bounded::<Batch>(QUEUE);
        // Room for every batch there can be, so returning one never blocks.
        let (give_back, free) = crossbeam_channel::bounded::<Batch>(QUEUE + 2);
        let worker = std::thread::Builder::new()
            .name("bvh-writer".into())
            .spawn(move || -> anyhow::Result<usize> {
                // One buffer: the batches' text is formatted into it and written from it once
                // `WRITE_BYTES` wait, no second copy in a buffered writer; its room is allocated once.
                let mut out = f;
                let mut text = Vec::with_capacity(header.len().max(WRITE_BYTES) + BATCH * ch * 12);
                text.extend_from_slice(header.as_bytes());
                let mut prev = vec![0f32; ch];
                let mut written = 0usize;
                let nj = joints.len();
                let mut memo = vec![Memo::default(); nj];
                for mut batch in rx {
                    let Batch { rows, rotations } = &mut batch;
                    for (r, row) in rows.chunks_exact_mut(ch.max(1)).enumerate() {
                        let p = (written > 0).then_some(prev.as_slice());
                        euler_into(&joints, |n, _| rotations[r * nj + n], p, row, &mut memo);
                        prev.copy_from_slice(row);
                        for (i, &v) in row.iter().enumerate() {
                            if i > 0 {
                                text.push(b' ');
                            }
                            push_fixed6(&mut text, v);
                        }
                        text.push(b'\n');
                        written += 1;
                    }
                    if text.len() >= WRITE_BYTES {
                        out.write_all(&text)?;
                        text.clear();
                    }
                    let _ = give_back.try_send(batch);
                }
                out.write_all(&text)?;
                out.flush()?;
                Ok(written)
            })
            .context("starting the BVH writer")?;
        Ok(BvhStream {
            tx: Some(tx),
            free,
            worker: Some(worker),
            batch: Batch {
                rows: Vec::with_capacity(BATCH * ch),
                rotations: Vec::with_capacity(BATCH * theirs.len()),
            },
            memo: vec![Memo::default(); mine.len()],
            mine,
            theirs,
            prev: vec![0f32; ch],
            channels: ch,
            frames,
            queued: 0,
            output: Some(output),
        })
    }

    /// Adds the next frame (its channel values continuous with the previous frame's).
    pub fn frame(&mut self, f: &TimedPose) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.queued < self.frames,
            "more frames than the header says ({})",
            self.frames
        );
        let ch = self.channels;
        let rows = &mut self.batch.rows;
        let start = rows.len();
        rows.resize(start + ch, 0.0);
        let row = &mut rows[start..];
        row[0] = f.root.x;
        row[1] = f.root.y;
        row[2] = f.root.z;
        let p = (self.queued > 0).then_some(self.prev.as_slice());
        euler_into(&self.mine, |_, ji| f.local[ji], p, row, &mut self.memo);
        self.prev.copy_from_slice(row);
        self.batch
            .rotations
            .extend(self.theirs.iter().map(|&(ji, _)| f.local[ji]));
        self.queued += 1;
        if self.batch.rows.len() >= BATCH * ch {
            self.send()?;
        }
        Ok(())
    }

    fn send(&mut self) -> anyhow::Result<()> {
        let mut next = self.free.try_recv().unwrap_or_default();
        next.rows.clear();
        next.rows.reserve(BATCH * self.channels);
        next.rotations.clear();
        next.rotations.reserve(BATCH * self.theirs.len());
        let batch = std::mem::replace(&mut self.batch, next);
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(batch).is_ok());
        if !sent {
            // The writer stopped: its error says why.
            self.tx = None;
            return match self.worker.take().map(|w| w.join()) {
                Some(Ok(Err(e))) => Err(e),
                _ => Err(anyhow::anyhow!("the BVH writer stopped")),
            };
        }
        Ok(())
    }

    /// Writes what is queued and waits for the file; the frames must be as many as the header says.
    pub fn finish(mut self) -> anyhow::Result<usize> {
        anyhow::ensure!(
            self.queued == self.frames,
            "{} frames written, the header says {}",
            self.queued,
            self.frames
        );
        if !self.batch.rows.is_empty() {
            self.send()?;
        }
        self.tx = None;
        let written = match self.worker.take().map(|w| w.join()) {
            Some(Ok(r)) => r?,
            _ => return Err(anyhow::anyhow!("the BVH writer panicked")),
        };
        self.output.take().context("finished twice")?.commit()?;
        Ok(written)
    }
}

/// Two decimal digits of each number below 100.
const PAIRS: &[u8; 200] = b"0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Appends `v` as `format!("{v:.6}")` would, with a non-finite value as 0 and `-0.000000` as `0.000000`
/// (what BVH text holds).
pub fn push_fixed6(out: &mut Vec<u8>, v: f32) {
    let v = if v.is_finite() { v } else { 0.0 };
    let bits = v.to_bits();
    let negative = bits >> 31 != 0;
    let exp = ((bits >> 23) & 0xff) as i32;
    let frac = (bits & 0x7f_ffff) as u64;
    // v = m · 2^e exactly; m < 2^24, so m · 10^6 < 2^44.
    let (m, e) = if exp == 0 {
        (frac, -149)
    } else {
        (frac | 0x80_0000, exp - 150)
    };
    let n = m * 1_000_000;
    // v · 10^6 correctly rounded (ties to even), in u64 while it fits (|v| < 2^43 or so).
    let scaled = if e >= 0 {
        if e > 19 {
            push_fixed6_wide(out, v);
            return;
        }
        n << e
    } else {
        let sh = (-e) as u32;
        if sh >= 46 {
            // n < 2^44 ≤ half of 2^sh: below one half of the last digit.
            0
        } else {
            let q = n >> sh;
            let r = n & ((1u64 << sh) - 1);
            let half = 1u64 << (sh - 1);
            if r > half || (r == half && q & 1 == 1) {
                q + 1
            } else {
                q
            }
        }
    };
    if scaled == 0 {
        out.extend_from_slice(b"0.000000");
        return;
    }
    // Sign, at most 14 integer digits, the point and 6 decimals.
    let mut buf = [0u8; 24];
    let mut i = buf.len();
    let mut fraction = (scaled % 1_000_000) as u32;
    for _ in 0..3 {
        let d = (fraction % 100) as usize * 2;
        fraction /= 100;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[d..d + 2]);
    }
    i -= 1;
    buf[i] = b'.';
    let mut int = scaled / 1_000_000;
    while int >= 100 {
        let d = (int % 100) as usize * 2;
        int /= 100;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[d..d + 2]);
    }
    if int >= 10 {
        let d = int as usize * 2;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[d..d + 2]);
    } else {
        i -= 1;
        buf[i] = b'0' + int as u8;
    }
    if negative {
        i -= 1;
        buf[i] = b'-';
    }
    out.extend_from_slice(&buf[i..]);
}

/// [`push_fixed6`] of a value too large for its integer arithmetic (|v| beyond about 2^43).
#[cold]
fn push_fixed6_wide(out: &mut Vec<u8>, v: f32) {
    use std::io::Write as _;
    let _ = write!(out, "{v:.6}");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(v: f32) -> String {
        let v = if v.is_finite() { v } else { 0.0 };
        let s = format!("{v:.6}");
        if s == "-0.000000" {
            "0.000000".into()
        } else {
            s
        }
    }

    #[test]
    fn fixed6_prints_what_format_prints() {
        let mut cases: Vec<f32> = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.0078125,
            0.0234375,
            -0.0078125,
            5e-7,
            -5e-7,
            4.9999997e-7,
            1e-45,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            f32::NAN,
            f32::INFINITY,
            179.99999,
            -180.0,
            123456.79,
            2.0e20,
            3.0e25,
        ];
        // Where the integer arithmetic changes width (2^43 and 2^44) and where the shift rounds to zero.
        for b in [43u32, 44, 45] {
            let x = (1u64 << b) as f32;
            for d in [-2i32, -1, 0, 1, 2] {
                let y = f32::from_bits((x.to_bits() as i32 + d) as u32);
                cases.extend([y, -y]);
            }
        }
        for sh in 20..50 {
            let x = 2f32.powi(-sh);
            cases.extend([x, x * 1.5, -x, 5e-7 + x, 5e-7 - x]);
        }
        // A deterministic walk over bit patterns of every exponent, and values near the angles BVH holds.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..400_000u32 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            cases.push(f32::from_bits(x as u32));
            cases.push((x % 36_000_000) as f32 / 100_000.0 - 180.0);
            cases.push(i as f32 / 128.0 - 1000.0);
        }
        let mut out = Vec::new();
        for v in cases {
            out.clear();
            push_fixed6(&mut out, v);
            assert_eq!(std::str::from_utf8(&out).unwrap(), reference(v), "{v:e}");
        }
    }
}
