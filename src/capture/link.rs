//! The suit's link: the port of one capture, opened and reopened, and what the suit on it turned out to be.
//!
//! A [`Link`] owns the [`ExoDriver`] of the current connection (the driver sends HELLO until the suit's IDENT and
//! CHANNELs are in) and the `reopen` of `run`. It knows the take's suit by the serial of the first IDENT; each
//! connection ends up as one [`News`]: the take's suit answered ([`News::Connected`], a reconnect when it is not
//! the first), another suit did ([`News::Foreign`], its port closed again and nothing of it passed on), the port
//! went away ([`News::Lost`]) or nothing answered in [`IDENT_TIMEOUT`] ([`News::NoAnswer`]). A reconnect is
//! counted when the take's suit answers on a reopened port, not when a port opens, so a foreign suit that sits
//! on the port and is reopened every [`REOPEN_EVERY`] is no reconnect.
//!
//! While the port is away, [`Link::wait_for_port`] is the one place that waits for it, with the reopen timing
//! the glove threads use too ([`Reopening`]): at once when its [`PortWatcher`] sees the port's folder change or a
//! USB device arrive, else by trying `reopen` every [`REOPEN_EVERY`].

use super::hotplug::{PortWatcher, Reopening};
#[cfg(doc)]
use super::REOPEN_EVERY;
use super::{IDENT_TIMEOUT, POLL_TIMEOUT};
use mocap_drivers::exo1::Message;
use mocap_drivers::exo1::{encode, DriverConfig, DriverError, DriverEvent, DriverStats, ExoDriver};
use mocap_drivers::{Transport, TransportError};
use std::time::Instant;

/// How `run` gets the port again: the next port that opens, or `Disconnected` while there is none.
pub(super) type Reopen<'r, T> = &'r mut dyn FnMut() -> Result<T, TransportError>;

/// What became of the current connection, when something did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum News {
    /// The take's suit answered (its first complete descriptor on this connection); `back` when the port was
    /// reopened for it.
    Connected { back: bool },
    /// Another suit answered: it was sent STOP and its port closed; nothing of it went past the link after its
    /// IDENT.
    Foreign {
        /// Its serial.
        serial: String,
        /// The take's suit's.
        expected: String,
    },
    /// The port went away.
    Lost,
    /// No complete descriptor within [`IDENT_TIMEOUT`]: closed (only with a `reopen`).
    NoAnswer,
}

/// What [`Link::poll`] hands on: a driver event of the take's suit, or news of the connection.
pub(crate) enum Seen<'a, 'e> {
    Event(&'a DriverEvent<'e>),
    News(News),
}

/// Driver counters summed over the connections of one capture.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Totals {
    pub samples: u64,
    pub decode_errors: u64,
    pub lost: u64,
    pub discarded: u64,
}

impl Totals {
    fn with(self, d: Option<&DriverStats>) -> Totals {
        let Some(d) = d else { return self };
        Totals {
            samples: self.samples + d.samples,
            decode_errors: self.decode_errors + d.decode.errors,
            lost: self.lost + d.lost_samples,
            discarded: self.discarded + d.no_descriptor + d.bad_n + d.duplicates,
        }
    }
}

/// The suit's port over one capture (see the module doc).
pub(crate) struct Link<'r, T: Transport> {
    driver: Option<ExoDriver<T>>,
    reopen: Option<Reopen<'r, T>>,
    cfg: DriverConfig,
    /// The take's suit, from the first IDENT.
    serial: Option<String>,
    /// The current connection gave the take's suit's descriptor.
    identified: bool,
    /// The current connection is a reopened port.
    reopened: bool,
    opened_at: Instant,
    /// Counters of the connections closed so far (the current one's are in its driver). A foreign suit's are
    /// not the take's and are left out.
    closed: Totals,
    reconnects: u64,
    /// When [`Link::wait_for_port`] tries again: on the port's folder changing (inotify) or a USB arrival (libusb
    /// hot-plug), else every [`REOPEN_EVERY`]; only the timer without a `reopen` or with hot-plug off.
    retry: Reopening,
}

impl<'r, T: Transport> Link<'r, T> {
    pub(super) fn new(
        transport: T,
        reopen: Option<Reopen<'r, T>>,
        cfg: DriverConfig,
        watcher: PortWatcher,
    ) -> Self {
        let now = Instant::now();
        Link {
            driver: Some(ExoDriver::new(transport, cfg)),
            reopen,
            cfg,
            serial: None,
            identified: false,
            reopened: false,
            opened_at: now,
            closed: Totals::default(),
            reconnects: 0,
            retry: Reopening::new(watcher),
        }
    }

    pub(super) fn is_open(&self) -> bool {
        self.driver.is_some()
    }

    /// Whether a closed port is looked for again (else a closed port ends the capture).
    pub(super) fn reopens(&self) -> bool {
        self.reopen.is_some()
    }

    /// Reconnects: the take's suit answering on a reopened port.
    pub(super) fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// The take's driver counters, the current connection's included.
    pub(super) fn totals(&self) -> Totals {
        self.closed.with(self.driver.as_ref().map(|d| d.stats()))
    }

    /// Waits for the port until `deadline`: tries `reopen` at once when the watcher says the port may be back,
    /// else every [`REOPEN_EVERY`]; true when it opened. The new connection says what it is through
    /// [`Link::poll`].
    pub(super) fn wait_for_port(&mut self, deadline: Instant) -> bool {
        let Some(reopen) = self.reopen.as_mut() else {
            return false;
        };
        if !self.retry.due(deadline) {
            return false;
        }
        let Ok(t) = reopen() else { return false };
        self.driver = Some(ExoDriver::new(t, self.cfg));
        self.identified = false;
        self.reopened = true;
        self.opened_at = Instant::now();
        true
    }

    /// Whether the bytes of the current connection must wait for its IDENT (a reopened port, a known suit).
    pub(super) fn unverified(&self) -> bool {
        self.reopened && !self.identified && self.serial.is_some()
    }

    /// Closes a port that gave no descriptor within [`IDENT_TIMEOUT`] (only when the port is reopened after).
    pub(super) fn check_answer(&mut self, now: Instant) -> Option<News> {
        let timed_out = self.driver.is_some()
            && self.reopen.is_some()
            && !self.identified
            && now.saturating_duration_since(self.opened_at) >= IDENT_TIMEOUT;
        timed_out.then(|| {
            self.close(true);
            News::NoAnswer
        })
    }

    /// Polls the driver for [`POLL_TIMEOUT`], handing every event of the take's suit to `on`, and the news of the
    /// connection in its place among them ([`News::Connected`] just before the descriptor that tells it). After
    /// another suit's IDENT nothing more is handed on and the port is closed ([`News::Foreign`]); a port that
    /// went away is [`News::Lost`]. Other driver errors are returned (the driver goes on).
    pub(super) fn poll(&mut self, on: &mut dyn FnMut(Seen<'_, '_>)) -> Result<(), DriverError> {
        let Link {
            driver,
            serial,
            identified,
            reopened,
            reconnects,
            ..
        } = self;
        let Some(d) = driver.as_mut() else {
            return Ok(());
        };
        let mut foreign = None;
        let polled = d.poll(POLL_TIMEOUT, &mut |ev| {
            if foreign.is_some() {
                return;
            }
            if let DriverEvent::Descriptor(desc) = &ev {
                let got = desc.ident.serial_str();
                if serial.as_deref().is_some_and(|s| s != got) {
                    foreign = Some(got.to_string());
                    return;
                }
                serial.get_or_insert_with(|| got.to_string());
                if !std::mem::replace(identified, true) {
                    let back = std::mem::replace(reopened, false);
                    *reconnects += u64::from(back);
                    on(Seen::News(News::Connected { back }));
                }
            }
            on(Seen::Event(&ev));
        });
        if let Some(serial) = foreign {
            self.send_stop();
            // Its counters are not the take's.
            self.close(false);
            let expected = self.serial.clone().unwrap_or_default();
            on(Seen::News(News::Foreign { serial, expected }));
            return Ok(());
        }
        match polled {
            Err(DriverError::Transport(TransportError::Disconnected)) => {
                self.close(true);
                on(Seen::News(News::Lost));
                Ok(())
            }
            other => other,
        }
    }

    /// Asks the suit to stop streaming (at the end of the capture).
    pub(super) fn send_stop(&mut self) {
        if let Some(d) = self.driver.as_mut() {
            let mut buf = [0u8; 16];
            if let Ok(n) = encode(&Message::Stop, &mut buf) {
                let _ = d.transport_mut().write(&buf[..n]);
            }
        }
    }

    fn close(&mut self, count: bool) {
        if let Some(d) = self.driver.take() {
            if count {
                self.closed = self.closed.with(Some(d.stats()));
            }
        }
        self.retry.restart();
    }

    /// When the port is tried again while it is away, for messages ([`Reopening::when`]).
    pub(super) fn reopens_when(&self) -> String {
        self.retry.when()
    }
}
