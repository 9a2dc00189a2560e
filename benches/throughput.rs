//! Measures EXO-1 stream decode throughput (MB/s, ns/sample) and solver cost per frame (µs), each against a same-process baseline.
//!
//! The machine's speed drifts, so absolute figures are only indicative: every subject is timed in the
//! same rounds as its baseline (order rotated each round), and the report gives best-of-N figures for
//! both, the ratio of the bests, and the median of the per-round ratios.
//!
//! Run with `cargo bench --bench throughput`.

#![forbid(unsafe_code)]

use glam::Quat;
use mocap_drivers::exo1::{self, Message, Sample, StreamDecoder};
use mocap_solve::layout::SuitLayout;
use mocap_solve::skeleton::{wrap_pi, Skeleton};
use mocap_solve::solver::{SolvedPose, Solver, SolverConfig, BONES};
use mocap_solve::stages;
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{synthesize, SynthOptions};
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/motion/cmu_max_131_01_mj_walk.bvh"
);
const CAPTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/drivers/tests/data/captures/exo1-walk.bin"
);

/// Interleaved rounds per comparison (best-of-N).
const ROUNDS: usize = 15;
/// Target duration of one timed measurement.
const TARGET: Duration = Duration::from_millis(40);
/// Seconds of samples pushed before timing, to finish the solver's T-pose calibration.
const CALIBRATION_S: f64 = 1.1;

fn timed(f: &mut dyn FnMut()) -> Duration {
    let t = Instant::now();
    f();
    t.elapsed()
}

/// Repetitions of `f` that take about [`TARGET`] (after one warm-up call).
fn reps_for(f: &mut dyn FnMut()) -> u32 {
    f();
    let one = timed(f).max(Duration::from_nanos(100));
    (TARGET.as_secs_f64() / one.as_secs_f64())
        .ceil()
        .clamp(1.0, 1e6) as u32
}

/// Times each subject in every round (rotating the order) and returns the per-round times of one
/// call of each.
fn interleave(subjects: &mut [&mut dyn FnMut()]) -> Vec<Vec<Duration>> {
    let reps: Vec<u32> = subjects.iter_mut().map(|f| reps_for(*f)).collect();
    let n = subjects.len();
    let mut times = vec![Vec::with_capacity(ROUNDS); n];
    for round in 0..ROUNDS {
        for k in 0..n {
            let i = (round + k) % n;
            let f = &mut subjects[i];
            let d = timed(&mut || {
                for _ in 0..reps[i] {
                    f();
                }
            });
            times[i].push(d / reps[i]);
        }
    }
    times
}

fn best(t: &[Duration]) -> Duration {
    t.iter().copied().min().unwrap_or_default()
}

/// Median over rounds of `a[r] / b[r]`.
fn median_ratio(a: &[Duration], b: &[Duration]) -> f64 {
    let mut r: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| x.as_secs_f64() / y.as_secs_f64())
        .collect();
    r.sort_by(f64::total_cmp);
    r[r.len() / 2]
}

fn mb_s(bytes: usize, t: Duration) -> f64 {
    bytes as f64 / t.as_secs_f64() / 1e6
}

/// Decodes `bytes` fed in `chunk`-byte pieces; returns the number of SAMPLE messages.
fn decode_pass(bytes: &[u8], chunk: usize) -> u64 {
    let mut dec = StreamDecoder::new();
    let mut samples = 0u64;
    for c in bytes.chunks(chunk) {
        dec.push(black_box(c), |m| {
            if matches!(m, Ok(Message::Sample(_))) {
                samples += 1;
            }
            let _ = black_box(m);
        });
    }
    black_box(dec.stats());
    samples
}

fn crc_pass(bytes: &[u8], chunk: usize) -> u16 {
    let mut acc = 0u16;
    for c in bytes.chunks(chunk) {
        acc ^= exo1::crc16(black_box(c));
    }
    black_box(acc)
}

fn memcpy_pass(bytes: &[u8], chunk: usize, buf: &mut [u8; 4096]) {
    for c in bytes.chunks(chunk) {
        buf[..c.len()].copy_from_slice(black_box(c));
        black_box(&mut *buf);
    }
}

fn bench_decode(stream: &[u8], samples_per_pass: u64) {
    println!(
        "== decode: StreamDecoder::push over {} bytes ({} SAMPLE frames), best of {ROUNDS} interleaved rounds",
        stream.len(),
        samples_per_pass
    );
    for chunk in [64usize, 4096] {
        let mut buf = [0u8; 4096];
        let times = interleave(&mut [
            &mut || {
                black_box(decode_pass(stream, chunk));
            },
            &mut || {
                crc_pass(stream, chunk);
            },
            &mut || memcpy_pass(stream, chunk, &mut buf),
        ]);
        let (dec, crc, cpy) = (best(&times[0]), best(&times[1]), best(&times[2]));
        let (dec_mb, crc_mb, cpy_mb) = (
            mb_s(stream.len(), dec),
            mb_s(stream.len(), crc),
            mb_s(stream.len(), cpy),
        );
        println!(
            "  {chunk:>4}-byte chunks: decode {dec_mb:8.1} MB/s | CRC-16 {crc_mb:8.1} MB/s | memcpy {cpy_mb:9.1} MB/s"
        );
        println!(
            "                   decode/CRC = {:.3} (best/best), {:.3} (median per round); decode/memcpy = {:.4}",
            dec_mb / crc_mb,
            1.0 / median_ratio(&times[0], &times[1]),
            dec_mb / cpy_mb
        );
        println!(
            "                   decode {:.1} ns/sample ({:.2} ns/byte) | CRC-16 over the same bytes {:.1} ns/sample",
            dec.as_secs_f64() * 1e9 / samples_per_pass as f64,
            dec.as_secs_f64() * 1e9 / stream.len() as f64,
            crc.as_secs_f64() * 1e9 / samples_per_pass as f64
        );
    }
}

/// Decodes every SAMPLE of `bytes`, with seq and t_us unwrapped to 64 bits.
fn decode_samples(bytes: &[u8]) -> Vec<(u64, u64, Sample)> {
    let mut dec = StreamDecoder::new();
    let mut out: Vec<(u64, u64, Sample)> = Vec::new();
    dec.push(bytes, |m| {
        if let Ok(Message::Sample(s)) = m {
            let (seq, t) = match out.last() {
                None => (u64::from(s.seq), u64::from(s.t_us)),
                Some((q, t, p)) => (
                    q + u64::from(s.seq.wrapping_sub(p.seq)),
                    t + u64::from(s.t_us.wrapping_sub(p.t_us)),
                ),
            };
            out.push((seq, t, s));
        }
    });
    assert_eq!(dec.stats().errors, 0, "synthesized take decodes cleanly");
    out
}

/// The unavoidable floor of a solve: word masking, angles against the zeros and stage composition of
/// every measured bone; with `skeleton`, also forward kinematics of the world rotations.
struct Floor {
    layout: SuitLayout,
    zeros: Vec<f32>,
    last_word: [u16; exo1::MAX_CHANNELS],
    local: [Quat; BONES],
    world: [Quat; BONES],
}

impl Floor {
    fn run(&mut self, samples: &[(u64, u64, Sample)], skeleton: Option<&Skeleton>) {
        for (_, _, s) in samples {
            for (i, &w) in s.words().iter().enumerate() {
                if w & 0xC000 == 0 {
                    self.last_word[i] = w;
                }
            }
            let mut angles = [0.0f32; stages::MAX_STAGES];
            for b in &self.layout.bones {
                for (k, &ch) in b.channels.iter().enumerate() {
                    let full = (1u32 << b.bits[k]) as f32;
                    angles[k] = wrap_pi(
                        (self.last_word[ch] as f32 - self.zeros[ch]) * std::f32::consts::TAU / full,
                    );
                }
                self.local[b.bone] = stages::compose(&b.axes, &angles[..b.axes.len()]);
            }
            if let Some(sk) = skeleton {
                sk.world_rotations(&self.local, &mut self.world);
            }
            black_box(&mut self.local);
            black_box(&mut self.world);
        }
    }
}

fn bench_solve(samples: &[(u64, u64, Sample)], desc: &exo1::Descriptor) {
    let t0 = samples[0].1;
    let cal_n = samples
        .iter()
        .position(|s| (s.1 - t0) as f64 >= CALIBRATION_S * 1e6)
        .expect("take longer than the calibration");
    let mut solver = Solver::new(desc, SolverConfig::default());
    let mut emit = |p: &SolvedPose| {
        black_box(p);
    };
    for (seq, t, s) in &samples[..cal_n] {
        solver.push(*seq, *t, 0, s, &mut emit);
    }
    assert!(solver.is_calibrated(), "calibrated after {CALIBRATION_S} s");
    let rest = &samples[cal_n..];
    let period = rest[1].1 - rest[0].1;
    let lap_t = rest[rest.len() - 1].1 - rest[0].1 + period;
    let lap_seq = rest[rest.len() - 1].0 - rest[0].0 + 1;
    println!(
        "== solve: Solver::push, {} channels, {} bones with stages; {} calibration samples, then {} samples per lap",
        desc.channels.len(),
        solver.layout().bones.len(),
        cal_n,
        rest.len()
    );

    let zeros: Vec<f32> = solver
        .calibration()
        .expect("calibrated")
        .zeros
        .iter()
        .map(|z| z.unwrap_or(0.0))
        .collect();
    let mut floor = Floor {
        layout: solver.layout().clone(),
        zeros,
        last_word: [0; exo1::MAX_CHANNELS],
        local: [Quat::IDENTITY; BONES],
        world: [Quat::IDENTITY; BONES],
    };
    let mut floor_fk = Floor {
        layout: floor.layout.clone(),
        zeros: floor.zeros.clone(),
        last_word: [0; exo1::MAX_CHANNELS],
        local: [Quat::IDENTITY; BONES],
        world: [Quat::IDENTITY; BONES],
    };
    let skeleton = solver.skeleton().clone();

    // Continuous stream across laps: every lap continues seq and t_us where the previous one ended.
    let mut lap = 1u64;
    let mut solved = 0u64;
    let times = interleave(&mut [
        &mut || {
            let mut emit = |p: &SolvedPose| {
                solved += 1;
                black_box(p);
            };
            for (seq, t, s) in rest {
                solver.push(seq + lap * lap_seq, t + lap * lap_t, 0, s, &mut emit);
            }
            lap += 1;
        },
        &mut || floor.run(rest, None),
        &mut || floor_fk.run(rest, Some(&skeleton)),
    ]);
    assert_eq!(solved, (lap - 1) * rest.len() as u64, "one pose per sample");
    assert_eq!(solver.stats().unfilled_gaps, 0);
    let n = rest.len() as f64;
    let us = |d: Duration| d.as_secs_f64() * 1e6 / n;
    let (solve, comp, fk) = (best(&times[0]), best(&times[1]), best(&times[2]));
    println!(
        "  solve           {:7.3} µs/frame  ({:9.0} frames/s)",
        us(solve),
        n / solve.as_secs_f64()
    );
    println!(
        "  compose floor   {:7.3} µs/frame  ({:9.0} frames/s)   solve/compose    = {:.2} (best/best), {:.2} (median per round)",
        us(comp),
        n / comp.as_secs_f64(),
        us(solve) / us(comp),
        median_ratio(&times[0], &times[1])
    );
    println!(
        "  compose+FK      {:7.3} µs/frame  ({:9.0} frames/s)   solve/compose+FK = {:.2} (best/best), {:.2} (median per round)",
        us(fk),
        n / fk.as_secs_f64(),
        us(solve) / us(fk),
        median_ratio(&times[0], &times[2])
    );
}

fn main() {
    let start = Instant::now();
    let bvh = Bvh::from_path(Path::new(CLIP)).expect("walk clip");
    let opts = SynthOptions {
        rate_hz: 240,
        ..SynthOptions::default()
    };
    let take = synthesize(&bvh, "cmu_max_131_01_mj_walk", &opts).expect("synthesize");
    let capture = std::fs::read(CAPTURE).expect("EXO-1 capture");
    let synth_bytes: Vec<u8> = take
        .chunks
        .iter()
        .flat_map(|(_, b)| b.iter().copied())
        .collect();
    let mut stream = synth_bytes.clone();
    stream.extend_from_slice(&capture);

    // Sanity: both parts decode without a single rejected frame, however the bytes are chunked.
    let samples_per_pass = decode_pass(&stream, 4096);
    assert_eq!(samples_per_pass, decode_pass(&stream, 64));
    let mut check = StreamDecoder::new();
    check.push(&stream, |_| {});
    assert_eq!(check.stats().errors, 0, "stream decodes cleanly");

    println!(
        "mocapd throughput: synthesized take {} bytes ({} samples at {} Hz) + capture {} bytes; setup {:.1} s",
        synth_bytes.len(),
        take.truth.len(),
        opts.rate_hz,
        capture.len(),
        start.elapsed().as_secs_f64()
    );
    bench_decode(&stream, samples_per_pass);

    let samples = decode_samples(&synth_bytes);
    assert_eq!(take.descriptor, exo1::default_layout(), "full suit");
    assert_eq!(take.descriptor.channels.len(), 44);
    bench_solve(&samples, &take.descriptor);
    println!("total {:.1} s", start.elapsed().as_secs_f64());
}
