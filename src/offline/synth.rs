//! The synthesizer: the byte stream a real EXO-1 suit would send if its wearer performed a motion clip.
//!
//! The clip becomes humanoid motion ([`crate::retarget::motion`]), a T-pose hold and a short settle into the clip's first
//! frame are put in front, and every sample is decomposed into the suit's stage angles relative to what the
//! host will reconstruct for the parent bone (so measurement error never accumulates down a chain, as with a
//! real exoskeleton whose encoders sit between its links). Random per-channel zeros, 14-bit quantisation,
//! encoder noise and foot switches derived from the motion follow. The session is the suit's side of a host
//! that opens the port, sends HELLO and START: boot LOG and IDENT, IDENT and CHANNELs, ACK, then SAMPLEs with a
//! STATUS every second. The ground truth (the motion the bytes came from) goes into the take beside them.

use crate::recording::{self, TakeWriter};
use crate::retarget::motion::{self, HumanoidMotion};
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_drivers::exo1::{encode, Ack, Descriptor, Message, Sample, Status, MAX_CHANNELS};
use mocap_solve::humanoid::{self, idx};
use mocap_solve::layout::{descriptor_json, SuitLayout};
use mocap_solve::solver::{body_positions, contact_points, BONES};
use mocap_solve::stages;
use serde_json::json;

/// Most samples one synthesized take holds (73 minutes at 240 Hz): the truth and the byte stream
/// are built in memory, so a clip's length is checked against this before anything is allocated.
pub const MAX_SAMPLES: usize = 1 << 20;
use std::path::Path;

mod long;
pub use long::{write_long_take, LongTake};

mod gloves;
pub use gloves::{
    synthesize_glove, wrist_angles, GloveStream, GloveSynth, HandTimeline, HandTruth, Phase,
};

/// Synthesizer settings.
#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub rate_hz: u16,
    pub seed: u64,
    /// T-pose hold before the motion, seconds.
    pub hold_s: f32,
    /// Settling from the T-pose into the clip's first frame, seconds.
    pub settle_s: f32,
    /// Encoder noise, standard deviation in LSB.
    pub noise_lsb: f32,
    /// Linear sensor noise, LSB.
    pub linear_noise_lsb: f32,
    pub descriptor: Descriptor,
    /// Host receive time of the first byte, ns since UNIX epoch (fixed so takes are reproducible).
    pub host_t0_ns: u64,
    /// Suit clock at START, µs.
    pub suit_t0_us: u32,
    /// Clip seconds to use (None = all).
    pub seconds: Option<f32>,
    /// Data gloves to synthesize beside the suit.
    pub gloves: Option<GloveSynth>,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            rate_hz: 240,
            seed: 1,
            hold_s: 1.5,
            settle_s: 0.5,
            noise_lsb: 0.5,
            linear_noise_lsb: 0.5,
            descriptor: mocap_drivers::exo1::default_layout(),
            host_t0_ns: 1_767_225_600_000_000_000,
            suit_t0_us: 5_000_000,
            seconds: None,
            gloves: None,
        }
    }
}

// The PRNG moved down into the solve crate (glove sensor physics draws from it); this path stays.
pub use mocap_solve::rng::Rng;

/// One truth sample.
#[derive(Debug, Clone, Copy)]
pub struct TruthSample {
    pub seq: u64,
    pub t_us: u64,
    pub rx_ns: u64,
    pub root: Vec3,
    pub local: [Quat; BONES],
}

/// What the synthesizer produced.
pub struct SynthOutput {
    /// Device → host bytes as a host would read them (one chunk per message), with receive times.
    pub chunks: Vec<(u64, Vec<u8>)>,
    pub truth: Vec<TruthSample>,
    pub descriptor: Descriptor,
    pub motion: HumanoidMotion,
    /// The encoder zeros the suit was given.
    pub zeros: Vec<u16>,
    pub lengths: std::collections::BTreeMap<String, f32>,
    /// Sample index where the clip itself starts (after hold and settle).
    pub clip_start: usize,
    pub options: SynthOptions,
    /// The gloves, when asked for.
    pub gloves: Vec<GloveStream>,
}

/// The suit's hinge axes from its descriptor: the first stage of each lower limb (elbow and knee flexion).
pub fn hinges_of(layout: &SuitLayout) -> motion::Hinges {
    let mut h = motion::Hinges::default();
    for b in &layout.bones {
        let a = b.axes[0];
        match b.bone {
            idx::L_LOWER_ARM => h.left_elbow = a,
            idx::R_LOWER_ARM => h.right_elbow = a,
            idx::L_LOWER_LEG => h.left_knee = a,
            idx::R_LOWER_LEG => h.right_knee = a,
            _ => {}
        }
    }
    h
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Synthesizes a suit session from a motion clip.
pub fn synthesize(
    bvh: &crate::formats::bvh::Bvh,
    clip_name: &str,
    opts: &SynthOptions,
) -> anyhow::Result<SynthOutput> {
    let layout = SuitLayout::from_descriptor(&opts.descriptor);
    let motion = motion::from_bvh(bvh, clip_name, hinges_of(&layout))?;
    let mut rng = Rng::new(opts.seed);
    let desc = opts.descriptor.clone();
    let nch = desc.channels.len().min(MAX_CHANNELS);
    let zeros: Vec<u16> = (0..nch)
        .map(|_| (rng.next_u64() % (1 << 14)) as u16)
        .collect();
    let rate = opts.rate_hz.max(1) as f64;
    let dt = 1.0 / rate;
    let clip_len = (motion.frames().saturating_sub(1)) as f64 * motion.frame_time;
    let clip_len = opts
        .seconds
        .map(|s| (s as f64).min(clip_len))
        .unwrap_or(clip_len);
    // With gloves, the arms stay in the T-pose through the hands' calibration poses.
    let tpose_s = (opts.hold_s
        + opts
            .gloves
            .as_ref()
            .map(GloveSynth::calibration_s)
            .unwrap_or(0.0)) as f64;
    let pre = tpose_s + opts.settle_s as f64;
    let samples = ((pre + clip_len) * rate).floor();
    anyhow::ensure!(
        samples < MAX_SAMPLES as f64,
        "the take would hold {samples} samples ({:.0} s at {rate} Hz), more than {MAX_SAMPLES}",
        pre + clip_len
    );
    let total = samples as usize + 1;
    let clip_start = (pre * rate).ceil() as usize;

    // The truth at each sample time.
    let skel = &motion.skeleton;
    let mut first_local = [Quat::IDENTITY; BONES];
    motion.local(0, &mut first_local);
    let mut tpose_pos = [Vec3::ZERO; 25];
    body_positions(skel, &[Quat::IDENTITY; BONES], &mut tpose_pos);
    let pts = contact_points(&motion.proportions);
    let tpose_low = pts
        .iter()
        .map(|(b, p)| tpose_pos[*b].y + p.y)
        .fold(f32::INFINITY, f32::min);
    let tpose_root = Vec3::new(motion.root[0].x, -tpose_low, motion.root[0].z);
    let mut truth = Vec::with_capacity(total);
    let mut la = [Quat::IDENTITY; BONES];
    let mut lb = [Quat::IDENTITY; BONES];
    let t0_us = opts.suit_t0_us as u64;
    // Host receive time of a sample: the suit clock mapped to the host, plus USB latency with jitter.
    let host_of = |t_us: u64, rng: &mut Rng| {
        opts.host_t0_ns
            + 1_000_000_000
            + (t_us - t0_us) * 1000
            + 900_000
            + (rng.uniform() * 300_000.0) as u64
    };
    for k in 0..total {
        let t = k as f64 * dt;
        let mut local = [Quat::IDENTITY; BONES];
        let root;
        if t < tpose_s {
            root = tpose_root;
        } else if t < pre {
            let s = smoothstep(((t - tpose_s) / opts.settle_s.max(1e-3) as f64) as f32);
            for b in 0..BONES {
                local[b] = Quat::IDENTITY.slerp(first_local[b], s);
            }
            root = tpose_root.lerp(motion.root[0], s);
        } else {
            let ft = ((t - pre) / motion.frame_time).max(0.0);
            let f0 = (ft.floor() as usize).min(motion.frames() - 1);
            let f1 = (f0 + 1).min(motion.frames() - 1);
            let s = (ft - f0 as f64).clamp(0.0, 1.0) as f32;
            motion.local(f0, &mut la);
            motion.local(f1, &mut lb);
            for b in 0..BONES {
                local[b] = la[b].slerp(lb[b], s).normalize();
            }
            root = motion.root[f0].lerp(motion.root[f1], s);
        }
        let t_us = t0_us + (t * 1e6).round() as u64;
        let rx_ns = host_of(t_us, &mut rng);
        truth.push(TruthSample {
            seq: k as u64,
            t_us,
            rx_ns,
            root,
            local,
        });
    }

    // Gloves: finger angles into the truth poses, and each glove's own stream on the same clock.
    let mut glove_streams = Vec::new();
    if let Some(gs) = &opts.gloves {
        let timeline = HandTimeline {
            hold_s: opts.hold_s as f64,
            move_s: gs.move_s as f64,
            fist_s: gs.fist_s as f64,
            spread_s: gs.spread_s as f64,
            settle_from: tpose_s,
            clip_from: pre,
        };
        let duration = (total - 1) as f64 * dt;
        let host_at = |t: f64| opts.host_t0_ns + 1_000_000_000 + (t * 1e9) as u64;
        for (hand, clip) in [
            (mocap_drivers::Hand::Left, &gs.left),
            (mocap_drivers::Hand::Right, &gs.right),
        ] {
            let Some(clip) = clip else { continue };
            for (k, ts) in truth.iter_mut().enumerate() {
                timeline
                    .at(clip, k as f64 * dt)
                    .0
                    .write_local(hand, &mut ts.local);
            }
            let bone = match hand {
                mocap_drivers::Hand::Left => idx::L_HAND,
                mocap_drivers::Hand::Right => idx::R_HAND,
            };
            let wrist = |t: f64| truth[((t / dt).round() as usize).min(total - 1)].local[bone];
            glove_streams.push(synthesize_glove(
                gs, hand, clip, &timeline, duration, &host_at, &wrist, &mut rng,
            )?);
        }
    }

    // Foot switches: a contact point that is low and slow, with hysteresis.
    let mut feet_bits = vec![0u8; total];
    let mut world = [Quat::IDENTITY; BONES];
    let mut pos = [Vec3::ZERO; 25];
    let mut prev_pts = [Vec3::ZERO; 4];
    let mut state = [true; 4];
    for (k, ts) in truth.iter().enumerate() {
        skel.world_rotations(&ts.local, &mut world);
        body_positions(skel, &world, &mut pos);
        let mut bits = 0u8;
        for (i, (b, p)) in pts.iter().enumerate() {
            let w = ts.root + pos[*b] + world[*b] * *p;
            let speed = if k == 0 {
                0.0
            } else {
                Vec3::new(w.x - prev_pts[i].x, 0.0, w.z - prev_pts[i].z).length() * rate as f32
            };
            prev_pts[i] = w;
            state[i] = if k < clip_start {
                true
            } else if state[i] {
                w.y < 0.05 && speed < 0.9
            } else {
                w.y < 0.03 && speed < 0.5
            };
            if state[i] {
                bits |= 1 << i;
            }
        }
        feet_bits[k] = bits;
    }

    // Stage angles relative to the reconstructed parents; words with zeros, noise and quantisation.
    let mut chunks: Vec<(u64, Vec<u8>)> = Vec::with_capacity(total + 64);
    let mut buf = [0u8; 2048];
    let mut push =
        |rx: u64, msg: &Message<'_>, chunks: &mut Vec<(u64, Vec<u8>)>| -> anyhow::Result<()> {
            let n = encode(msg, &mut buf).map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
            chunks.push((rx, buf[..n].to_vec()));
            Ok(())
        };
    let boot_ns = opts.host_t0_ns;
    push(boot_ns, &Message::Log("boot ok"), &mut chunks)?;
    push(boot_ns + 50_000, &Message::Ident(desc.ident), &mut chunks)?;
    push(
        boot_ns + 200_000_000,
        &Message::Ident(desc.ident),
        &mut chunks,
    )?;
    for (i, c) in desc.channels.iter().enumerate() {
        push(
            boot_ns + 200_100_000 + i as u64 * 20_000,
            &Message::Channel(*c),
            &mut chunks,
        )?;
    }
    push(
        boot_ns + 999_000_000,
        &Message::Ack(Ack {
            command: 0x02,
            result: 0,
        }),
        &mut chunks,
    )?;
    let full14 = 1u32 << 14;
    let mut prev_angles: Vec<Vec<f32>> = layout
        .bones
        .iter()
        .map(|b| vec![0.0; b.axes.len()])
        .collect();
    let mut angles = [0.0f32; stages::MAX_STAGES];
    let mut rec_world = [Quat::IDENTITY; BONES];
    let mut lengths = std::collections::BTreeMap::new();
    for l in &layout.linear {
        let bone_len = bone_length(skel, l.bone);
        lengths.insert(humanoid::BONES[l.bone].to_string(), bone_len);
    }
    let mut last_status_us = t0_us;
    for (k, ts) in truth.iter().enumerate() {
        skel.world_rotations(&ts.local, &mut world);
        let mut s = Sample {
            seq: (k & 0xFFFF) as u16,
            t_us: (ts.t_us & 0xFFFF_FFFF) as u32,
            n: nch as u8,
            ..Sample::default()
        };
        // Pelvis quaternion, Q14, as the host will see it.
        let h = world[idx::HIPS];
        let h = if h.w < 0.0 { -h } else { h };
        let q14 = |v: f32| (v * 16384.0).round().clamp(-32768.0, 32767.0) as i16;
        let quat = [q14(h.w), q14(h.x), q14(h.y), q14(h.z)];
        s.quat = Some(quat);
        s.feet = Some(feet_bits[k]);
        let hq = Quat::from_xyzw(
            quat[1] as f32,
            quat[2] as f32,
            quat[3] as f32,
            quat[0] as f32,
        )
        .normalize();
        // Reconstructed world rotations, parents first: unmeasured bones keep their parent's rotation.
        let mut rec_local = [Quat::IDENTITY; BONES];
        rec_local[idx::HIPS] = hq;
        let mut next_bone = 0;
        for b in 0..BONES {
            let parent_world = skel
                .parent(b)
                .map(|p| rec_world[p])
                .unwrap_or(Quat::IDENTITY);
            if b != idx::HIPS {
                if let Some(bi) = layout
                    .bones
                    .iter()
                    .skip(next_bone)
                    .position(|x| x.bone == b)
                    .map(|p| p + next_bone)
                {
                    next_bone = bi + 1;
                    let bs = &layout.bones[bi];
                    let target = (parent_world.conjugate() * world[b]).normalize();
                    let d = humanoid::rest_direction(skel, b);
                    let n = bs.axes.len();
                    stages::fit(&bs.axes, d, target, &prev_angles[bi], &mut angles[..n]);
                    prev_angles[bi].copy_from_slice(&angles[..n]);
                    rec_local[b] = stages::compose(&bs.axes, &angles[..n]);
                    for (st, &ch) in bs.channels.iter().enumerate() {
                        let full = (1u32 << bs.bits[st]) as f64;
                        let v = zeros[ch] as f64
                            + angles[st] as f64 / std::f64::consts::TAU * full
                            + rng.gauss() * opts.noise_lsb as f64;
                        s.words[ch] = (v.round().rem_euclid(full) as u32 % full14) as u16;
                    }
                }
            }
            rec_world[b] = (parent_world * rec_local[b]).normalize();
        }
        for l in &layout.linear {
            let full = ((1u32 << l.bits) - 1) as f64;
            let len = lengths[humanoid::BONES[l.bone]] as f64;
            let v = (len - l.range_min as f64) / (l.range_max - l.range_min) as f64 * full
                + rng.gauss() * opts.linear_noise_lsb as f64;
            s.words[l.channel] = v.round().clamp(0.0, full) as u16;
        }
        push(ts.rx_ns, &Message::Sample(s), &mut chunks)?;
        if ts.t_us >= last_status_us + 1_000_000 {
            last_status_us = ts.t_us;
            let st = Status {
                battery_mv: 3900 - (k / 2400) as u16,
                temp_c10: 312,
                dropped: 0,
                rx_errors: 0,
            };
            push(ts.rx_ns + 50_000, &Message::Status(st), &mut chunks)?;
        }
    }
    Ok(SynthOutput {
        chunks,
        truth,
        descriptor: desc,
        motion,
        zeros,
        lengths,
        clip_start,
        options: opts.clone(),
        gloves: glove_streams,
    })
}

/// Length of a bone on a skeleton: the offset of its primary child.
pub fn bone_length(s: &mocap_solve::skeleton::Skeleton, bone: usize) -> f32 {
    s.joints()[bone].tail.length()
}

/// Writes a synthesized session as a take: raw bytes, descriptor, ground truth and how it was made.
pub fn write_take(out: &SynthOutput, path: &Path, command: &str) -> anyhow::Result<()> {
    let mut w = TakeWriter::create_output(path)?;
    let dev = w.add_device("exo", "exo1", "synth")?;
    let t0 = out.chunks.first().map(|c| c.0).unwrap_or(0);
    w.write_json(
        recording::TOPIC_META,
        t0,
        &json!({
            "kind": "synth",
            "command": command,
            "clip": out.motion.name,
            "seed": out.options.seed,
            "rate_hz": out.options.rate_hz,
            "hold_s": out.options.hold_s,
            "settle_s": out.options.settle_s,
            "noise_lsb": out.options.noise_lsb,
            "clip_start_seq": out.clip_start,
            "zeros": out.zeros,
            "lengths_m": out.lengths,
            "unit_scale": out.motion.unit_scale,
            "up_axis": out.motion.up_axis,
            "mapped": humanoid::BONES.iter().zip(out.motion.mapped).filter(|(_, m)| *m).map(|(b, _)| *b).collect::<Vec<_>>(),
            "truth_skeleton": crate::skeleton_json(&out.motion.skeleton),
            "truth_proportions": out.motion.proportions,
            // What an operator would enter for this performer (the suit measures the limbs itself).
            "performer": out.motion.proportions,
            "clip_start_s": out.clip_start as f64 / out.options.rate_hz.max(1) as f64,
            "gloves": out.gloves.iter().map(|g| json!({
                "device": g.device,
                "model": g.model.as_str(),
                "hand": g.hand.as_str(),
                "clip": g.clip,
                "rate_hz": g.rate_hz,
                "full_scale": g.full_scale,
                "serial": g.serial,
                "sensor_open": g.physics.open,
                "sensor_gain_counts_per_rad": g.physics.gain,
                "sensor_curvature": g.physics.curvature,
                "sensor_crosstalk": g.physics.crosstalk,
                "noise_counts": g.physics.noise,
            })).collect::<Vec<_>>(),
        }),
    )?;
    w.write_descriptor(&dev, t0, &descriptor_json(&out.descriptor))?;
    let mut glove_devs = Vec::new();
    for g in &out.gloves {
        let d = w.add_device(&g.device, g.model.as_str(), "synth")?;
        w.write_descriptor(&d, t0, &glove_descriptor_json(g))?;
        glove_devs.push(d);
    }
    // Every glove read and hand truth, merged by time with the suit's so a streaming reader sees them in order.
    let mut glove_events: Vec<(u64, usize, usize, bool)> = Vec::new();
    for (gi, g) in out.gloves.iter().enumerate() {
        glove_events.extend(
            g.chunks
                .iter()
                .enumerate()
                .map(|(i, c)| (c.0, gi, i, false)),
        );
        glove_events.extend(
            g.truth
                .iter()
                .enumerate()
                .map(|(i, t)| (t.rx_ns, gi, i, true)),
        );
    }
    glove_events.sort_by_key(|e| (e.0, e.3));
    let mut gi_next = 0;
    let write_glove = |w: &mut TakeWriter, e: &(u64, usize, usize, bool)| -> anyhow::Result<()> {
        let g = &out.gloves[e.1];
        if e.3 {
            let t = &g.truth[e.2];
            w.write_json(
                recording::TOPIC_HAND_TRUTH,
                t.rx_ns,
                &json!({"hand": g.hand.as_str(), "device": g.device, "seq": t.seq, "phase": t.phase.as_str(), "angles": t.angles}),
            )
        } else {
            w.write_raw(&glove_devs[e.1], e.0, &g.chunks[e.2].1)
        }
    };
    let mut ti = 0;
    let write_truth = |w: &mut TakeWriter, t: &TruthSample| {
        w.write_pose(
            recording::TOPIC_POSE_TRUTH,
            t.rx_ns,
            t.seq,
            t.t_us,
            0,
            t.root,
            &t.local,
        )
    };
    for (rx, bytes) in &out.chunks {
        // Interleave truth poses by time so a streaming reader sees them in order.
        while ti < out.truth.len() && out.truth[ti].rx_ns <= *rx {
            write_truth(&mut w, &out.truth[ti])?;
            ti += 1;
        }
        while gi_next < glove_events.len() && glove_events[gi_next].0 <= *rx {
            write_glove(&mut w, &glove_events[gi_next])?;
            gi_next += 1;
        }
        w.write_raw(&dev, *rx, bytes)?;
    }
    for t in &out.truth[ti..] {
        write_truth(&mut w, t)?;
    }
    for e in &glove_events[gi_next..] {
        write_glove(&mut w, e)?;
    }
    w.finish()
        .with_context(|| format!("finishing {}", path.display()))?;
    Ok(())
}

/// A synthesized glove's descriptor: what the driver would learn from the device or the operator.
pub fn glove_descriptor_json(g: &GloveStream) -> serde_json::Value {
    json!({
        "model": g.model.as_str(),
        "hand": g.hand.as_str(),
        "serial": g.serial,
        "full_scale": g.full_scale,
        "rate_hz": g.rate_hz,
        "sensors": g.model.sensor_names(),
    })
}
