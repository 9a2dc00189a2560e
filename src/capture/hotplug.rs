//! Hot-plug: wakes the suit's reopen the moment its port can be there again, instead of at the next poll.
//!
//! A [`PortWatcher`] for `--exo` combines what the machine offers, each optional: the port's folder watched with
//! inotify (the `notify` crate: a new node, a rename into the folder, a symlink, or udev's permission change on a
//! node is seen as it happens), and libusb's hot-plug callbacks (a USB device's arrival) for ports under `/dev`
//! and `auto`. Whatever is missing (no USB in CI or containers, no inotify) is said once in a log line and left
//! out; the reopen loop's 250 ms poll ([`crate::capture::REOPEN_EVERY`]) stays as the last fallback either way, since
//! it bounds every wait.
//!
//! [`watch`] is `mocapd devices --watch`: arrivals and departures of USB devices and of serial/HID nodes in `/dev`
//! (and of any entry of the `--watch-dir` folders), printed as they happen until Ctrl-C.
//!
//! libusb's rules, checked against its hot-plug documentation (`libusb_hotplug_register_callback`, the
//! `libusb_hotplug` page of libusb 1.0.27, the version vendored): callbacks run on the thread that calls
//! `libusb_handle_events`, here the watcher's own `usb-hotplug` thread, with a timeout so it sees its stop flag;
//! on ARRIVED only functions that take a `libusb_device` are safe and on LEFT only the device descriptor, so the
//! callback does nothing but a non-blocking `try_send` of the device (string descriptors, which block, are read
//! on another thread); the callback is deregistered (the `Registration` dropped) after the event thread is
//! joined and before the context is released (`libusb_exit` on the last reference). The hot-plug capability is
//! asked of libusb directly: `rusb::has_hotplug()` first initialises rusb's global context, which panics where
//! libusb cannot start (seen in CI).

use crate::capture::{wildcard_match, REOPEN_EVERY};
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use rusb::UsbContext;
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
/// How long `handle_events` waits before the USB thread looks at its stop flag again.
const USB_EVENT_TIMEOUT: Duration = Duration::from_millis(100);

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

/// Wakes the reopen loop when the suit's port may have appeared; see the module doc.
pub struct PortWatcher {
    rx: Receiver<Change>,
    /// Kept so that `rx` never reads as disconnected when no mechanism could be started.
    _tx: Sender<Change>,
    folder: Option<(PathBuf, notify::RecommendedWatcher)>,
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

    /// The watcher for `--exo SPEC` (a path, a glob over one folder, or `auto`): the folder watched when there is
    /// one (a bare name such as `pty` has none), USB hot-plug for `auto` and ports under `/dev`. Never fails: what
    /// cannot be started is said in one log line and left to the poll.
    pub fn for_port(spec: &str) -> Self {
        let mut w = PortWatcher::polling();
        let (dir, names) = if spec == "auto" {
            (Some(PathBuf::from("/dev")), Names::UsbSerial)
        } else {
            let path = Path::new(spec);
            let names = match path.file_name() {
                Some(n) if n.to_str().is_some_and(|s| s.contains(['*', '?'])) => {
                    Names::Glob(n.to_string_lossy().into_owned())
                }
                Some(n) => Names::Exact(n.to_owned()),
                None => return w,
            };
            let dir = path
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map(Path::to_path_buf);
            (dir, names)
        };
        if let Some(dir) = dir {
            let tx = w._tx.clone();
            match watch_folder(&dir, move |kind, name| {
                if is_appearance(kind) && names.matches(name) {
                    wake(&tx, Change::Folder);
                }
            }) {
                Ok(watcher) => w.folder = Some((dir, watcher)),
                Err(e) => tracing::warn!(
                    "{spec}: cannot watch {} ({e}); reopening by polling every {} ms",
                    dir.display(),
                    REOPEN_EVERY.as_millis()
                ),
            }
        }
        if spec == "auto" || spec.starts_with("/dev/") {
            let tx = w._tx.clone();
            match UsbHotplug::start(move |ev| {
                if let UsbEvent::Arrived(_) = ev {
                    wake(&tx, Change::Usb);
                }
            }) {
                Ok(u) => w.usb = Some(u),
                Err(e) => tracing::warn!(
                    "{spec}: no USB hot-plug ({e}); {}",
                    if w.folder.is_some() {
                        "the port's folder is watched instead"
                    } else {
                        "reopening by polling"
                    }
                ),
            }
        }
        w
    }

    /// Waits up to `timeout` for a change; [`Change::Timeout`] when none came (at once when nothing watches: the
    /// caller's poll goes on).
    pub fn wait_for_change(&self, timeout: Duration) -> Change {
        self.rx.recv_timeout(timeout).unwrap_or(Change::Timeout)
    }

    /// True when anything but the poll watches the port.
    pub fn is_watching(&self) -> bool {
        self.folder.is_some() || self.usb.is_some()
    }

    /// What watches the port, for messages: "inotify on DIR, USB hot-plug" or "polling".
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some((dir, _)) = &self.folder {
            parts.push(format!("inotify on {}", dir.display()));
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

/// Waits for the first port `open` opens: tries at once, then after each change or [`REOPEN_EVERY`], until
/// `stop` is set or `deadline` passes (then `None`). `run --wait-for-suit` starts with this.
pub fn wait_for<T>(
    watcher: &PortWatcher,
    stop: &AtomicBool,
    deadline: Option<Instant>,
    mut open: impl FnMut() -> Option<T>,
) -> Option<T> {
    loop {
        if let Some(t) = open() {
            return Some(t);
        }
        let now = Instant::now();
        let left = deadline.map_or(REOPEN_EVERY, |d| d.saturating_duration_since(now));
        if stop.load(Ordering::Relaxed) || left.is_zero() {
            return None;
        }
        watcher.wait_for_change(REOPEN_EVERY.min(left));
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
    let watcher = PortWatcher::for_port(spec);
    if !quiet {
        eprintln!(
            "exo: waiting for the suit on {spec} ({}): {why:#}",
            watcher.describe()
        );
    }
    wait_for(&watcher, crate::capture::interrupt_flag(), deadline, || {
        ports.open(baud).ok()
    })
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

/// A name appearing in or leaving the folder.
fn is_entry_change(kind: &notify::EventKind) -> bool {
    use notify::event::{EventKind, ModifyKind};
    matches!(
        kind,
        EventKind::Create(_) | EventKind::Remove(_) | EventKind::Modify(ModifyKind::Name(_))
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

/// A USB device arriving or leaving, as libusb's hot-plug callback hands it over.
pub enum UsbEvent {
    Arrived(rusb::Device<rusb::Context>),
    Left(rusb::Device<rusb::Context>),
}

/// libusb hot-plug on its own context and event thread; dropping it stops the thread, then deregisters the
/// callback, then releases the context.
pub struct UsbHotplug {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    registration: Option<rusb::Registration<rusb::Context>>,
    context: rusb::Context,
}

struct Callback<F>(F);

impl<F: Fn(UsbEvent) + Send> rusb::Hotplug<rusb::Context> for Callback<F> {
    // Called on the event thread, inside libusb_handle_events: nothing here may block or call into libusb
    // beyond what the device already carries; `on` is a try_send.
    fn device_arrived(&mut self, device: rusb::Device<rusb::Context>) {
        (self.0)(UsbEvent::Arrived(device));
    }
    fn device_left(&mut self, device: rusb::Device<rusb::Context>) {
        (self.0)(UsbEvent::Left(device));
    }
}

impl UsbHotplug {
    /// Opens a libusb context of its own and registers `on` for every device's arrival and departure (no
    /// enumeration of the devices already there). Fails where libusb cannot run (no `/dev/bus/usb`) or has no
    /// hot-plug on this platform.
    pub fn start(on: impl Fn(UsbEvent) + Send + 'static) -> Result<Self, String> {
        let context = crate::capture::usb::context()?;
        // Not rusb::has_hotplug(): it first initialises rusb's global context, which panics where libusb cannot
        // start (no /dev/bus/usb, as in CI). Registration itself fails with LIBUSB_ERROR_NOT_SUPPORTED on a
        // backend without hot-plug (libusb_hotplug_register_callback), which is the same answer, safely.
        let registration = rusb::HotplugBuilder::new()
            .enumerate(false)
            .register(&context, Box::new(Callback(on)))
            .map_err(|e| match e {
                rusb::Error::NotSupported => {
                    "libusb has no hot-plug support on this platform".to_string()
                }
                e => format!("libusb hot-plug registration: {e}"),
            })?;
        let stop = Arc::new(AtomicBool::new(false));
        let (ctx, flag) = (context.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("usb-hotplug".into())
            .spawn(move || {
                while !flag.load(Ordering::Relaxed) {
                    // Errors (an interrupted poll) are retried; the timeout bounds how long a stop waits.
                    let _ = ctx.handle_events(Some(USB_EVENT_TIMEOUT));
                }
            })
            .map_err(|e| format!("starting the USB hot-plug thread: {e}"))?;
        Ok(UsbHotplug {
            stop,
            thread: Some(thread),
            registration: Some(registration),
            context,
        })
    }
}

impl Drop for UsbHotplug {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.context.interrupt_handle_events();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // Deregistered before the context goes (the registration holds a reference to it, so libusb_exit comes
        // after, with the last one).
        drop(self.registration.take());
    }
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
/// looked at every 250 ms), until `stop` is set (Ctrl-C).
pub fn watch(dirs: &[PathBuf], stop: &AtomicBool) -> anyhow::Result<()> {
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
        let w = PortWatcher::for_port(&format!("{}/suit*", dir.display()));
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
    fn a_bare_name_or_a_missing_folder_falls_back_to_polling() {
        assert!(!PortWatcher::for_port("pty").is_watching());
        let w = PortWatcher::for_port("/nonexistent-mocapd-folder/suit*");
        assert!(!w.is_watching());
        assert_eq!(w.describe(), "polling every 250 ms");
        assert_eq!(w.wait_for_change(Duration::from_millis(1)), Change::Timeout);
    }
}
