//! Gloves end to end: synth (a body clip plus Leap Motion hand clips through each glove model) → take → replay through the glove drivers → per-finger accuracy against the angles the streams came from.
//!
//! The acceptance figures of the gloves issue: on every Leap clip, for the joints each glove model measures,
//! finger flexion error mean ≤ 3° and p95 ≤ 8° after the take calibrated itself from its opening poses.

use mocap_drivers::{GloveModel, Hand};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::eval::{evaluate_hands, hand_text, HandReport};
use mocapd::offline::resolve;
use mocapd::offline::synth::{synthesize, write_take, GloveSynth, SynthOptions};
use mocapd::recording::Take;
use std::path::{Path, PathBuf};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
const CLIPS: [&str; 3] = [
    "leap_grab.json",
    "leap_HandSplay-110fps.json",
    "leap_pinch-57fps.json",
];

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hands");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    let _ = std::fs::remove_file(&p);
    p
}

/// Synthesizes a take with `clip` on both hands through `model`, writes and reopens it, re-solves it.
fn run(model: GloveModel, clip: &str, seed: u64) -> Vec<HandReport> {
    let bvh = Bvh::from_path(Path::new(&format!("{DATA}/cmu_max_131_01_mj_walk.bvh"))).unwrap();
    let hand = mocapd::formats::leap::load(Path::new(&format!("{DATA}/hand/{clip}"))).unwrap();
    let mut gs = GloveSynth::new(model);
    gs.left = Some(hand.clone());
    gs.right = Some(hand.clone());
    let opts = SynthOptions {
        seed,
        // Long enough for the hand clip to play forward and back once.
        seconds: Some((2.0 * hand.duration() as f32).min(7.0)),
        gloves: Some(gs),
        ..SynthOptions::default()
    };
    let s = synthesize(&bvh, "walk", &opts).unwrap();
    assert_eq!(s.gloves.len(), 2);
    let path = tmp(&format!("{model}-{clip}.mcap"));
    write_take(&s, &path, "test").unwrap();
    let take = Take::open(&path).unwrap();
    assert_eq!(take.devices.len(), 3, "suit and two gloves");
    let r = resolve(&take, None).unwrap();
    assert_eq!(r.gloves.len(), 2);
    for g in &r.gloves {
        assert_eq!(
            g.garbage, 0,
            "{model} {clip}: the synthesized stream decodes cleanly"
        );
        assert_eq!(
            g.samples as usize,
            s.gloves
                .iter()
                .find(|x| x.device == g.device.device)
                .unwrap()
                .truth
                .len()
        );
        let c = g
            .calibration
            .as_ref()
            .expect("calibrated from the opening poses");
        assert_eq!(c.source, "opening poses");
        assert!(c.fist.is_some(), "{model} {clip}: found the fist");
    }
    // The glove calibrations travel with the body's.
    let cal = r.calibration.as_ref().unwrap();
    assert_eq!(cal.gloves.len(), 2);
    // Fingers joined to the body pose: after the opening, a finger bone of the solved pose is not at rest.
    let moved = r.poses.iter().rev().take(200).any(|p| {
        p.local[mocap_solve::hand::finger_bone(Hand::Left, 1, 1)]
            .angle_between(glam::Quat::IDENTITY)
            > 0.05
    });
    assert!(
        moved,
        "{model} {clip}: the left index finger moves in the solved poses"
    );
    evaluate_hands(&take.hand_truth, &r.gloves)
}

#[test]
fn every_glove_model_on_every_leap_clip_meets_the_flexion_target() {
    let mut table = String::new();
    let mut failures = Vec::new();
    for (mi, model) in GloveModel::ALL.into_iter().enumerate() {
        for (ci, clip) in CLIPS.iter().enumerate() {
            for h in run(model, clip, 11 + (mi * 7 + ci) as u64) {
                let f = h.measured_flexion_deg;
                table += &format!(
                    "{model:<13} {clip:<28} {:<6} samples {:>4}  flexion mean {:>5.2}° p95 {:>5.2}° max {:>5.2}°\n",
                    h.hand, h.samples, f.mean, f.p95, f.max
                );
                assert!(
                    h.samples > 100,
                    "{model} {clip} {}: {} clip samples",
                    h.hand,
                    h.samples
                );
                if f.mean > 3.0 || f.p95 > 8.0 {
                    failures.push(hand_text(&h));
                }
                for fr in &h.fingers {
                    if fr.measured_flexion_deg.mean > 3.0 || fr.measured_flexion_deg.p95 > 8.0 {
                        failures.push(format!(
                            "{model} {clip} {} {}: {:?}",
                            h.hand, fr.finger, fr.measured_flexion_deg
                        ));
                    }
                }
            }
        }
    }
    eprintln!("{table}");
    assert!(
        failures.is_empty(),
        "over the target:\n{}",
        failures.join("\n")
    );
}

#[test]
fn a_stored_glove_calibration_replays_the_same_as_the_opening() {
    let bvh = Bvh::from_path(Path::new(&format!("{DATA}/cmu_max_131_01_mj_walk.bvh"))).unwrap();
    let hand =
        mocapd::formats::leap::load(Path::new(&format!("{DATA}/hand/leap_grab.json"))).unwrap();
    let mut gs = GloveSynth::new(GloveModel::CyberGlove22);
    gs.right = Some(hand);
    let opts = SynthOptions {
        seconds: Some(3.0),
        gloves: Some(gs),
        ..SynthOptions::default()
    };
    let s = synthesize(&bvh, "walk", &opts).unwrap();
    let path = tmp("stored.mcap");
    write_take(&s, &path, "test").unwrap();
    let take = Take::open(&path).unwrap();
    let first = resolve(&take, None).unwrap();
    let cal = first.calibration.clone().unwrap();
    // Through JSON, as `--calibration FILE` reads it.
    let cal = mocap_solve::solver::Calibration::from_json(&cal.to_json()).unwrap();
    assert_eq!(cal.gloves.len(), 1);
    let second = resolve(&take, Some(cal)).unwrap();
    let g1 = &first.gloves[0];
    let g2 = &second.gloves[0];
    assert_eq!(g2.calibration.as_ref().unwrap().source, "stored");
    // With a stored calibration every sample is solved (none wait for the opening); the shared ones agree.
    assert_eq!(g2.solved.len() as u64, g2.samples);
    let by_seq: std::collections::HashMap<u64, _> =
        g2.solved.iter().map(|h| (h.seq, h.angles)).collect();
    for h in &g1.solved {
        let b = by_seq[&h.seq];
        for f in 0..5 {
            for k in 0..3 {
                assert!((h.angles.flex[f][k] - b.flex[f][k]).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn an_inverted_sensor_and_a_take_without_spread_still_calibrate() {
    use mocap_solve::gloves::{solve, GloveCalibration, SensorPhysics};
    use mocap_solve::hand::HandAngles;
    let mut rng = mocapd::offline::synth::Rng::new(5);
    let model = GloveModel::FiveDt14;
    let mut ph = SensorPhysics::random(model, 4095, &mut rng);
    // Invert every sensor: open reads high, the fist low.
    for (o, g) in ph.open.iter_mut().zip(ph.gain.iter_mut()) {
        *g = -g.abs();
        *o = 3500.0;
    }
    let mut raw = [0u16; 24];
    let mut mean_of = |a: &HandAngles| -> Vec<f32> {
        let mut acc = vec![0.0f32; 14];
        for _ in 0..50 {
            ph.raw(model, a, &mut rng, &mut raw[..14]);
            for i in 0..14 {
                acc[i] += raw[i] as f32 / 50.0;
            }
        }
        acc
    };
    let open = mean_of(&HandAngles::flat());
    let fist = mean_of(&HandAngles::fist());
    let cal = GloveCalibration::from_poses(model, Hand::Right, 4095, &open, Some(&fist), None);
    assert!(cal
        .gain
        .iter()
        .zip(&cal.gain_source)
        .all(|(g, s)| s != "fist" || *g < 0.0));
    assert!(cal.warnings.iter().any(|w| w.contains("nominal")) || cal.spread.is_none());
    let half = HandAngles::flat().lerp(&HandAngles::fist(), 0.5);
    ph.raw(model, &half, &mut rng, &mut raw[..14]);
    let mut out = HandAngles::default();
    solve(model, &cal, &raw[..14], &mut out);
    for f in 1..5 {
        for k in 0..2 {
            let e = (out.flex[f][k] - half.flex[f][k]).to_degrees().abs();
            assert!(e < 4.0, "finger {f} joint {k}: {e}°");
        }
    }
}
