//! USB: the devices `mocapd devices` lists (bus, address, VID:PID, manufacturer, product and serial strings),
//! and libusb hot-plug ([`UsbHotplug`]).
//!
//! Strings are read from the device with a timeout ([`STRING_TIMEOUT`]) on a libusb context of our own. Opening a
//! device needs write access to its `/dev/bus/usb` node; without it (no udev rule, not root) the strings the kernel
//! read at enumeration are taken from sysfs instead, and the line says so. A machine without USB (CI, containers:
//! no `/dev/bus/usb`) gets one line saying why, never an error.
//!
//! [`UsbHotplug`] is libusb's hot-plug on a context of its own, checked against the `libusb_hotplug` page and
//! `libusb_hotplug_register_callback` of libusb 1.0.27 (the version vendored):
//! - callbacks run on the thread that calls `libusb_handle_events`, here the `usb-hotplug` thread, with a
//!   timeout ([`USB_EVENT_TIMEOUT`]) and `libusb_interrupt_event_handler` on drop, so it sees its stop flag;
//! - on ARRIVED only functions that take a `libusb_device` are safe, on LEFT only `libusb_get_device_descriptor`:
//!   the callback does nothing but a non-blocking `try_send` (or a wake-up); string descriptors, which block,
//!   are read on another thread ([`describe`]). rusb's trampoline itself refs the device (`libusb_ref_device`,
//!   an atomic count, no I/O) and our drop of it unrefs; libusb holds its own reference across the callback, so
//!   the device is never freed inside it, and the context outlives every callback (held by [`UsbHotplug`]);
//! - `LIBUSB_HOTPLUG_ENUMERATE` is not asked: a wake-up is only "look again", and every reopen loop tries once
//!   before it waits, so devices already there need no callback (and ENUMERATE may report one twice);
//! - the callback is deregistered after the event thread is joined (so no callback runs on the freed
//!   registration) and before the context goes (`libusb_exit` with its last reference), which `libusb_exit`
//!   would also do;
//! - `rusb::Context::new()` fails where libusb cannot start (no `/dev/bus/usb`, as in CI): [`context`] says so
//!   in words and every caller goes on without USB. `rusb::has_hotplug()` is not used: it initialises rusb's
//!   global context first, which panics there; registration answers `NotSupported` on a backend without
//!   hot-plug instead.

use rusb::UsbContext;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How long `handle_events` waits before the USB thread looks at its stop flag again.
pub const USB_EVENT_TIMEOUT: Duration = Duration::from_millis(100);

/// How long reading one string descriptor may take.
pub const STRING_TIMEOUT: Duration = Duration::from_millis(200);

/// A libusb context of our own, its error said in words (with the likely reason when there is no USB).
pub fn context() -> Result<rusb::Context, String> {
    rusb::Context::new().map_err(|e| {
        if Path::new("/dev/bus/usb").exists() {
            format!("libusb: {e}")
        } else {
            format!("libusb: {e}; no /dev/bus/usb on this machine")
        }
    })
}

/// One USB device as far as it can be read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct UsbDevice {
    pub bus: u8,
    pub address: u8,
    pub vid: u16,
    pub pid: u16,
    pub manufacturer: Option<String>,
    pub product: Option<String>,
    pub serial: Option<String>,
    /// What could not be read, and why (no permission, a timeout, no descriptor).
    pub note: Option<String>,
}

impl UsbDevice {
    /// `BUS:ADDR  VID:PID  driver D  manufacturer "M"  product "P"  serial "S"  (note)`.
    pub fn line(&self) -> String {
        let mut s = format!(
            "{:03}:{:03}  {:04x}:{:04x}  driver {}",
            self.bus,
            self.address,
            self.vid,
            self.pid,
            crate::capture::driver_for(self.vid, self.pid)
        );
        for (what, v) in [
            ("manufacturer", &self.manufacturer),
            ("product", &self.product),
            ("serial", &self.serial),
        ] {
            if let Some(v) = v {
                s.push_str(&format!("  {what} {v:?}"));
            }
        }
        if let Some(n) = &self.note {
            s.push_str(&format!("  ({n})"));
        }
        s
    }
}

/// Every USB device on `ctx`, sorted by bus and address.
pub fn list(ctx: &rusb::Context) -> rusb::Result<Vec<UsbDevice>> {
    let mut v: Vec<UsbDevice> = ctx.devices()?.iter().map(|d| describe(&d)).collect();
    v.sort_by_key(|d| (d.bus, d.address));
    Ok(v)
}

/// What can be read of `device`: its descriptor, then its strings from the device, or from sysfs when it cannot
/// be opened. Blocks up to [`STRING_TIMEOUT`] per string: never call it inside a hot-plug callback.
pub fn describe<T: UsbContext>(device: &rusb::Device<T>) -> UsbDevice {
    let mut u = UsbDevice {
        bus: device.bus_number(),
        address: device.address(),
        ..UsbDevice::default()
    };
    let desc = match device.device_descriptor() {
        Ok(d) => d,
        Err(e) => {
            u.note = Some(format!("no device descriptor: {e}"));
            return u;
        }
    };
    u.vid = desc.vendor_id();
    u.pid = desc.product_id();
    let has_strings = desc.manufacturer_string_index().is_some()
        || desc.product_string_index().is_some()
        || desc.serial_number_string_index().is_some();
    if !has_strings {
        return u;
    }
    match device.open() {
        Ok(h) => {
            let lang = match h.read_languages(STRING_TIMEOUT) {
                Ok(l) if !l.is_empty() => l[0],
                Ok(_) => {
                    u.note = Some("no string languages".into());
                    return u;
                }
                Err(e) => {
                    u.note = Some(format!("strings not read: {e}"));
                    return from_sysfs(device, u);
                }
            };
            let mut failed = None;
            let mut read = |r: rusb::Result<String>, present: bool| match r {
                Ok(s) => Some(s.trim().to_string()),
                Err(e) => {
                    if present {
                        failed.get_or_insert(e);
                    }
                    None
                }
            };
            u.manufacturer = read(
                h.read_manufacturer_string(lang, &desc, STRING_TIMEOUT),
                desc.manufacturer_string_index().is_some(),
            );
            u.product = read(
                h.read_product_string(lang, &desc, STRING_TIMEOUT),
                desc.product_string_index().is_some(),
            );
            u.serial = read(
                h.read_serial_number_string(lang, &desc, STRING_TIMEOUT),
                desc.serial_number_string_index().is_some(),
            );
            if let Some(e) = failed {
                u.note = Some(format!("some strings not read: {e}"));
            }
            u
        }
        Err(rusb::Error::Access) => {
            u.note =
                Some("no permission to open: strings from sysfs (see `mocapd udev-rules`)".into());
            from_sysfs(device, u)
        }
        Err(e) => {
            u.note = Some(format!("cannot open: {e}; strings from sysfs"));
            from_sysfs(device, u)
        }
    }
}

/// The strings the kernel read at enumeration, from `/sys/bus/usb/devices/<bus>-<port.port...>` (`usb<bus>` for a
/// root hub); readable by everyone.
fn from_sysfs<T: UsbContext>(device: &rusb::Device<T>, mut u: UsbDevice) -> UsbDevice {
    let name = match device.port_numbers() {
        Ok(p) if !p.is_empty() => format!(
            "{}-{}",
            u.bus,
            p.iter().map(u8::to_string).collect::<Vec<_>>().join(".")
        ),
        _ => format!("usb{}", u.bus),
    };
    let dir = Path::new("/sys/bus/usb/devices").join(name);
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .ok()
            .map(|s| s.trim().to_string())
    };
    u.manufacturer = u.manufacturer.or_else(|| read("manufacturer"));
    u.product = u.product.or_else(|| read("product"));
    u.serial = u.serial.or_else(|| read("serial"));
    u
}

/// Prints the `USB devices:` section of `mocapd devices`.
pub fn print_list() {
    println!("USB devices:");
    let ctx = match context() {
        Ok(c) => c,
        Err(e) => {
            println!("  none readable ({e})");
            return;
        }
    };
    match list(&ctx) {
        Ok(v) if v.is_empty() => println!("  none"),
        Ok(v) => {
            for d in v {
                println!("  {}", d.line());
            }
        }
        Err(e) => println!("  cannot list USB devices: {e}"),
    }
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
        let context = context()?;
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
                    // The timeout bounds how long a stop waits. An interrupted poll is retried at once; another
                    // error (libusb's poll failing) after a pause, so a lasting one does not spin a core.
                    match ctx.handle_events(Some(USB_EVENT_TIMEOUT)) {
                        Ok(()) | Err(rusb::Error::Interrupted) => {}
                        Err(_) => std::thread::sleep(USB_EVENT_TIMEOUT),
                    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_names_ids_driver_strings_and_what_was_not_read() {
        let d = UsbDevice {
            bus: 1,
            address: 5,
            vid: 0x1209,
            pid: 0x0001,
            manufacturer: Some("Exo".into()),
            product: Some("EXO-1".into()),
            serial: None,
            note: Some("no permission to open".into()),
        };
        assert_eq!(
            d.line(),
            "001:005  1209:0001  driver exo1  manufacturer \"Exo\"  product \"EXO-1\"  (no permission to open)"
        );
    }

    #[test]
    fn no_usb_is_an_answer_not_a_panic() {
        // Here (CI: no /dev/bus/usb) this is the error path; on a machine with USB, a list.
        match context() {
            Ok(c) => assert!(list(&c).is_ok()),
            Err(e) => assert!(e.starts_with("libusb: "), "{e}"),
        }
    }
}
