//! Scratch files: temporary files that offline work sets data aside in (poses between passes, sorted errors, a
//! glTF's binary data before its base64), in the system's temporary folder. The name is removed as soon as the
//! file is open, so the data lives only as long as the open handles: nothing is left behind, even when the
//! process is killed mid-export.

use anyhow::Context;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The name a scratch file was created under (already removed: for messages only).
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl Scratch {
    /// A new, empty, nameless file, open for reading and writing (created as `mocapd-<kind>-<pid>-<n>.bin`,
    /// whose name is removed at once).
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
        std::fs::remove_file(&path).with_context(|| format!("unlinking {}", path.display()))?;
        Ok((file, Scratch(path)))
    }

    /// The name it was created under.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Seek, SeekFrom, Write};

    #[test]
    fn a_scratch_file_has_no_name_and_keeps_its_data_while_open() {
        let (mut f, s) = Scratch::create("test").unwrap();
        assert!(!s.path().exists(), "{}", s.path().display());
        f.write_all(b"kept").unwrap();
        let mut g = f;
        g.seek(SeekFrom::Start(0)).unwrap();
        let mut back = String::new();
        g.read_to_string(&mut back).unwrap();
        assert_eq!(back, "kept");
    }
}
