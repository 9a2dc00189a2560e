//! USB HID devices as a [`Transport`] through `hidapi` (on Linux its pure-Rust hidraw backend: no libudev or libusb needed), and HID enumeration.
//!
//! Each read returns one input report. A read error (hidapi's −1: POLLERR/POLLHUP on an
//! unplugged hidraw node, ENODEV, EIO) means the handle is dead: the transport answers
//! [`TransportError::Disconnected`] from then on and the caller reopens by enumerating again
//! ([`HidTransport::open_first`]), matching by path or serial when two equal gloves are plugged.
//!
//! Permissions (Linux): hidraw nodes are root-only by default. A rule such as
//! `KERNEL=="hidraw*", ATTRS{idVendor}=="5d70", TAG+="uaccess", GROUP="plugdev", MODE="0660"` in a
//! file that sorts before `73-seat-late.rules` (say `/etc/udev/rules.d/70-5dt.rules`), then
//! `udevadm control --reload-rules && udevadm trigger` and a replug. Right after a node appears
//! its open can fail with EACCES until udev has applied the rule
//! ([`HidError::is_permission_denied`]): retry after a short delay.

use std::ffi::CString;
use std::fmt;
use std::io;
use std::time::Duration;

use crate::transport::{Transport, TransportError};

/// What enumeration says about one HID interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HidDeviceInfo {
    /// Platform path (`/dev/hidraw3` on Linux), to open with [`HidTransport::open_path`].
    pub path: String,
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// The USB serial number string, when the device has one.
    pub serial: Option<String>,
    /// The USB product string.
    pub product: Option<String>,
    /// The USB manufacturer string.
    pub manufacturer: Option<String>,
    /// USB interface number (−1 when unknown).
    pub interface: i32,
}

impl HidDeviceInfo {
    fn from_hidapi(d: &hidapi::DeviceInfo) -> Self {
        Self {
            path: d.path().to_string_lossy().into_owned(),
            vendor_id: d.vendor_id(),
            product_id: d.product_id(),
            serial: d
                .serial_number()
                .filter(|s| !s.is_empty())
                .map(str::to_owned),
            product: d.product_string().map(str::to_owned),
            manufacturer: d.manufacturer_string().map(str::to_owned),
            interface: d.interface_number(),
        }
    }
}

/// Why enumerating or opening a HID device failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HidError {
    /// hidapi could not start (or enumerate).
    #[error("cannot enumerate HID devices")]
    Enumerate(#[source] hidapi::HidError),
    /// The device could not be opened.
    #[error("cannot open HID device {path}")]
    Open {
        /// The device path.
        path: String,
        /// The underlying error.
        #[source]
        source: hidapi::HidError,
    },
    /// The path contains a NUL byte.
    #[error("HID device path {0:?} contains a NUL byte")]
    BadPath(String),
    /// No HID device with this vendor id passed the product-id filter.
    #[error("no HID device with vendor id {vendor:04x} and a matching product id")]
    NotFound {
        /// The vendor id searched for.
        vendor: u16,
    },
}

impl HidError {
    /// True when the OS refused access (no udev rule yet, or udev has not applied it yet).
    pub fn is_permission_denied(&self) -> bool {
        match self {
            HidError::Open {
                source: hidapi::HidError::IoError { error },
                ..
            } => error.kind() == io::ErrorKind::PermissionDenied,
            _ => false,
        }
    }
}

/// Enumerate HID devices (vid, pid, path, serial, product string) without panicking when there is no USB / no hidraw (CI has none: return an empty list or a typed error, never panic).
///
/// Sorted by path in natural order (`hidraw2` before `hidraw10`). An empty list when the
/// machine has no hidraw devices.
pub fn enumerate() -> Result<Vec<HidDeviceInfo>, HidError> {
    let api = hidapi::HidApi::new().map_err(HidError::Enumerate)?;
    let mut list: Vec<HidDeviceInfo> = api.device_list().map(HidDeviceInfo::from_hidapi).collect();
    list.sort_by(|a, b| (a.path.len(), &a.path).cmp(&(b.path.len(), &b.path)));
    Ok(list)
}

/// A USB HID device through hidapi as a Transport: each read returns one input report (blocking up to the timeout with read_timeout; 0 = timeout); hidapi's -1 / error means Disconnected (the handle is dead: the caller reopens by enumerating again). write sends an output report (prepend report id 0 when the device has unnumbered reports).
pub struct HidTransport {
    device: hidapi::HidDevice,
    path: String,
    numbered_reports: bool,
    dead: bool,
    last_error: Option<String>,
}

impl fmt::Debug for HidTransport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("HidTransport")
            .field("path", &self.path)
            .field("numbered_reports", &self.numbered_reports)
            .field("dead", &self.dead)
            .field("last_error", &self.last_error)
            .finish()
    }
}

/// `timeout` in whole milliseconds for `hid_read_timeout`, rounded up (a non-zero timeout never
/// becomes a non-blocking read) and capped at `i32::MAX`.
fn timeout_ms(timeout: Duration) -> i32 {
    let ms = timeout.as_nanos().div_ceil(1_000_000);
    i32::try_from(ms).unwrap_or(i32::MAX)
}

/// Linux errno values that mean the device is gone.
const GONE_ERRNO: [i32; 5] = [
    5,   // EIO
    6,   // ENXIO
    19,  // ENODEV
    32,  // EPIPE
    108, // ESHUTDOWN
];

impl HidTransport {
    /// Open by hidraw path (e.g. "/dev/hidraw3").
    pub fn open_path(path: &str) -> Result<Self, HidError> {
        let cpath = CString::new(path).map_err(|_| HidError::BadPath(path.to_owned()))?;
        let api = hidapi::HidApi::new().map_err(HidError::Enumerate)?;
        let device = api.open_path(&cpath).map_err(|source| HidError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self {
            device,
            path: path.to_owned(),
            numbered_reports: false,
            dead: false,
            last_error: None,
        })
    }

    /// Open the first device with this vendor id whose product id satisfies `pid_filter` (and the given hand, if any): used for `--glove 5dt14:auto`.
    ///
    /// Put the hand into the filter (for the 5DT: [`crate::fivedt::pid_matches`]). Devices are
    /// tried in [`enumerate`] order; when every match fails to open, the last open error is
    /// returned, and [`HidError::NotFound`] when nothing matched.
    pub fn open_first(
        vendor: u16,
        pid_filter: impl Fn(u16) -> bool,
    ) -> Result<(Self, HidDeviceInfo), HidError> {
        let mut last = HidError::NotFound { vendor };
        for info in enumerate()?
            .into_iter()
            .filter(|d| d.vendor_id == vendor && pid_filter(d.product_id))
        {
            match Self::open_path(&info.path) {
                Ok(t) => return Ok((t, info)),
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    /// Declare that the device uses numbered reports: `write` then sends `data` as is (its first
    /// byte is the report id) instead of prepending report id 0. The 5DT uses none.
    pub fn set_numbered_reports(&mut self, numbered: bool) {
        self.numbered_reports = numbered;
    }

    /// The path the device was opened by.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The hidapi error that killed the handle, if one did.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// True once a read or write found the device gone.
    pub fn is_dead(&self) -> bool {
        self.dead
    }

    fn die(&mut self, e: &hidapi::HidError) -> TransportError {
        self.dead = true;
        self.last_error = Some(e.to_string());
        TransportError::Disconnected
    }
}

impl Transport for HidTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if self.dead {
            return Err(TransportError::Disconnected);
        }
        if buf.is_empty() {
            return Ok(0);
        }
        match self.device.read_timeout(buf, timeout_ms(timeout)) {
            Ok(n) => Ok(n),
            Err(hidapi::HidError::IoError { error })
                if error.kind() == io::ErrorKind::Interrupted =>
            {
                Ok(0)
            }
            Err(e) => Err(self.die(&e)),
        }
    }

    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        if self.dead {
            return Err(TransportError::Disconnected);
        }
        if data.is_empty() {
            return Ok(());
        }
        // Output reports are rare (never on the 5DT's sample path): a Vec is fine here.
        let framed;
        let report = if self.numbered_reports {
            data
        } else {
            framed = [&[0u8][..], data].concat();
            &framed[..]
        };
        match self.device.write(report) {
            Ok(n) if n == report.len() => Ok(()),
            Ok(n) => Err(TransportError::Io(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("HID write sent {n} of {} bytes", report.len()),
            ))),
            Err(hidapi::HidError::IoError { error })
                if !error
                    .raw_os_error()
                    .is_some_and(|code| GONE_ERRNO.contains(&code)) =>
            {
                Err(TransportError::Io(error))
            }
            Err(e) => Err(self.die(&e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeouts_round_up() {
        assert_eq!(timeout_ms(Duration::ZERO), 0);
        assert_eq!(timeout_ms(Duration::from_micros(1)), 1);
        assert_eq!(timeout_ms(Duration::from_millis(13)), 13);
        assert_eq!(timeout_ms(Duration::from_micros(13_001)), 14);
        assert_eq!(timeout_ms(Duration::MAX), i32::MAX);
    }

    #[test]
    fn bad_paths_are_errors() {
        assert!(matches!(
            HidTransport::open_path("/dev/hid\0raw"),
            Err(HidError::BadPath(_))
        ));
        match HidTransport::open_path("/nonexistent/hidraw99") {
            Err(HidError::Open { path, .. }) => assert_eq!(path, "/nonexistent/hidraw99"),
            other => panic!("{other:?}"),
        }
    }
}
