//! Synth → replay → eval on every clip in tests/data/motion: the solver's accuracy against the motion each
//! stream came from (the acceptance figures).

use mocap_drivers::ReplayChunk;
use mocap_solve::layout::SuitLayout;
use mocap_solve::pipeline::replay_chunks;
use mocap_solve::solver::{SolverConfig, BONES};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::eval::{evaluate, EvalReport};
use mocapd::offline::synth::{synthesize, SynthOptions};
use mocapd::recording::PoseRecord;

use crate::support::six_channel;

const MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");

fn load(clip: &str) -> Bvh {
    Bvh::from_path(std::path::Path::new(&format!("{MOTION}/{clip}.bvh"))).expect("clip")
}

fn run(clip: &str, bvh: &Bvh) -> EvalReport {
    let s = synthesize(bvh, clip, &SynthOptions::default()).expect("synth");
    let chunks = s
        .chunks
        .iter()
        .map(|(t, b)| ReplayChunk {
            rx_time_ns: *t,
            data: b.clone(),
        })
        .collect();
    let cfg = SolverConfig {
        proportions: Some(s.motion.proportions),
        ..SolverConfig::default()
    };
    let r = replay_chunks(chunks, cfg, |_, _| {}).expect("replay");
    assert_eq!(r.driver.decode.errors, 0);
    assert_eq!(
        r.poses.len(),
        s.truth.len(),
        "{clip}: a pose for every sample"
    );
    let truth: Vec<PoseRecord> = s
        .truth
        .iter()
        .map(|t| PoseRecord {
            seq: t.seq,
            t_us: t.t_us,
            flags: 0,
            root: t.root,
            rotations: t.local.to_vec(),
        })
        .collect();
    let solved: Vec<(u64, glam::Vec3, [glam::Quat; BONES])> =
        r.poses.iter().map(|p| (p.seq, p.root, p.local)).collect();
    evaluate(
        &solved,
        &truth,
        &SuitLayout::from_descriptor(&s.descriptor),
        s.clip_start as u64,
    )
}

fn check(clip: &str, walk: bool) {
    check_bvh(clip, &load(clip), walk);
}

/// A CMU clip rewritten with six channels per joint (positions in every frame), in centimetres, tab-separated,
/// every `step`-th frame (`support/six_channel.rs`): the convention of the Bandai Namco clips these tests used to
/// read, which are non-commercial and not in the repository.
fn check_six_channel(cmu: &str, step: usize, walk: bool) {
    let (text, _) = six_channel::bandai_style(&load(cmu), six_channel::CMU_TO_CM, step);
    let bvh = Bvh::parse(&text).expect("six-channel clip");
    assert!(bvh.joints.iter().all(|j| j.channels.len() == 6));
    check_bvh(&format!("{cmu} six-channel cm 1/{step}"), &bvh, walk);
}

fn check_bvh(clip: &str, bvh: &Bvh, walk: bool) {
    let r = run(clip, bvh);
    eprintln!("{clip}\n{}", r.to_text());
    assert!(r.samples > 200, "{clip}: {} samples evaluated", r.samples);
    for b in &r.bones {
        let e = b.error_deg;
        if [
            "Spine",
            "Neck",
            "LeftUpperArm",
            "RightUpperArm",
            "LeftUpperLeg",
            "RightUpperLeg",
        ]
        .contains(&b.bone.as_str())
        {
            assert_eq!(b.stages, 3, "{clip}: {} is a 3-stage bone", b.bone);
            assert!(
                e.mean <= 0.5 && e.p95 <= 1.5,
                "{clip}: {} mean {:.3}° p95 {:.3}°",
                b.bone,
                e.mean,
                e.p95
            );
        }
        if b.stages > 0 && b.stages < 3 {
            let f = b
                .floor_deg
                .expect("floor for bones with fewer than 3 stages");
            assert!(
                e.mean <= f.mean + 0.3,
                "{clip}: {} mean {:.3}° vs floor {:.3}°",
                b.bone,
                e.mean,
                f.mean
            );
            assert!(
                e.mean >= f.mean - 0.3,
                "{clip}: {} beats its floor ({:.3}° vs {:.3}°): the floor is wrong",
                b.bone,
                e.mean,
                f.mean
            );
        }
    }
    if walk {
        let root = &r.root;
        assert!(
            root.distance_m > 3.0,
            "{clip}: walks {:.2} m",
            root.distance_m
        );
        assert!(
            root.rms_pct_of_distance <= 5.0 && root.max_pct_of_distance <= 5.0,
            "{clip}: root rms {:.2}% max {:.2}% of {:.2} m",
            root.rms_pct_of_distance,
            root.max_pct_of_distance,
            root.distance_m
        );
    }
}

#[test]
fn cmu_walk() {
    check("cmu_max_131_01_mj_walk", true);
}

#[test]
fn cmu_hop() {
    check("cmu_max_131_03_mj_hop", false);
}

#[test]
fn cmu_jumping_jacks() {
    check("cmu_max_jumping_jacks", false);
}

#[test]
fn animdraw_wave_hello() {
    check("animdraw_fair1_wave_hello", false);
}

#[test]
fn animdraw_zombie_walk() {
    check("animdraw_fair1_zombie", true);
}

#[test]
fn six_channel_cm_walk() {
    check_six_channel("cmu_max_131_01_mj_walk", 1, true);
}

#[test]
fn six_channel_cm_walk_at_30_fps() {
    check_six_channel("cmu_max_131_01_mj_walk", 4, true);
}

#[test]
fn six_channel_cm_hop_at_30_fps() {
    check_six_channel("cmu_max_131_03_mj_hop", 4, false);
}
