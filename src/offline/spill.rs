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
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};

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

/// A temporary file of poses (see the module docs).
pub(super) struct Spill {
    out: Option<BufWriter<File>>,
    /// The file once written (it can be read again and again).
    file: Option<File>,
    len: u64,
    buf: Vec<u8>,
    /// Last: the file is removed after its handles are closed.
    _scratch: Scratch,
}

impl Spill {
    /// A new, empty spill file in the system's temporary folder.
    pub(super) fn new() -> anyhow::Result<Spill> {
        let (f, scratch) = Scratch::create("poses")?;
        Ok(Spill {
            out: Some(BufWriter::with_capacity(1 << 20, f)),
            file: None,
            len: 0,
            buf: Vec::with_capacity(RECORD),
            _scratch: scratch,
        })
    }

    pub(super) fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub(super) fn push(&mut self, p: &TimedPose) -> anyhow::Result<()> {
        let b = &mut self.buf;
        b.clear();
        b.extend_from_slice(&p.seq.to_le_bytes());
        b.extend_from_slice(&p.t_us.to_le_bytes());
        b.extend_from_slice(&p.host_ns.unwrap_or(0).to_le_bytes());
        b.extend_from_slice(&p.flags.to_le_bytes());
        b.push(p.feet);
        for v in p.root.to_array() {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let mask = p
            .local
            .iter()
            .enumerate()
            .filter(|(_, q)| is_identity(q))
            .fold(0u64, |m, (k, _)| m | 1 << k);
        b.extend_from_slice(&mask.to_le_bytes());
        for q in p.local.iter().filter(|q| !is_identity(q)) {
            for v in q.to_array() {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.out
            .as_mut()
            .context("spill already read")?
            .write_all(b)
            .context("writing the poses' temporary file")?;
        self.len += 1;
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
        if let Some(out) = self.out.take() {
            self.file = Some(out.into_inner().map_err(|e| e.into_error())?);
        }
        let f = self.file.as_mut().context("spill not written")?;
        f.seek(SeekFrom::Start(0))?;
        Ok(SpillCursor {
            r: BufReader::with_capacity(1 << 20, &*f),
            left: self.len,
        })
    }
}

/// Reads a [`Spill`]'s poses in order.
pub(super) struct SpillCursor<'s> {
    r: BufReader<&'s File>,
    left: u64,
}

impl SpillCursor<'_> {
    /// The next pose, or `None` after the last.
    pub(super) fn next(&mut self) -> anyhow::Result<Option<TimedPose>> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        let mut rec = [0u8; RECORD];
        self.r
            .read_exact(&mut rec[..HEAD])
            .context("reading the poses' temporary file")?;
        let u64_at = |r: &[u8], i: usize| u64::from_le_bytes(r[i..i + 8].try_into().expect("8"));
        let f32_at = |r: &[u8], i: usize| f32::from_le_bytes(r[i..i + 4].try_into().expect("4"));
        let mask = u64_at(&rec, 41);
        let stored = BONES - (mask & ((1u64 << BONES) - 1)).count_ones() as usize;
        self.r
            .read_exact(&mut rec[HEAD..HEAD + stored * 16])
            .context("reading the poses' temporary file")?;
        let mut local = [Quat::IDENTITY; BONES];
        let mut o = HEAD;
        for (k, q) in local.iter_mut().enumerate() {
            if mask & (1 << k) == 0 {
                *q = Quat::from_xyzw(
                    f32_at(&rec, o),
                    f32_at(&rec, o + 4),
                    f32_at(&rec, o + 8),
                    f32_at(&rec, o + 12),
                );
                o += 16;
            }
        }
        Ok(Some(TimedPose {
            seq: u64_at(&rec, 0),
            t_us: u64_at(&rec, 8),
            host_ns: Some(u64_at(&rec, 16)).filter(|&h| h > 0),
            flags: u32::from_le_bytes(rec[24..28].try_into().expect("4")),
            feet: rec[28],
            root: Vec3::new(f32_at(&rec, 29), f32_at(&rec, 33), f32_at(&rec, 37)),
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
        for i in 0..5u64 {
            let mut local = [Quat::IDENTITY; BONES];
            local[3] = Quat::from_xyzw(0.5, -0.5, 0.5, 0.5);
            // Almost the identity (a signed zero), and a rotation of one bone per pose.
            local[7] = Quat::from_xyzw(-0.0, 0.0, 0.0, 1.0);
            local[(i as usize * 11) % BONES] = Quat::from_xyzw(0.1, 0.2, 0.3, i as f32);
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
