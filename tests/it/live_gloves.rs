//! Live gloves without hardware: `mocapd demo` with two virtual CyberGloves on pseudo-terminals, and the guided `calibrate` walking virtual gloves (CyberGlove and OpenGloves emulators) through the poses.
//!
//! Real-time tests: they assert on content, with generous timeouts, never on timing.

use crate::support::glove::GloveRig;
use crate::support::{temp_dir, Rng};
use mocap_drivers::{GloveModel, Hand};
use mocap_solve::gloves::{solve, GloveCalibration, SensorPhysics};
use mocap_solve::hand::{finger_bone, HandAngles};
use mocapd::capture::{self, GloveSpec, Opener};
use mocapd::recording::Take;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[test]
fn demo_captures_two_gloves_that_calibrate_and_move_the_fingers() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("gloves", "demo");
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join(capture::DEMO_TAKE);
    assert!(
        bundled.is_file(),
        "the bundled demo recording {} is missing",
        bundled.display()
    );
    let record = dir.join("d.mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "9", "--record"])
        .arg(&record)
        .current_dir(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed: {stderr}");
    for hand in ["left", "right"] {
        assert!(
            stderr.contains(&format!("cyberglove22 {hand}: calibrated")),
            "the {hand} glove never calibrated:\n{stderr}"
        );
    }
    let take = Take::open(&record).unwrap();
    assert_eq!(take.devices.len(), 3, "suit and two gloves");
    for name in ["glove-left", "glove-right"] {
        let d = take.devices.iter().find(|d| d.name == name).expect(name);
        assert_eq!(d.driver, "cyberglove22");
        assert!(d.raw.len() > 300, "{name}: {} reads", d.raw.len());
        let desc = d.descriptors.last().expect("a descriptor");
        assert_eq!(desc["hand"], name.trim_start_matches("glove-"));
        assert_eq!(desc["full_scale"], 254);
    }
    let cal = take.calibration.as_ref().expect("/calibration");
    assert_eq!(cal["gloves"].as_array().map(Vec::len), Some(2), "{cal}");
    // The live poses carry the hands: after the gloves calibrated, the fingers bend.
    let bends = |h: Hand| {
        take.solved
            .iter()
            .map(|p| p.rotations[finger_bone(h, 1, 0)].angle_between(glam::Quat::IDENTITY))
            .fold(0.0f32, f32::max)
    };
    assert!(
        bends(Hand::Left) > 0.5,
        "left index never bends: {}",
        bends(Hand::Left)
    );
    assert!(
        bends(Hand::Right) > 0.2,
        "right index never bends: {}",
        bends(Hand::Right)
    );
    // The take replays with its gloves: the same drivers, over the replay transport, calibrate again.
    let r = mocapd::offline::resolve(&take, None).unwrap();
    assert_eq!(r.gloves.len(), 2);
    assert!(r
        .gloves
        .iter()
        .all(|g| g.calibration.is_some() && g.garbage == 0));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A virtual glove that holds each pose of `script` for its duration (seconds), then the last one.
fn scripted_glove(
    model: GloveModel,
    script: Vec<(HandAngles, f64)>,
    seed: u64,
    stop: Arc<AtomicBool>,
) -> (
    SensorPhysics,
    GloveSpec,
    Opener,
    std::thread::JoinHandle<()>,
) {
    let rig = GloveRig::new(model).at(100.0);
    let mut rng = Rng::new(seed);
    let physics = SensorPhysics::random(model, rig.full_scale, &mut rng);
    let ph = physics.clone();
    let start = Instant::now();
    let pose_now = move || {
        let t = start.elapsed().as_secs_f64();
        let mut acc = 0.0;
        for (a, d) in &script {
            acc += d;
            if t < acc {
                return *a;
            }
        }
        script.last().unwrap().0
    };
    let source = move |out: &mut [u16]| {
        ph.raw(model, &pose_now(), &mut rng, out);
        true
    };
    let (spec, opener, thread) = rig.on_pty(source, stop);
    (physics, spec, opener, thread)
}

#[test]
fn guided_calibration_walks_two_gloves_through_open_fist_and_spread() {
    static STOP: AtomicBool = AtomicBool::new(false);
    let emu_stop = Arc::new(AtomicBool::new(false));
    let (flat, fist, spread) = (HandAngles::flat(), HandAngles::fist(), HandAngles::spread());
    // The performer takes a while to settle into each pose, then holds it; the glove moves in between.
    let script = vec![
        (flat.lerp(&fist, 0.3), 0.6),
        (flat, 2.5),
        (flat.lerp(&fist, 0.5), 0.5),
        (fist, 2.5),
        (fist.lerp(&spread, 0.5), 0.5),
        (spread, 60.0),
    ];
    let mut specs = Vec::new();
    let mut openers = Vec::new();
    let mut physics = Vec::new();
    let mut threads = Vec::new();
    for (i, model) in [GloveModel::CyberGlove22, GloveModel::OpenGloves]
        .into_iter()
        .enumerate()
    {
        let (ph, spec, op, th) =
            scripted_glove(model, script.clone(), 40 + i as u64, emu_stop.clone());
        physics.push(ph);
        specs.push(spec);
        openers.push(op);
        threads.push(th);
    }
    let hands = capture::glove_hands(&specs).unwrap();
    assert_eq!(hands, vec![Hand::Left, Hand::Right]);
    let mut said = Vec::new();
    let cals = capture::calibrate(
        &specs,
        &hands,
        openers,
        Duration::from_secs(30),
        &STOP,
        &mut |s| said.push(s.to_string()),
    );
    emu_stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    let cals = cals.unwrap_or_else(|e| panic!("{e:#}\n{}", said.join("\n")));
    assert!(said.iter().any(|s| s.contains("fists")), "{said:?}");
    assert_eq!(cals.len(), 2);
    for ((c, ph), spec) in cals.iter().zip(&physics).zip(&specs) {
        assert_eq!(c.source, "guided");
        assert!(
            c.fist.is_some() && c.spread.is_some(),
            "{}: {:?}",
            c.model,
            c.warnings
        );
        // Every gain a pose determined within 5 % of the glove's response between the poses, signs included
        // (inverted sensors).
        // (The middle finger's splay does not move between the poses: its gain stays nominal.)
        let measured = c.gain_source.iter().filter(|s| *s != "nominal").count();
        assert!(
            measured >= spec.model.sensors() / 2,
            "{}: {:?}",
            c.model,
            c.gain_source
        );
        // The glove's own response between the poses, noise-free (curvature and crosstalk included).
        let mut quiet = ph.clone();
        quiet.noise = 0.0;
        let mut qrng = mocapd::offline::synth::Rng::new(1);
        let nq = spec.model.sensors();
        let mut read = |a: &HandAngles| {
            let mut r = [0u16; 24];
            quiet.raw(spec.model, a, &mut qrng, &mut r[..nq]);
            r
        };
        let (r_flat, r_fist, r_spread) = (read(&flat), read(&fist), read(&spread));
        for (i, q) in mocap_solve::gloves::quantities(spec.model)
            .iter()
            .enumerate()
        {
            let (pose, r_pose) = match c.gain_source[i].as_str() {
                "fist" => (&fist, &r_fist),
                "spread" => (&spread, &r_spread),
                _ => continue,
            };
            let want = (r_pose[i] as f32 - r_flat[i] as f32) / (q.measure(pose) - q.measure(&flat));
            let rel = (c.gain[i] - want).abs() / want.abs();
            assert!(
                rel < 0.05,
                "{} {}: gain {} vs {want} (true {})",
                c.model,
                q.label(),
                c.gain[i],
                ph.gain[i]
            );
            assert_eq!(
                c.gain[i].signum(),
                ph.gain[i].signum(),
                "{} {}: inversion",
                c.model,
                q.label()
            );
        }
        // And the calibration reads a half-closed hand back to within a few degrees.
        let mut rng = mocapd::offline::synth::Rng::new(9);
        let half = flat.lerp(&fist, 0.5);
        let mut raw = [0u16; 24];
        let n = spec.model.sensors();
        ph.raw(spec.model, &half, &mut rng, &mut raw[..n]);
        let mut out = HandAngles::default();
        solve(spec.model, c, &raw[..n], &mut out);
        for q in mocap_solve::gloves::quantities(spec.model)
            .iter()
            .filter(|q| q.is_flexion())
        {
            let e = (q.measure(&out) - q.measure(&half)).to_degrees().abs();
            assert!(e < 5.0, "{} {}: {e}°", c.model, q.label());
        }
    }
    // The file `--calibration` reads.
    let dir = temp_dir("gloves", "cal");
    let path = dir.join("gloves.json");
    capture::write_glove_calibration(&cals, &path).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let back: Vec<GloveCalibration> = serde_json::from_value(v["gloves"].clone()).unwrap();
    assert_eq!(back, cals);
    let _ = std::fs::remove_dir_all(&dir);
}
