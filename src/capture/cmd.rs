//! The capture commands: `mocapd run` (the suit on a serial port, reopened when it is unplugged) with its sinks,
//! and `mocapd calibrate` (the guided glove calibration).

use super::plan::{Record, RunPlan, SinksPlan};
use super::{
    calibrate, capture_with_gloves, glove_hands, hardware_opener, interrupt_flag, new_take_in,
    wall_ns, CaptureOptions, CaptureReport, GloveSpec, Opener, SuitPorts, BAUD,
};
use anyhow::{bail, Context};
use mocap_drivers::{SerialTransport, TransportError};
use mocap_solve::solver::SolverConfig;
use serde_json::json;
use std::path::Path;
use std::time::Duration;

pub(crate) fn print_report(r: &CaptureReport) {
    eprintln!(
        "captured {:.1} s: {} samples, {} poses, decode errors {}, lost samples {}, discarded samples {}, recorder drops {}, reconnects {}, calibration: {}",
        r.elapsed.as_secs_f64(),
        r.samples,
        r.poses,
        r.decode_errors,
        r.lost_samples,
        r.discarded_samples,
        r.recorder_drops,
        r.reconnects,
        r.calibration.as_ref().map_or("none", |c| c.source.as_str())
    );
    for (name, n) in &r.gloves {
        eprintln!("{name}: {n} samples solved");
    }
    if r.glove_drops > 0 {
        eprintln!("glove queue drops: {}", r.glove_drops);
    }
    if let Some(t) = &r.record {
        eprintln!(
            "wrote {} ({} messages, {} bytes)",
            t.path.display(),
            t.messages,
            t.bytes
        );
    }
    if !r.other_suits.is_empty() {
        eprintln!(
            "other suits seen and not recorded: {}",
            r.other_suits.join(", ")
        );
    }
}

/// The end of `run` and `demo`: a take that could not be written fails the command (after the capture ran to its
/// end), naming what is left of it.
pub(crate) fn check_recorded(r: &CaptureReport, path: Option<&Path>) -> anyhow::Result<()> {
    match (&r.record_error, path) {
        (Some(e), Some(p)) => bail!(
            "the take {} is incomplete: {e}; {} records were not written; `mocapd replay {}` reads what reached the disk",
            p.display(),
            r.recorder_drops,
            p.display()
        ),
        (Some(e), None) => bail!("the take is incomplete: {e}"),
        _ => Ok(()),
    }
}

/// `mocapd run`: live capture from the suit on the plan's port, reopening it when it is unplugged, until its
/// `seconds` or Ctrl-C.
pub fn run(plan: &RunPlan) -> anyhow::Result<()> {
    let stored = plan.stored.clone();
    let live = plan
        .character
        .as_ref()
        .map(|c| {
            c.live(
                stored.body.as_ref().map(|c| c.proportions),
                (plan.seconds.unwrap_or(60.0).max(1.0) * 250.0) as usize,
                plan.quiet,
            )
        })
        .transpose()?;
    let exo = &plan.exo;
    let record = match &plan.record {
        Record::To(p) => Some(p.clone()),
        Record::NewTake => Some(new_take_in(
            plan.record_dir.as_deref().unwrap_or(Path::new(".")),
        )?),
        Record::Off => None,
    };
    let mut ports = SuitPorts::new(exo);
    let (transport, first) = if plan.wait_for_suit {
        super::hotplug::wait_for_suit(&mut ports, BAUD, exo, plan.seconds, plan.quiet)?
    } else {
        ports
            .open(BAUD)
            .with_context(|| format!("opening the suit ({exo})"))?
    };
    if ports.is_pattern() && !plan.quiet {
        eprintln!("exo: {exo} matches {first}");
    }
    let gloves = plan.gloves.clone();
    let hands = glove_hands(&gloves)?;
    let openers: Vec<Opener> = gloves
        .iter()
        .zip(&hands)
        .map(|(g, h)| hardware_opener(g, *h))
        .collect();
    let opts = CaptureOptions {
        record,
        seconds: plan.seconds,
        solver: SolverConfig {
            calibration: stored.body,
            gloves: stored.gloves,
            ..SolverConfig::default()
        },
        quiet: plan.quiet,
        port: exo.clone(),
        gloves,
        performer: plan.performer.clone(),
        ..CaptureOptions::default()
    };
    let mut sinks = start_sinks(plan.sinks.clone())?;
    // Last, so the sinks' order on the status line and the page stays as without it.
    let retarget = live
        .map(|l| crate::sinks::retarget::spawn(&mut sinks, l))
        .transpose()?;
    let opts = CaptureOptions {
        sink_stats: sinks.stats(),
        feed: sinks.feed(),
        record_dir: plan.record_dir.clone(),
        ..opts
    };
    let stop = interrupt_flag();
    let mut reopen = reopen_suit(ports, plan.quiet);
    let report = capture_with_gloves(
        transport,
        Some(&mut reopen),
        openers,
        &opts,
        stop,
        &mut |p| sinks.push(p),
    )?;
    finish_sinks(sinks);
    print_report(&report);
    if let Some(l) = retarget {
        l.finish()?;
    }
    let given = match &plan.record {
        Record::To(p) => Some(p.as_path()),
        _ => None,
    };
    check_recorded(&report, given)
}

/// `run`'s reopen: the next port `ports` matches that opens, or `Disconnected` while there is none (the capture loop
/// tries again every [`REOPEN_EVERY`]).
pub fn reopen_suit(
    mut ports: SuitPorts,
    quiet: bool,
) -> impl FnMut() -> Result<SerialTransport, TransportError> {
    move || match ports.open(BAUD) {
        Ok((t, path)) => {
            if !quiet && ports.is_pattern() {
                eprintln!("exo: opened {path}");
            }
            Ok(t)
        }
        Err(_) => Err(TransportError::Disconnected),
    }
}

/// The sinks the plan asks for, running; a busy web port is an error.
pub fn start_sinks(plan: impl Into<SinksPlan>) -> anyhow::Result<crate::sinks::Sinks> {
    start_sinks_inner(&plan.into(), false)
}

/// As [`start_sinks`], but a busy `--web` port falls back to a free one on the same address (for `demo`).
pub fn start_sinks_with_fallback(
    plan: impl Into<SinksPlan>,
) -> anyhow::Result<crate::sinks::Sinks> {
    start_sinks_inner(&plan.into(), true)
}

fn start_sinks_inner(args: &SinksPlan, fallback: bool) -> anyhow::Result<crate::sinks::Sinks> {
    use crate::sinks::{vmc, web, Sinks, SINK_QUEUE};
    let mut sinks = Sinks::new();
    if let Some(target) = &args.vmc {
        let cfg = vmc::VmcConfig::new(target, args.vmc_rate)?;
        eprintln!(
            "vmc: sending to {} at {} Hz (VSeeFace, VMC-compatible receivers)",
            cfg.target, cfg.rate_hz
        );
        eprintln!(
            "vmc: while nothing listens there, the status line says `no receiver` (the refused datagrams are still counted); capture is unaffected"
        );
        sinks.spawn(vmc::VmcSender::new(cfg)?, SINK_QUEUE)?;
    }
    if args.web_token.is_some() && args.web.is_none() {
        bail!("--web-token needs --web");
    }
    if let Some(listen) = &args.web {
        let cfg = web::WebConfig {
            fallback,
            ..web::WebConfig::new(listen, args.web_token.clone())
        };
        let feed = sinks.feed_or_new();
        let w = web::WebSink::start(&cfg, feed)?;
        eprintln!(
            "web: {} (the page; its buttons use the token in this URL)",
            w.url()
        );
        eprintln!(
            "web: Foxglove/Lichtblick: open connection > Foxglove WebSocket > {}",
            w.ws_url()
        );
        sinks.spawn(w, SINK_QUEUE)?;
    }
    if let Some(target) = &args.rokoko {
        let cfg = crate::sinks::rokoko::RokokoConfig::new(
            target,
            args.rokoko_rate,
            args.performer.as_deref(),
        )?;
        eprintln!(
            "rokoko: Rokoko Studio Live to {} at {} Hz, actor {:?} (Rokoko's Unreal/Unity/Blender plugins, Warudo)",
            cfg.target, cfg.rate_hz, cfg.actor
        );
        let feed = sinks.feed_or_new();
        let s = crate::sinks::rokoko::RokokoSender::new(cfg, Some(feed))?;
        sinks.spawn(s, SINK_QUEUE)?;
    }
    if let Some(target) = &args.vrchat {
        let cfg = crate::sinks::vrchat::VrchatConfig::new(target, args.vrchat_rate)?;
        eprintln!(
            "vrchat: OSC trackers to {} at {} Hz (VRChat: Action Menu > Options > OSC > Enabled)",
            cfg.target, cfg.rate_hz
        );
        let feed = sinks.feed_or_new();
        let s = crate::sinks::vrchat::VrchatSender::new(cfg, Some(feed))?;
        sinks.spawn(s, SINK_QUEUE)?;
    }
    if args.ros2 {
        let rate = args.ros2_rate.unwrap_or(crate::ros2::DEFAULT_RATE_HZ);
        let cfg = crate::ros2::sink::Ros2Config::new(
            args.ros2_domain,
            args.ros2_namespace.as_deref(),
            args.performer.as_deref(),
            rate,
        )?;
        let s = crate::ros2::sink::Ros2Sink::start(cfg, Some(sinks.feed_or_new()))?;
        sinks.spawn(s, SINK_QUEUE)?;
    }
    Ok(sinks)
}

pub(crate) fn finish_sinks(sinks: crate::sinks::Sinks) {
    for st in sinks.stats() {
        eprintln!("{}", st.summary());
    }
    sinks.finish();
}

/// `mocapd calibrate`: the guided glove calibration, written to `out` as `{"gloves": [...]}`.
pub fn calibrate_cmd(
    specs: &[GloveSpec],
    full_scale: u16,
    step_timeout_s: f32,
    out: &Path,
) -> anyhow::Result<()> {
    let mut specs = specs.to_vec();
    for g in &mut specs {
        if g.model == mocap_drivers::GloveModel::OpenGloves {
            g.full_scale = full_scale;
        }
    }
    let hands = glove_hands(&specs)?;
    let openers = specs
        .iter()
        .zip(&hands)
        .map(|(g, h)| hardware_opener(g, *h))
        .collect();
    let cals = calibrate(
        &specs,
        &hands,
        openers,
        Duration::from_secs_f32(step_timeout_s.max(1.0)),
        interrupt_flag(),
        &mut |s| eprintln!("{s}"),
    )?;
    write_glove_calibration(&cals, out)?;
    for c in &cals {
        eprintln!(
            "{} {}: gains from {}{}",
            c.hand,
            c.model,
            c.gain_source.join(","),
            if c.warnings.is_empty() {
                String::new()
            } else {
                format!("; {}", c.warnings.join("; "))
            }
        );
    }
    eprintln!(
        "wrote {}; use it with --calibration {}",
        out.display(),
        out.display()
    );
    Ok(())
}

/// Writes glove calibrations as `--calibration` reads them.
pub fn write_glove_calibration(
    cals: &[mocap_solve::gloves::GloveCalibration],
    out: &Path,
) -> anyhow::Result<()> {
    let doc =
        json!({ "gloves": cals, "created_ns": wall_ns(), "mocapd": env!("CARGO_PKG_VERSION") });
    crate::formats::outfile::write_durable(
        out,
        (serde_json::to_string_pretty(&doc)? + "\n").as_bytes(),
    )
}
