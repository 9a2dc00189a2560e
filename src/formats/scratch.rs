//! Scratch files: temporary files that offline work sets data aside in (poses between passes, sorted errors, a
//! glTF's binary data before its base64), in the system's temporary folder and removed when dropped.

use anyhow::Context;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A scratch file's name; the file is removed when this is dropped (keep it after every handle to the file).
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl Scratch {
    /// A new, empty file `mocapd-<kind>-<pid>-<n>.bin`, open for reading and writing.
    pub fn create(kind: &str) -> anyhow::Result<(File, Scratch)> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("mocapd-{kind}-{}-{n}.bin", std::process::id()));
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .with_context(|| format!("creating {}", path.display()))?;
        Ok((file, Scratch(path)))
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
