//! Output files: each command writes the formats named here, chosen by the output's extension. An extension
//! that names a format the command does not write is an error before anything is written (one line, exit 1);
//! an output without an extension (`/dev/null`, a name without a dot) gets the command's first format.
//!
//! Every file a command writes under a name the user gave goes through [`Output`]: it is written to a hidden
//! temporary in the same folder and renamed over the name only when the command succeeded, so a failure leaves
//! no file and an existing file untouched.

use anyhow::Context;
use std::fs::{File, OpenOptions};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// `export --out`, `replay --export` without `--character`: the performer's take.
pub const TAKE_EXPORT: &[&str] = &["bvh", "fbx"];
/// `retarget --out`, `replay --character … --export`, `run`/`demo --export`: a take on a character.
pub const CHARACTER_EXPORT: &[&str] = &["glb", "gltf", "bvh", "fbx", "vrm"];
/// `synth --out`, `replay --out`, `run`/`demo --record`: takes.
pub const TAKE: &[&str] = &["mcap"];
/// `calibrate --out`: a glove calibration.
pub const CALIBRATION: &[&str] = &["json"];

/// The output's format (its lower-cased extension, or `formats[0]` when it has none), or an error naming the
/// file, the flag and the formats it takes.
pub fn check(path: &Path, formats: &[&'static str], flag: &str) -> anyhow::Result<&'static str> {
    let Some(ext) = path.extension() else {
        return Ok(formats[0]);
    };
    let ext = ext.to_string_lossy().to_ascii_lowercase();
    if let Some(f) = formats.iter().find(|f| **f == ext) {
        return Ok(f);
    }
    anyhow::bail!(
        "{}: {flag} writes {}; .{ext} is not a format mocapd writes there",
        path.display(),
        list(formats)
    )
}

/// `.a, .b or .c`.
pub fn list(formats: &[&str]) -> String {
    let dotted: Vec<String> = formats.iter().map(|f| format!(".{f}")).collect();
    match dotted.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        _ => dotted.join(""),
    }
}

/// A file being written under the name a user gave, all or nothing: [`Output::create`] opens a hidden
/// temporary next to it (`.NAME.mocapd-tmp-PID-N`: a leading dot and a foreign extension, so a killed process
/// leaves nothing a user would take for the output), [`Output::commit`] renames it over the name, and dropping an
/// `Output` that was not committed (an error returned, a panic unwinding) removes the temporary.
///
/// Written in place instead, as before: a name that exists and is not a regular file (`/dev/null`,
/// `/dev/stdout`, a FIFO), and an existing file in a folder where no file can be created (a read-only folder
/// with a writable file). A symlink is followed: the file it names is replaced, the link kept.
#[derive(Debug)]
pub struct Output {
    /// The user's name (for messages), and the file it resolves to.
    name: PathBuf,
    target: PathBuf,
    /// The temporary (None: written in place) until committed.
    temp: Option<PathBuf>,
    /// Never replace an existing file (takes): the name is taken at commit by a hard link.
    no_clobber: bool,
    /// fsync the file (and its folder) before and after the rename.
    durable: bool,
}

/// Temporaries of one process are numbered, so two outputs of the same name never share one.
static NEXT: AtomicU32 = AtomicU32::new(0);

impl Output {
    /// Opens `path` to be written (read and write, for formats that seek back), replacing an existing file at
    /// [`Output::commit`]; not fsynced (an export can be written again from its take).
    pub fn create(path: &Path) -> anyhow::Result<(File, Output)> {
        Self::open(path, false, false).with_context(|| format!("writing {}", path.display()))
    }

    /// As [`Output::create`] for a file that must survive a crash once committed (a take, a calibration): the
    /// data and the rename are fsynced.
    pub fn create_durable(path: &Path) -> anyhow::Result<(File, Output)> {
        Self::open(path, false, true).with_context(|| format!("writing {}", path.display()))
    }

    /// As [`Output::create_durable`], refusing a name that exists now or at commit (`AlreadyExists`).
    pub fn create_new(path: &Path) -> std::io::Result<(File, Output)> {
        Self::open(path, true, true)
    }

    fn open(path: &Path, no_clobber: bool, durable: bool) -> std::io::Result<(File, Output)> {
        let mut out = Output {
            name: path.to_path_buf(),
            target: path.to_path_buf(),
            temp: None,
            no_clobber,
            durable,
        };
        let existing = std::fs::metadata(path).ok();
        if no_clobber && (existing.is_some() || std::fs::symlink_metadata(path).is_ok()) {
            return Err(std::io::Error::new(
                ErrorKind::AlreadyExists,
                "the file exists",
            ));
        }
        if existing.as_ref().is_some_and(|m| !m.is_file()) {
            // A device or a FIFO: there is nothing to rename over.
            let f = OpenOptions::new().write(true).truncate(true).open(path)?;
            return Ok((f, out));
        }
        if existing.is_some() {
            out.target = std::fs::canonicalize(path)?;
        }
        let dir = match out.target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = out
            .target
            .file_name()
            .ok_or_else(|| std::io::Error::new(ErrorKind::InvalidInput, "not a file name"))?;
        let temp = dir.join(format!(
            ".{}.mocapd-tmp-{}-{}",
            name.to_string_lossy(),
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let opened = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&temp);
        match opened {
            Ok(f) => {
                if let Some(m) = &existing {
                    // The replacement keeps the replaced file's permissions.
                    let _ = f.set_permissions(m.permissions());
                }
                out.temp = Some(temp);
                Ok((f, out))
            }
            Err(e)
                if existing.is_some()
                    && matches!(
                        e.kind(),
                        ErrorKind::PermissionDenied | ErrorKind::ReadOnlyFilesystem
                    ) =>
            {
                // No room for a temporary beside a file the user may still write: in place, as before.
                let f = OpenOptions::new()
                    .read(true)
                    .write(true)
                    .truncate(true)
                    .open(&out.target)?;
                Ok((f, out))
            }
            Err(e) => Err(e),
        }
    }

    /// The name the user gave.
    pub fn name(&self) -> &Path {
        &self.name
    }

    /// Puts the written file under its name; call it once everything is written and flushed.
    pub fn commit(mut self) -> anyhow::Result<()> {
        let Some(temp) = self.temp.take() else {
            if self.durable && std::fs::metadata(&self.target).is_ok_and(|m| m.is_file()) {
                File::open(&self.target)
                    .and_then(|f| f.sync_all())
                    .with_context(|| format!("writing {}", self.name.display()))?;
            }
            return Ok(());
        };
        let done = self.put(&temp);
        if done.is_err() {
            let _ = std::fs::remove_file(&temp);
        }
        done.with_context(|| format!("writing {}", self.name.display()))
    }

    fn put(&self, temp: &Path) -> std::io::Result<()> {
        if self.durable {
            File::open(temp)?.sync_all()?;
        }
        if self.no_clobber {
            // A hard link takes the name only if it is free; a file system without links gets the check and
            // a rename.
            match std::fs::hard_link(temp, &self.target) {
                Ok(()) => std::fs::remove_file(temp)?,
                Err(e) if e.kind() == ErrorKind::AlreadyExists => return Err(e),
                Err(_) if std::fs::symlink_metadata(&self.target).is_ok() => {
                    return Err(std::io::Error::new(
                        ErrorKind::AlreadyExists,
                        "the file exists",
                    ))
                }
                Err(_) => std::fs::rename(temp, &self.target)?,
            }
        } else {
            std::fs::rename(temp, &self.target)?;
        }
        if self.durable {
            // The folder's entry too (best effort: not every file system opens a folder).
            let dir = match self.target.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            let _ = File::open(dir).and_then(|d| d.sync_all());
        }
        Ok(())
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        if let Some(t) = self.temp.take() {
            let _ = std::fs::remove_file(t);
        }
    }
}

/// Writes `bytes` as the file `path`, all or nothing ([`Output::create`]).
pub fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_with(Output::create(path)?, path, bytes)
}

/// As [`write`], fsynced ([`Output::create_durable`]).
pub fn write_durable(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_with(Output::create_durable(path)?, path, bytes)
}

fn write_with((mut f, out): (File, Output), path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::io::Write::write_all(&mut f, bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    drop(f);
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions_pick_a_format_or_fail() {
        let cases: &[(&str, &[&'static str], Option<&str>)] = &[
            ("a.bvh", TAKE_EXPORT, Some("bvh")),
            ("a.FBX", TAKE_EXPORT, Some("fbx")),
            ("a.glb", TAKE_EXPORT, None),
            ("a.glb", CHARACTER_EXPORT, Some("glb")),
            ("a.obj", CHARACTER_EXPORT, None),
            ("/dev/null", TAKE, Some("mcap")),
            ("take.mcap", TAKE, Some("mcap")),
            ("take.bvh", TAKE, None),
            ("g.json", CALIBRATION, Some("json")),
            ("g.toml", CALIBRATION, None),
        ];
        for (path, formats, want) in cases {
            let got = check(Path::new(path), formats, "--out");
            match want {
                Some(w) => assert_eq!(got.unwrap(), *w, "{path}"),
                None => {
                    let e = got.unwrap_err().to_string();
                    assert!(e.starts_with(path) && e.contains(&list(formats)), "{e}");
                }
            }
        }
        assert_eq!(list(CHARACTER_EXPORT), ".glb, .gltf, .bvh, .fbx or .vrm");
        assert_eq!(list(TAKE), ".mcap");
    }

    /// A fresh folder under the temp folder, removed at the end.
    struct Dir(PathBuf);
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
    fn dir(name: &str) -> Dir {
        let d = std::env::temp_dir().join(format!("mocapd-outfile-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Dir(d)
    }
    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn an_output_appears_whole_at_commit_and_not_at_all_when_dropped() {
        use std::io::Write;
        let d = dir("commit");
        let p = d.0.join("a.bvh");
        // Dropped: nothing under the name, no temporary.
        let (mut f, out) = Output::create(&p).unwrap();
        f.write_all(b"half").unwrap();
        assert!(!p.exists(), "nothing under the name before the commit");
        let hidden = names(&d.0);
        assert!(
            hidden.len() == 1 && hidden[0].starts_with(".a.bvh.mocapd-tmp-"),
            "{hidden:?}"
        );
        drop((f, out));
        assert!(names(&d.0).is_empty());
        // An existing file stays as it is until the commit replaces it (permissions kept).
        std::fs::write(&p, b"old").unwrap();
        std::fs::set_permissions(&p, std::os::unix::fs::PermissionsExt::from_mode(0o640)).unwrap();
        let (mut f, out) = Output::create(&p).unwrap();
        f.write_all(b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        drop(f);
        out.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let mode =
            std::os::unix::fs::PermissionsExt::mode(&std::fs::metadata(&p).unwrap().permissions());
        assert_eq!(mode & 0o777, 0o640);
        assert_eq!(names(&d.0), ["a.bvh"]);
        // write(): the same in one call.
        write(&p, b"whole").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(names(&d.0), ["a.bvh"]);
    }

    #[test]
    fn a_take_output_never_replaces_a_file_and_devices_are_written_in_place() {
        use std::io::Write;
        let d = dir("new");
        let p = d.0.join("t.mcap");
        std::fs::write(&p, b"take").unwrap();
        let e = Output::create_new(&p).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::AlreadyExists);
        // Taken between create and commit: refused, the other file kept, no temporary left.
        let q = d.0.join("u.mcap");
        let (mut f, out) = Output::create_new(&q).unwrap();
        f.write_all(b"mine").unwrap();
        std::fs::write(&q, b"theirs").unwrap();
        assert!(out.commit().is_err());
        assert_eq!(std::fs::read(&q).unwrap(), b"theirs");
        assert_eq!(names(&d.0), ["t.mcap", "u.mcap"]);
        // A device: written in place, nothing to rename.
        let (mut f, out) = Output::create(Path::new("/dev/null")).unwrap();
        f.write_all(b"gone").unwrap();
        out.commit().unwrap();
        let ty = std::fs::metadata("/dev/null").unwrap().file_type();
        assert!(std::os::unix::fs::FileTypeExt::is_char_device(&ty));
    }
}
