//! Per-sample figures (eval's errors, the retarget quality's figures) set aside on disk, so the statistics
//! of a take of any length ([`Stats::of`]: mean, p95, max) come out exactly as from the values in memory, in
//! memory that does not grow with the take: each series' values gather in a small buffer, written sorted as
//! a run when it fills; its statistics merge the runs in order (an external merge sort), so the mean is
//! summed in the very order [`Stats::of`] sums it and the p95 is the same order statistic. Runs are merged as
//! they come, [`FAN_IN`] of one length into one longer run, so a series keeps fewer than `FAN_IN` runs of each
//! length: its bookkeeping grows with the logarithm of the take's length, not with the length. A temporary
//! file, removed when dropped.

use crate::formats::scratch::Scratch;
use anyhow::Context;
use mocap_solve::stats::Stats;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::FileExt;

/// Values a series holds in memory before it writes them as a sorted run: small enough that a 10 s take
/// fills every series' buffer, so an hour-long one holds no more.
const RUN: usize = 2048;
/// Runs merged at once; more runs are first merged in groups into longer runs (written to the file too).
const FAN_IN: usize = 64;
/// Values read from a run at a time while merging.
const READ: usize = 256;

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
    /// Runs written: offset in the file (bytes), values and level (0: a buffer's values; `k + 1`: [`FAN_IN`]
    /// runs of level `k` merged), levels falling from the first run to the last.
    runs: Vec<(u64, usize, u8)>,
    len: usize,
}

/// Series of values on disk (see the module docs).
pub(super) struct SortedSpill {
    out: BufWriter<File>,
    /// The same file, read while merging.
    file: File,
    at: u64,
    series: Vec<Series>,
    /// Last: the file is removed after its handle is closed.
    scratch: Scratch,
}

/// One run being merged: its read buffer, the place in it, where its next read starts and what is left.
struct Run {
    buf: Vec<f32>,
    pos: usize,
    next: u64,
    left: usize,
}

/// Sorted runs merged into one sorted sequence (a heap of each run's next value).
struct Merge<'f> {
    file: &'f File,
    runs: Vec<Run>,
    heap: BinaryHeap<Reverse<(Total, usize)>>,
    bytes: Vec<u8>,
}

impl<'f> Merge<'f> {
    /// The runs `(offset, values)` of `file`, and `rest` (sorted, in memory).
    fn new(file: &'f File, runs: &[(u64, usize)], rest: Vec<f32>) -> anyhow::Result<Merge<'f>> {
        let mut m = Merge {
            file,
            runs: runs
                .iter()
                .map(|&(at, n)| Run {
                    buf: Vec::with_capacity(READ),
                    pos: 0,
                    next: at,
                    left: n,
                })
                .collect(),
            heap: BinaryHeap::with_capacity(runs.len() + 1),
            bytes: vec![0u8; READ * 4],
        };
        m.runs.push(Run {
            buf: rest,
            pos: 0,
            next: 0,
            left: 0,
        });
        for i in 0..m.runs.len() {
            if let Some(v) = m.refill(i)? {
                m.heap.push(Reverse((Total(v), i)));
            }
        }
        Ok(m)
    }

    /// Run `i`'s next value.
    fn refill(&mut self, i: usize) -> anyhow::Result<Option<f32>> {
        let r = &mut self.runs[i];
        if r.pos == r.buf.len() {
            if r.left == 0 {
                return Ok(None);
            }
            let n = r.left.min(READ);
            self.file
                .read_exact_at(&mut self.bytes[..n * 4], r.next)
                .context("reading the errors' temporary file")?;
            r.buf.clear();
            r.buf.extend(
                self.bytes[..n * 4]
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
    }

    /// The next value in order.
    fn next(&mut self) -> anyhow::Result<Option<f32>> {
        let Some(Reverse((Total(v), i))) = self.heap.pop() else {
            return Ok(None);
        };
        if let Some(n) = self.refill(i)? {
            self.heap.push(Reverse((Total(n), i)));
        }
        Ok(Some(v))
    }
}

impl SortedSpill {
    /// `n` empty series in a new temporary file.
    pub(super) fn new(n: usize) -> anyhow::Result<SortedSpill> {
        let (f, scratch) = Scratch::create("errors")?;
        let file = f
            .try_clone()
            .context("opening the errors' temporary file")?;
        Ok(SortedSpill {
            // One run's bytes: a 10 s take fills it as an hour-long one does (a retarget's quality meter
            // has a spill per figure, each buffer touched only as far as its values reach).
            out: BufWriter::with_capacity(RUN * 4, f),
            file,
            at: 0,
            series: (0..n).map(|_| Series::default()).collect(),
            scratch,
        })
    }

    pub(super) fn push(&mut self, series: usize, v: f32) -> anyhow::Result<()> {
        let s = &mut self.series[series];
        if s.buf.capacity() == 0 {
            s.buf.reserve_exact(RUN);
        }
        s.buf.push(v);
        s.len += 1;
        if s.buf.len() == RUN {
            s.buf.sort_by(f32::total_cmp);
            for v in &s.buf {
                self.out.write_all(&v.to_le_bytes())?;
            }
            s.runs.push((self.at, s.buf.len(), 0));
            self.at += (s.buf.len() * 4) as u64;
            s.buf.clear();
            self.cascade(series)?;
        }
        Ok(())
    }

    /// While the last [`FAN_IN`] runs of `series` are of one level, merges them into one run of the next.
    fn cascade(&mut self, series: usize) -> anyhow::Result<()> {
        loop {
            let runs = &self.series[series].runs;
            let n = runs.len();
            // Levels fall along the runs: the first and the last of the group share theirs, so all do.
            if n < FAN_IN || runs[n - FAN_IN].2 != runs[n - 1].2 {
                return Ok(());
            }
            let level = runs[n - 1].2;
            let mut group = [(0u64, 0usize); FAN_IN];
            for (g, r) in group.iter_mut().zip(&runs[n - FAN_IN..]) {
                *g = (r.0, r.1);
            }
            self.out
                .flush()
                .context("writing the errors' temporary file")?;
            let mut m = Merge::new(&self.file, &group, Vec::new())?;
            let (at, mut k) = (self.at, 0usize);
            while let Some(v) = m.next()? {
                self.out
                    .write_all(&v.to_le_bytes())
                    .context("writing the errors' temporary file")?;
                k += 1;
            }
            self.at += (k * 4) as u64;
            let runs = &mut self.series[series].runs;
            runs.truncate(n - FAN_IN);
            runs.push((at, k, level + 1));
        }
    }

    /// [`Stats::of`] the series' values so far, exactly.
    pub(super) fn stats(&mut self, series: usize) -> anyhow::Result<Stats> {
        let len = self.series[series].len;
        if len == 0 {
            return Ok(Stats::default());
        }
        // Too many runs to merge at once: groups of them merged into longer runs first.
        let mut runs: Vec<(u64, usize)> = self.series[series]
            .runs
            .iter()
            .map(|&(at, n, _)| (at, n))
            .collect();
        while runs.len() > FAN_IN {
            self.out
                .flush()
                .context("writing the errors' temporary file")?;
            let mut longer = Vec::with_capacity(runs.len().div_ceil(FAN_IN));
            for group in runs.chunks(FAN_IN) {
                let mut m = Merge::new(&self.file, group, Vec::new())?;
                let (at, mut n) = (self.at, 0usize);
                while let Some(v) = m.next()? {
                    self.out
                        .write_all(&v.to_le_bytes())
                        .context("writing the errors' temporary file")?;
                    n += 1;
                }
                self.at += (n * 4) as u64;
                longer.push((at, n));
            }
            runs = longer;
        }
        self.out
            .flush()
            .context("writing the errors' temporary file")?;
        let mut rest = self.series[series].buf.clone();
        rest.sort_by(f32::total_cmp);
        let mut m = Merge::new(&self.file, &runs, rest)?;
        let p95_at = ((len - 1) as f32 * 0.95).round() as usize;
        let (mut p95, mut max, mut k) = (0.0f32, 0.0f32, 0usize);
        let mut failed = None;
        let sorted = std::iter::from_fn(|| match m.next() {
            Ok(v) => v,
            Err(e) => {
                failed = Some(e);
                None
            }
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
        anyhow::ensure!(k == len, "the errors' temporary file is short");
        Ok(Stats {
            mean: sum / len as f32,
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
        for n in [
            0usize,
            1,
            2,
            19,
            RUN - 1,
            RUN,
            RUN + 1,
            3 * RUN + 517,
            (FAN_IN + 1) * RUN + 3,
            (FAN_IN * FAN_IN + 2) * RUN + 1,
        ] {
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
            // Runs merged as they come: fewer than FAN_IN of each level, whatever the count.
            let runs = &spill.series[1].runs;
            assert_eq!(runs.iter().map(|r| r.1).sum::<usize>(), n - n % RUN);
            for level in 0..4u8 {
                let k = runs.iter().filter(|r| r.2 == level).count();
                assert!(k < FAN_IN, "{n} values: {k} runs of level {level}");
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
