//! Reading input files with a size bound: a hostile or mistaken path (`/dev/zero`, a huge file)
//! fails with a one-line error instead of exhausting memory. Each reader names its own bound.
//!
//! The rule every reader keeps (sizes and counts bounded before anything is allocated): file sizes here and for
//! take files; MCAP record and chunk lengths against the bytes left; BVH joints (1024), channels per joint (6) and
//! rows against the text left; glTF node depth (1024), joints (4096) and every inverse bind matrix inside its
//! buffer view and buffer; synthesized takes (2^20 samples); calibrations (64 zeros, 24 sensors per glove); JSON
//! and TOML nesting stops at the parsers' recursion limits. No reader recurses in proportion to the input's
//! nesting: BVH and glTF trees are walked with explicit stacks, and a glTF node with two parents or on a cycle is
//! an error. Values that are not finite are refused where they are read (BVH numbers, glTF transforms, mapping
//! rotations, calibrations).

use std::io::Read;
use std::path::Path;

use anyhow::{ensure, Context};

/// Most bytes a BVH motion file may have.
pub const MAX_BVH_BYTES: u64 = 256 << 20;
/// Most bytes a glTF/GLB character, or one of its external buffers, may have.
pub const MAX_CHARACTER_BYTES: u64 = 1 << 30;
/// Most bytes a JSON input (calibration, Leap recording) may have.
pub const MAX_JSON_BYTES: u64 = 256 << 20;
/// Most bytes a TOML mapping file may have.
pub const MAX_TOML_BYTES: u64 = 16 << 20;

/// The file's bytes, at most `max` of them (errors name the file).
pub fn read_bounded(path: &Path, max: u64) -> anyhow::Result<Vec<u8>> {
    let inner = || -> anyhow::Result<Vec<u8>> {
        let file = std::fs::File::open(path)?;
        let meta = file.metadata()?;
        ensure!(!meta.is_dir(), "is a directory");
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileTypeExt as _;
            let t = meta.file_type();
            ensure!(
                !(t.is_char_device() || t.is_block_device()),
                "is a device, not a file"
            );
        }
        ensure!(
            meta.len() <= max,
            "file is {} bytes, more than the {max} allowed",
            meta.len()
        );
        let mut bytes = Vec::with_capacity(meta.len() as usize);
        file.take(max + 1).read_to_end(&mut bytes)?;
        ensure!(
            bytes.len() as u64 <= max,
            "more than the {max} bytes allowed"
        );
        Ok(bytes)
    };
    inner().with_context(|| format!("{}: cannot read", path.display()))
}

/// The file as UTF-8 text, at most `max` bytes (errors name the file).
pub fn read_text(path: &Path, max: u64) -> anyhow::Result<String> {
    let bytes = read_bounded(path, max)?;
    String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "{}: not UTF-8 text (invalid byte at offset {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })
}
