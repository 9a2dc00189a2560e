//! BVH written as the frames come: the header with the frame count known up front (from the [`Plan`]), then
//! one line per frame through one buffered writer, each value formatted by a fixed-precision formatter that
//! prints exactly what `format!("{v:.6}")` prints (integer arithmetic on the float's bits, correctly rounded,
//! ties to even), so the text is byte for byte [`Bvh::write`]'s at a fraction of the cost.
//!
//! [`Plan`]: super::export::Plan
//! [`Bvh::write`]: crate::bvh::Bvh::write

use super::export::{BvhLayout, TimedPose};
use anyhow::Context;
use std::io::Write;
use std::path::Path;

/// Size of the one buffered writer (one large write per this many bytes of text).
const BUFFER_BYTES: usize = 1 << 20;

/// A BVH file being written frame by frame.
pub struct BvhStream<'l, W: Write> {
    out: W,
    layout: &'l BvhLayout,
    frames: usize,
    written: usize,
    row: Vec<f32>,
    prev: Vec<f32>,
    line: Vec<u8>,
}

impl<'l> BvhStream<'l, std::io::BufWriter<std::fs::File>> {
    /// Creates `path` and writes the header of a file of `frames` frames.
    pub fn create(path: &Path, layout: &'l BvhLayout, frames: usize) -> anyhow::Result<Self> {
        let f =
            std::fs::File::create(path).with_context(|| format!("writing {}", path.display()))?;
        BvhStream::new(
            std::io::BufWriter::with_capacity(BUFFER_BYTES, f),
            layout,
            frames,
        )
    }
}

impl<'l, W: Write> BvhStream<'l, W> {
    /// Writes the header (hierarchy, frame count, frame time) to `out`.
    pub fn new(mut out: W, layout: &'l BvhLayout, frames: usize) -> anyhow::Result<Self> {
        let head = layout.header.write();
        let (hierarchy, rest) = head
            .rsplit_once("MOTION\nFrames: 0\n")
            .context("BVH header without a MOTION section")?;
        write!(out, "{hierarchy}MOTION\nFrames: {frames}\n{rest}")?;
        let ch = layout.channels();
        Ok(BvhStream {
            out,
            layout,
            frames,
            written: 0,
            row: vec![0.0; ch],
            prev: vec![0.0; ch],
            line: Vec::with_capacity(ch * 12),
        })
    }

    /// Writes the next frame.
    pub fn frame(&mut self, f: &TimedPose) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.written < self.frames,
            "more frames than the header says ({})",
            self.frames
        );
        let prev = (self.written > 0).then_some(self.prev.as_slice());
        self.layout.row(f, prev, &mut self.row);
        self.line.clear();
        for (i, &v) in self.row.iter().enumerate() {
            if i > 0 {
                self.line.push(b' ');
            }
            push_fixed6(&mut self.line, v);
        }
        self.line.push(b'\n');
        self.out.write_all(&self.line)?;
        std::mem::swap(&mut self.row, &mut self.prev);
        self.written += 1;
        Ok(())
    }

    /// Flushes the file; the frames written must be as many as the header says.
    pub fn finish(mut self) -> anyhow::Result<usize> {
        anyhow::ensure!(
            self.written == self.frames,
            "{} frames written, the header says {}",
            self.written,
            self.frames
        );
        self.out.flush()?;
        Ok(self.written)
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
