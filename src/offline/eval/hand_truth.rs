//! A take's `/hand/truth` set aside on disk by glove sample, so `eval` of a take with gloves can measure each
//! hand as it is solved in memory that does not grow with the take: one temporary file per glove, a
//! fixed-size record at each sample's sequence number (a later record of the same sample replaces the
//! earlier, as the whole-take join's map does), removed when dropped.

use crate::formats::scratch::Scratch;
use anyhow::Context;
use mocap_solve::hand::HandAngles;
use std::fs::File;
use std::os::unix::fs::FileExt;

/// A record: present (1), then the angles (flexion, abduction, arch, wrist), 23 floats.
const RECORD: usize = 96;
/// The highest sequence number set aside (a take of some 80 hours at 1 kHz); above it, `eval` reads the
/// take whole.
pub(super) const MAX_SEQ: u64 = 1 << 28;
/// Records read (or written in one run) at a time.
const BLOCK: u64 = 512;

/// One glove's truth by sequence number (see the module docs).
pub(super) struct HandTruth {
    file: File,
    /// A run of records being written: its first sequence number and its bytes.
    run: (u64, Vec<u8>),
    /// The block last read: its first sequence number and its bytes (zeros past the end of the file).
    block: (u64, Vec<u8>),
    /// Last: the file is removed after its handle is closed.
    _scratch: Scratch,
}

impl HandTruth {
    pub(super) fn new() -> anyhow::Result<HandTruth> {
        let (file, scratch) = Scratch::create("hand-truth")?;
        Ok(HandTruth {
            file,
            run: (0, Vec::new()),
            block: (u64::MAX, Vec::new()),
            _scratch: scratch,
        })
    }

    /// Sets the truth of sample `seq` (at most [`MAX_SEQ`]) aside.
    pub(super) fn put(&mut self, seq: u64, a: &HandAngles) -> anyhow::Result<()> {
        anyhow::ensure!(seq <= MAX_SEQ, "hand truth sequence number {seq} too high");
        let at = seq * RECORD as u64;
        let (start, bytes) = &self.run;
        if bytes.len() >= BLOCK as usize * RECORD || at != start + bytes.len() as u64 {
            self.flush()?;
            self.run.0 = at;
        }
        let mut rec = [0u8; RECORD];
        rec[0] = 1;
        let values = a
            .flex
            .iter()
            .flatten()
            .chain(&a.abd)
            .chain(std::iter::once(&a.arch))
            .chain(&a.wrist);
        for (k, v) in values.enumerate() {
            rec[4 + k * 4..8 + k * 4].copy_from_slice(&v.to_le_bytes());
        }
        self.run.1.extend_from_slice(&rec);
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        if !self.run.1.is_empty() {
            self.file
                .write_all_at(&self.run.1, self.run.0)
                .context("writing the hand truth's temporary file")?;
            self.run.1.clear();
            self.block.0 = u64::MAX;
        }
        Ok(())
    }

    /// The truth of sample `seq`, if the take has one.
    pub(super) fn get(&mut self, seq: u64) -> anyhow::Result<Option<HandAngles>> {
        if seq > MAX_SEQ {
            return Ok(None);
        }
        self.flush()?;
        let first = seq / BLOCK * BLOCK;
        if self.block.0 != first {
            let b = &mut self.block.1;
            b.clear();
            b.resize(BLOCK as usize * RECORD, 0);
            let mut filled = 0;
            while filled < b.len() {
                let n = self
                    .file
                    .read_at(&mut b[filled..], first * RECORD as u64 + filled as u64)
                    .context("reading the hand truth's temporary file")?;
                if n == 0 {
                    break;
                }
                filled += n;
            }
            self.block.0 = first;
        }
        let o = (seq - first) as usize * RECORD;
        let r = &self.block.1[o..o + RECORD];
        if r[0] == 0 {
            return Ok(None);
        }
        let v = |k: usize| f32::from_le_bytes(r[4 + k * 4..8 + k * 4].try_into().expect("4"));
        let mut a = HandAngles::default();
        for f in 0..5 {
            for j in 0..3 {
                a.flex[f][j] = v(f * 3 + j);
            }
            a.abd[f] = v(15 + f);
        }
        a.arch = v(20);
        a.wrist = [v(21), v(22)];
        Ok(Some(a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn angles(x: f32) -> HandAngles {
        let mut a = HandAngles::default();
        for f in 0..5 {
            for j in 0..3 {
                a.flex[f][j] = x + (f * 3 + j) as f32 * 0.01;
            }
            a.abd[f] = -x - f as f32 * 0.1;
        }
        a.arch = x * 2.0;
        a.wrist = [x * 3.0, -x];
        a
    }

    #[test]
    fn the_truth_of_each_sample_comes_back_by_sequence_number_the_latest_winning() {
        let mut t = HandTruth::new().unwrap();
        // In order across a block boundary, then a gap, an earlier sample again and one out of order.
        for seq in 0..(BLOCK + 10) {
            t.put(seq, &angles(seq as f32)).unwrap();
        }
        t.put(5000, &angles(5000.0)).unwrap();
        t.put(3, &angles(-3.0)).unwrap();
        t.put(2000, &angles(2000.0)).unwrap();
        assert_eq!(t.get(0).unwrap(), Some(angles(0.0)));
        assert_eq!(t.get(3).unwrap(), Some(angles(-3.0)));
        assert_eq!(t.get(BLOCK + 9).unwrap(), Some(angles((BLOCK + 9) as f32)));
        assert_eq!(t.get(BLOCK + 10).unwrap(), None);
        assert_eq!(t.get(2000).unwrap(), Some(angles(2000.0)));
        assert_eq!(t.get(5000).unwrap(), Some(angles(5000.0)));
        assert_eq!(t.get(4999).unwrap(), None);
        assert_eq!(t.get(1 << 20).unwrap(), None);
        assert_eq!(t.get(MAX_SEQ + 1).unwrap(), None);
        assert!(t.put(MAX_SEQ + 1, &angles(1.0)).is_err());
        // Written after reading: read again.
        t.put(4999, &angles(7.0)).unwrap();
        assert_eq!(t.get(4999).unwrap(), Some(angles(7.0)));
    }
}
