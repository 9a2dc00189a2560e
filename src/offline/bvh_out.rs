//! BVH written as the frames come: the header with the frame count known up front (from the [`Plan`]), then
//! one line per frame through one buffered writer on a thread of its own (fed through a bounded queue), each value formatted by a fixed-precision formatter that
//! prints exactly what `format!("{v:.6}")` prints (integer arithmetic on the float's bits, correctly rounded,
//! ties to even), so the text is byte for byte [`Bvh::write`]'s at a fraction of the cost.
//!
//! [`Plan`]: super::export::Plan
//! [`Bvh::write`]: crate::formats::bvh::Bvh::write

use super::export::{BvhLayout, TimedPose};
use anyhow::Context;
use std::io::Write;
use std::path::Path;

/// Size of the one buffered writer (one large write per this many bytes of text).
const BUFFER_BYTES: usize = 1 << 20;
/// Frames handed to the writing thread at a time.
const BATCH: usize = 256;
/// Batches waiting for the writing thread at most: the producer blocks while the queue is full (about 3.8 MB
/// of frames in flight), so memory stays bounded and no frame is dropped.
const QUEUE: usize = 16;

/// A BVH file being written frame by frame: the frames go through a bounded queue to a thread of its own that
/// turns them into text (Euler angles, formatting) and writes it, while the caller reads and solves the next
/// ones.
pub struct BvhStream {
    tx: Option<crossbeam_channel::Sender<Vec<TimedPose>>>,
    worker: Option<std::thread::JoinHandle<anyhow::Result<usize>>>,
    batch: Vec<TimedPose>,
    frames: usize,
    queued: usize,
}

impl BvhStream {
    /// Creates `path` and writes the header of a file of `frames` frames (on the writing thread).
    pub fn create(path: &Path, layout: &BvhLayout, frames: usize) -> anyhow::Result<Self> {
        let f =
            std::fs::File::create(path).with_context(|| format!("writing {}", path.display()))?;
        let head = layout.header.write();
        let (hierarchy, rest) = head
            .rsplit_once("MOTION\nFrames: 0\n")
            .context("BVH header without a MOTION section")?;
        let header = format!("{hierarchy}MOTION\nFrames: {frames}\n{rest}");
        let layout = layout.clone();
        let (tx, rx) = crossbeam_channel::bounded::<Vec<TimedPose>>(QUEUE);
        let worker = std::thread::Builder::new()
            .name("bvh-writer".into())
            .spawn(move || -> anyhow::Result<usize> {
                let mut out = std::io::BufWriter::with_capacity(BUFFER_BYTES, f);
                out.write_all(header.as_bytes())?;
                let ch = layout.channels();
                let mut row = vec![0f32; ch];
                let mut prev = vec![0f32; ch];
                let mut line = Vec::with_capacity(ch * 12);
                let mut written = 0usize;
                for batch in rx {
                    for f in &batch {
                        let p = (written > 0).then_some(prev.as_slice());
                        layout.row(f, p, &mut row);
                        line.clear();
                        for (i, &v) in row.iter().enumerate() {
                            if i > 0 {
                                line.push(b' ');
                            }
                            push_fixed6(&mut line, v);
                        }
                        line.push(b'\n');
                        out.write_all(&line)?;
                        std::mem::swap(&mut row, &mut prev);
                        written += 1;
                    }
                }
                out.flush()?;
                Ok(written)
            })
            .context("starting the BVH writer")?;
        Ok(BvhStream {
            tx: Some(tx),
            worker: Some(worker),
            batch: Vec::with_capacity(BATCH),
            frames,
            queued: 0,
        })
    }

    /// Queues the next frame.
    pub fn frame(&mut self, f: &TimedPose) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.queued < self.frames,
            "more frames than the header says ({})",
            self.frames
        );
        self.batch.push(*f);
        self.queued += 1;
        if self.batch.len() == BATCH {
            self.send()?;
        }
        Ok(())
    }

    fn send(&mut self) -> anyhow::Result<()> {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH));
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
        if !self.batch.is_empty() {
            self.send()?;
        }
        self.tx = None;
        match self.worker.take().map(|w| w.join()) {
            Some(Ok(r)) => r,
            _ => Err(anyhow::anyhow!("the BVH writer panicked")),
        }
    }
}

/// Appends `v` as `format!("{v:.6}")` would, with a non-finite value as 0 and `-0.000000` as `0.000000`
/// (what BVH text holds).
pub fn push_fixed6(out: &mut Vec<u8>, v: f32) {
    let v = if v.is_finite() { v } else { 0.0 };
    let bits = v.to_bits();
    let negative = bits >> 31 != 0;
    let exp = ((bits >> 23) & 0xff) as i32;
    let frac = (bits & 0x7f_ffff) as u128;
    // v = m · 2^e exactly.
    let (m, e) = if exp == 0 {
        (frac, -149)
    } else {
        (frac | 0x80_0000, exp - 150)
    };
    let n = m * 1_000_000;
    let scaled = if e >= 0 {
        if e > 60 {
            // Beyond 2^84: rare enough for the general formatter.
            let s = format!("{v:.6}");
            out.extend_from_slice(s.as_bytes());
            return;
        }
        n << e
    } else {
        let sh = (-e) as u32;
        if sh >= 100 {
            0
        } else {
            let q = n >> sh;
            let r = n & ((1u128 << sh) - 1);
            let half = 1u128 << (sh - 1);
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
    if negative {
        out.push(b'-');
    }
    let int = scaled / 1_000_000;
    let fraction = (scaled % 1_000_000) as u32;
    let mut digits = [0u8; 40];
    let mut i = digits.len();
    let mut x = int;
    loop {
        i -= 1;
        digits[i] = b'0' + (x % 10) as u8;
        x /= 10;
        if x == 0 {
            break;
        }
    }
    out.extend_from_slice(&digits[i..]);
    out.push(b'.');
    let mut f = [b'0'; 6];
    let mut x = fraction;
    for d in f.iter_mut().rev() {
        *d = b'0' + (x % 10) as u8;
        x /= 10;
    }
    out.extend_from_slice(&f);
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
