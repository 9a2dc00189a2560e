//! `mocapd demo`: a virtual suit (and the recording's gloves) on pseudo-terminals play a recording; the daemon
//! captures it exactly as `run` would. Also the readers of a recorded suit's and glove's session.

use super::cmd::{check_recorded, finish_sinks, print_report, start_sinks_with_fallback};
use super::plan::DemoPlan;
use super::{
    capture_with_gloves, interrupt_flag, CaptureOptions, GloveSpec, Opener, DEMO_RECORD, DEMO_TAKE,
};
use crate::recording::Take;
use anyhow::{bail, Context};
use mocap_drivers::exo1::{
    ChannelDesc, Descriptor, EmulatorConfig, Ident, Message, Sample, StreamDecoder, SuitEmulator,
    VecSource,
};
use mocap_drivers::{SerialTransport, Transport, TransportError};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The suit's side of a recorded session: the descriptor its IDENT and CHANNELs announce and its samples, decoded
/// from the raw reads of the device.
pub fn suit_session<'a>(
    reads: impl IntoIterator<Item = &'a [u8]>,
) -> anyhow::Result<(Descriptor, Vec<Sample>)> {
    let mut dec = StreamDecoder::new();
    let mut ident: Option<Ident> = None;
    let mut channels: Vec<Option<ChannelDesc>> = Vec::new();
    let mut samples = Vec::new();
    for bytes in reads {
        dec.push(bytes, |m| match m {
            Ok(Message::Ident(i)) => {
                if ident != Some(i) {
                    channels = vec![None; i.channels as usize];
                }
                ident = Some(i);
            }
            Ok(Message::Channel(c)) => {
                if let Some(slot) = channels.get_mut(c.index as usize) {
                    *slot = Some(c);
                }
            }
            Ok(Message::Sample(s)) => samples.push(s),
            _ => {}
        });
    }
    let ident = ident.context("the recording has no IDENT")?;
    let channels: Vec<ChannelDesc> = channels.into_iter().flatten().collect();
    if channels.len() != ident.channels as usize {
        bail!(
            "the recording describes {} of {} channels",
            channels.len(),
            ident.channels
        );
    }
    samples.retain(|s: &Sample| s.n as usize == channels.len());
    if samples.is_empty() {
        bail!("the recording has no samples");
    }
    Ok((Descriptor { ident, channels }, samples))
}

fn default_demo_take() -> anyhow::Result<PathBuf> {
    let bundled = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/")).join(DEMO_TAKE);
    [bundled, PathBuf::from(DEMO_TAKE)].into_iter().find(|p| p.is_file()).with_context(|| {
        format!("the bundled recording {DEMO_TAKE} is missing; give one with --take (e.g. from `mocapd synth MOTION.bvh --out walk.mcap`)")
    })
}

/// `mocapd demo`: a virtual suit on a pseudo-terminal plays a recording; the daemon captures it as `run` would.
pub fn demo(plan: &DemoPlan) -> anyhow::Result<()> {
    let DemoPlan {
        seconds,
        record,
        record_dir,
        take,
        ..
    } = plan.clone();
    let record = match (record, &record_dir) {
        (None, Some(dir)) => Some(super::new_take_in(dir)?),
        (r, _) => r,
    };
    let take_path = match take {
        Some(p) => p,
        None => default_demo_take()?,
    };
    let recorded = Take::open(&take_path)?;
    let dev = recorded
        .devices
        .iter()
        .find(|d| d.name == "exo")
        .with_context(|| format!("{}: no device \"exo\"", take_path.display()))?;
    let (descriptor, samples) = suit_session(dev.raw.iter().map(|(_, b)| b.as_slice()))
        .with_context(|| format!("{}", take_path.display()))?;
    let virtual_gloves = mocap_solve::pipeline::glove_devices(&recorded)
        .into_iter()
        .map(|g| {
            let values = glove_session(&recorded, &g)?;
            let raw = recorded
                .devices
                .iter()
                .find(|d| d.name == g.device)
                .map(|d| d.raw.clone())
                .unwrap_or_default();
            Ok((g, values, raw))
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .with_context(|| format!("{}", take_path.display()))?;
    drop(recorded);
    let rate = descriptor.ident.rate_hz.max(1);
    let length_s = samples.len() as f32 / f32::from(rate);
    let record = match record {
        Some(p) => p,
        None => {
            let p = PathBuf::from(DEMO_RECORD);
            if p.is_file() {
                // The demo's own output from an earlier run.
                std::fs::remove_file(&p).with_context(|| format!("replacing {}", p.display()))?;
            }
            p
        }
    };
    let live = plan
        .character
        .as_ref()
        .map(|c| {
            c.live(
                None,
                (seconds.unwrap_or(length_s) * f32::from(rate) * 1.05) as usize + 16,
                false,
            )
        })
        .transpose()?;
    let mut sinks = start_sinks_with_fallback(plan.sinks.clone())?;
    let retarget = live
        .map(|l| crate::sinks::retarget::spawn(&mut sinks, l))
        .transpose()?;
    let (host, suit) = serialport::TTYPort::pair().context("opening a pseudo-terminal pair")?;
    let port = serialport::SerialPort::name(&suit).unwrap_or_else(|| "pty".into());
    let how_long = match seconds {
        Some(s) => format!("{s:.1} s"),
        None => "until Ctrl-C".to_string(),
    };
    eprintln!(
        "demo: virtual suit {} on {port} plays {} ({:.1} s at {rate} Hz) in a loop (each restart is a suit reboot: \
         a new timeline in the take); capturing {how_long} into {}",
        descriptor.ident.serial_str(),
        take_path.display(),
        length_s,
        record.display()
    );
    let emu_stop = Arc::new(AtomicBool::new(false));
    let emulator = {
        let stop = emu_stop.clone();
        let cfg = EmulatorConfig {
            descriptor,
            realtime: true,
            boot_log: true,
            ..EmulatorConfig::default()
        };
        std::thread::Builder::new()
            .name("mocapd-demo-suit".into())
            .spawn(move || demo_suit(SerialTransport::from_tty(suit), samples, cfg, &stop))
            .context("starting the virtual suit")?
    };
    let mut specs = Vec::new();
    let mut openers: Vec<Opener> = Vec::new();
    let mut glove_emulators = Vec::new();
    for (g, values, raw) in virtual_gloves {
        let (spec, opener, thread) = virtual_glove(&g, values, raw, emu_stop.clone())?;
        eprintln!(
            "demo: virtual {} glove ({}) on {}",
            g.hand, g.model, spec.path
        );
        specs.push(spec);
        openers.push(opener);
        if let Some(t) = thread {
            glove_emulators.push(t);
        }
    }
    let opts = CaptureOptions {
        record: Some(record),
        seconds,
        port,
        gloves: specs,
        sink_stats: sinks.stats(),
        feed: sinks.feed(),
        record_dir,
        performer: plan.sinks.performer.clone(),
        ..CaptureOptions::default()
    };
    let report = capture_with_gloves(
        SerialTransport::from_tty(host),
        None,
        openers,
        &opts,
        interrupt_flag(),
        &mut |p| sinks.push(p),
    );
    finish_sinks(sinks);
    emu_stop.store(true, Ordering::Relaxed);
    let emulated = emulator.join();
    for t in glove_emulators {
        let _ = t.join();
    }
    let report = report?;
    match emulated {
        Ok(Ok((st, passes))) => eprintln!(
            "demo: the virtual suit sent {} samples ({passes} times the recording, whole or in part)",
            st.samples
        ),
        Ok(Err(e)) => eprintln!(
            "demo: the virtual suit failed: {:#}",
            anyhow::Error::from(e)
        ),
        Err(_) => eprintln!("demo: the virtual suit panicked"),
    }
    print_report(&report);
    if let Some(l) = retarget {
        l.finish()?;
    }
    check_recorded(&report, opts.record.as_deref())?;
    if let Some(p) = report.path() {
        eprintln!(
            "demo: the take is in {0}; try `mocapd replay {0} --export demo.bvh`",
            p.display()
        );
    }
    Ok(())
}

/// The demo's virtual suit: plays the recording's samples, then starts over as a suit does when it reboots (boot
/// log and IDENT, seq and clock from 0), so the take marks each restart the way it marks a reboot (an `/events`
/// `rebooted`, pose flag bit1) and still replays; until `stop` or the host end closes. Returns the counters summed
/// over the passes, and how many passes began.
fn demo_suit(
    transport: SerialTransport,
    samples: Vec<Sample>,
    cfg: EmulatorConfig,
    stop: &AtomicBool,
) -> Result<(mocap_drivers::exo1::EmulatorStats, u32), TransportError> {
    let mut total = mocap_drivers::exo1::EmulatorStats::default();
    let (mut transport, mut passes) = (Some(transport), 0u32);
    while let Some(t) = transport.take() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        passes += 1;
        if passes > 1 {
            eprintln!("demo: the recording starts over (pass {passes}): the virtual suit reboots");
        }
        let mut emu = SuitEmulator::new(t, VecSource::new(samples.clone(), false), cfg.clone());
        let st = emu.run(stop)?;
        total.samples += st.samples;
        total.dropped += st.dropped;
        total.hellos += st.hellos;
        total.starts += st.starts;
        total.stops += st.stops;
        total.pings += st.pings;
        total.statuses += st.statuses;
        total.rx_errors += st.rx_errors;
        // The whole recording went out: play it again. Fewer samples: stopped, or the host end closed.
        if st.samples >= samples.len() as u64 {
            transport = Some(emu.into_transport());
        }
    }
    Ok((total, passes))
}

/// The raw sensor values of a recorded glove, sample by sample, decoded by its driver.
pub fn glove_session(
    take: &Take,
    g: &mocap_solve::pipeline::GloveDevice,
) -> anyhow::Result<Vec<Vec<u16>>> {
    let mut out = Vec::new();
    mocap_solve::pipeline::replay_glove_samples(take, g, &mut |_, s| out.push(s.values().to_vec()))
        .context("decoding the recorded glove")?;
    if out.is_empty() {
        bail!("glove {} has no samples", g.device);
    }
    Ok(out)
}

/// A virtual glove for the demo: serial gloves get their device-side emulator on a pseudo-terminal; a 5DT (USB
/// HID, no pseudo-terminal) replays its recorded reports in real time through the HID replay backend.
#[allow(clippy::type_complexity)]
fn virtual_glove(
    g: &mocap_solve::pipeline::GloveDevice,
    values: Vec<Vec<u16>>,
    raw: Vec<(u64, Vec<u8>)>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<(GloveSpec, Opener, Option<std::thread::JoinHandle<()>>)> {
    use mocap_drivers::GloveModel;
    let spec_for = |path: String| GloveSpec {
        model: g.model,
        path,
        hand: Some(g.hand),
        full_scale: g.full_scale,
    };
    if g.model.is_hid() {
        let chunks: Vec<mocap_drivers::ReplayChunk> = raw
            .into_iter()
            .map(|(t, data)| mocap_drivers::ReplayChunk {
                rx_time_ns: t,
                data,
            })
            .collect();
        // At the end of its recording the replay reads as unplugged; the reopen plays it again (a loop, with a
        // disconnect and connect in the take's `/events` at each restart).
        let opener: Opener = Box::new(move || {
            Ok(
                Box::new(mocap_drivers::ReplayTransport::new(chunks.clone()).realtime())
                    as Box<dyn Transport>,
            )
        });
        return Ok((spec_for("hid-replay".into()), opener, None));
    }
    let (host, dev) =
        serialport::TTYPort::pair().context("opening a pseudo-terminal pair for a glove")?;
    let path = serialport::SerialPort::name(&dev).unwrap_or_else(|| "pty".into());
    let rate = g.model.nominal_rate_hz();
    let model = g.model;
    let full_scale = g.full_scale;
    let thread = std::thread::Builder::new()
        .name(format!("mocapd-demo-glove-{}", g.hand))
        .spawn(move || {
            let mut k = 0usize;
            let t = SerialTransport::from_tty(dev);
            let _ = match model {
                GloveModel::OpenGloves => {
                    use mocap_drivers::opengloves::{EmuFrame, EmulatorConfig, GloveEmulator};
                    let src = move |f: &mut EmuFrame| {
                        // In a loop, as the suit plays its recording.
                        let Some(v) = values.get(k % values.len().max(1)) else {
                            return false;
                        };
                        k += 1;
                        f.curl.copy_from_slice(&v[..5]);
                        f.splay.copy_from_slice(&v[5..10]);
                        true
                    };
                    let cfg = EmulatorConfig {
                        full_scale,
                        rate_hz: rate,
                        realtime: true,
                        send_splay: true,
                        ..EmulatorConfig::default()
                    };
                    GloveEmulator::new(t, src, cfg).run(&stop).map(|_| ())
                }
                _ => {
                    use mocap_drivers::cyberglove::{EmulatorConfig, GloveEmulator};
                    let src = move |out: &mut [u16]| {
                        let Some(v) = values.get(k % values.len().max(1)) else {
                            return false;
                        };
                        k += 1;
                        let n = out.len().min(v.len());
                        out[..n].copy_from_slice(&v[..n]);
                        true
                    };
                    let cfg = EmulatorConfig {
                        model,
                        realtime: true,
                        rate_hz: rate,
                        ..EmulatorConfig::default()
                    };
                    GloveEmulator::new(t, src, cfg).run(&stop).map(|_| ())
                }
            };
        })
        .context("starting a virtual glove")?;
    let mut once = Some(host);
    let opener: Opener = Box::new(move || {
        once.take()
            .map(|h| Box::new(SerialTransport::from_tty(h)) as Box<dyn Transport>)
            .context("the virtual glove has gone")
    });
    Ok((spec_for(path), opener, Some(thread)))
}
