//! Poses set aside on disk between the two passes of a streamed export: re-solved poses are written here as
//! they are solved (the timeline is planned meanwhile), then read back in order to write the frames, so
//! neither pass holds more than one pose (a pass that needs the whole take first, such as the retarget's
//! foot-switch check, reads it again). A temporary file of records, removed when dropped: each rotation that is
//! exactly the identity (the bones the suit does not measure) is one bit of a mask, not 16 bytes.

use super::export::TimedPose;
use crate::formats::scratch::Scratch;
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_solve::solver::BONES;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};

/// seq, t_us, host_ns (0: none), flags, feet, root, the mask of identity rotations (bit `b`: bone `b`); then
/// each other rotation.
const HEAD: usize = 8 + 8 + 8 + 4 + 1 + 12 + 8;
/// The longest record.
const RECORD: usize = HEAD + BONES * 16;

const _: () = assert!(BONES <= 64, "the identity mask is a u64");

/// The identity's bits: a rotation with exactly these is left out of its record.
fn is_identity(q: &Quat) -> bool {
    q.to_array().map(f32::to_bits) == Quat::IDENTITY.to_array().map(f32::to_bits)
}

/// The spill's one buffer, for writing and then for reading: fixed, so a take of any length fills it alike.
const BUF: usize = 256 << 10;

/// A temporary file of poses (see the module docs).
pub(super) struct Spill {
    file: File,
    /// Records waiting to be written (`buf[..end]`) while poses are pushed; a cursor's read buffer after.
    buf: Box<[u8]>,
    end: usize,
    /// Written out: no more can be pushed, it can be read again and again.
    done: bool,
    len: u64,
    /// Last: the file is removed after its handles are closed.
    _scratch: Scratch,
}

impl Spill {
    /// A new, empty spill file in the system's temporary folder.
    pub(super) fn new() -> anyhow::Result<Spill> {
        let (file, scratch) = Scratch::create("poses")?;
        Ok(Spill {
            file,
            buf: vec![0u8; BUF].into_boxed_slice(),
            end: 0,
            done: false,
            len: 0,
            _scratch: scratch,
        })
    }

    pub(super) fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub(super) fn push(&mut self, p: &TimedPose) -> anyhow::Result<()> {
        anyhow::ensure!(!self.done, "spill already read");
        if self.end + RECORD > BUF {
            self.write_out()?;
        }
        let b = &mut self.buf[self.end..];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            b[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&p.seq.to_le_bytes());
        put(&p.t_us.to_le_bytes());
        put(&p.host_ns.unwrap_or(0).to_le_bytes());
        put(&p.flags.to_le_bytes());
        put(&[p.feet]);
        for v in p.root.to_array() {
            put(&v.to_le_bytes());
        }
        let mask = p
            .local
            .iter()
            .enumerate()
            .filter(|(_, q)| is_identity(q))
            .fold(0u64, |m, (k, _)| m | 1 << k);
        put(&mask.to_le_bytes());
        for q in p.local.iter().filter(|q| !is_identity(q)) {
            for v in q.to_array() {
                put(&v.to_le_bytes());
            }
        }
        self.end += at;
        self.len += 1;
        Ok(())
    }

    /// Writes the waiting records to the file.
    fn write_out(&mut self) -> anyhow::Result<()> {
        self.file
            .write_all(&self.buf[..self.end])
            .context("writing the poses' temporary file")?;
        self.end = 0;
        Ok(())
    }

    /// Every pose written, in order, to `each` (no more can be pushed after; it can be read again).
    pub(super) fn read(
        &mut self,
        each: &mut dyn FnMut(TimedPose) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let mut c = self.cursor()?;
        while let Some(p) = c.next()? {
            each(p)?;
        }
        Ok(())
    }

    /// The poses written, from the first, one at a time (no more can be pushed after).
    pub(super) fn cursor(&mut self) -> anyhow::Result<SpillCursor<'_>> {
        if !self.done {
            self.write_out()?;
            self.done = true;
        }
        self.file.seek(SeekFrom::Start(0))?;
        Ok(SpillCursor {
            file: &self.file,
            buf: &mut self.buf,
            pos: 0,
            end: 0,
            left: self.len,
        })
    }
}

/// Reads a [`Spill`]'s poses in order, through the spill's buffer.
pub(super) struct SpillCursor<'s> {
    file: &'s File,
    buf: &'s mut [u8],
    /// Unread bytes: `buf[pos..end]`.
    pos: usize,
    end: usize,
    left: u64,
}

impl SpillCursor<'_> {
    /// Makes the next `n` bytes (at most a record) readable at `buf[pos..]`.
    fn want(&mut self, n: usize) -> anyhow::Result<()> {
        if self.end - self.pos >= n {
            return Ok(());
        }
        self.buf.copy_within(self.pos..self.end, 0);
        self.end -= self.pos;
        self.pos = 0;
        while self.end < n {
            let got = self
                .file
                .read(&mut self.buf[self.end..])
                .context("reading the poses' temporary file")?;
            anyhow::ensure!(got > 0, "the poses' temporary file is short");
            self.end += got;
        }
        Ok(())
    }

    /// The next pose, or `None` after the last.
    pub(super) fn next(&mut self) -> anyhow::Result<Option<TimedPose>> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        self.want(HEAD)?;
        let u64_at = |r: &[u8], i: usize| u64::from_le_bytes(r[i..i + 8].try_into().expect("8"));
        let f32_at = |r: &[u8], i: usize| f32::from_le_bytes(r[i..i + 4].try_into().expect("4"));
        let mask = u64_at(&self.buf[self.pos..], 41);
        let stored = BONES - (mask & ((1u64 << BONES) - 1)).count_ones() as usize;
        self.want(HEAD + stored * 16)?;
        let rec = &self.buf[self.pos..self.pos + HEAD + stored * 16];
        self.pos += rec.len();
        let mut local = [Quat::IDENTITY; BONES];
        let mut o = HEAD;
        for (k, q) in local.iter_mut().enumerate() {
            if mask & (1 << k) == 0 {
                *q = Quat::from_xyzw(
                    f32_at(rec, o),
                    f32_at(rec, o + 4),
                    f32_at(rec, o + 8),
                    f32_at(rec, o + 12),
                );
                o += 16;
            }
        }
        Ok(Some(TimedPose {
            seq: u64_at(rec, 0),
            t_us: u64_at(rec, 8),
            host_ns: Some(u64_at(rec, 16)).filter(|&h| h > 0),
            flags: u32::from_le_bytes(rec[24..28].try_into().expect("4")),
            feet: rec[28],
            root: Vec3::new(f32_at(rec, 29), f32_at(rec, 33), f32_at(rec, 37)),
            local,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_come_back_bit_for_bit() {
        let mut spill = Spill::new().unwrap();
        let mut poses = Vec::new();
        // Enough poses that the records cross the buffer's end several times, at every offset.
        for i in 0..(3 * BUF / HEAD) as u64 {
            let mut local = [Quat::IDENTITY; BONES];
            local[3] = Quat::from_xyzw(0.5, -0.5, 0.5, 0.5);
            // Almost the identity (a signed zero), and a rotation of one bone per pose.
            local[7] = Quat::from_xyzw(-0.0, 0.0, 0.0, 1.0);
            local[(i as usize * 11) % BONES] = Quat::from_xyzw(0.1, 0.2, 0.3, i as f32);
            for k in 0..(i as usize % 17) {
                local[(k * 5 + 1) % BONES] = Quat::from_xyzw(0.0, k as f32, 0.5, i as f32);
            }
            let p = TimedPose {
                seq: i,
                t_us: 1000 * i,
                host_ns: (i % 2 == 1).then_some(77 + i),
                flags: i as u32,
                feet: i as u8,
                root: Vec3::new(i as f32, -1.0, 2.5),
                local,
            };
            spill.push(&p).unwrap();
            poses.push(p);
        }
        let bits = |p: &TimedPose| {
            let q: Vec<u32> = p
                .local
                .iter()
                .flat_map(|q| q.to_array().map(f32::to_bits))
                .collect();
            (
                p.seq,
                p.t_us,
                p.host_ns,
                p.flags,
                p.feet,
                p.root.to_array().map(f32::to_bits),
                q,
            )
        };
        for _ in 0..2 {
            let mut back = Vec::new();
            spill
                .read(&mut |p| {
                    back.push(p);
                    Ok(())
                })
                .unwrap();
            assert_eq!(
                back.iter().map(bits).collect::<Vec<_>>(),
                poses.iter().map(bits).collect::<Vec<_>>()
            );
        }
    }
}
