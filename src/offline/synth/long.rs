//! Takes of any length for benchmarks and memory tests: a clip synthesized once, its samples looped (seq,
//! suit clock and host times running on) and written through the take writer as they are made, so a
//! one-hour take costs the memory of one clip. Gloves, when asked for, loop their reads on the same period.

use super::{synthesize, SynthOptions};
use crate::recording::{self, TakeWriter};
use mocap_drivers::exo1::{encode, Message, Sample, StreamDecoder};
use mocap_solve::layout::descriptor_json;
use serde_json::json;
use std::path::Path;

/// What a long take holds besides the suit's raw bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LongTake {
    /// Also record the solved poses (`/pose/solved`, with `/skeleton` and `/calibration`), as a live take
    /// does: re-solved from the raw bytes as they are written.
    pub solved: bool,
    /// Also record the ground truth (`/pose/truth`, each sample's clip pose), as a synthesized take does,
    /// so `eval` can measure a long take.
    pub truth: bool,
}

/// Writes a take of `seconds` at `opts.rate_hz` to `path`: `clip` synthesized once with `opts` (its T-pose
/// hold first), then its samples after the hold looped until the take is long enough. Returns the samples
/// written.
pub fn write_long_take(
    clip: &crate::formats::bvh::Bvh,
    name: &str,
    opts: &SynthOptions,
    seconds: f64,
    what: LongTake,
    path: &Path,
) -> anyhow::Result<u64> {
    let s = synthesize(clip, name, opts)?;
    // The boot (everything before the first sample) as recorded, then the samples, decoded.
    let mut head: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut samples: Vec<Sample> = Vec::new();
    let mut dec = StreamDecoder::new();
    for (rx, bytes) in &s.chunks {
        let mut is_sample = false;
        dec.push(bytes, |m| {
            if let Ok(Message::Sample(x)) = m {
                samples.push(x);
                is_sample = true;
            }
        });
        if samples.is_empty() && !is_sample {
            head.push((*rx, bytes.clone()));
        }
    }
    anyhow::ensure!(!samples.is_empty(), "the clip gave no samples");
    anyhow::ensure!(
        !what.truth || s.truth.len() >= samples.len(),
        "the clip's truth is shorter than its samples"
    );
    let rate = opts.rate_hz.max(1) as u64;
    let period_us = 1_000_000 / rate;
    let total = (seconds * rate as f64).round() as u64;
    let loop_from = (s.clip_start as usize).min(samples.len() - 1);
    let t0_us = u64::from(samples[0].t_us);
    let rx0 = s.truth.first().map(|t| t.rx_ns).unwrap_or(opts.host_t0_ns);

    let mut w = TakeWriter::create(path)?;
    let dev = w.add_device("exo", "exo1", "synth")?;
    w.write_json(
        recording::TOPIC_META,
        rx0,
        &json!({ "kind": "synth-long", "clip": name, "rate_hz": opts.rate_hz, "seconds": seconds,
                 "clip_start_seq": s.clip_start }),
    )?;
    w.write_descriptor(&dev, rx0, &descriptor_json(&s.descriptor))?;
    // Gloves: their reads as synthesized up to the end of the clip's first loop, then those from the loop's
    // start on, again and again, each time one loop later.
    let loop_start_ns = rx0 + loop_from as u64 * period_us * 1000 + 300_000;
    let loop_ns = (samples.len() - loop_from).max(1) as u64 * period_us * 1000;
    let mut gloves = Vec::new();
    for g in &s.gloves {
        let d = w.add_device(&g.device, g.model.as_str(), "synth")?;
        w.write_descriptor(&d, rx0, &super::glove_descriptor_json(g))?;
        let from = g.chunks.partition_point(|c| c.0 < loop_start_ns);
        let end = g.chunks.partition_point(|c| c.0 < loop_start_ns + loop_ns);
        gloves.push((d, &g.chunks, from, end, 0usize, 0u64));
    }
    let mut write_gloves = |w: &mut TakeWriter, until: u64| -> anyhow::Result<()> {
        for (d, chunks, from, end, next, lap) in gloves.iter_mut() {
            loop {
                if *next >= *end {
                    if *from >= *end {
                        break;
                    }
                    *next = *from;
                    *lap += 1;
                }
                let (t, b) = &chunks[*next];
                let at = t + *lap * loop_ns;
                if at > until {
                    break;
                }
                w.write_raw(d, at, b)?;
                *next += 1;
            }
        }
        Ok(())
    };
    let mut suit = what.solved.then(|| {
        let cfg = mocap_solve::solver::SolverConfig::default();
        super::super::replay::SuitStream::new(cfg)
    });
    for (rx, b) in &head {
        w.write_raw(&dev, *rx, b)?;
        if let Some(suit) = suit.as_mut() {
            suit.push(*rx, b, &mut |_, _| Ok(()))?;
        }
    }
    let mut calibrated = false;
    let mut buf = [0u8; 2048];
    for k in 0..total {
        let i = k as usize;
        let src = if i < samples.len() {
            i
        } else {
            loop_from + (i - samples.len()) % (samples.len() - loop_from).max(1)
        };
        let mut x = samples[src];
        x.seq = (k & 0xFFFF) as u16;
        let t_us = t0_us + k * period_us;
        x.t_us = (t_us & 0xFFFF_FFFF) as u32;
        let rx = rx0 + k * period_us * 1000 + 300_000;
        write_gloves(&mut w, rx)?;
        if what.truth {
            let t = &s.truth[src];
            w.write_pose(
                recording::TOPIC_POSE_TRUTH,
                rx,
                k,
                t_us,
                0,
                t.root,
                &t.local,
            )?;
        }
        let n =
            encode(&Message::Sample(x), &mut buf).map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
        w.write_raw(&dev, rx, &buf[..n])?;
        if let Some(suit) = suit.as_mut() {
            let mut poses = Vec::new();
            suit.push(rx, &buf[..n], &mut |p, host| {
                poses.push((*p, host));
                Ok(())
            })?;
            for (p, host) in poses {
                if !calibrated {
                    calibrated = true;
                    if let Some(s) = suit.solver() {
                        if let Some(c) = s.calibration() {
                            w.write_json(recording::TOPIC_CALIBRATION, host, &c.to_json())?;
                        }
                        w.write_json(
                            recording::TOPIC_SKELETON,
                            host,
                            &crate::skeleton_json(s.skeleton()),
                        )?;
                    }
                }
                w.write_pose(
                    recording::TOPIC_POSE_SOLVED,
                    host,
                    p.seq,
                    p.t_us,
                    p.flags,
                    p.root,
                    &p.local,
                )?;
            }
        }
    }
    w.finish()?;
    Ok(total)
}
