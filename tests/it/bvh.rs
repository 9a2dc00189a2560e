//! Integration tests of the BVH reader/writer, FK and Euler conversion (`mocapd::formats::bvh`).

use crate::support::Rng;
use std::path::{Path, PathBuf};

use glam::{Mat3, Quat, Vec3};
use mocapd::formats::bvh::{euler_to_quat, quat_to_euler, Bvh, Channel};

use crate::support::six_channel;

const MOTION_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");

/// (file, joints, channels, frames, end sites) from tests/data/SOURCES.md.
const FIXTURES: &[(&str, usize, usize, usize, usize)] = &[
    ("cmu_max_131_01_mj_walk.bvh", 31, 96, 994, 7),
    ("cmu_max_131_03_mj_hop.bvh", 31, 96, 1102, 7),
    ("cmu_max_jumping_jacks.bvh", 31, 96, 125, 7),
    ("animdraw_fair1_wave_hello.bvh", 27, 84, 839, 7),
    ("animdraw_fair1_zombie.bvh", 27, 84, 779, 7),
];

/// The six-channel, centimetre, tab-separated clips built in code from the CMU ones (`support/six_channel.rs`):
/// (name, CMU clip, frame step, frames).
const SIX_CHANNEL: &[(&str, &str, usize, usize)] = &[
    ("six-channel walk", "cmu_max_131_01_mj_walk.bvh", 1, 994),
    (
        "six-channel walk 30 fps",
        "cmu_max_131_01_mj_walk.bvh",
        4,
        249,
    ),
    (
        "six-channel hop 30 fps",
        "cmu_max_131_03_mj_hop.bvh",
        4,
        276,
    ),
];

/// A six-channel clip: its text, parsed, and the CMU clip it came from with the joint map.
fn six_channel(cmu: &str, step: usize) -> (String, Bvh, Bvh, Vec<Option<usize>>) {
    let src = load(cmu);
    let (text, map) = six_channel::bandai_style(&src, six_channel::CMU_TO_CM, step);
    let b = Bvh::parse(&text).unwrap_or_else(|e| panic!("six-channel {cmu}: {e}"));
    (text, b, src, map)
}

const ORDERS: [[Channel; 3]; 6] = {
    use Channel::{Xrotation as X, Yrotation as Y, Zrotation as Z};
    [
        [X, Y, Z],
        [X, Z, Y],
        [Y, X, Z],
        [Y, Z, X],
        [Z, X, Y],
        [Z, Y, X],
    ]
};

fn fixture(name: &str) -> PathBuf {
    Path::new(MOTION_DIR).join(name)
}

fn load(name: &str) -> Bvh {
    Bvh::from_path(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e:#}"))
}

/// Tolerance of a value printed with 6 decimals and re-read as f32.
fn printed_tol(v: f32) -> f32 {
    1e-6 + v.abs() * 1e-6
}

/// Max component difference of two quaternions, up to sign.
fn quat_diff(a: Quat, b: Quat) -> f32 {
    let d1 = (a - b).to_array().iter().fold(0f32, |m, v| m.max(v.abs()));
    let d2 = (a + b).to_array().iter().fold(0f32, |m, v| m.max(v.abs()));
    d1.min(d2)
}

#[test]
fn every_fixture_parses_with_the_documented_counts() {
    let mut seen = 0;
    for entry in std::fs::read_dir(MOTION_DIR).expect("motion dir") {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("bvh") {
            continue;
        }
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        let &(_, joints, channels, frames, end_sites) = FIXTURES
            .iter()
            .find(|f| f.0 == name)
            .unwrap_or_else(|| panic!("{name} is not in the fixture table"));
        let text = std::fs::read_to_string(&path).unwrap();
        let (b, info) = Bvh::parse_with_info(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(b.joints.len(), joints, "{name} joints");
        assert_eq!(b.num_channels, channels, "{name} channels");
        assert_eq!(b.num_frames(), frames, "{name} frames");
        assert_eq!(b.frames.len(), frames * channels, "{name} data");
        assert_eq!(
            b.joints.iter().filter(|j| j.end_site.is_some()).count(),
            end_sites,
            "{name} end sites"
        );
        assert_eq!(info.extra_end_sites, 0);
        assert!(
            b.frame_time > 0.0 && b.frame_time < 0.05,
            "{name} frame time"
        );
        // Structure invariants.
        assert_eq!(b.joints[0].parent, None);
        let mut off = 0;
        for (i, j) in b.joints.iter().enumerate() {
            if i > 0 {
                assert!(j.parent.unwrap() < i, "{name}: parent after child");
            }
            assert_eq!(j.channel_offset, off);
            off += j.channels.len();
        }
        assert_eq!(off, channels);
        assert_eq!(b.frame(frames - 1).len(), channels);
        seen += 1;
    }
    assert_eq!(seen, FIXTURES.len(), "every fixture present");
}

#[test]
fn six_channel_clips_parse_with_their_counts_and_keep_the_cmu_world_pose() {
    for &(name, cmu, step, frames) in SIX_CHANNEL {
        let (text, b, src, map) = six_channel(cmu, step);
        // Tab-separated keys and values, as the convention writes them.
        assert!(
            text.contains("\nFrames:\t") && text.contains("\nFrame Time:\t"),
            "{name}"
        );
        let (_, info) = Bvh::parse_with_info(&text).unwrap();
        assert_eq!(info.extra_end_sites, 0, "{name}");
        assert_eq!(b.joints.len(), 22, "{name} joints");
        assert_eq!(b.num_channels, 132, "{name} channels");
        assert_eq!(b.num_frames(), frames, "{name} frames");
        assert_eq!(b.frames.len(), frames * 132, "{name} data");
        assert_eq!(
            b.joints.iter().filter(|j| j.end_site.is_some()).count(),
            5,
            "{name} end sites"
        );
        assert!((b.frame_time - src.frame_time * step as f64).abs() < 1e-9);
        use Channel::*;
        assert!(
            b.joints.iter().all(|j| j.channels
                == [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]),
            "{name}: every joint has 6 channels"
        );
        // The OFFSETs lie along +X (no usable rest pose): every translation comes from the position channels.
        assert!(b
            .joints
            .iter()
            .all(|j| j.offset.y == 0.0 && j.offset.z == 0.0));
        // FK with replacing position channels gives every joint the CMU clip's world pose, in centimetres.
        let (mut pb, mut ps) = (Vec::new(), Vec::new());
        let n = b.num_frames();
        for f in [0, n / 3, n / 2, n - 1] {
            b.world_pose(f, &mut pb);
            src.world_pose(f * step, &mut ps);
            for (j, m) in map.iter().enumerate() {
                let Some(m) = *m else { continue };
                let want = ps[m].1 * six_channel::CMU_TO_CM;
                assert!(
                    (pb[j].1 - want).length() < 1e-3 * (1.0 + want.length()),
                    "{name} frame {f} {}: {} vs {want}",
                    b.joints[j].name,
                    pb[j].1
                );
                assert!(
                    quat_diff(pb[j].0, ps[m].0) < 1e-4,
                    "{name} frame {f} {}",
                    b.joints[j].name
                );
            }
        }
        // A standing adult's head, in centimetres, while walking or hopping.
        let head = b.joints.iter().position(|j| j.name == "Head").unwrap();
        b.world_pose(0, &mut pb);
        assert!(
            pb[head].1.y > 120.0 && pb[head].1.y < 200.0,
            "{name}: head at {}",
            pb[head].1
        );
    }
}

#[test]
fn fixture_details() {
    let b = load("cmu_max_131_01_mj_walk.bvh");
    assert!((b.frame_time - 0.0083333).abs() < 1e-12);
    assert_eq!(b.joints[0].name, "Hips");
    use Channel::*;
    assert_eq!(
        b.joints[0].channels,
        [Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation]
    );
    let first = b.frame(0);
    assert_eq!(&first[..3], &[5.2300, 16.9002, -33.8986]);
    assert!(b.joints[4].end_site.is_none() && b.joints[5].end_site.is_some());
    assert_eq!(b.joints[5].name, "LeftToe");
    assert_eq!(b.joints[5].end_site, Some(Vec3::new(0.0, -0.0, 1.13491)));
    let jj = load("cmu_max_jumping_jacks.bvh");
    assert!((jj.frame_time - 0.03333).abs() < 1e-12);

    let fair = load("animdraw_fair1_zombie.bvh");
    assert!((fair.frame_time - 0.0333333).abs() < 1e-12);
    let thumbs: Vec<_> = fair
        .joints
        .iter()
        .filter(|j| j.channels == [Yrotation, Xrotation, Zrotation])
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(thumbs.len(), 2, "{thumbs:?}");

    // Six channels per joint (built from the CMU walk in code): FK with replacing position channels puts the head
    // where the CMU clip has it, in centimetres (135.5 cm up in the first frame: 24.0 CMU units).
    let (_, six, _, _) = six_channel("cmu_max_131_01_mj_walk.bvh", 1);
    assert!(six.joints.iter().all(|j| j.channels.len() == 6));
    let head = six.joints.iter().position(|j| j.name == "Head").unwrap();
    let cmu_head = b.joints.iter().position(|j| j.name == "Head").unwrap();
    let (mut pose, mut cmu_pose) = (Vec::new(), Vec::new());
    six.world_pose(0, &mut pose);
    b.world_pose(0, &mut cmu_pose);
    assert!(
        (pose[head].1.y - cmu_pose[cmu_head].1.y * six_channel::CMU_TO_CM).abs() < 0.01,
        "head at {:?}",
        pose[head].1
    );
    assert!(
        (pose[head].1.y - 135.5).abs() < 1.0,
        "head at {:?}",
        pose[head].1
    );
}

fn assert_same_motion(name: &str, a: &Bvh, b: &Bvh) {
    assert_eq!(a.joints.len(), b.joints.len());
    assert_eq!(a.num_frames(), b.num_frames());
    assert!((a.frame_time - b.frame_time).abs() < 1e-9);
    for (i, (ja, jb)) in a.joints.iter().zip(&b.joints).enumerate() {
        assert_eq!(ja.name, jb.name);
        assert_eq!(ja.parent, jb.parent);
        assert_eq!(ja.end_site.is_some(), jb.end_site.is_some());
        if let (Some(ea), Some(eb)) = (ja.end_site, jb.end_site) {
            assert!((ea - eb).abs().max_element() <= printed_tol(ea.abs().max_element()));
        }
        if i == 0 {
            assert_eq!(
                jb.offset,
                Vec3::ZERO,
                "{name}: root OFFSET written as 0 0 0"
            );
            assert_eq!(jb.channels.len(), 6);
            assert!(jb.channels[..3].iter().all(|c| c.is_position()));
        } else {
            assert_eq!(ja.channels, jb.channels, "{name}: channels of {}", ja.name);
            assert!(
                (ja.offset - jb.offset).abs().max_element()
                    <= printed_tol(ja.offset.abs().max_element())
            );
        }
    }
    for f in 0..a.num_frames() {
        let (ra, rb) = (a.frame(f), b.frame(f));
        for (i, (ja, jb)) in a.joints.iter().zip(&b.joints).enumerate() {
            for (k, c) in ja.channels.iter().enumerate() {
                if i == 0 && c.is_position() {
                    continue; // compared through local_translation below
                }
                let kb = jb.channels.iter().position(|x| x == c).unwrap();
                let (va, vb) = (ra[ja.channel_offset + k], rb[jb.channel_offset + kb]);
                assert!(
                    (va - vb).abs() <= printed_tol(va),
                    "{name}: frame {f} joint {} {c:?}: {va} vs {vb}",
                    ja.name
                );
            }
        }
        let (ta, tb) = (a.local_translation(f, 0), b.local_translation(f, 0));
        assert!(
            (ta - tb).abs().max_element() <= printed_tol(ta.abs().max_element()),
            "{name}: root translation {ta} vs {tb}"
        );
    }
}

#[test]
fn write_read_write_is_stable_and_preserves_motion() {
    let mut clips: Vec<(&str, Bvh)> = FIXTURES.iter().map(|f| (f.0, load(f.0))).collect();
    clips.extend(
        SIX_CHANNEL
            .iter()
            .map(|&(name, cmu, step, _)| (name, six_channel(cmu, step).1)),
    );
    for (name, a) in &clips {
        let (name, a) = (*name, a);
        let w1 = a.write();
        assert!(!w1.contains('\r'));
        // Plain decimals with 6 fraction digits: no exponents, NaN or infinities.
        let motion = w1.find("MOTION\n").unwrap();
        let data_start = motion + w1[motion..].find("Frame Time: ").unwrap();
        let data_start = data_start + w1[data_start..].find('\n').unwrap() + 1;
        let numbers = w1[..motion]
            .lines()
            .filter_map(|l| l.trim_start().strip_prefix("OFFSET "))
            .chain(w1[data_start..].lines())
            .flat_map(str::split_whitespace);
        for tok in numbers {
            let digits = tok.strip_prefix('-').unwrap_or(tok);
            let (int, frac) = digits
                .split_once('.')
                .unwrap_or_else(|| panic!("{name}: {tok}"));
            assert!(
                !int.is_empty() && int.bytes().all(|c| c.is_ascii_digit()),
                "{name}: {tok}"
            );
            assert!(
                frac.len() == 6 && frac.bytes().all(|c| c.is_ascii_digit()),
                "{name}: {tok}"
            );
        }
        let b = Bvh::parse(&w1).unwrap_or_else(|e| panic!("{name} rewritten: {e}"));
        let w2 = b.write();
        assert!(w1 == w2, "{name}: second write differs");
        assert_same_motion(name, a, &b);

        // FK: world positions and rotations of every joint unchanged.
        let n = a.num_frames();
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        for f in [0, n / 3, n / 2, n - 1] {
            a.world_pose(f, &mut pa);
            b.world_pose(f, &mut pb);
            assert_eq!(pa.len(), a.joints.len());
            for (j, (x, y)) in pa.iter().zip(&pb).enumerate() {
                let scale = 1.0 + x.1.abs().max_element();
                assert!(
                    (x.1 - y.1).abs().max_element() < 1e-4 * scale,
                    "{name} frame {f} joint {j}: {} vs {}",
                    x.1,
                    y.1
                );
                assert!(
                    quat_diff(x.0, y.0) < 1e-4,
                    "{name} frame {f} joint {j} rotation"
                );
            }
        }
    }
}

#[test]
fn writer_rules_on_a_nonzero_root_offset() {
    // Root with an OFFSET and no position channels: the writer adds them.
    let text =
        "HIERARCHY\nROOT Hips\n{\n OFFSET 1 2 3\n CHANNELS 3 Yrotation Xrotation Zrotation\n \
                JOINT Spine\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  \
                End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n\
                10 20 30 1 2 3\n-10 -20 -30 4 5 6\n";
    let a = Bvh::parse(text).unwrap();
    let w = a.write();
    assert!(w.contains(
        "\tOFFSET 0.000000 0.000000 0.000000\n\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\n"
    ), "{w}");
    // The non-root joint keeps its channels.
    assert!(w.contains("\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"));
    assert!(w.contains("Frame Time: 0.5\n"));
    assert!(w.contains("\n1.000000 2.000000 3.000000 10.000000 20.000000 30.000000 1.000000 2.000000 3.000000\n"), "{w}");
    let b = Bvh::parse(&w).unwrap();
    assert_eq!(b.write(), w);
    let (mut pa, mut pb) = (Vec::new(), Vec::new());
    for f in 0..2 {
        a.world_pose(f, &mut pa);
        b.world_pose(f, &mut pb);
        for (x, y) in pa.iter().zip(&pb) {
            assert!((x.1 - y.1).abs().max_element() < 1e-5);
            assert!(quat_diff(x.0, y.0) < 1e-6);
        }
    }

    // Root with an OFFSET and a partial set of position channels (replacing semantics), rotation
    // channels mixed in, and a name with spaces.
    let text = "HIERARCHY\nROOT my root\n{\n OFFSET 5 6 7\n CHANNELS 2 Zrotation Yposition\n \
                JOINT a\n {\n  OFFSET 1 0 0\n  CHANNELS 0\n  End Site\n  {\n   OFFSET 1 0 0\n  }\n }\n}\n\
                MOTION\nFrames: 1\nFrame Time: 0.04\n90 100\n";
    let a = Bvh::parse(text).unwrap();
    assert_eq!(a.local_translation(0, 0), Vec3::new(5.0, 100.0, 7.0));
    let w = a.write();
    assert!(w.contains("ROOT my_root\n"));
    assert!(w.contains("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"));
    assert!(
        w.contains("\n5.000000 100.000000 7.000000 90.000000 0.000000 0.000000\n"),
        "{w}"
    );
    let b = Bvh::parse(&w).unwrap();
    a.world_pose(0, &mut pa);
    b.world_pose(0, &mut pb);
    for (x, y) in pa.iter().zip(&pb) {
        assert!((x.1 - y.1).abs().max_element() < 1e-5, "{} vs {}", x.1, y.1);
    }
    // Rz(90) turns the child's +X offset into +Y.
    assert!(
        (pa[1].1 - Vec3::new(5.0, 101.0, 7.0)).length() < 1e-5,
        "{}",
        pa[1].1
    );
}

#[test]
fn rotation_composition_matches_hand_calculation() {
    let text = "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\
                End Site\n\t{\n\t\tOFFSET 0 1 0\n\t}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n30 20 10\n";
    let b = Bvh::parse(text).unwrap();
    let q = b.local_rotation(0, 0);
    let (z, x, y) = (30f32.to_radians(), 20f32.to_radians(), 10f32.to_radians());
    // Column-major constructors: each argument is a column.
    let rz = Mat3::from_cols(
        Vec3::new(z.cos(), z.sin(), 0.0),
        Vec3::new(-z.sin(), z.cos(), 0.0),
        Vec3::Z,
    );
    let rx = Mat3::from_cols(
        Vec3::X,
        Vec3::new(0.0, x.cos(), x.sin()),
        Vec3::new(0.0, -x.sin(), x.cos()),
    );
    let ry = Mat3::from_cols(
        Vec3::new(y.cos(), 0.0, -y.sin()),
        Vec3::Y,
        Vec3::new(y.sin(), 0.0, y.cos()),
    );
    let expected = rz * rx * ry;
    let got = Mat3::from_quat(q);
    for c in 0..3 {
        assert!(
            (got.col(c) - expected.col(c)).abs().max_element() < 1e-6,
            "{got:?} vs {expected:?}"
        );
    }
    // Not the reverse order.
    let reversed = ry * rx * rz;
    assert!((got.col(0) - reversed.col(0)).abs().max_element() > 1e-2);
    // euler_to_quat agrees, and decomposition recovers the angles.
    let order = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
    assert!(quat_diff(euler_to_quat([30.0, 20.0, 10.0], order), q) < 1e-6);
    let e = quat_to_euler(q, order, None);
    for (a, b) in e.iter().zip([30.0, 20.0, 10.0]) {
        assert!((a - b).abs() < 1e-4, "{e:?}");
    }
    // FK: the End Site direction follows R.
    let mut pose = Vec::new();
    b.world_pose(0, &mut pose);
    assert_eq!(pose[0].1, Vec3::ZERO);
    let tip = pose[0].0 * b.joints[0].end_site.unwrap();
    assert!((tip - expected * Vec3::Y).length() < 1e-6);
}

#[test]
fn euler_round_trips_for_all_orders_including_gimbal_lock() {
    let mut rng = Rng::new(7);
    for order in ORDERS {
        let mut cases: Vec<[f32; 3]> = Vec::new();
        for mid in [
            89.9f32, -89.9, 90.0, -90.0, 89.999, -89.999, 0.0, 45.0, -135.0, 180.0,
        ] {
            for _ in 0..20 {
                cases.push([
                    rng.range(-180.0, 180.0) as f32,
                    mid,
                    rng.range(-180.0, 180.0) as f32,
                ]);
            }
        }
        for _ in 0..500 {
            cases.push([
                rng.range(-360.0, 360.0) as f32,
                rng.range(-360.0, 360.0) as f32,
                rng.range(-360.0, 360.0) as f32,
            ]);
        }
        for angles in cases {
            let q = euler_to_quat(angles, order);
            let e = quat_to_euler(q, order, None);
            assert!(e[1].abs() <= 90.0 + 1e-3, "{order:?} {angles:?} -> {e:?}");
            for v in e {
                assert!(v.is_finite() && v.abs() <= 180.0 + 1e-3);
            }
            let q2 = euler_to_quat(e, order);
            assert!(
                quat_diff(q, q2) < 1e-5,
                "{order:?} {angles:?} -> {e:?}: {q} vs {q2}"
            );
            // With an arbitrary `prev` the result still reproduces q, and lies near prev.
            let prev = [
                rng.range(-400.0, 400.0) as f32,
                rng.range(-400.0, 400.0) as f32,
                rng.range(-400.0, 400.0) as f32,
            ];
            let e = quat_to_euler(q, order, Some(prev));
            assert!(
                quat_diff(q, euler_to_quat(e, order)) < 1e-5,
                "{order:?} {angles:?} prev {prev:?}"
            );
            // Each angle is within 180 of prev (otherwise a 360 shift would be nearer), except the
            // held angle at gimbal lock, which equals prev.
            for (a, p) in e.iter().zip(prev) {
                assert!(
                    (a - p).abs() <= 180.0 + 1e-2,
                    "{order:?} {e:?} prev {prev:?}"
                );
            }
            // When prev is the exact answer, it is returned.
            let back = quat_to_euler(q, order, Some(angles));
            // (Within 0.01° of lock an f32 quaternion no longer separates the outer angles.)
            if ((angles[1].abs() % 180.0) - 90.0).abs() > 0.01 {
                let q3 = euler_to_quat(back, order);
                assert!(quat_diff(q, q3) < 1e-5);
                for (a, b) in back.iter().zip(angles) {
                    assert!((a - b).abs() < 0.05, "{order:?} {angles:?} -> {back:?}");
                }
            }
        }
        // Random quaternions, not built from Euler angles.
        for _ in 0..500 {
            let q = Quat::from_xyzw(
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
                rng.range(-1.0, 1.0) as f32,
            )
            .normalize();
            let e = quat_to_euler(q, order, None);
            assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
        }
        // Exactly at gimbal lock, the held angle keeps prev's value.
        let q = euler_to_quat([10.0, 90.0, 20.0], order);
        let e = quat_to_euler(q, order, Some([0.0, 90.0, 25.0]));
        assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
        assert!((e[1] - 90.0).abs() < 0.1, "{e:?}");
    }
}

#[test]
fn euler_sequences_are_continuous() {
    for order in ORDERS {
        // A smooth path that spins about a tilted axis and passes through (and over) gimbal lock.
        let mut prev: Option<[f32; 3]> = None;
        let axis = Vec3::new(0.3, 0.8, -0.5).normalize();
        for step in 0..=1440 {
            let t = step as f32 / 1440.0;
            let mid = 120.0 * (t * std::f32::consts::TAU).sin(); // sweeps through ±90
            let q = Quat::from_axis_angle(axis, t * 4.0 * std::f32::consts::PI)
                * euler_to_quat([0.0, mid, 0.0], order)
                * Quat::from_rotation_z(t * 3.0);
            let e = quat_to_euler(q, order, prev);
            assert!(
                quat_diff(q, euler_to_quat(e, order)) < 1e-5,
                "{order:?} step {step}"
            );
            if let Some(p) = prev {
                for n in 0..3 {
                    assert!(
                        (e[n] - p[n]).abs() < 180.0,
                        "{order:?} step {step}: {p:?} -> {e:?}"
                    );
                }
            }
            prev = Some(e);
        }
        // Middle angle sweeping straight through ±90 with the others fixed: no flip at all.
        let mut prev = None;
        for step in 0..=360 {
            let mid = -180.0 + step as f32;
            let q = euler_to_quat([40.0, mid, -70.0], order);
            let e = quat_to_euler(q, order, prev);
            assert!(quat_diff(q, euler_to_quat(e, order)) < 1e-5);
            if let Some(p) = prev {
                for n in 0..3 {
                    assert!((e[n] - p[n]).abs() < 5.0, "{order:?} {mid}: {p:?} -> {e:?}");
                }
            }
            prev = Some(e);
        }
    }
}

#[test]
fn set_local_rotation_round_trips_and_stays_continuous() {
    let mut b = load("cmu_max_131_01_mj_walk.bvh");
    let n = b.num_frames();
    for j in 0..b.joints.len() {
        for f in [0, n / 2, n - 1] {
            let q = b.local_rotation(f, j);
            let before = b.frame(f).to_vec();
            let prev = if f > 0 {
                Some(b.frame(f - 1).to_vec())
            } else {
                None
            };
            b.set_local_rotation(f, j, q, prev.as_deref());
            assert!(quat_diff(b.local_rotation(f, j), q) < 1e-5);
            // Positions untouched, and for real mocap the angles come back as they were.
            let jt = &b.joints[j];
            for (k, c) in jt.channels.iter().enumerate() {
                let (x, y) = (
                    before[jt.channel_offset + k],
                    b.frame(f)[jt.channel_offset + k],
                );
                if c.is_position() {
                    assert_eq!(x, y);
                } else if f > 0 {
                    assert!((x - y).abs() < 0.01, "joint {} {c:?}: {x} vs {y}", jt.name);
                }
            }
        }
    }
    // Rotating a 6-channel joint whose rotations follow its positions (the six-channel hop, built in code).
    let (_, mut b, _, _) = six_channel("cmu_max_131_03_mj_hop.bvh", 4);
    let head = b.joints.iter().position(|j| j.name == "Head").unwrap();
    let q = Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.0);
    let prev = [0.0f32, 0.0, 0.0];
    let before = b.frame(3).to_vec();
    b.set_local_rotation(3, head, q, Some(&prev));
    assert!(quat_diff(b.local_rotation(3, head), q) < 1e-5);
    let o = b.joints[head].channel_offset;
    assert_eq!(
        b.frame(3)[o..o + 3],
        before[o..o + 3],
        "positions untouched"
    );

    // One rotation channel: the twist is kept.
    let text =
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 4 Xposition Yposition Zposition Yrotation\n\
                End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0\n";
    let mut b = Bvh::parse(text).unwrap();
    b.set_local_rotation(0, 0, Quat::from_rotation_y(1.0), None);
    assert!((b.frame(0)[3] - 1f32.to_degrees()).abs() < 1e-3);
    b.set_local_rotation(0, 0, Quat::from_rotation_y(-3.0), Some(&[170.0]));
    assert!(
        (b.frame(0)[3] - (360.0 - 3f32.to_degrees())).abs() < 1e-3,
        "{}",
        b.frame(0)[3]
    );
}

const QUIRKY: &str = "HIERARCHY\r\nROOT Hips\n{\r\nOFFSET 0.5 0 0\r\n\tCHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition   \r\n\
\tJOINT Chest\n\t{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 0\n\
\t\tJOINT Neck\n\t\t{\n\t\tOFFSET 0 .5 -.25\n\t\t\tCHANNELS 2 Xrotation Zrotation\n\
\t\t\tEnd Site Neck_End\n\t\t\t{\n\t\t\t\tOFFSET 0 1 0\n\t\t\t}\n\
\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 2 0\n\t\t\t}\n\t\t}\n\t}\n\
  JOINT Leg \n  {\n    OFFSET 1 -1 0\n\
    End Site\n    {\n      OFFSET 0 -1 0\n    }\n  }\n}\r\n\
MOTION\r\nFrames:\t2\nFrame Time: .0083333   \n\
10 1 20 2 30 3 40 50\r\n\t-1e-3 +1.5 0 0 0 0 0 0  \n\n\n   \n";

#[test]
fn reader_accepts_format_variants() {
    let (b, info) = Bvh::parse_with_info(QUIRKY).unwrap();
    use Channel::*;
    assert_eq!(b.joints.len(), 4);
    assert_eq!(b.num_channels, 8);
    assert_eq!(b.num_frames(), 2);
    assert!((b.frame_time - 0.0083333).abs() < 1e-12);
    assert_eq!(
        b.joints[0].channels,
        [Zrotation, Xposition, Yrotation, Yposition, Xrotation, Zposition]
    );
    assert_eq!(b.joints[1].channels, []);
    assert_eq!(b.joints[1].channel_offset, 6);
    assert_eq!(b.joints[2].channel_offset, 6);
    assert_eq!(b.joints[2].offset, Vec3::new(0.0, 0.5, -0.25));
    assert_eq!(b.joints[2].end_site, Some(Vec3::Y));
    assert_eq!(info.extra_end_sites, 1);
    assert_eq!(b.joints[3].name, "Leg");
    assert_eq!(b.joints[3].parent, Some(0));
    assert!(b.joints[3].channels.is_empty());
    assert_eq!(b.frame(1)[..2], [-1e-3, 1.5]);
    // Position channels replace the OFFSET; rotations compose in declared order.
    assert_eq!(b.local_translation(0, 0), Vec3::new(1.0, 2.0, 3.0));
    let expected = euler_to_quat([10.0, 20.0, 30.0], [Zrotation, Yrotation, Xrotation]);
    assert!(quat_diff(b.local_rotation(0, 0), expected) < 1e-6);
    assert_eq!(b.local_rotation(0, 1), Quat::IDENTITY);

    let w = b.write();
    let b2 = Bvh::parse(&w).unwrap();
    assert_eq!(b2.write(), w);
    assert_same_motion("quirky", &b, &b2);
    let (mut pa, mut pb) = (Vec::new(), Vec::new());
    for f in 0..2 {
        b.world_pose(f, &mut pa);
        b2.world_pose(f, &mut pb);
        for (x, y) in pa.iter().zip(&pb) {
            assert!((x.1 - y.1).abs().max_element() < 1e-5);
        }
    }
    assert!(w.contains("\t\tCHANNELS 0\n"));
    assert!(w.contains("\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0.000000 1.000000 0.000000\n"));
}

fn parse_err(text: &str) -> mocapd::formats::bvh::BvhError {
    match Bvh::parse(text) {
        Ok(b) => panic!(
            "accepted: {} joints, {} frames",
            b.joints.len(),
            b.num_frames()
        ),
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "{msg}");
            assert!(msg.starts_with(&format!("line {}: ", e.line)), "{msg}");
            e
        }
    }
}

const SMALL: &str = "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Xposition Yposition Zposition\n\
                     \tJOINT c\n\t{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\
                     \t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t}\n\t}\n}\n\
                     MOTION\nFrames: 2\nFrame Time: 0.033333\n1 2 3 4 5 6\n7 8 9 10 11 12\n";

#[test]
fn hostile_input_is_rejected_with_line_numbers() {
    assert!(Bvh::parse(SMALL).is_ok());
    // Short and long rows, with the offending line.
    let e = parse_err(&SMALL.replace("7 8 9 10 11 12", "7 8 9 10 11"));
    assert_eq!(e.line, 20, "{e}");
    assert!(e.message.contains("5 values"), "{e}");
    let e = parse_err(&SMALL.replace("1 2 3 4 5 6", "1 2 3 4 5 6 7"));
    assert_eq!(e.line, 19, "{e}");
    // Not numbers, NaN, infinities, f32 overflow.
    for bad in [
        "x", "NaN", "nan", "inf", "-inf", "infinity", "1e39", "1,5", "0x10",
    ] {
        let e = parse_err(&SMALL.replace("10 11 12", &format!("10 {bad} 12")));
        assert_eq!(e.line, 20, "{bad}: {e}");
    }
    let e = parse_err(&SMALL.replace("OFFSET 0 1 0\n\t\tCHANNELS", "OFFSET 0 NaN 0\n\t\tCHANNELS"));
    assert_eq!(e.line, 8);
    // Too few / too many rows; huge frame counts are not allocated.
    let e = parse_err(&SMALL.replace("Frames: 2", "Frames: 3"));
    assert!(e.message.contains("2 of 3"), "{e}");
    let e = parse_err(&SMALL.replace("Frames: 2", "Frames: 1"));
    assert_eq!(e.line, 20);
    parse_err(&SMALL.replace("Frames: 2", "Frames: 999999999999"));
    parse_err(&SMALL.replace("Frames: 2", "Frames: 18446744073709551615"));
    parse_err(&SMALL.replace("Frames: 2", "Frames: 99999999999999999999999999"));
    parse_err(&SMALL.replace("Frames: 2", "Frames: -2"));
    parse_err(&SMALL.replace("Frames: 2", "Frames:"));
    parse_err(&SMALL.replace("Frame Time: 0.033333", "Frame Time: NaN"));
    parse_err(&SMALL.replace("Frame Time: 0.033333", "Frame Time: -1"));
    parse_err(&SMALL.replace("Frame Time: 0.033333\n", ""));
    // Missing MOTION, unbalanced braces, stray tokens.
    let e = parse_err(&SMALL[..SMALL.find("MOTION").unwrap()]);
    assert!(e.message.contains("MOTION"), "{e}");
    let e = parse_err(&SMALL.replacen("\t}\n}\n", "\t}\n", 1));
    assert!(
        e.message.contains("unexpected end") || e.message.contains("MOTION"),
        "{e}"
    );
    parse_err(&SMALL.replacen("\t}\n}\n", "\t}\n}\n}\n", 1));
    parse_err(&SMALL.replace(
        "\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t}",
        "\t\t{\n\t\t\tOFFSET 0 1 0\n",
    ));
    parse_err(&SMALL.replace("JOINT c", "JOINT"));
    parse_err(&SMALL.replace("JOINT c", "JIONT c"));
    parse_err(&SMALL.replace("HIERARCHY", "HIERARCY"));
    parse_err(&SMALL.replace("\t}\n}\n", "\t}\n}\nROOT x\n{\nOFFSET 0 0 0\n}\n"));
    // Channel declarations.
    parse_err(&SMALL.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation",
        "CHANNELS 3 Zrotation Xrotation",
    ));
    parse_err(&SMALL.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"));
    parse_err(&SMALL.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation",
        "CHANNELS 3 Zrotation Zrotation Yrotation",
    ));
    let e = parse_err(&SMALL.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation",
        "CHANNELS 7 Zrotation Xrotation Yrotation Xposition Yposition Zposition Xrotation",
    ));
    assert_eq!(e.line, 9);
    parse_err(&SMALL.replace(
        "CHANNELS 3 Zrotation",
        "CHANNELS 99999999999999999999 Zrotation",
    ));
    parse_err(&SMALL.replace("\t\tOFFSET 0 1 0\n\t\tCHANNELS", "\t\tCHANNELS"));
    parse_err("");
    parse_err("\n\n");
    parse_err("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 0\nFrame Time: 1\n");
}

#[test]
fn truncated_files_error_instead_of_panicking() {
    let text = std::fs::read_to_string(fixture("cmu_max_jumping_jacks.bvh")).unwrap();
    let motion = text.find("MOTION").unwrap();
    // Cut anywhere in the hierarchy, the header, or mid-row: always an error.
    let mut cuts: Vec<usize> = (0..motion + 60).step_by(7).collect();
    // Cuts in the data that drop whole values from the last row.
    let body = text.trim_end();
    let last_space = body.rfind(' ').unwrap();
    cuts.extend([
        text.len() / 2,
        last_space,
        body[..last_space].trim_end().rfind(' ').unwrap(),
    ]);
    for cut in cuts {
        let mut cut = cut;
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        let piece = &text[..cut];
        // A cut exactly after a complete row with a still-correct count cannot happen here:
        // the declared 125 frames are never all present before the end.
        assert!(Bvh::parse(piece).is_err(), "cut at {cut} accepted");
    }
    // Garbage bytes of every kind never panic.
    let mut rng = Rng::new(99);
    let bytes = SMALL.as_bytes();
    for _ in 0..2000 {
        let mut v = bytes.to_vec();
        for _ in 0..3 {
            let i = rng.below(v.len() as u64) as usize;
            v[i] = b" \t\n{}0-.eMOTIONJ"[rng.below(16) as usize];
        }
        let s = String::from_utf8_lossy(&v);
        if let Ok(b) = Bvh::parse(&s) {
            let mut pose = Vec::new();
            for f in 0..b.num_frames() {
                b.world_pose(f, &mut pose);
            }
            Bvh::parse(&b.write()).unwrap();
        }
    }
}

fn nested(depth: usize, channels: &str) -> String {
    let mut s = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    for i in 1..depth {
        s.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\n{channels}\n"));
    }
    s.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
    for _ in 0..depth {
        s.push_str("}\n");
    }
    let n = 6
        + (depth - 1)
            * channels
                .split_whitespace()
                .nth(1)
                .unwrap()
                .parse::<usize>()
                .unwrap();
    s.push_str("MOTION\nFrames: 1\nFrame Time: 0.01\n");
    let row: Vec<&str> = (0..n).map(|_| "0").collect();
    s.push_str(&row.join(" "));
    s.push('\n');
    s
}

#[test]
fn deep_nesting_and_joint_cap() {
    let b = Bvh::parse(&nested(1024, "CHANNELS 1 Zrotation")).unwrap();
    assert_eq!(b.joints.len(), 1024);
    let mut pose = Vec::new();
    b.world_pose(0, &mut pose);
    assert!((pose[1023].1.y - 1023.0).abs() < 1e-3);
    let w = b.write();
    assert_eq!(Bvh::parse(&w).unwrap().write(), w);
    let e = parse_err(&nested(1025, "CHANNELS 1 Zrotation"));
    assert!(e.message.contains("1024"), "{e}");
    let e = parse_err(&nested(100_000, "CHANNELS 0"));
    assert!(e.message.contains("1024"), "{e}");
    // Only opening braces.
    let mut s = String::from("HIERARCHY\nROOT a\n");
    s.push_str(&"{\n".repeat(100_000));
    parse_err(&s);
}

#[test]
fn six_channel_joint_mid_chain() {
    // A 6-channel joint in the middle of a chain: its positions replace the OFFSET.
    let text = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n\
                JOINT mid\n{\nOFFSET 100 100 100\nCHANNELS 6 Xrotation Yrotation Zrotation Xposition Yposition Zposition\n\
                JOINT tip\n{\nOFFSET 0 0 1\nCHANNELS 3 Yrotation Zrotation Xrotation\n\
                End Site\n{\nOFFSET 0 0 1\n}\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n\
                90 0 0  0 0 0 1 0 0  0 0 0\n";
    let b = Bvh::parse(text).unwrap();
    assert_eq!(b.num_channels, 12);
    assert_eq!(b.local_translation(0, 1), Vec3::X);
    let mut pose = Vec::new();
    b.world_pose(0, &mut pose);
    // Root Rz(90): mid at Rz·(1,0,0) = (0,1,0); tip one unit further along z.
    assert!((pose[1].1 - Vec3::Y).length() < 1e-6, "{}", pose[1].1);
    assert!((pose[2].1 - Vec3::new(0.0, 1.0, 1.0)).length() < 1e-6);
    let w = b.write();
    assert!(
        w.contains("\tCHANNELS 6 Xrotation Yrotation Zrotation Xposition Yposition Zposition\n")
    );
    let b2 = Bvh::parse(&w).unwrap();
    let mut pose2 = Vec::new();
    b2.world_pose(0, &mut pose2);
    for (x, y) in pose.iter().zip(&pose2) {
        assert!((x.1 - y.1).length() < 1e-6);
    }
}

#[test]
fn from_path_names_the_file() {
    let missing = Path::new(MOTION_DIR).join("no_such_file.bvh");
    let e = Bvh::from_path(&missing).unwrap_err();
    assert!(format!("{e:#}").contains("no_such_file.bvh"), "{e:#}");
    let dir = std::env::temp_dir().join(format!("mocapd-bvh-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("short_row.bvh");
    std::fs::write(&bad, SMALL.replace("7 8 9 10 11 12", "7 8")).unwrap();
    let e = Bvh::from_path(&bad).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("short_row.bvh") && msg.contains("line 20"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
