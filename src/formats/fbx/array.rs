//! The curves' key arrays in memory that does not grow with them. fbxcel compresses an array through
//! libflate, which holds up to 1 MiB of input as deflate symbols and, from 32 KiB on, a prefix table of some
//! 1.5 MB (12.5 MB of heap for a one-hour take's arrays, heaptrack); so an array under [`SMALL_ARRAY_BYTES`]
//! goes through fbxcel as before (the same bytes as earlier files: a take under some 17 s at 240 Hz is
//! unchanged), and a larger one is written by fbxcel as an empty array whose header is then rewritten
//! around a zlib stream (`flate2`, its window and buffers fixed) written straight into the file.

use flate2::write::ZlibEncoder;
use std::cell::RefCell;
use std::io::{Seek, SeekFrom, Write};
use std::rc::Rc;

/// Arrays of this many bytes and more (uncompressed) are compressed by the streaming encoder: libflate's
/// small prefix table ends at 32 KiB.
pub(super) const SMALL_ARRAY_BYTES: usize = 32 * 1024;

/// zlib level of the streamed arrays: float keys hardly compress (level 6 saves 0.5 % of the size of level 1
/// and takes two to three times as long).
const LEVEL: u32 = 1;

/// `encoding` of a zlib array in an array attribute's header.
const ZLIB: u32 = 1;

/// A writer shared between fbxcel's writer and the streamed arrays written past it.
pub(super) struct Shared<T>(Rc<RefCell<T>>);

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        Shared(self.0.clone())
    }
}

impl<T> Shared<T> {
    pub(super) fn new(t: T) -> Self {
        Shared(Rc::new(RefCell::new(t)))
    }

    /// The writer, once every other handle is gone.
    pub(super) fn into_inner(self) -> Option<T> {
        Rc::try_unwrap(self.0).ok().map(RefCell::into_inner)
    }
}

impl<T: Write> Write for Shared<T> {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(b)
    }
    fn write_all(&mut self, b: &[u8]) -> std::io::Result<()> {
        self.0.borrow_mut().write_all(b)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.borrow_mut().flush()
    }
}

impl<T: Seek> Seek for Shared<T> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

/// Compresses, right after the empty array attribute fbxcel has just written (its 12-byte header: count,
/// encoding, compressed length), the `count` elements `fill` writes, and rewrites that header for them.
pub(super) fn stream_into_empty_array<S: Write + Seek>(
    out: &mut Shared<S>,
    count: usize,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let count = u32::try_from(count)
        .map_err(|_| std::io::Error::other(format!("{count} keys: too many for an FBX array")))?;
    let start = out.stream_position()?;
    let header = start
        .checked_sub(12)
        .ok_or_else(|| std::io::Error::other("no array header before the keys"))?;
    let mut z = ZlibEncoder::new(out.clone(), flate2::Compression::new(LEVEL));
    fill(&mut z)?;
    z.finish()?;
    let end = out.stream_position()?;
    let len = u32::try_from(end - start)
        .map_err(|_| std::io::Error::other("compressed keys over 4 GiB"))?;
    out.seek(SeekFrom::Start(header))?;
    let mut h = [0u8; 12];
    h[..4].copy_from_slice(&count.to_le_bytes());
    h[4..8].copy_from_slice(&ZLIB.to_le_bytes());
    h[8..].copy_from_slice(&len.to_le_bytes());
    out.write_all(&h)?;
    out.seek(SeekFrom::Start(end))?;
    Ok(())
}
