//! The UDP sender every datagram sink uses (VMC, Rokoko, VRChat): non-blocking, connected to one receiver, so a
//! receiver that is slow or gone costs counted send errors, never a stall, and one that is gone shows as
//! `no receiver` on the status line instead of an error count that grows every frame.

use anyhow::Context;
use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use super::SinkStats;

/// How long after the last refused send the target still counts as having no receiver (ICMP port-unreachable
/// replies from a remote host are rate-limited, so not every datagram sees one).
pub const NO_RECEIVER_HOLD: Duration = Duration::from_secs(2);

/// A non-blocking UDP socket connected to one receiver.
pub struct Sender {
    socket: UdpSocket,
    /// When a send was last refused (nothing listening at the target).
    last_refused: Cell<Option<Instant>>,
}

impl Sender {
    /// Opens the socket for `target`; `what` names the sink in errors.
    pub fn new(target: SocketAddr, what: &str) -> anyhow::Result<Self> {
        let local: SocketAddr = if target.is_ipv4() {
            "0.0.0.0:0".parse()?
        } else {
            "[::]:0".parse()?
        };
        let socket =
            UdpSocket::bind(local).with_context(|| format!("opening a UDP socket for {what}"))?;
        socket
            .set_nonblocking(true)
            .with_context(|| format!("making the {what} socket non-blocking"))?;
        // Connected, so that a receiver that has gone (ICMP port unreachable) shows as a send error to count; the
        // socket keeps sending and delivers again when the receiver is back.
        socket
            .connect(target)
            .with_context(|| format!("setting the {what} target {target}"))?;
        Ok(Sender {
            socket,
            last_refused: Cell::new(None),
        })
    }

    /// Sends one datagram; false (and counted in `errors`) if it did not go. A refusal (counted in `errors` and
    /// `refused`) keeps `stats.no_receiver` set for [`NO_RECEIVER_HOLD`]; a receiver that is back clears it.
    pub fn send(&self, datagram: &[u8], stats: &SinkStats) -> bool {
        let ok = match self.socket.send(datagram) {
            Ok(_) => true,
            // The refusal of an earlier datagram comes back on this send, which then did not go: counted, and
            // sent again so a receiver that is back gets it whole.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                stats.errors.fetch_add(1, Ordering::Relaxed);
                stats.refused.fetch_add(1, Ordering::Relaxed);
                self.last_refused.set(Some(Instant::now()));
                self.socket.send(datagram).is_ok()
            }
            Err(_) => {
                stats.errors.fetch_add(1, Ordering::Relaxed);
                false
            }
        };
        let absent = self
            .last_refused
            .get()
            .is_some_and(|t| t.elapsed() < NO_RECEIVER_HOLD);
        stats.no_receiver.store(absent, Ordering::Relaxed);
        ok
    }
}
