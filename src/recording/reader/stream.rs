//! A zstd chunk of a finished take decompressed straight from the file as [`visit_take`](super::visit_take)
//! reads it: the compressed bytes pass through the file's read buffer and the decompressed ones through a
//! small output buffer, records are handed on one at a time, so memory holds neither chunk whole (only zstd's
//! window, which the chunk's own length bounds). The same checks as the whole-chunk path: record lengths
//! against what the chunk holds, its uncompressed length and CRC once all is read.

use std::io::BufRead;

use anyhow::{anyhow, bail, ensure, Context, Result};
use zstd::zstd_safe::{self, DCtx, InBuffer, OutBuffer, ResetDirective};

use super::records::Builder;
use super::{TakeVisitor, RECORD_PREFIX};
use crate::recording::MAX_RECORD_BYTES;

/// Decompressed bytes produced at a time.
const OUT: usize = 64 << 10;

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

/// The decompressor, kept from chunk to chunk (its window is allocated once).
pub(super) struct ChunkStream {
    dctx: DCtx<'static>,
    out: Vec<u8>,
    /// Unread decompressed bytes: `out[pos..end]`.
    pos: usize,
    end: usize,
    body: Vec<u8>,
}

/// One chunk being read: the compressed bytes left in the file, the decompressed bytes left to read.
struct Left {
    compressed: u64,
    uncompressed: u64,
    crc: crc32fast::Hasher,
}

impl ChunkStream {
    pub(super) fn new() -> Result<ChunkStream> {
        Ok(ChunkStream {
            dctx: DCtx::try_create().context("zstd: cannot create a decompressor")?,
            out: vec![0; OUT],
            pos: 0,
            end: 0,
            body: Vec::new(),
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
        self.dctx
            .reset(ResetDirective::SessionOnly)
            .map_err(zstd_error)?;
        self.pos = 0;
        self.end = 0;
        let mut left = Left {
            compressed: h.records,
            uncompressed: h.uncompressed,
            crc: crc32fast::Hasher::new(),
        };
        let mut prefix = [0u8; RECORD_PREFIX];
        let mut read = 0u64;
        while read < h.uncompressed {
            self.fill(r, &mut left, &mut prefix)
                .context("chunk: record prefix")?;
            let opcode = prefix[0];
            let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
            read += RECORD_PREFIX as u64;
            ensure!(
                len <= h.uncompressed - read && len <= MAX_RECORD_BYTES as u64,
                "chunk: record 0x{opcode:02x} says {len} bytes but the chunk has {} left",
                h.uncompressed - read
            );
            let mut body = std::mem::take(&mut self.body);
            body.resize(len as usize, 0);
            let filled = self.fill(r, &mut left, &mut body).context("chunk: record");
            let applied = filled.and_then(|()| b.inner(opcode, &body));
            self.body = body;
            applied?;
            read += len;
        }
        // What zstd produced past the chunk's length is refused; compressed bytes after it (padding, a
        // skippable frame) are skipped.
        ensure!(
            self.pos == self.end,
            "chunk: decompressed more than its {} bytes",
            h.uncompressed
        );
        skip(r, left.compressed)?;
        if h.crc != 0 {
            let got = left.crc.finalize();
            ensure!(
                got == h.crc,
                "chunk: CRC mismatch (header {:08x}, data {got:08x})",
                h.crc
            );
        }
        Ok(())
    }

    /// Fills `dst` with the next decompressed bytes.
    fn fill(&mut self, r: &mut impl BufRead, left: &mut Left, dst: &mut [u8]) -> Result<()> {
        let mut at = 0;
        while at < dst.len() {
            if self.pos == self.end {
                self.decompress(r, left)?;
            }
            let n = (self.end - self.pos).min(dst.len() - at);
            dst[at..at + n].copy_from_slice(&self.out[self.pos..self.pos + n]);
            self.pos += n;
            at += n;
        }
        Ok(())
    }

    /// Decompresses at least one byte into the (empty) output buffer.
    fn decompress(&mut self, r: &mut impl BufRead, left: &mut Left) -> Result<()> {
        // Never more than the chunk's length, so a damaged frame cannot make the output grow.
        let room = (self.out.len() as u64).min(left.uncompressed) as usize;
        ensure!(room > 0, "chunk: records run past its uncompressed length");
        loop {
            let input = r.fill_buf()?;
            let avail = (input.len() as u64).min(left.compressed) as usize;
            if avail == 0 {
                bail!("chunk: compressed data ends early");
            }
            let mut src = InBuffer::around(&input[..avail]);
            let mut dst = OutBuffer::around(&mut self.out[..room]);
            self.dctx
                .decompress_stream(&mut dst, &mut src)
                .map_err(zstd_error)?;
            let (consumed, wrote) = (src.pos(), dst.pos());
            r.consume(consumed);
            left.compressed -= consumed as u64;
            if wrote > 0 {
                left.crc.update(&self.out[..wrote]);
                left.uncompressed -= wrote as u64;
                self.pos = 0;
                self.end = wrote;
                return Ok(());
            }
            ensure!(consumed > 0, "chunk: zstd made no progress");
        }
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
