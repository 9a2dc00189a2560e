//! A virtual EXO-1 suit: the drivers' suit emulator on the device end of a link (a pseudo-terminal, or any
//! transport wrapping one), on its own thread. Shared by the integration tests and the latency bench (`#[path]`).
//!
//! The suit plays its samples and then stays connected until it is stopped (or released): serialport reports a
//! hang-up before the bytes still buffered in the pty, so closing the suit's end at once would cut off the tail
//! the host has not read yet.

use mocap_drivers::exo1::{EmulatorConfig, EmulatorStats, Sample, SuitEmulator, VecSource};
use mocap_drivers::{SerialTransport, Transport, TransportError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a released suit ([`VirtualSuit::spawn_released`]) waits for its release at the most.
pub(crate) const RELEASE_TIMEOUT: Duration = Duration::from_secs(30);

/// A new pseudo-terminal pair, as `TTYPort::pair()` gives it: (master, slave); only the slave has a path
/// (`/dev/pts/N`) that a daemon can open by name.
pub(crate) fn pty_pair() -> (serialport::TTYPort, serialport::TTYPort) {
    serialport::TTYPort::pair().expect("a pseudo-terminal pair")
}

/// What the suit's thread hands back: the emulator's result and, when kept, its transport (otherwise it closes
/// as the thread ends, which is the unplug a host sees).
type Outcome<T> = (Result<EmulatorStats, TransportError>, Option<T>);

/// A suit emulator running on its own thread (see the module docs); dropping it stops it.
pub(crate) struct VirtualSuit<T: Transport + Send + 'static = SerialTransport> {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Outcome<T>>>,
}

impl VirtualSuit<SerialTransport> {
    /// A suit on the slave end of a new pty pair, playing `samples` (`looping`: over and over until stopped);
    /// returns the master end, for the host.
    pub(crate) fn on_pty(
        samples: Vec<Sample>,
        looping: bool,
        cfg: EmulatorConfig,
    ) -> (serialport::TTYPort, VirtualSuit) {
        let (host, device) = pty_pair();
        let suit = VirtualSuit::spawn(SerialTransport::from_tty(device), samples, looping, cfg);
        (host, suit)
    }
}

impl<T: Transport + Send + 'static> VirtualSuit<T> {
    /// A suit playing `samples` on `device` (`looping`: over and over until stopped), staying connected after
    /// them until stopped.
    pub(crate) fn spawn(
        device: T,
        samples: Vec<Sample>,
        looping: bool,
        cfg: EmulatorConfig,
    ) -> Self {
        Self::start(device, samples, looping, cfg, None, false)
    }

    /// Like [`Self::spawn`], and [`Self::finish_with_transport`] hands the device transport back (a wrapper that
    /// recorded what went through it).
    pub(crate) fn spawn_keeping(
        device: T,
        samples: Vec<Sample>,
        looping: bool,
        cfg: EmulatorConfig,
    ) -> Self {
        Self::start(device, samples, looping, cfg, None, true)
    }

    /// A suit playing `samples` once on `device`, staying connected after them until `release` says so (or
    /// [`RELEASE_TIMEOUT`] passed, or it is stopped). Stopping does not cut its samples short.
    pub(crate) fn spawn_released(
        device: T,
        samples: Vec<Sample>,
        cfg: EmulatorConfig,
        release: impl Fn() -> bool + Send + 'static,
    ) -> Self {
        Self::start(device, samples, false, cfg, Some(Box::new(release)), false)
    }

    #[allow(clippy::type_complexity)]
    fn start(
        device: T,
        samples: Vec<Sample>,
        looping: bool,
        cfg: EmulatorConfig,
        release: Option<Box<dyn Fn() -> bool + Send>>,
        keep: bool,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let thread = std::thread::Builder::new()
            .name("test-suit".into())
            .spawn(move || {
                let mut emu = SuitEmulator::new(device, VecSource::new(samples, looping), cfg);
                let never = AtomicBool::new(false);
                let result = emu.run(if release.is_some() { &never } else { &st });
                let deadline = Instant::now() + RELEASE_TIMEOUT;
                let released = || match &release {
                    Some(r) => r() || Instant::now() >= deadline,
                    None => false,
                };
                while !st.load(Ordering::Relaxed) && !released() {
                    std::thread::sleep(Duration::from_millis(5));
                }
                (result, keep.then(|| emu.into_transport()))
            })
            .expect("spawning the suit thread");
        VirtualSuit {
            stop,
            thread: Some(thread),
        }
    }

    /// The flag that stops the suit (to hand to code that outlives this handle's borrow).
    pub(crate) fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Stops the suit (pulls the plug: its end of the link closes) and returns what it sent; panics if the
    /// emulator failed.
    pub(crate) fn finish(self) -> EmulatorStats {
        self.finish_with_transport()
            .0
            .expect("the suit emulator failed")
    }

    /// Stops the suit and returns the emulator's result and its transport (`Some` for [`Self::spawn_keeping`]).
    pub(crate) fn finish_with_transport(mut self) -> Outcome<T> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("the suit thread panicked")
    }

    /// Waits for a released suit ([`Self::spawn_released`]) to be released, and returns what it sent.
    pub(crate) fn join(mut self) -> EmulatorStats {
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("the suit thread panicked")
            .0
            .expect("the suit emulator failed")
    }
}

impl<T: Transport + Send + 'static> Drop for VirtualSuit<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
