//! The port's folder watched with inotify, also before it exists: until then its nearest existing ancestor is.
//!
//! `/dev/serial/by-id/usb-...` has no `by-id/` before udev links the first serial device, and udev removes it
//! again with the last one. A [`FolderWatch`] watches the deepest folder that exists on the way to the port's
//! folder; a folder on the way appearing (or the watched one going) flags a re-arm, done by the waiting thread
//! ([`FolderWatch::rearm`]; never on notify's own thread, whose `watch` call would wait for itself). Each re-arm
//! is race-free: after a watch is placed the path is looked at again, and the watch moves down while a deeper
//! folder exists already; the caller then tries the port once, since it may have appeared before the watch.

use super::{is_appearance, wake, Change, Names};
use crossbeam_channel::Sender;
use notify::Watcher;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// How often one re-arm moves the watch before it gives up until the next one (folders created and removed
/// faster than a watch can be placed; the poll covers that).
const MAX_MOVES: usize = 64;

/// See the module doc.
pub(super) struct FolderWatch {
    /// The port's folder, absolute.
    target: PathBuf,
    /// The folder watched now: `target`, or while it does not exist its nearest existing ancestor.
    watched: Option<PathBuf>,
    /// Set on notify's thread when a folder on the way to `target` appeared or went.
    rearm: Arc<AtomicBool>,
    watcher: notify::RecommendedWatcher,
}

impl FolderWatch {
    /// Watches `dir` (or its nearest existing ancestor) for names `names` matches appearing in `dir`, each a
    /// [`Change::Folder`] on `tx`.
    pub(super) fn new(dir: &Path, names: Names, tx: Sender<Change>) -> notify::Result<Self> {
        let target = absolute(dir);
        let rearm = Arc::new(AtomicBool::new(false));
        let watcher = {
            let (target, rearm) = (target.clone(), rearm.clone());
            notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
                let Ok(ev) = res else { return };
                if ev.need_rescan() {
                    rearm.store(true, Ordering::Relaxed);
                    wake(&tx, Change::Folder);
                    return;
                }
                for p in &ev.paths {
                    if p.parent() == Some(target.as_path()) {
                        if is_appearance(&ev.kind)
                            && p.file_name().is_some_and(|n| names.matches(n))
                        {
                            wake(&tx, Change::Folder);
                        }
                    } else if target.starts_with(p) && is_entry_change(&ev.kind) {
                        // The port's folder or one on its way appeared, went or was renamed.
                        rearm.store(true, Ordering::Relaxed);
                        wake(&tx, Change::Folder);
                    }
                }
            })?
        };
        let mut w = FolderWatch {
            target,
            watched: None,
            rearm,
            watcher,
        };
        w.rearm(true);
        match w.watched {
            Some(_) => Ok(w),
            None => Err(notify::Error::generic(
                "no folder on the way could be watched",
            )),
        }
    }

    /// The port's folder.
    pub(super) fn target(&self) -> &Path {
        &self.target
    }

    /// The folder watched now (the port's own or an ancestor).
    pub(super) fn watched(&self) -> Option<&Path> {
        self.watched.as_deref()
    }

    /// Moves the watch when a folder on the way changed (`force`: flagged by an event, or asked), else only
    /// when the deepest existing folder is not the watched one. True when the watch was placed again: the
    /// port may have appeared while it was being moved, so the caller looks.
    pub(super) fn rearm(&mut self, force: bool) -> bool {
        let flagged = self.rearm.swap(false, Ordering::Relaxed);
        if !force && !flagged && self.watched.as_deref() == Some(deepest_existing(&self.target)) {
            return false;
        }
        if let Some(old) = self.watched.take() {
            // Gone already when that folder was removed (notify drops the watch itself).
            let _ = self.watcher.unwatch(&old);
        }
        for _ in 0..MAX_MOVES {
            let d = deepest_existing(&self.target).to_path_buf();
            if self
                .watcher
                .watch(&d, notify::RecursiveMode::NonRecursive)
                .is_err()
            {
                // Removed between the look and the watch: look again.
                continue;
            }
            // Looked at again after the watch is placed: a folder created in between has no event.
            if deepest_existing(&self.target) == d {
                self.watched = Some(d);
                break;
            }
            let _ = self.watcher.unwatch(&d);
        }
        true
    }

    /// True when a re-arm is flagged or the port's folder is not the one watched.
    pub(super) fn wants_rearm(&self) -> bool {
        self.rearm.load(Ordering::Relaxed) || self.watched.as_deref() != Some(self.target.as_path())
    }
}

/// A name appearing in, leaving or renamed in a folder.
pub(super) fn is_entry_change(kind: &notify::EventKind) -> bool {
    use notify::event::{EventKind, ModifyKind};
    matches!(
        kind,
        EventKind::Create(_) | EventKind::Remove(_) | EventKind::Modify(ModifyKind::Name(_))
    )
}

/// The deepest folder on the way to `dir` (itself included) that exists; `/` at worst (`dir` is absolute).
fn deepest_existing(dir: &Path) -> &Path {
    dir.ancestors()
        .find(|a| a.is_dir())
        .unwrap_or_else(|| Path::new("/"))
}

/// `dir` made absolute against the current folder (not canonical: it may not exist).
fn absolute(dir: &Path) -> PathBuf {
    if dir.is_absolute() {
        return dir.to_path_buf();
    }
    std::env::current_dir()
        .map(|c| c.join(dir))
        .unwrap_or_else(|_| dir.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossbeam_channel::bounded;
    use std::time::Duration;

    #[test]
    fn the_watch_moves_down_as_folders_appear_and_up_as_they_go() {
        let root = std::env::temp_dir().join(format!("mocapd-folder-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let target = root.join("serial/by-id");
        let (tx, rx) = bounded(1);
        let mut w = FolderWatch::new(&target, Names::Glob("usb-*".into()), tx).unwrap();
        assert_eq!(w.watched(), Some(root.as_path()));
        std::fs::create_dir_all(&target).unwrap();
        // Each folder on the way flags a re-arm; the re-arm goes as deep as exists.
        assert_eq!(rx.recv_timeout(Duration::from_secs(10)), Ok(Change::Folder));
        assert!(w.wants_rearm());
        assert!(w.rearm(false));
        assert_eq!(w.watched(), Some(target.as_path()));
        assert!(!w.wants_rearm());
        while rx.try_recv().is_ok() {}
        std::os::unix::fs::symlink("/dev/null", target.join("usb-suit")).unwrap();
        assert_eq!(rx.recv_timeout(Duration::from_secs(10)), Ok(Change::Folder));
        // udev removes by-id/ with the last device: the watch goes up to serial/.
        std::fs::remove_file(target.join("usb-suit")).unwrap();
        std::fs::remove_dir(&target).unwrap();
        assert_eq!(rx.recv_timeout(Duration::from_secs(10)), Ok(Change::Folder));
        assert!(w.wants_rearm());
        w.rearm(false);
        assert_eq!(w.watched(), Some(root.join("serial").as_path()));
        let _ = std::fs::remove_dir_all(&root);
    }
}
