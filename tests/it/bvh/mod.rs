//! Integration tests of the BVH reader/writer, FK and Euler conversion (`mocapd::formats::bvh`).

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use mocapd::formats::bvh::{Bvh, Channel};

use crate::support::six_channel;

mod fixtures;
mod reader;
mod rotation;
mod writer;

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
