//! Virtual serial gloves: the drivers' CyberGlove or OpenGloves emulator on the device end of a pseudo-terminal,
//! on its own thread, reporting what a source writes. Shared by the integration tests and the latency bench
//! (`#[path]`).
//!
//! A source fills one report's raw counts, `model.sensors()` of them in the model's sensor order (for OpenGloves
//! the five curls, then the five splays), and returns false to end the stream.

use mocap_drivers::{GloveModel, SerialTransport, Transport};
use mocapd::capture::{GloveSpec, Opener};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::thread::JoinHandle;

/// How a virtual glove reports.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GloveRig {
    pub model: GloveModel,
    /// The wire's full scale (OpenGloves: the board's `ANALOG_MAX`).
    pub full_scale: u16,
    /// Reports per second.
    pub rate_hz: f32,
}

impl GloveRig {
    /// A glove of `model` at its default full scale and nominal rate.
    pub(crate) fn new(model: GloveModel) -> Self {
        GloveRig {
            model,
            full_scale: model.default_full_scale(),
            rate_hz: model.nominal_rate_hz(),
        }
    }

    /// The same at `rate_hz` reports per second.
    pub(crate) fn at(self, rate_hz: f32) -> Self {
        GloveRig { rate_hz, ..self }
    }

    /// Runs the emulator on `device`, in real time, until `stop` (or the source ends); the thread ends with it.
    pub(crate) fn spawn(
        self,
        device: SerialTransport,
        mut source: impl FnMut(&mut [u16]) -> bool + Send + 'static,
        stop: Arc<AtomicBool>,
    ) -> JoinHandle<()> {
        let GloveRig {
            model,
            full_scale,
            rate_hz,
        } = self;
        std::thread::Builder::new()
            .name("test-glove".into())
            .spawn(move || {
                if model == GloveModel::OpenGloves {
                    use mocap_drivers::opengloves::{EmuFrame, EmulatorConfig, GloveEmulator};
                    let mut raw = [0u16; 10];
                    let src = move |f: &mut EmuFrame| {
                        let more = source(&mut raw);
                        f.curl.copy_from_slice(&raw[..5]);
                        f.splay.copy_from_slice(&raw[5..10]);
                        more
                    };
                    let cfg = EmulatorConfig {
                        full_scale,
                        rate_hz,
                        realtime: true,
                        send_splay: true,
                        ..EmulatorConfig::default()
                    };
                    let _ = GloveEmulator::new(device, src, cfg).run(&stop);
                } else {
                    use mocap_drivers::cyberglove::{EmulatorConfig, GloveEmulator};
                    let cfg = EmulatorConfig {
                        model,
                        realtime: true,
                        rate_hz,
                        ..EmulatorConfig::default()
                    };
                    let _ = GloveEmulator::new(device, source, cfg).run(&stop);
                }
            })
            .expect("spawning the glove thread")
    }
}

impl GloveRig {
    /// Runs the emulator on the slave end of a new pty pair (see [`GloveRig::spawn`]); returns the glove as the
    /// daemon is given it (`--glove` spec: the slave's path, no hand, this full scale) and an opener handing the
    /// master end over once.
    pub(crate) fn on_pty(
        self,
        source: impl FnMut(&mut [u16]) -> bool + Send + 'static,
        stop: Arc<AtomicBool>,
    ) -> (GloveSpec, Opener, JoinHandle<()>) {
        let (host, dev) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
        let path = serialport::SerialPort::name(&dev).unwrap_or_default();
        let thread = self.spawn(SerialTransport::from_tty(dev), source, stop);
        let mut once = Some(host);
        let opener: Opener = Box::new(move || {
            once.take()
                .map(|h| Box::new(SerialTransport::from_tty(h)) as Box<dyn Transport>)
                .ok_or_else(|| anyhow::anyhow!("the virtual glove is gone"))
        });
        let spec = GloveSpec {
            model: self.model,
            path,
            hand: None,
            full_scale: self.full_scale,
        };
        (spec, opener, thread)
    }
}

/// A source that plays recorded reports (`values[k]`, from `start` on, over and over).
pub(crate) fn looping(
    values: Arc<Vec<Vec<u16>>>,
    start: usize,
) -> impl FnMut(&mut [u16]) -> bool + Send + 'static {
    let mut k = start;
    move |out: &mut [u16]| {
        let v = &values[k % values.len()];
        k += 1;
        let n = out.len().min(v.len());
        out[..n].copy_from_slice(&v[..n]);
        true
    }
}
