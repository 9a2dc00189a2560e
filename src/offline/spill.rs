//! Poses set aside on disk between the two passes of a streamed export: re-solved poses are written here as
//! they are solved (the timeline is planned meanwhile), then read back in order to write the frames, so
//! neither pass holds more than one pose (a pass that needs the whole take first, such as the retarget's
//! foot-switch check, reads it again). A temporary file of fixed-size records, removed when dropped.

use super::export::TimedPose;
use crate::formats::scratch::Scratch;
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_solve::solver::BONES;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};

/// seq, t_us, host_ns (0: none), flags, feet, root, rotations.
const RECORD: usize = 8 + 8 + 8 + 4 + 1 + 12 + BONES * 16;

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
        for q in &p.local {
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
            .read_exact(&mut rec)
            .context("reading the poses' temporary file")?;
        let u64_at = |r: &[u8], i: usize| u64::from_le_bytes(r[i..i + 8].try_into().expect("8"));
        let f32_at = |r: &[u8], i: usize| f32::from_le_bytes(r[i..i + 4].try_into().expect("4"));
        let mut local = [Quat::IDENTITY; BONES];
        for (k, q) in local.iter_mut().enumerate() {
            let o = 41 + k * 16;
            *q = Quat::from_xyzw(
                f32_at(&rec, o),
                f32_at(&rec, o + 4),
                f32_at(&rec, o + 8),
                f32_at(&rec, o + 12),
            );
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
