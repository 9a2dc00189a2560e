//! A zstd chunk of a finished take decompressed straight from the file as [`visit_take`](super::visit_take)
//! reads it: the compressed bytes pass through the file's read buffer, the decompressed ones go into one chunk
//! buffer that is also zstd's window, and records are handed on one at a time from it, so memory holds no
//! compressed chunk and the decompressed one once (a fixed size, see [`COMMITTED`]). The same checks as the
//! whole-chunk path: record lengths against what the chunk holds, its uncompressed length and CRC once all is
//! read.

use std::io::BufRead;

use anyhow::{anyhow, bail, ensure, Context, Result};
use zstd::zstd_safe::{self, DCtx, DParameter, InBuffer, OutBuffer, ResetDirective};

use super::records::Builder;
use super::{TakeVisitor, RECORD_PREFIX};
use crate::recording::MAX_RECORD_BYTES;

/// The chunk buffer's size from the first chunk on: the writer's target chunk (1 MiB, `CHUNK_SIZE` in
/// [`crate::recording::TakeWriter`]'s module) and room for the message that closes it. A reader commits this
/// much at its first chunk, whatever the take's length, so a short take (one small chunk) and an hour-long one
/// (full chunks) read in the same memory; a larger chunk (another writer's) grows it once.
const COMMITTED: usize = (1 << 20) + (64 << 10);

/// What a chunk record's header says (the fields before its records).
pub(super) struct ChunkHeader {
    pub(super) uncompressed: u64,
    pub(super) crc: u32,
    /// Length of the compressed records.
    pub(super) records: u64,
}

/// Parses a chunk record's header from `body` (at least its first bytes): the header, the compression and
/// the header's length; `None` if `body` is too short to hold it.
pub(super) fn chunk_header(body: &[u8]) -> Option<(ChunkHeader, &str, usize)> {
    let u64_at = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(body.get(at..at + 8)?.try_into().ok()?))
    };
    let uncompressed = u64_at(16)?;
    let crc = u32::from_le_bytes(body.get(24..28)?.try_into().ok()?);
    let n = u32::from_le_bytes(body.get(28..32)?.try_into().ok()?) as usize;
    let compression = std::str::from_utf8(body.get(32..32usize.checked_add(n)?)?).ok()?;
    let records = u64_at(32 + n)?;
    Some((
        ChunkHeader {
            uncompressed,
            crc,
            records,
        },
        compression,
        32 + n + 8,
    ))
}

/// Decompressors put back by finished reads, for the next read to take (see [`Lease`]).
static SPARE: std::sync::Mutex<Vec<ChunkStream>> = std::sync::Mutex::new(Vec::new());

/// A decompressor lent to one read of a take: taken from those a finished read gave back (a new one only when
/// none is free), given back when the read ends. A run that reads its take several times (a plan, then the
/// re-solve; a copy's passes) so allocates its chunk buffer (zstd's window) and zstd's state once, instead
/// of once per pass: the allocator never frees and reallocates a megabyte-sized buffer
/// between passes (with glibc a freed one stays resident in the arena of the thread that read, and the next
/// pass's thread takes another). [`release_readers`] frees them once reading is over. The lock is taken
/// twice per read, never per record.
#[derive(Default)]
pub(super) struct Lease(Option<ChunkStream>);

impl Lease {
    /// The lent decompressor (taken at the first chunk).
    pub(super) fn get(&mut self) -> Result<&mut ChunkStream> {
        if self.0.is_none() {
            let spare = SPARE.lock().ok().and_then(|mut s| s.pop());
            self.0 = Some(match spare {
                Some(c) => c,
                None => ChunkStream::new()?,
            });
        }
        Ok(self.0.as_mut().expect("just set"))
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        if let (Some(c), Ok(mut spare)) = (self.0.take(), SPARE.lock()) {
            spare.push(c);
        }
    }
}

/// Frees the decompressors finished reads gave back: for a command whose reading is over and whose writing
/// comes next, so the writing does not run beside an idle chunk buffer. A later read makes a new one.
pub fn release_readers() {
    if let Ok(mut spare) = SPARE.lock() {
        spare.clear();
    }
}

/// The decompressor, kept from chunk to chunk and from read to read (its buffers are allocated once).
pub(super) struct ChunkStream {
    dctx: DCtx<'static>,
    /// The chunk's records, decompressed in place: zstd writes straight into it (a stable output buffer)
    /// and keeps its window there, so it holds no window of its own and no record is copied out.
    buf: Vec<u8>,
}

/// The compressed bytes of one chunk left in the file, the decompressed bytes of `buf` so far and their CRC
/// (each byte summed as it comes out, while in cache).
struct Progress {
    compressed: u64,
    done: usize,
    crc: crc32fast::Hasher,
}

impl ChunkStream {
    pub(super) fn new() -> Result<ChunkStream> {
        let mut dctx = DCtx::try_create().context("zstd: cannot create a decompressor")?;
        dctx.set_parameter(DParameter::StableOutBuffer(true))
            .map_err(zstd_error)?;
        Ok(ChunkStream {
            dctx,
            buf: Vec::new(),
        })
    }

    /// Reads the zstd records of a chunk (`h`) from `r` and applies each to `b`; every compressed byte of
    /// the chunk is consumed from `r`.
    pub(super) fn chunk<V: TakeVisitor>(
        &mut self,
        r: &mut impl BufRead,
        h: &ChunkHeader,
        b: &mut Builder<V>,
    ) -> Result<()> {
        ensure!(
            h.uncompressed <= MAX_RECORD_BYTES as u64,
            "chunk says it holds {} bytes, more than {MAX_RECORD_BYTES}",
            h.uncompressed
        );
        let n = h.uncompressed as usize;
        if self.buf.len() < n {
            // Written once (zeros), so its pages are the reader's from the start.
            self.buf.resize(n.max(COMMITTED), 0);
        }
        self.dctx
            .reset(ResetDirective::SessionOnly)
            .map_err(zstd_error)?;
        let mut p = Progress {
            compressed: h.records,
            done: 0,
            crc: crc32fast::Hasher::new(),
        };
        let mut at = 0usize;
        while at < n {
            ensure!(
                n - at >= RECORD_PREFIX,
                "chunk: record prefix: chunk: records run past its uncompressed length"
            );
            self.produce(r, &mut p, n, at + RECORD_PREFIX)
                .context("chunk: record prefix")?;
            let prefix = &self.buf[at..at + RECORD_PREFIX];
            let opcode = prefix[0];
            let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
            at += RECORD_PREFIX;
            ensure!(
                len <= (n - at) as u64 && len <= MAX_RECORD_BYTES as u64,
                "chunk: record 0x{opcode:02x} says {len} bytes but the chunk has {} left",
                n - at
            );
            let len = len as usize;
            self.produce(r, &mut p, n, at + len)
                .context("chunk: record")?;
            b.inner(opcode, &self.buf[at..at + len])?;
            at += len;
        }
        // Compressed bytes after the chunk's length (padding, a skippable frame) are skipped; a frame that
        // holds more than the chunk's length cannot have been written past it (zstd refuses to).
        skip(r, p.compressed)?;
        if h.crc != 0 {
            let got = p.crc.finalize();
            ensure!(
                got == h.crc,
                "chunk: CRC mismatch (header {:08x}, data {got:08x})",
                h.crc
            );
        }
        Ok(())
    }

    /// Decompresses until `buf[..upto]` holds the chunk's bytes (of `n`).
    fn produce(
        &mut self,
        r: &mut impl BufRead,
        p: &mut Progress,
        n: usize,
        upto: usize,
    ) -> Result<()> {
        while p.done < upto {
            let input = r.fill_buf()?;
            let avail = (input.len() as u64).min(p.compressed) as usize;
            if avail == 0 {
                bail!("chunk: compressed data ends early");
            }
            let mut src = InBuffer::around(&input[..avail]);
            // The same whole output every call of the chunk, as a stable output buffer must be.
            let mut dst = OutBuffer::around_pos(&mut self.buf[..n], p.done);
            self.dctx
                .decompress_stream(&mut dst, &mut src)
                .map_err(zstd_error)?;
            let (consumed, done) = (src.pos(), dst.pos());
            r.consume(consumed);
            p.compressed -= consumed as u64;
            ensure!(
                consumed > 0 || done > p.done,
                "chunk: zstd made no progress"
            );
            p.crc.update(&self.buf[p.done..done]);
            p.done = done;
        }
        Ok(())
    }
}

/// Skips `n` bytes of `r`.
fn skip(r: &mut impl BufRead, mut n: u64) -> Result<()> {
    while n > 0 {
        let have = r.fill_buf()?;
        ensure!(!have.is_empty(), "chunk: file ends early");
        let k = (have.len() as u64).min(n) as usize;
        r.consume(k);
        n -= k as u64;
    }
    Ok(())
}

fn zstd_error(code: usize) -> anyhow::Error {
    anyhow!("chunk: zstd: {}", zstd_safe::get_error_name(code))
}

#[cfg(test)]
mod tests {
    use crate::recording::{visit_take, Take, TakeWriter};

    /// A finished take of several zstd chunks.
    fn take(path: &std::path::Path) {
        let mut w = TakeWriter::create(path).unwrap();
        let dev = w.add_device("exo", "exo1", "/dev/null").unwrap();
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for i in 0..40_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let bytes: Vec<u8> = (0..(x % 90) as usize)
                .map(|k| (x >> (k % 57)) as u8)
                .collect();
            w.write_raw(&dev, 1_000 + i, &bytes).unwrap();
            if i % 10_000 == 0 {
                w.write_json("/meta", 1_000 + i, &serde_json::json!({ "i": i }))
                    .unwrap();
            }
        }
        w.finish().unwrap();
    }

    #[test]
    fn streamed_chunks_read_as_the_whole_take_and_damage_is_an_error() {
        let path = std::env::temp_dir().join(format!("mocapd-stream-{}.mcap", std::process::id()));
        let _ = std::fs::remove_file(&path);
        take(&path);
        let whole = Take::open(&path).unwrap();
        let mut visited = Take::default();
        assert_eq!(visit_take(&path, &mut visited).unwrap(), None);
        assert_eq!(visited, whole);
        assert_eq!(visited.devices[0].raw.len(), 40_000);
        // Read again: the decompressor (and its buffer, still holding the last chunk) the first read gave
        // back is lent again, and the messages are the same; so once the spares are freed.
        for _ in 0..2 {
            let mut again = Take::default();
            assert_eq!(visit_take(&path, &mut again).unwrap(), None);
            assert_eq!(again, whole);
            crate::recording::release_readers();
        }

        // A flipped byte in the middle of the second chunk's compressed records: both readers refuse the take.
        let mut bytes = std::fs::read(&path).unwrap();
        let (mut pos, mut chunks) = (8usize, 0);
        let mid = loop {
            let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
            if bytes[pos] == 0x06 {
                chunks += 1;
                if chunks == 2 {
                    break pos + 9 + len / 2;
                }
            }
            pos += 9 + len;
        };
        bytes[mid] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        assert!(Take::open(&path).is_err());
        let e = visit_take(&path, &mut Take::default()).unwrap_err();
        assert!(format!("{e:#}").contains("cannot read take"), "{e:#}");
        std::fs::remove_file(&path).unwrap();
    }
}
