//! Live gloves: one I/O thread per glove (open, read, reopen when unplugged) feeding the capture thread through a bounded queue.
//!
//! A glove that is away is reopened with the suit's timing ([`Reopening`], watching what
//! [`PortWatcher::for_glove`] says): at once when its port's folder shows it again (inotify; for a HID glove
//! found by USB id, its `hidraw*` node in `/dev`) or a USB device arrives (libusb hot-plug), else every
//! [`REOPEN_EVERY`].
//!
//! Queue policy: the glove threads never block. A message that does not fit is dropped and counted (the
//! capture thread drains the queue every poll, so it fills only if capture stalls for seconds); the count shows
//! on the status line and in the take's `/events`. Messages are fixed-size, so the per-sample path does not
//! allocate; only the rare ones (device info, connect/disconnect) carry heap data.

use super::hotplug::{PortWatcher, Reopening};
use super::POLL_TIMEOUT;
#[cfg(doc)]
use super::REOPEN_EVERY;
use crate::recording::recorder::RAW_CHUNK;
use anyhow::{bail, Context};
use crossbeam_channel::{Receiver, Sender, TrySendError};
use mocap_drivers::fivedt;
use mocap_drivers::hid::HidTransport;
use mocap_drivers::sched::{self, ThreadClass};
use mocap_drivers::{
    GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand, SerialTransport, Transport,
    TransportError,
};
use mocap_solve::pipeline::{glove_driver, HandSolved};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Messages in the glove queue: about 4 s of two gloves at 120 Hz with a raw read and a sample each.
pub const GLOVE_QUEUE: usize = 2048;
/// Solved hand samples kept per glove to join each body pose with the glove sample of its time.
pub const HAND_HISTORY: usize = 64;

/// `--glove MODEL:PATH[:HAND]`: a glove model, where it is (serial port, hidraw path, or `auto`), and optionally
/// the hand (default: the first glove is the left hand, the second the right).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GloveSpec {
    pub model: GloveModel,
    pub path: String,
    pub hand: Option<Hand>,
    /// OpenGloves boards: 4095 (ESP32) or 1023 (AVR).
    pub full_scale: u16,
}

impl FromStr for GloveSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (model, rest) = s.split_once(':').ok_or_else(|| {
            format!("{s:?}: expected MODEL:PATH (e.g. cyberglove22:/dev/ttyUSB0 or 5dt14:auto)")
        })?;
        let model: GloveModel = model.parse()?;
        let (path, hand) = match rest.rsplit_once(':') {
            Some((p, h)) if h.parse::<Hand>().is_ok() => (p, Some(h.parse::<Hand>()?)),
            _ => (rest, None),
        };
        if path.is_empty() {
            return Err(format!(
                "{s:?}: empty PATH (a serial port, a hidraw path, or auto)"
            ));
        }
        Ok(GloveSpec {
            model,
            path: path.to_owned(),
            hand,
            full_scale: model.default_full_scale(),
        })
    }
}

/// Opens a glove's transport (again, after an unplug).
pub type Opener = Box<dyn FnMut() -> anyhow::Result<Box<dyn Transport>> + Send>;

/// USB-serial bridges the serial gloves are built on (CP2102 and CH340 for LucidGloves, FTDI for CyberGlove).
const SERIAL_BRIDGES: [(u16, u16); 4] = [
    (0x10C4, 0xEA60),
    (0x1A86, 0x7523),
    (0x0403, 0x6001),
    (0x0403, 0x6015),
];

/// The opener for a spec on real hardware.
pub fn hardware_opener(spec: &GloveSpec, hand: Hand) -> Opener {
    let spec = spec.clone();
    Box::new(move || -> anyhow::Result<Box<dyn Transport>> {
        if spec.model.is_hid() {
            let t = if spec.path == "auto" {
                let m = spec.model;
                HidTransport::open_first(fivedt::VENDOR_ID, move |pid| {
                    fivedt::pid_matches(pid, m, Some(hand))
                })
                .map(|(t, _)| t)
                .with_context(|| {
                    format!(
                        "no {} {} glove (USB {:04x}) found",
                        spec.model,
                        hand,
                        fivedt::VENDOR_ID
                    )
                })?
            } else {
                HidTransport::open_path(&spec.path)
                    .with_context(|| format!("opening {}", spec.path))?
            };
            return Ok(Box::new(t));
        }
        let path = if spec.path == "auto" {
            find_serial_glove()?
        } else {
            spec.path.clone()
        };
        let t = SerialTransport::open(&path, 115_200).with_context(|| format!("opening {path}"))?;
        Ok(Box::new(t))
    })
}

/// The first serial port on a USB-serial bridge a glove uses.
fn find_serial_glove() -> anyhow::Result<String> {
    let ports = serialport::available_ports().context("listing serial ports")?;
    for p in ports {
        if let Some(u) = super::devices::sysfs_usb(&p.port_name) {
            if SERIAL_BRIDGES.contains(&(u.vid, u.pid)) {
                return Ok(p.port_name);
            }
        }
    }
    bail!("no serial glove found (looked for USB-serial bridges {SERIAL_BRIDGES:04x?}); give its port instead of auto")
}

/// What a glove thread tells the capture thread.
#[allow(clippy::large_enum_variant)] // fixed-size on purpose: no allocation per read
pub(crate) enum GloveMsg {
    Raw {
        glove: u8,
        rx_ns: u64,
        len: u16,
        bytes: [u8; RAW_CHUNK],
    },
    Sample {
        glove: u8,
        rx_ns: u64,
        sample: GloveSample,
    },
    Info {
        glove: u8,
        info: GloveInfo,
    },
    Connected {
        glove: u8,
    },
    Disconnected {
        glove: u8,
        why: String,
        /// When it is tried again ([`Reopening::when`]).
        when: String,
    },
}

/// The running glove threads.
pub(crate) struct GloveThreads {
    pub rx: Receiver<GloveMsg>,
    pub drops: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    handles: Vec<JoinHandle<()>>,
}

impl GloveThreads {
    /// One thread per glove; `watch`: reopen on hot-plug ([`PortWatcher::for_glove`]), else only by polling
    /// (the baseline).
    pub(super) fn spawn(
        gloves: Vec<(GloveSpec, Hand, Opener)>,
        outer_stop: &'static AtomicBool,
        watch: bool,
    ) -> anyhow::Result<Self> {
        let (tx, rx) = crossbeam_channel::bounded(GLOVE_QUEUE);
        let drops = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let mut handles = Vec::new();
        for (i, (spec, hand, open)) in gloves.into_iter().enumerate() {
            let (tx, drops, stop) = (tx.clone(), drops.clone(), stop.clone());
            let h = std::thread::Builder::new()
                .name(format!("mocapd-glove-{hand}"))
                .spawn(move || {
                    sched::apply_or_note(ThreadClass::Latency, |e| {
                        eprintln!("{}: {e}", sched::NOTE)
                    });
                    let watcher = match watch {
                        true => PortWatcher::for_glove(&spec),
                        false => PortWatcher::polling(),
                    };
                    let retry = Reopening::new(watcher);
                    glove_main(
                        i as u8, spec, hand, open, retry, tx, drops, stop, outer_stop,
                    )
                })
                .context("starting a glove thread")?;
            handles.push(h);
        }
        Ok(GloveThreads {
            rx,
            drops,
            stop,
            handles,
        })
    }

    pub(super) fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        for h in self.handles {
            let _ = h.join();
        }
    }
}

fn send(tx: &Sender<GloveMsg>, drops: &AtomicU64, m: GloveMsg) {
    match tx.try_send(m) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
            drops.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn glove_main(
    glove: u8,
    spec: GloveSpec,
    hand: Hand,
    mut open: Opener,
    mut retry: Reopening,
    tx: Sender<GloveMsg>,
    drops: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    outer_stop: &'static AtomicBool,
) {
    let stopped = || stop.load(Ordering::Relaxed) || outer_stop.load(Ordering::Relaxed);
    let mut last_error = String::new();
    while !stopped() {
        let transport = match open() {
            Ok(t) => t,
            Err(e) => {
                let why = format!("{e:#}");
                if why != last_error {
                    send(
                        &tx,
                        &drops,
                        GloveMsg::Disconnected {
                            glove,
                            why: why.clone(),
                            when: retry.when(),
                        },
                    );
                    last_error = why;
                }
                // Until a try is due (hot-plug or the poll), looking at the stop flags every POLL_TIMEOUT.
                retry.restart();
                while !stopped() && !retry.due(Instant::now() + POLL_TIMEOUT) {}
                continue;
            }
        };
        last_error.clear();
        send(&tx, &drops, GloveMsg::Connected { glove });
        let mut driver = glove_driver(spec.model, transport, spec.full_scale, Some(hand), true);
        let mut last_info: Option<GloveInfo> = None;
        while !stopped() {
            let r = driver.poll(POLL_TIMEOUT, &mut |ev| match ev {
                GloveEvent::Raw { bytes, rx_time_ns } => {
                    for piece in bytes.chunks(RAW_CHUNK) {
                        let mut b = [0u8; RAW_CHUNK];
                        b[..piece.len()].copy_from_slice(piece);
                        send(
                            &tx,
                            &drops,
                            GloveMsg::Raw {
                                glove,
                                rx_ns: rx_time_ns,
                                len: piece.len() as u16,
                                bytes: b,
                            },
                        );
                    }
                }
                GloveEvent::Sample {
                    sample, rx_time_ns, ..
                } => send(
                    &tx,
                    &drops,
                    GloveMsg::Sample {
                        glove,
                        rx_ns: rx_time_ns,
                        sample: *sample,
                    },
                ),
                // Only when it changes: a driver may repeat it.
                GloveEvent::Info(info) if last_info.as_ref() != Some(info) => {
                    last_info = Some(info.clone());
                    send(
                        &tx,
                        &drops,
                        GloveMsg::Info {
                            glove,
                            info: info.clone(),
                        },
                    );
                }
                _ => {}
            });
            match r {
                Ok(()) => {}
                Err(GloveError::Transport(TransportError::Disconnected)) => {
                    send(
                        &tx,
                        &drops,
                        GloveMsg::Disconnected {
                            glove,
                            why: "unplugged".into(),
                            when: retry.when(),
                        },
                    );
                    retry.restart();
                    break;
                }
                Err(e) => {
                    let why = format!("{:#}", anyhow::Error::from(e));
                    if why != last_error {
                        send(
                            &tx,
                            &drops,
                            GloveMsg::Disconnected {
                                glove,
                                why: why.clone(),
                                when: retry.when(),
                            },
                        );
                        last_error = why;
                    }
                    std::thread::sleep(POLL_TIMEOUT);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The newest solved samples of one glove, to give each body pose the hand of its time. Fixed-size.
pub(crate) struct HandHistory {
    ring: [Option<HandSolved>; HAND_HISTORY],
    next: usize,
}

impl HandHistory {
    pub(super) fn new() -> Self {
        HandHistory {
            ring: [None; HAND_HISTORY],
            next: 0,
        }
    }

    pub(super) fn push(&mut self, h: HandSolved) {
        self.ring[self.next] = Some(h);
        self.next = (self.next + 1) % HAND_HISTORY;
    }

    /// The newest sample received at or before `host_ns` (or the oldest kept, if all are newer).
    pub(super) fn at(&self, host_ns: Option<u64>) -> Option<&HandSolved> {
        let all = self.ring.iter().flatten();
        match host_ns {
            None => all.max_by_key(|h| h.rx_ns),
            Some(t) => all
                .clone()
                .filter(|h| h.rx_ns <= t)
                .max_by_key(|h| h.rx_ns)
                .or_else(|| all.min_by_key(|h| h.rx_ns)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glove_specs_parse_with_and_without_a_hand() {
        let s: GloveSpec = "cyberglove22:/dev/ttyUSB0".parse().unwrap();
        assert_eq!(s.model, GloveModel::CyberGlove22);
        assert_eq!(s.path, "/dev/ttyUSB0");
        assert_eq!(s.hand, None);
        let s: GloveSpec = "5dt14:auto:right".parse().unwrap();
        assert_eq!(
            (s.model, s.path.as_str(), s.hand),
            (GloveModel::FiveDt14, "auto", Some(Hand::Right))
        );
        assert!("opengloves".parse::<GloveSpec>().is_err());
        assert!("glove9:/dev/x".parse::<GloveSpec>().is_err());
        assert!("5dt5:".parse::<GloveSpec>().is_err());
    }

    #[test]
    fn hand_history_picks_the_sample_of_the_pose_time() {
        let mut h = HandHistory::new();
        for k in 0..100u64 {
            let a = mocap_solve::hand::HandAngles {
                arch: k as f32,
                ..Default::default()
            };
            h.push(HandSolved {
                seq: k,
                rx_ns: 1000 + k * 10,
                angles: a,
            });
        }
        assert_eq!(h.at(Some(1000 + 95 * 10 + 5)).unwrap().seq, 95);
        assert_eq!(h.at(None).unwrap().seq, 99);
        // Older than everything kept: the oldest kept.
        assert_eq!(h.at(Some(0)).unwrap().seq, 100 - HAND_HISTORY as u64);
    }
}
