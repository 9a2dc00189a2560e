//! Per-sample figures (eval's errors, the retarget quality's figures) set aside on disk, so the statistics
//! of a take of any length ([`Stats::of`]: mean, p95, max) come out exactly as from the values in memory, in
//! memory that does not grow with the take: each series' values gather in a small buffer, written sorted as
//! a run when it fills; its statistics merge the runs in order (an external merge sort), so the mean is
//! summed in the very order [`Stats::of`] sums it and the p95 is the same order statistic. A temporary file,
//! removed when dropped.

use crate::formats::scratch::Scratch;
use anyhow::Context;
use mocap_solve::stats::Stats;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::FileExt;

/// Values a series holds in memory before it writes them as a sorted run.
const RUN: usize = 8192;
/// Values read from a run at a time while merging.
const READ: usize = 1024;

/// A value ordered as [`f32::total_cmp`] orders it.
#[derive(Clone, Copy, PartialEq)]
struct Total(f32);

impl Eq for Total {}
impl PartialOrd for Total {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Total {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

#[derive(Default)]
struct Series {
    buf: Vec<f32>,
    /// Runs written: offset in the file (bytes) and values.
    runs: Vec<(u64, usize)>,
    len: usize,
}

/// Series of values on disk (see the module docs).
pub(super) struct SortedSpill {
    out: BufWriter<File>,
    at: u64,
    series: Vec<Series>,
    /// Last: the file is removed after its handle is closed.
    scratch: Scratch,
}

impl SortedSpill {
    /// `n` empty series in a new temporary file.
    pub(super) fn new(n: usize) -> anyhow::Result<SortedSpill> {
        let (f, scratch) = Scratch::create("errors")?;
        Ok(SortedSpill {
            out: BufWriter::with_capacity(1 << 16, f),
            at: 0,
            series: (0..n).map(|_| Series::default()).collect(),
            scratch,
        })
    }

    pub(super) fn push(&mut self, series: usize, v: f32) -> anyhow::Result<()> {
        let s = &mut self.series[series];
        s.buf.push(v);
        s.len += 1;
        if s.buf.len() == RUN {
            s.buf.sort_by(f32::total_cmp);
            for v in &s.buf {
                self.out.write_all(&v.to_le_bytes())?;
            }
            s.runs.push((self.at, s.buf.len()));
            self.at += (s.buf.len() * 4) as u64;
            s.buf.clear();
        }
        Ok(())
    }

    /// [`Stats::of`] the series' values so far, exactly.
    pub(super) fn stats(&mut self, series: usize) -> anyhow::Result<Stats> {
        self.out
            .flush()
            .context("writing the errors' temporary file")?;
        let s = &self.series[series];
        if s.len == 0 {
            return Ok(Stats::default());
        }
        let file = self.out.get_ref();
        let mut rest = s.buf.clone();
        rest.sort_by(f32::total_cmp);
        // Each run's read buffer, its place in it, and where its next read starts.
        struct Run {
            buf: Vec<f32>,
            pos: usize,
            next: u64,
            left: usize,
        }
        let mut runs: Vec<Run> = s
            .runs
            .iter()
            .map(|&(at, n)| Run {
                buf: Vec::new(),
                pos: 0,
                next: at,
                left: n,
            })
            .collect();
        runs.push(Run {
            left: 0,
            pos: 0,
            next: 0,
            buf: rest,
        });
        let mut bytes = vec![0u8; READ * 4];
        let mut refill = |r: &mut Run| -> anyhow::Result<Option<f32>> {
            if r.pos == r.buf.len() {
                if r.left == 0 {
                    return Ok(None);
                }
                let n = r.left.min(READ);
                file.read_exact_at(&mut bytes[..n * 4], r.next)
                    .context("reading the errors' temporary file")?;
                r.buf.clear();
                r.buf.extend(
                    bytes[..n * 4]
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().expect("4"))),
                );
                r.pos = 0;
                r.next += (n * 4) as u64;
                r.left -= n;
            }
            let v = r.buf[r.pos];
            r.pos += 1;
            Ok(Some(v))
        };
        let mut heap = BinaryHeap::with_capacity(runs.len());
        for (i, r) in runs.iter_mut().enumerate() {
            if let Some(v) = refill(r)? {
                heap.push(Reverse((Total(v), i)));
            }
        }
        let p95_at = ((s.len - 1) as f32 * 0.95).round() as usize;
        let (mut p95, mut max, mut k) = (0.0f32, 0.0f32, 0usize);
        let mut failed = None;
        let sorted = std::iter::from_fn(|| {
            let Reverse((Total(v), i)) = heap.pop()?;
            match refill(&mut runs[i]) {
                Ok(Some(n)) => heap.push(Reverse((Total(n), i))),
                Ok(None) => {}
                Err(e) => failed = Some(e),
            }
            Some(v)
        });
        // Summed as Stats::of sums the sorted values.
        let sum: f32 = sorted
            .inspect(|&v| {
                if k == p95_at {
                    p95 = v;
                }
                max = v;
                k += 1;
            })
            .sum();
        if let Some(e) = failed {
            return Err(e);
        }
        anyhow::ensure!(k == s.len, "the errors' temporary file is short");
        Ok(Stats {
            mean: sum / s.len as f32,
            p95,
            max,
        })
    }
}

impl std::fmt::Debug for SortedSpill {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SortedSpill({})", self.scratch.path().display())
    }
}

/// One set of samples on disk, for [`crate::retarget::QualityMeter::with_samples`]. Should the temporary
/// file fail, that is said once (a warning) and the set's figures are zero.
#[derive(Debug)]
pub(super) struct SpilledSamples {
    spill: std::sync::Mutex<SortedSpill>,
    failed: bool,
}

impl SpilledSamples {
    pub(super) fn new() -> anyhow::Result<SpilledSamples> {
        Ok(SpilledSamples {
            spill: std::sync::Mutex::new(SortedSpill::new(1)?),
            failed: false,
        })
    }
}

impl mocap_solve::stats::Samples for SpilledSamples {
    fn push(&mut self, v: f32) {
        if self.failed {
            return;
        }
        let spill = self.spill.get_mut().unwrap_or_else(|e| e.into_inner());
        if let Err(e) = spill.push(0, v) {
            tracing::warn!("retarget quality figures lost: {e:#}");
            self.failed = true;
        }
    }

    fn stats(&self) -> Stats {
        if self.failed {
            return Stats::default();
        }
        let mut spill = self.spill.lock().unwrap_or_else(|e| e.into_inner());
        spill.stats(0).unwrap_or_else(|e| {
            tracing::warn!("retarget quality figures lost: {e:#}");
            Stats::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spilled_stats_are_the_in_memory_ones_bit_for_bit() {
        // Lengths around the run size, values with ties, signed zeros and a wide range (so the summing
        // order shows in the mean's last bits).
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        for n in [0usize, 1, 2, 19, RUN - 1, RUN, RUN + 1, 3 * RUN + 517] {
            let mut spill = SortedSpill::new(2).unwrap();
            let mut vals = Vec::with_capacity(n);
            for i in 0..n {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let v = match i % 5 {
                    0 => (x % 1000) as f32 / 7.0,
                    1 => (x % 3) as f32,
                    2 => -0.0,
                    3 => (x % 1_000_000) as f32 * 1e-3 + 1e4,
                    _ => f32::from_bits(x as u32 & 0x3fff_ffff),
                };
                vals.push(v);
                spill.push(1, v).unwrap();
                spill.push(0, -v).unwrap();
            }
            let got = spill.stats(1).unwrap();
            let want = Stats::of(vals.clone());
            assert_eq!(
                (got.mean.to_bits(), got.p95.to_bits(), got.max.to_bits()),
                (want.mean.to_bits(), want.p95.to_bits(), want.max.to_bits()),
                "{n} values"
            );
            let neg = Stats::of(vals.iter().map(|v| -v).collect());
            let got = spill.stats(0).unwrap();
            assert_eq!(
                got.mean.to_bits(),
                neg.mean.to_bits(),
                "{n} values, negated"
            );
            assert_eq!(got.p95.to_bits(), neg.p95.to_bits(), "{n} values, negated");
        }
    }
}
