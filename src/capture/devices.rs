//! `mocapd devices`: serial ports and HID devices, with VID:PID and the driver that would claim each.
//!
//! serialport is built without libudev, so USB details of `/dev/ttyACM*` and `/dev/ttyUSB*` fall back on sysfs.
//! A machine without hidraw (CI, containers) prints "no HID devices" rather than failing.

use std::path::Path;

/// One USB identity as far as it is known.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct UsbIdent {
    pub vid: u16,
    pub pid: u16,
    pub product: Option<String>,
    pub serial: Option<String>,
}

/// The driver that would claim a USB device, or `-`.
pub fn driver_for(vid: u16, pid: u16) -> String {
    match (vid, pid) {
        (0x1209, 0x0001) => "exo1".into(),
        (mocap_drivers::fivedt::VENDOR_ID, _) => {
            let (model, hand, link) = mocap_drivers::fivedt::identify(pid);
            format!("{model} ({hand} hand, {link}; --glove {model}:auto:{hand})")
        }
        // USB-serial bridges: LucidGloves boards (CP2102, CH340) and CyberGlove cables (FTDI) use these, but so do
        // many other devices, so only a hint.
        (0x10C4, 0xEA60) | (0x1A86, 0x7523) => {
            "serial bridge: opengloves? (--glove opengloves:PORT)".into()
        }
        (0x0403, 0x6001) | (0x0403, 0x6015) => {
            "serial bridge: cyberglove? (--glove cyberglove22:PORT)".into()
        }
        _ => "-".into(),
    }
}

/// Prints the list on stdout.
pub(super) fn list() -> anyhow::Result<()> {
    println!("serial ports:");
    match serialport::available_ports() {
        Ok(ports) if ports.is_empty() => println!("  none"),
        Ok(ports) => {
            for p in ports {
                let ident = match &p.port_type {
                    serialport::SerialPortType::UsbPort(u) => Some(UsbIdent {
                        vid: u.vid,
                        pid: u.pid,
                        product: u.product.clone(),
                        serial: u.serial_number.clone(),
                    }),
                    _ => sysfs_usb(&p.port_name),
                };
                let kind = match &p.port_type {
                    serialport::SerialPortType::UsbPort(_) => "usb",
                    serialport::SerialPortType::PciPort => "pci",
                    serialport::SerialPortType::BluetoothPort => "bluetooth",
                    serialport::SerialPortType::Unknown if ident.is_some() => "usb",
                    serialport::SerialPortType::Unknown => "serial",
                };
                println!("  {}", line(&p.port_name, kind, ident.as_ref()));
            }
        }
        Err(e) => println!("  cannot list serial ports: {e}"),
    }
    println!("HID devices:");
    match hidapi::HidApi::new() {
        Ok(api) => {
            let mut any = false;
            for d in api.device_list() {
                any = true;
                let ident = UsbIdent {
                    vid: d.vendor_id(),
                    pid: d.product_id(),
                    product: d.product_string().map(str::to_owned),
                    serial: d.serial_number().map(str::to_owned),
                };
                println!(
                    "  {}",
                    line(&d.path().to_string_lossy(), "hid", Some(&ident))
                );
            }
            if !any {
                println!("  no HID devices");
            }
        }
        Err(e) => println!("  no HID devices ({e})"),
    }
    Ok(())
}

fn line(name: &str, kind: &str, ident: Option<&UsbIdent>) -> String {
    match ident {
        Some(u) => {
            let mut s = format!(
                "{name:<24} {kind:<9} {:04x}:{:04x}  driver {}",
                u.vid,
                u.pid,
                driver_for(u.vid, u.pid)
            );
            if let Some(p) = &u.product {
                s.push_str(&format!("  product {p:?}"));
            }
            if let Some(n) = &u.serial {
                s.push_str(&format!("  serial {n:?}"));
            }
            s
        }
        None => format!("{name:<24} {kind:<9} ----:----  driver -"),
    }
}

/// VID:PID, product and serial of a USB serial port from sysfs (`/sys/class/tty/<name>/device/..`): the USB
/// device is the parent of a CDC-ACM interface, and the grandparent of a usb-serial port.
pub fn sysfs_usb(port: &str) -> Option<UsbIdent> {
    let name = Path::new(port).file_name()?.to_str()?;
    if !(name.starts_with("ttyACM") || name.starts_with("ttyUSB")) {
        return None;
    }
    let dev = Path::new("/sys/class/tty").join(name).join("device");
    [dev.join(".."), dev.join("../..")]
        .into_iter()
        .find_map(|d| usb_at(&d))
}

fn usb_at(dir: &Path) -> Option<UsbIdent> {
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .ok()
            .map(|s| s.trim().to_string())
    };
    let hex = |f: &str| read(f).and_then(|s| u16::from_str_radix(&s, 16).ok());
    Some(UsbIdent {
        vid: hex("idVendor")?,
        pid: hex("idProduct")?,
        product: read("product"),
        serial: read("serial"),
    })
}
