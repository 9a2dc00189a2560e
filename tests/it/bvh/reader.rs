//! The reader: format variants accepted; hostile, truncated and deeply nested input rejected with line numbers and the file's name.

use super::*;
use crate::support::Rng;
use glam::{Quat, Vec3};
use mocapd::formats::bvh::{euler_to_quat, Bvh, Channel};
use std::path::Path;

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
