//! Where the suit is: `--exo` names one port, a glob over one folder (`/dev/ttyACM*`) or `auto` (every serial port
//! whose USB id is the suit's, `1209:0001`); every open and reopen looks again, so a suit unplugged from
//! `/dev/ttyACM0` is found when it comes back as `/dev/ttyACM1`.
//!
//! Which suit it is is decided later, from its IDENT (see the capture loop): a port that answers with another
//! suit's serial is closed and reported, and the next open starts with the candidate after it.
//!
//! Reconnect and identify, as the capture loop does it: `run` reopens the port after a disconnect (at once on
//! hot-plug, see `hotplug`, else every 250 ms),
//! keeping the pipeline and so the calibration. The first IDENT of a take names its suit; after a reopen the
//! port's raw reads wait (at most 1 MiB) for its descriptor: the take's serial flushes them into the take, another
//! serial is sent STOP, closed, reported once (stderr, `/events` `{"kind":"other suit"}`,
//! `CaptureReport::other_suits`) and never recorded. A reopened port without a complete descriptor within 3 s is
//! closed and looked for again (a glob may match a port that is no suit). A new connection, and an IDENT while
//! streaming (a reboot), reset the solver's timeline, not its calibration.

use mocap_drivers::SerialTransport;
use std::path::Path;

/// The suit's USB id (exo1.md, Transport).
pub const SUIT_USB_ID: (u16, u16) = (0x1209, 0x0001);

/// The ports `--exo` may mean, tried in turn.
#[derive(Debug, Clone)]
pub struct SuitPorts {
    spec: String,
    /// The port opened last: the next open starts after it (so a foreign suit on one port does not hide ours).
    last: Option<String>,
}

impl SuitPorts {
    /// `spec`: a port path, a path whose last component has `*` or `?` wildcards, or `auto`.
    pub fn new(spec: &str) -> Self {
        SuitPorts {
            spec: spec.to_owned(),
            last: None,
        }
    }

    /// True when `spec` may match more than one port.
    pub fn is_pattern(&self) -> bool {
        self.spec == "auto" || has_wildcard(&self.spec)
    }

    /// The port opened last.
    pub fn last(&self) -> Option<&str> {
        self.last.as_deref()
    }

    /// The ports the spec matches now, sorted.
    pub fn candidates(&self) -> Vec<String> {
        if self.spec == "auto" {
            let mut v: Vec<String> = serialport::available_ports()
                .unwrap_or_default()
                .into_iter()
                .map(|p| p.port_name)
                .filter(|p| {
                    super::devices::sysfs_usb(p).is_some_and(|u| (u.vid, u.pid) == SUIT_USB_ID)
                })
                .collect();
            v.sort();
            return v;
        }
        if !has_wildcard(&self.spec) {
            return vec![self.spec.clone()];
        }
        let path = Path::new(&self.spec);
        let (dir, pattern) = match (path.parent(), path.file_name().and_then(|n| n.to_str())) {
            (Some(d), Some(p)) => (
                if d.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    d
                },
                p,
            ),
            _ => return Vec::new(),
        };
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .map(|rd| {
                rd.flatten()
                    .filter_map(|e| e.file_name().into_string().ok())
                    .filter(|name| wildcard_match(pattern, name))
                    .map(|name| dir.join(name).to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    }

    /// Opens the first candidate that opens, starting after the one opened last.
    pub fn open(&mut self, baud: u32) -> anyhow::Result<(SerialTransport, String)> {
        let mut c = self.candidates();
        if c.is_empty() {
            anyhow::bail!(
                "no serial port matches {}{}",
                self.spec,
                if self.spec == "auto" {
                    " (looked for USB 1209:0001, EXO-1)"
                } else {
                    ""
                }
            );
        }
        if let Some(last) = &self.last {
            if let Some(i) = c.iter().position(|p| p == last) {
                c.rotate_left(i + 1);
            }
        }
        let mut first_error = None;
        for path in c {
            match SerialTransport::open(&path, baud) {
                Ok(t) => {
                    self.last = Some(path.clone());
                    return Ok((t, path));
                }
                Err(e) => {
                    first_error.get_or_insert_with(|| anyhow::Error::from(e));
                }
            }
        }
        Err(first_error.expect("at least one candidate"))
    }
}

fn has_wildcard(s: &str) -> bool {
    Path::new(s)
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.contains(['*', '?']))
}

/// Shell-style `*` (any run, also empty) and `?` (one character) over a file name; everything else literal.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut i, mut j) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|c| *c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards_match_like_a_shell() {
        assert!(wildcard_match("ttyACM*", "ttyACM0"));
        assert!(wildcard_match("ttyACM*", "ttyACM"));
        assert!(wildcard_match("tty?CM1", "ttyACM1"));
        assert!(wildcard_match("*suit*", "my-suit-1"));
        assert!(!wildcard_match("ttyACM*", "ttyUSB0"));
        assert!(!wildcard_match("tty?", "tty"));
        assert!(!wildcard_match("suit0", "suit1"));
    }

    #[test]
    fn a_glob_lists_the_matching_names_of_its_folder_sorted() {
        let dir = std::env::temp_dir().join(format!("mocapd-ports-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["suit1", "suit0", "glove0"] {
            std::fs::write(dir.join(n), b"").unwrap();
        }
        let spec = format!("{}/suit*", dir.display());
        let ports = SuitPorts::new(&spec);
        assert!(ports.is_pattern());
        let want: Vec<String> = ["suit0", "suit1"]
            .iter()
            .map(|n| dir.join(n).to_string_lossy().into_owned())
            .collect();
        assert_eq!(ports.candidates(), want);
        let plain = SuitPorts::new("/dev/ttyACM0");
        assert!(!plain.is_pattern());
        assert_eq!(plain.candidates(), vec!["/dev/ttyACM0".to_string()]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
