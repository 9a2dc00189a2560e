//! Retarget quality, the acceptance of issue 4: the walks (the bundled take replayed, the CMU walk, and the CMU
//! walk rewritten with six channels per joint in centimetres at 120 and at 30 fps, `support/six_channel.rs`, as
//! clips) onto RiggedFigure, CesiumMan and the Quaternius Soldier keep planted feet still
//! (mean skate ≤ 5 mm/s) with no joint-limit violations; the Fox maps what maps and does not crash. The
//! figures, the performer's beside the character's, are printed (`--nocapture`) for the closing note. The
//! meter itself is checked on motions whose skate and violations are known, and the transfer without IK is
//! shown to fail the same gates.

use glam::{Quat, Vec3};
use mocap_solve::skeleton::Skeleton;
use mocapd::formats::bvh::Bvh;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::BoneMap;
use mocapd::retarget::{
    CharacterIk, CharacterPose, IkStage, QualityMeter, QualityReport, Retargeter,
};
use std::path::Path;
use std::sync::OnceLock;

use crate::support::six_channel;

const CHARACTERS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/characters");
const MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
const HUMANOIDS: [&str; 3] = [
    "RiggedFigure.glb",
    "CesiumMan.glb",
    "quaternius_modular_women_Soldier.glb",
];

/// A walk: the performer skeleton, frames (root, local rotations), foot switches if the suit sent them.
struct Walk {
    name: String,
    skeleton: Skeleton,
    frames: Vec<(Vec3, [Quat; 55])>,
    feet: Option<Vec<u8>>,
    dt: f32,
}

fn clip(file: &str) -> Walk {
    let bvh = Bvh::from_path(Path::new(&format!("{MOTION}/{file}"))).expect("clip");
    clip_of(file, &bvh)
}

/// A CMU clip rewritten with six channels per joint, in centimetres, every `step`-th frame.
fn six_channel_clip(file: &str, step: usize) -> Walk {
    let cmu = Bvh::from_path(Path::new(&format!("{MOTION}/{file}"))).expect("clip");
    let (text, _) = six_channel::bandai_style(&cmu, six_channel::CMU_TO_CM, step);
    let name = format!("{file} (six channels per joint, cm, every {step}. frame)");
    clip_of(&name, &Bvh::parse(&text).expect("six-channel clip"))
}

fn clip_of(file: &str, bvh: &Bvh) -> Walk {
    let m =
        mocapd::retarget::motion::from_bvh(bvh, file, mocapd::retarget::motion::Hinges::default())
            .expect("motion");
    let frames = (0..m.frames())
        .map(|f| {
            let mut l = [Quat::IDENTITY; 55];
            m.local(f, &mut l);
            (m.root[f], l)
        })
        .collect();
    Walk {
        name: file.to_string(),
        skeleton: m.skeleton.clone(),
        frames,
        feet: None,
        dt: m.frame_time as f32,
    }
}

/// The bundled take re-solved from its bytes, on the suit clock's uniform timeline, with its foot switches.
fn replayed() -> Walk {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/exo1-walk.mcap");
    let take = mocapd::recording::Take::open(&path).expect("take");
    let r = mocapd::offline::resolve(&take, None).expect("replay");
    let rate = 240.0;
    let uniform = mocapd::offline::take_frames(&r, rate).expect("timeline");
    let feet = mocapd::offline::feet_of(&uniform).expect("the take has foot switches");
    assert!(feet.iter().any(|&b| b != 0), "the take has foot switches");
    let frames = uniform.iter().map(|f| (f.root, f.local)).collect();
    Walk {
        name: "exo1-walk.mcap (replayed)".into(),
        skeleton: r.skeleton.expect("skeleton"),
        frames,
        feet: Some(feet),
        dt: (1.0 / rate) as f32,
    }
}

fn walks() -> &'static [Walk] {
    static W: OnceLock<Vec<Walk>> = OnceLock::new();
    W.get_or_init(|| {
        vec![
            replayed(),
            clip("cmu_max_131_01_mj_walk.bvh"),
            six_channel_clip("cmu_max_131_01_mj_walk.bvh", 1),
            six_channel_clip("cmu_max_131_01_mj_walk.bvh", 4),
        ]
    })
}

fn character(file: &str) -> Character {
    Character::load(&Path::new(CHARACTERS).join(file)).unwrap_or_else(|e| panic!("{file}: {e:#}"))
}

/// Retargets a walk onto a character (through the IK stage or not) and measures it.
fn measure(w: &Walk, c: &Character, ik: bool) -> (QualityReport, Vec<CharacterPose>) {
    let map = BoneMap::new(c, None).expect("map");
    let mut r = Retargeter::new(&w.skeleton, c, &map).expect("retargeter");
    let mut stage = CharacterIk::new(&r);
    let mut meter = QualityMeter::new(&r, w.frames.len());
    let mut poses = Vec::with_capacity(w.frames.len());
    let frames = w
        .frames
        .iter()
        .enumerate()
        .map(|(f, (root, local))| (*root, *local, w.feet.as_ref().map(|b| b[f])));
    let s: Option<&mut dyn IkStage> = if ik { Some(&mut stage) } else { None };
    mocapd::retarget::retarget_clip(&mut r, frames, w.dt, s, Some(&mut meter), |p| poses.push(p));
    (meter.report(ik.then(|| stage.stats())), poses)
}

#[test]
fn walks_onto_humanoids_keep_planted_feet_still_within_the_joint_limits() {
    let mut summary = Vec::new();
    for w in walks() {
        for file in HUMANOIDS {
            let c = character(file);
            let (q, poses) = measure(w, &c, true);
            eprintln!("== {} onto {file}\n{}", w.name, q.to_text());
            let ours = &q.character_quality;
            let planted: usize = q.planted_frames.iter().sum();
            let contact: usize = q.contact_frames.iter().sum();
            // Planting has to happen for the gate to mean anything.
            assert!(
                planted as f32 >= 0.4 * contact as f32 && contact as f32 >= 0.3 * q.frames as f32,
                "{} onto {file}: {planted} planted of {contact} contact frames",
                w.name
            );
            assert!(
                ours.foot_skate_mm_s.mean <= 5.0,
                "{} onto {file}: mean foot skate {:.2} mm/s",
                w.name,
                ours.foot_skate_mm_s.mean
            );
            assert_eq!(
                ours.limit_violations, 0,
                "{} onto {file}: {} joint-frames outside the limits (worst {:.2}° {:?})",
                w.name, ours.limit_violations, ours.worst_violation_deg, ours.worst_violation_joint
            );
            assert!(ours.joint_frames_checked >= 13 * q.frames);
            // The planted points sit on their anchors and the hands reach (relative to the limbs).
            assert!(
                ours.foot_error_rel.p95 < 0.01,
                "{}: {:?}",
                w.name,
                ours.foot_error_rel
            );
            let hands = ours.hand_error_rel.expect("hands");
            assert!(hands.mean < 0.01, "{} onto {file}: hands {hands:?}", w.name);
            assert!(poses
                .iter()
                .all(|p| p.local.iter().all(|q| q.is_finite()) && p.translation.is_finite()));
            summary.push(format!(
                "{:<28} {:<38} skate planted mean/p95/max {:.2}/{:.2}/{:.1} mm/s (performer {:.1}/{:.1}/{:.1}); height {:.2} mm (performer {:.1}); feet {:.5}, hands {:.5} of limb; violations {} (performer {} of {})",
                w.name,
                file,
                ours.foot_skate_mm_s.mean,
                ours.foot_skate_mm_s.p95,
                ours.foot_skate_mm_s.max,
                q.source.foot_skate_mm_s.mean,
                q.source.foot_skate_mm_s.p95,
                q.source.foot_skate_mm_s.max,
                ours.contact_height_mm.mean,
                q.source.contact_height_mm.mean,
                ours.foot_error_rel.mean,
                hands.mean,
                ours.limit_violations,
                q.source.limit_violations,
                q.source.joint_frames_checked
            ));
        }
    }
    eprintln!("{}", summary.join("\n"));
}

#[test]
fn the_transfer_alone_fails_the_same_gates() {
    // Without the IK stage the same metrics see the feet slide and the source's violations come through:
    // the gates above are met by the IK, not by the meter.
    let w = &walks()[0];
    for file in HUMANOIDS {
        let (q, _) = measure(w, &character(file), false);
        let ours = &q.character_quality;
        eprintln!(
            "{file} without IK: skate planted {:.1} mm/s, {} violations",
            ours.foot_skate_mm_s.mean, ours.limit_violations
        );
        assert!(
            ours.foot_skate_mm_s.mean > 5.0,
            "{file}: {:?}",
            ours.foot_skate_mm_s
        );
        assert!(ours.limit_violations > 0, "{file}");
    }
}

#[test]
fn fox_maps_what_maps_reports_the_rest_and_retargets_through_ik() {
    let c = character("Fox.glb");
    let report = BoneMap::new(&c, None).unwrap().report(&c);
    assert!(!report.unmapped_joints.is_empty() && !report.unfilled_bones.is_empty());
    for w in &walks()[..2] {
        let (q, poses) = measure(w, &c, true);
        eprintln!(
            "== {} onto Fox.glb\n{}{}",
            w.name,
            report.to_text(),
            q.to_text()
        );
        assert_eq!(poses.len(), w.frames.len());
        assert!(poses.iter().all(|p| p
            .local
            .iter()
            .all(|q| q.is_finite() && (q.length() - 1.0).abs() < 1e-3)
            && p.translation.is_finite()));
        assert_eq!(q.character_quality.limit_violations, 0);
    }
}

#[test]
fn the_meter_measures_a_known_slide_and_a_known_violation() {
    // The performer's own skeleton as the character (scale 1, metres): standing, feet down, the whole body
    // gliding sideways at 0.1 m/s, then the left knee bent backwards by 20°.
    let m = clip("cmu_max_131_01_mj_walk.bvh");
    let c = Character::from_skeleton(&m.skeleton);
    let n = 120;
    let dt = 1.0 / 120.0;
    // Hips high enough that the heels stand on the floor: the ankle's height (the template puts the ball
    // 0.75 ankle heights below it) above the floor, the leg's length above the ankle.
    let j = m.skeleton.joints();
    let side = |b: usize| {
        let drop = -j[b + 3].offset.y / 0.75;
        drop - (j[b].offset.y + j[b + 1].offset.y + j[b + 2].offset.y)
    };
    let hips = (side(17) + side(21)) / 2.0;
    let stand = [Quat::IDENTITY; 55];
    let mut bent = stand;
    bent[mocap_solve::humanoid::idx::L_LOWER_LEG] = Quat::from_rotation_x(-20f32.to_radians());
    let glide: Vec<(Vec3, [Quat; 55])> = (0..n)
        .map(|f| (Vec3::new(0.1 * f as f32 * dt, hips, 0.0), stand))
        .chain(std::iter::once((
            Vec3::new(0.1 * n as f32 * dt, hips, 0.0),
            bent,
        )))
        .collect();
    let w = Walk {
        name: "glide".into(),
        skeleton: m.skeleton.clone(),
        frames: glide,
        feet: Some(vec![0b1111; n + 1]),
        dt,
    };
    let (q, _) = measure(&w, &c, false);
    eprintln!("{}", q.to_text());
    // All planted (the left foot, kicked by the knee in the last frame, may release there).
    assert!(
        q.planted_frames.iter().all(|&p| p >= n),
        "{:?}",
        q.planted_frames
    );
    for side in [&q.source, &q.character_quality] {
        let s = side.foot_skate_mm_s;
        assert!((s.mean - 100.0).abs() < 1.0, "{s:?}");
        // (The clip's skeleton is a little asymmetric: its heels stand within a millimetre of the floor.)
        assert!(
            side.contact_height_mm.p95 < 1.5,
            "{:?}",
            side.contact_height_mm
        );
        assert_eq!(side.limit_violations, 1, "the bent knee");
        assert!(
            (side.worst_violation_deg - 20.0).abs() < 0.1,
            "{}",
            side.worst_violation_deg
        );
    }
    assert_eq!(
        q.character_quality.worst_violation_joint.as_deref(),
        Some("LeftLowerLeg")
    );
    // Through the IK stage the glide is held (the hips come down as the feet fall behind) and the knee is
    // brought back into its limits.
    let (q, _) = measure(&w, &c, true);
    assert!(
        q.character_quality.foot_skate_mm_s.mean < 0.5,
        "{}",
        q.to_text()
    );
    assert_eq!(q.character_quality.limit_violations, 0);
    assert!(q.ik.unwrap().hip_drop_frames > 0);
}

#[test]
fn eval_character_reports_the_quality_as_json() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let take = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-walk.mcap");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["eval", take, "--json", "--character"])
        .arg(format!("{CHARACTERS}/CesiumMan.glb"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("mapping onto CesiumMan"), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    let ours = &v["character_quality"];
    assert!(
        ours["foot_skate_mm_s"]["mean"].as_f64().unwrap() <= 5.0,
        "{v:#}"
    );
    assert_eq!(ours["limit_violations"], 0);
    assert!(v["source"]["foot_skate_mm_s"]["mean"].as_f64().unwrap() > 0.0);
    assert!(v["source"]["hand_error_rel"].is_null());
    assert_eq!(v["character"], "CesiumMan");
    assert!(v["limits"]["template"].as_array().unwrap().len() >= 10);
    assert!(v["ik"]["two_bone"].as_u64().unwrap() > 0);
    // The same figures as the library's, on the same re-solved take.
    let (q, _) = measure(&walks()[0], &character("CesiumMan.glb"), true);
    let mean = ours["foot_skate_mm_s"]["mean"].as_f64().unwrap() as f32;
    assert!((mean - q.character_quality.foot_skate_mm_s.mean).abs() < 1e-3);
    // Text mode prints the table.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["eval", take, "--character"])
        .arg(format!("{CHARACTERS}/RiggedFigure.glb"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        stdout.contains("foot skate planted") && stdout.contains("joint-limit violations"),
        "{stdout}"
    );
}
