//! Hot-plug: wakes a port's reopen the moment the port can be there again, instead of at the next poll.
//!
//! A [`PortWatcher`] for a port (the suit's `--exo`, a glove's `--glove` path) combines what the machine offers,
//! each optional: the port's folder watched with inotify (the `notify` crate: a new node, a rename into the
//! folder, a symlink, or udev's permission change on a node is seen as it happens; a folder that does not exist
//! yet, such as `/dev/serial/by-id` before the first device, through its nearest existing ancestor, see
//! `folder.rs`), and libusb's hot-plug callbacks (a USB device's arrival) for ports under `/dev`, `auto`, and
//! HID gloves (no path to watch). Whatever is missing (no USB in CI or containers, no inotify) is said once in
//! a log line and left out. [`Reopening`] is the one reopen timing on top of it, shared by the suit's link, the
//! glove threads and `run --wait-for-suit`: a try at once on a change, else every
//! [`REOPEN_EVERY`](crate::capture::REOPEN_EVERY), the last fallback either way, since it bounds every wait.
//!
//! [`watch`] is `mocapd devices --watch`: arrivals and departures of USB devices and of serial/HID nodes in `/dev`
//! (and of any entry of the `--watch-dir` folders), printed as they happen until Ctrl-C.
//!
//! The USB side ([`UsbHotplug`], in `usb.rs`) follows libusb's hot-plug rules, listed there.

mod folder;

pub use crate::capture::usb::{UsbEvent, UsbHotplug};
use crate::capture::{wildcard_match, REOPEN_EVERY};
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use folder::{is_entry_change, FolderWatch};
use std::collections::{BTreeMap, BTreeSet};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Wake-ups waiting for [`PortWatcher::wait_for_change`]: one. A wake-up only means "look at the port again", so
/// when one is already waiting a new one is dropped without losing anything (the next look sees both changes).
pub const WAKEUPS: usize = 1;
/// USB events waiting for `devices --watch` to read their strings. When full (a hub of devices at once while a
/// slow device's strings are being read), further events are dropped and counted; the count is printed.
pub const USB_EVENTS: usize = 64;

/// What woke [`PortWatcher::wait_for_change`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// Something appeared in the port's folder (created, renamed in, or its permissions changed).
    Folder,
    /// A USB device arrived.
    Usb,
    /// Nothing within the timeout.
    Timeout,
}

impl Change {
    /// True when the port may be there now (anything but a timeout).
    pub fn is_arrival(self) -> bool {
        self != Change::Timeout
    }
}

/// Which names in the watched folder are the port's.
#[derive(Debug, Clone)]
enum Names {
    /// One file name (the port given as a path).
    Exact(std::ffi::OsString),
    /// A shell pattern (`*`, `?`) over the file name.
    Glob(String),
    /// `auto`: USB serial nodes.
    UsbSerial,
}

impl Names {
    fn matches(&self, name: &OsStr) -> bool {
        match self {
            Names::Exact(n) => n == name,
            Names::Glob(p) => name.to_str().is_some_and(|n| wildcard_match(p, n)),
            Names::UsbSerial => name
                .to_str()
                .is_some_and(|n| n.starts_with("ttyACM") || n.starts_with("ttyUSB")),
        }
    }
}

/// Wakes the reopen loop when a port (the suit's or a glove's) may have appeared; see the module doc.
pub struct PortWatcher {
    rx: Receiver<Change>,
    /// Kept so that `rx` never reads as disconnected when no mechanism could be started.
    _tx: Sender<Change>,
    folder: Option<FolderWatch>,
    usb: Option<UsbHotplug>,
}

impl std::fmt::Debug for PortWatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

impl PortWatcher {
    /// Only the poll: [`wait_for_change`](Self::wait_for_change) sleeps its timeout.
    pub fn polling() -> Self {
        let (tx, rx) = bounded(WAKEUPS);
        PortWatcher {
            rx,
            _tx: tx,
            folder: None,
            usb: None,
        }
    }

    /// The watcher for a port given as `spec` (a path, a glob over one folder, or `auto`): the folder watched
    /// when there is one (a bare name such as `pty` has none; a folder that does not exist yet through its
    /// nearest existing ancestor), USB hot-plug for `auto` and ports under `/dev` (not `/dev/pts`). Never fails:
    /// what cannot be started is said in one log line and left to the poll.
    pub fn for_port(spec: &str) -> Self {
        let (dir, names) = if spec == "auto" {
            (Some(PathBuf::from("/dev")), Names::UsbSerial)
        } else {
            let path = Path::new(spec);
            let names = match path.file_name() {
                Some(n) if n.to_str().is_some_and(|s| s.contains(['*', '?'])) => {
                    Names::Glob(n.to_string_lossy().into_owned())
                }
                Some(n) => Names::Exact(n.to_owned()),
                None => return PortWatcher::polling(),
            };
            let dir = path
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map(Path::to_path_buf);
            (dir, names)
        };
        // A pseudo-terminal (a virtual device) never comes over USB.
        let usb = spec == "auto" || (spec.starts_with("/dev/") && !spec.starts_with("/dev/pts/"));
        PortWatcher::watching(spec, dir.as_deref(), names, usb)
    }

    /// `names` appearing in `dir` (when there is one) and, with `usb`, USB arrivals; `what` names the port in
    /// log lines.
    fn watching(what: &str, dir: Option<&Path>, names: Names, usb: bool) -> Self {
        let mut w = PortWatcher::polling();
        if let Some(dir) = dir {
            match FolderWatch::new(dir, names, w._tx.clone()) {
                Ok(f) => w.folder = Some(f),
                Err(e) => tracing::warn!(
                    "{what}: cannot watch {} ({e}); reopening by polling every {} ms",
                    dir.display(),
                    REOPEN_EVERY.as_millis()
                ),
            }
        }
        if usb {
            w.add_usb(what);
        }
        w
    }

    /// The watcher for a glove's port ([`for_port`](Self::for_port) of its path, or of `auto` for a serial
    /// glove). A HID glove found by its USB id (`auto`) has no path to watch: USB arrivals, and `hidraw*` nodes
    /// appearing in `/dev` (the node comes a little after the USB arrival, once the HID driver has bound, and
    /// udev's permission change after that; a try on the arrival alone would often be too early). A replayed
    /// one has USB arrivals only.
    pub fn for_glove(spec: &crate::capture::GloveSpec) -> Self {
        let what = format!("{} {}", spec.model, spec.path);
        if spec.model.is_hid() && spec.path == "auto" {
            let names = Names::Glob("hidraw*".into());
            PortWatcher::watching(&what, Some(Path::new("/dev")), names, true)
        } else if spec.model.is_hid() && !spec.path.starts_with('/') {
            PortWatcher::usb_only(&what)
        } else {
            PortWatcher::for_port(&spec.path)
        }
    }

    /// Only USB arrivals (and the poll): for a device with no path to watch, such as a HID glove found by its
    /// USB id.
    pub fn usb_only(what: &str) -> Self {
        let mut w = PortWatcher::polling();
        w.add_usb(what);
        w
    }

    fn add_usb(&mut self, what: &str) {
        let tx = self._tx.clone();
        match UsbHotplug::start(move |ev| {
            if let UsbEvent::Arrived(_) = ev {
                wake(&tx, Change::Usb);
            }
        }) {
            Ok(u) => self.usb = Some(u),
            Err(e) => tracing::warn!(
                "{what}: no USB hot-plug ({e}); {}",
                if self.folder.is_some() {
                    "the port's folder is watched instead"
                } else {
                    "reopening by polling"
                }
            ),
        }
    }

    /// Waits up to `timeout` for a change; [`Change::Timeout`] when none came (at once when nothing watches: the
    /// caller's poll goes on). A folder watch waiting on an ancestor is moved down here as folders appear (a
    /// move is a [`Change::Folder`]: the port may be there already).
    pub fn wait_for_change(&mut self, timeout: Duration) -> Change {
        let c = self.rx.recv_timeout(timeout).unwrap_or(Change::Timeout);
        if let Some(f) = &mut self.folder {
            if f.wants_rearm() && f.rearm(false) {
                return Change::Folder;
            }
        }
        c
    }

    /// True when anything but the poll watches the port.
    pub fn is_watching(&self) -> bool {
        self.folder.is_some() || self.usb.is_some()
    }

    /// What watches the port, for messages: "inotify on DIR, USB hot-plug", "inotify on ANCESTOR (until DIR
    /// appears)" or "polling every 250 ms".
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(f) = &self.folder {
            match f.watched() {
                Some(d) if d == f.target() => parts.push(format!("inotify on {}", d.display())),
                Some(d) => parts.push(format!(
                    "inotify on {} (until {} appears)",
                    d.display(),
                    f.target().display()
                )),
                None => parts.push(format!("inotify on the way to {}", f.target().display())),
            }
        }
        if self.usb.is_some() {
            parts.push("USB hot-plug".to_string());
        }
        if parts.is_empty() {
            format!("polling every {} ms", REOPEN_EVERY.as_millis())
        } else {
            parts.join(", ")
        }
    }
}

/// When to try a port that is away again: at once when its [`PortWatcher`] says it may be back, else every
/// [`REOPEN_EVERY`] since the last try. The one reopen timing of the suit's link, each glove's thread and
/// `run --wait-for-suit`.
#[derive(Debug)]
pub struct Reopening {
    watcher: PortWatcher,
    last_try: Instant,
}

impl Reopening {
    /// Tries counted from now.
    pub fn new(watcher: PortWatcher) -> Self {
        Reopening {
            watcher,
            last_try: Instant::now(),
        }
    }

    /// Waits until a try is due, or until `deadline` (then false): due when the watcher sees a change or
    /// [`REOPEN_EVERY`] has passed since the last try; the next one is counted from now.
    pub fn due(&mut self, deadline: Instant) -> bool {
        let due = self.last_try + REOPEN_EVERY;
        let now = Instant::now();
        if now < due {
            let change = self
                .watcher
                .wait_for_change(due.min(deadline).saturating_duration_since(now));
            if !change.is_arrival() && Instant::now() < due {
                return false;
            }
        }
        self.last_try = Instant::now();
        true
    }

    /// A try just failed or the port just closed: the next poll is [`REOPEN_EVERY`] from now.
    pub fn restart(&mut self) {
        self.last_try = Instant::now();
    }

    /// What watches the port.
    pub fn watcher(&self) -> &PortWatcher {
        &self.watcher
    }

    /// When the next tries come, for messages: "as soon as it appears (inotify on DIR), else every 250 ms", or
    /// "every 250 ms" with the poll alone.
    pub fn when(&self) -> String {
        let every = REOPEN_EVERY.as_millis();
        match self.watcher.is_watching() {
            true => format!(
                "as soon as it appears ({}), else every {every} ms",
                self.watcher.describe()
            ),
            false => format!("every {every} ms"),
        }
    }
}

/// Waits for the first port `open` opens: tries at once, then whenever `retry` says a try is due, until `stop`
/// is set or `deadline` passes (then `None`). `run --wait-for-suit` starts with this.
pub fn wait_for<T>(
    retry: &mut Reopening,
    stop: &AtomicBool,
    deadline: Option<Instant>,
    mut open: impl FnMut() -> Option<T>,
) -> Option<T> {
    loop {
        if let Some(t) = open() {
            return Some(t);
        }
        loop {
            let now = Instant::now();
            if stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| now >= d) {
                return None;
            }
            let until = deadline.map_or(now + REOPEN_EVERY, |d| d.min(now + REOPEN_EVERY));
            if retry.due(until) {
                break;
            }
        }
    }
}

/// `run --wait-for-suit`: the first port `ports` opens, waiting for one to appear (see [`wait_for`]) when none
/// does yet, for up to `seconds` or until Ctrl-C.
pub fn wait_for_suit(
    ports: &mut crate::capture::SuitPorts,
    baud: u32,
    spec: &str,
    seconds: Option<f32>,
    quiet: bool,
) -> anyhow::Result<(mocap_drivers::SerialTransport, String)> {
    let why = match ports.open(baud) {
        Ok(opened) => return Ok(opened),
        Err(e) => e,
    };
    let deadline = seconds
        .filter(|s| s.is_finite() && *s >= 0.0)
        .map(|s| Instant::now() + Duration::from_secs_f32(s));
    let mut retry = Reopening::new(PortWatcher::for_port(spec));
    if !quiet {
        eprintln!(
            "exo: waiting for the suit on {spec} ({}): {why:#}",
            retry.watcher().describe()
        );
    }
    wait_for(
        &mut retry,
        crate::capture::interrupt_flag(),
        deadline,
        || ports.open(baud).ok(),
    )
    .ok_or_else(|| match seconds {
        Some(s) if !crate::capture::interrupt_flag().load(Ordering::Relaxed) => {
            anyhow::anyhow!("no suit appeared on {spec} within {s} s")
        }
        _ => anyhow::anyhow!("no suit appeared on {spec} (interrupted)"),
    })
}

fn wake(tx: &Sender<Change>, c: Change) {
    // Full: a wake-up is already waiting, which says the same.
    let _ = tx.try_send(c);
}

/// A node appearing or becoming usable: created, renamed into the folder, or its attributes changed (udev sets a
/// new node's group and mode just after creating it, so the first open may have failed).
fn is_appearance(kind: &notify::EventKind) -> bool {
    use notify::event::{EventKind, ModifyKind, RenameMode};
    matches!(
        kind,
        EventKind::Create(_)
            | EventKind::Modify(ModifyKind::Metadata(_))
            | EventKind::Modify(ModifyKind::Name(
                RenameMode::To | RenameMode::Both | RenameMode::Any
            ))
    )
}

/// Watches `dir` (not its subfolders) with the platform's watcher; `on` gets each event's kind and the file name
/// of each of its paths, on the watcher's own thread.
fn watch_folder(
    dir: &Path,
    on: impl Fn(&notify::EventKind, &OsStr) + Send + 'static,
) -> notify::Result<notify::RecommendedWatcher> {
    use notify::Watcher;
    let mut w = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
        if let Ok(ev) = res {
            for p in &ev.paths {
                if let Some(n) = p.file_name() {
                    on(&ev.kind, n);
                }
            }
        }
    })?;
    w.watch(dir, notify::RecursiveMode::NonRecursive)?;
    Ok(w)
}

/// Which names of `/dev` `devices --watch` reports: serial and HID nodes.
fn is_device_node(name: &str) -> bool {
    ["ttyACM", "ttyUSB", "ttyAMA", "rfcomm", "hidraw"]
        .iter()
        .any(|p| name.starts_with(p))
}

/// A watched folder's entries, with whether every entry counts (a `--watch-dir`) or only device nodes (`/dev`).
struct Folder {
    dir: PathBuf,
    all: bool,
    seen: BTreeSet<String>,
    watched: bool,
    _watcher: Option<notify::RecommendedWatcher>,
}

impl Folder {
    fn scan(&self) -> BTreeSet<String> {
        std::fs::read_dir(&self.dir)
            .map(|rd| {
                rd.flatten()
                    .filter_map(|e| e.file_name().into_string().ok())
                    .filter(|n| self.all || is_device_node(n))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Prints what appeared and went since the last look.
    fn report(&mut self) {
        let now = self.scan();
        for n in now.difference(&self.seen) {
            let path = self.dir.join(n);
            let ident = crate::capture::sysfs_usb(&path.to_string_lossy())
                .map(|u| {
                    format!(
                        "  {:04x}:{:04x}  driver {}",
                        u.vid,
                        u.pid,
                        crate::capture::driver_for(u.vid, u.pid)
                    )
                })
                .unwrap_or_default();
            println!("arrived  {}{ident}", path.display());
        }
        for n in self.seen.difference(&now) {
            println!("left     {}", self.dir.join(n).display());
        }
        self.seen = now;
    }
}

/// `mocapd devices --watch`: prints arrivals and departures of USB devices (libusb hot-plug, where there is USB)
/// and of serial/HID nodes in `/dev` and of every entry in `dirs` (inotify; folders that cannot be watched are
/// looked at every 250 ms), until `stop` is set (Ctrl-C). `list` (the listing of `mocapd devices`) runs once
/// everything watches, so that nothing arriving between the listing and the watch is missed.
pub fn watch(
    dirs: &[PathBuf],
    stop: &AtomicBool,
    list: impl FnOnce() -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    // Folder wake-ups (one waiting is enough: every wake-up rescans every folder) and USB events share one loop.
    let (wake_tx, wake_rx) = bounded::<()>(WAKEUPS);
    let (usb_tx, usb_rx) = bounded::<UsbEvent>(USB_EVENTS);
    let dropped = Arc::new(AtomicU64::new(0));
    let mut watching = Vec::new();
    let usb = {
        let dropped = dropped.clone();
        match UsbHotplug::start(move |ev| {
            if let Err(TrySendError::Full(_)) = usb_tx.try_send(ev) {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }) {
            Ok(u) => {
                watching.push("USB hot-plug".to_string());
                Some(u)
            }
            Err(e) => {
                eprintln!(
                    "devices: no USB hot-plug ({e}); USB arrivals show as their /dev nodes only"
                );
                None
            }
        }
    };
    let mut folders = Vec::new();
    let listed = std::iter::once((PathBuf::from("/dev"), false))
        .chain(dirs.iter().map(|d| (d.clone(), true)));
    for (dir, all) in listed {
        let tx = wake_tx.clone();
        // Only what changes the folder's names, and in /dev only device nodes: /dev sees thousands of opens
        // and closes a second on a busy machine (every pty, /dev/null), each an inotify event.
        let watcher = watch_folder(&dir, move |kind, name| {
            if is_entry_change(kind) && (all || name.to_str().is_some_and(is_device_node)) {
                let _ = tx.try_send(());
            }
        });
        let watched = match &watcher {
            Ok(_) => {
                watching.push(format!("inotify on {}", dir.display()));
                true
            }
            Err(e) => {
                eprintln!(
                    "devices: cannot watch {} ({e}); looking every {} ms",
                    dir.display(),
                    REOPEN_EVERY.as_millis()
                );
                false
            }
        };
        let mut f = Folder {
            dir,
            all,
            seen: BTreeSet::new(),
            watched,
            _watcher: watcher.ok(),
        };
        f.seen = f.scan();
        folders.push(f);
    }
    // Without USB the callback (and with it the sender) is gone: never ready, rather than disconnected at once.
    let usb_rx = if usb.is_some() {
        usb_rx
    } else {
        crossbeam_channel::never()
    };
    // Listed once everything watches: what arrives meanwhile is reported (perhaps listed too), never missed.
    list()?;
    eprintln!("watching ({}); Ctrl-C ends", watching.join(", "));
    let poll = folders.iter().any(|f| !f.watched);
    // USB devices seen arrive, by bus and address, so that a departure names what left (its strings cannot be
    // read any more).
    let mut usb_seen: BTreeMap<(u8, u8), String> = BTreeMap::new();
    let mut reported_drops = 0;
    while !stop.load(Ordering::Relaxed) {
        crossbeam_channel::select! {
            recv(wake_rx) -> _ => {
                for f in &mut folders {
                    f.report();
                }
            }
            recv(usb_rx) -> ev => match ev {
                Ok(UsbEvent::Arrived(d)) => {
                    let line = crate::capture::usb::describe(&d).line();
                    println!("arrived  usb {line}");
                    usb_seen.insert((d.bus_number(), d.address()), line);
                }
                Ok(UsbEvent::Left(d)) => {
                    let key = (d.bus_number(), d.address());
                    let line = usb_seen.remove(&key).unwrap_or_else(|| {
                        let ids = d
                            .device_descriptor()
                            .map(|dd| format!("{:04x}:{:04x}", dd.vendor_id(), dd.product_id()))
                            .unwrap_or_else(|_| "----:----".into());
                        format!("{:03}:{:03}  {ids}", key.0, key.1)
                    });
                    println!("left     usb {line}");
                }
                Err(_) => {}
            },
            default(REOPEN_EVERY) => {
                if poll {
                    for f in folders.iter_mut().filter(|f| !f.watched) {
                        f.report();
                    }
                }
            }
        }
        let d = dropped.load(Ordering::Relaxed);
        if d != reported_drops {
            eprintln!(
                "devices: {} USB events dropped (more than {USB_EVENTS} at once)",
                d - reported_drops
            );
            reported_drops = d;
        }
    }
    drop(usb);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_of_a_path_a_glob_and_auto() {
        assert!(Names::Exact("ttyACM0".into()).matches(OsStr::new("ttyACM0")));
        assert!(!Names::Exact("ttyACM0".into()).matches(OsStr::new("ttyACM1")));
        assert!(Names::Glob("suit*".into()).matches(OsStr::new("suit3")));
        assert!(!Names::Glob("suit*".into()).matches(OsStr::new("glove0")));
        assert!(Names::UsbSerial.matches(OsStr::new("ttyUSB2")));
        assert!(!Names::UsbSerial.matches(OsStr::new("ttyS0")));
    }

    #[test]
    fn a_symlink_into_the_watched_folder_wakes_the_watcher() {
        let dir = std::env::temp_dir().join(format!("mocapd-hotplug-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = PortWatcher::for_port(&format!("{}/suit*", dir.display()));
        assert!(w.is_watching(), "{}", w.describe());
        assert!(w.describe().contains("inotify on"), "{}", w.describe());
        // Another name is no wake-up; the suit's is.
        std::fs::write(dir.join("glove0"), b"").unwrap();
        assert_eq!(
            w.wait_for_change(Duration::from_millis(100)),
            Change::Timeout
        );
        std::os::unix::fs::symlink("/dev/null", dir.join("suit0")).unwrap();
        assert_eq!(w.wait_for_change(Duration::from_secs(10)), Change::Folder);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_glove_is_watched_where_its_port_appears() {
        let glove = |s: &str| PortWatcher::for_glove(&s.parse().unwrap()).describe();
        let dir = std::env::temp_dir();
        let serial = glove(&format!("cyberglove22:{}/glove0", dir.display()));
        assert!(
            serial.starts_with(&format!("inotify on {}", dir.display())),
            "{serial}"
        );
        // A HID glove by USB id: its hidraw node in /dev (and USB arrivals where there is USB).
        assert!(glove("5dt14:auto").starts_with("inotify on /dev"));
        // Replayed: nothing to watch but USB (here in CI, most likely, only the poll).
        let replay = glove("5dt14:hid-replay");
        assert!(!replay.contains("inotify"), "{replay}");
    }

    #[test]
    fn a_bare_name_falls_back_to_polling() {
        let mut w = PortWatcher::for_port("pty");
        assert!(!w.is_watching());
        assert_eq!(w.describe(), "polling every 250 ms");
        assert_eq!(w.wait_for_change(Duration::from_millis(1)), Change::Timeout);
    }

    #[test]
    fn a_missing_folder_is_watched_through_its_nearest_ancestor() {
        let dir = std::env::temp_dir().join(format!("mocapd-hotplug-nest-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let by_id = dir.join("serial/by-id");
        let mut w = PortWatcher::for_port(&format!("{}/usb-suit", by_id.display()));
        assert_eq!(
            w.describe(),
            format!(
                "inotify on {} (until {} appears)",
                dir.display(),
                by_id.display()
            )
        );
        std::fs::create_dir_all(&by_id).unwrap();
        // The folders appearing move the watch down (a wake-up: the port may be there already).
        assert_eq!(w.wait_for_change(Duration::from_secs(10)), Change::Folder);
        assert_eq!(w.describe(), format!("inotify on {}", by_id.display()));
        // Wake-ups of the folders' own events may still be waiting; then the port's.
        while w.wait_for_change(Duration::from_millis(100)) != Change::Timeout {}
        std::os::unix::fs::symlink("/dev/null", by_id.join("usb-suit")).unwrap();
        assert_eq!(w.wait_for_change(Duration::from_secs(10)), Change::Folder);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
