//! Hostile BVH files through every command that reads a motion.

use super::*;

const TINY_HIERARCHY: &str = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\tJOINT Spine\n\t{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t}\n\t}\n}\n";

fn hostile_bvh() -> Vec<(String, Vec<u8>)> {
    let good = std::fs::read(motion("cmu_max_jumping_jacks.bvh")).unwrap();
    let mut v: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        ("wrong magic".into(), b"HIERARCHX\nROOT a\n{\n}\n".to_vec()),
        ("binary garbage".into(), (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect()),
        (
            "Frames: 4000000000".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 4000000000\nFrame Time: 0.033\n0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "Frames: 2^64".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 18446744073709551616\nFrame Time: 0.033\n").into_bytes(),
        ),
        (
            "CHANNELS 99999".into(),
            b"HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 99999 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n".to_vec(),
        ),
        ("deep nesting 100000".into(), {
            let mut s = String::from("HIERARCHY\nROOT j\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n");
            for _ in 0..100_000 {
                s.push_str("JOINT j\n{\nOFFSET 0 1 0\n");
            }
            s.push_str(&"}\n".repeat(100_001));
            s.push_str("MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0\n");
            s.into_bytes()
        }),
        ("non-UTF-8".into(), {
            let mut b = TINY_HIERARCHY.as_bytes().to_vec();
            b.extend_from_slice(b"MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 \xff\xfe 0 0 0 0 0 0\n");
            b
        }),
        (
            "NaN value".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 NaN 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "inf offset".into(),
            TINY_HIERARCHY.replace("OFFSET 0 1 0\n\t\tCHANNELS", "OFFSET 0 inf 0\n\t\tCHANNELS").into_bytes(),
        ),
        (
            "1e39 value (f32 overflow)".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 1e39 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "Frame Time: NaN".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: NaN\n0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "too many values in a row".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "unbalanced braces".into(),
            TINY_HIERARCHY.trim_end().trim_end_matches('}').as_bytes().to_vec(),
        ),
    ];
    // The real clip, played at an absurd or zero frame time.
    let text = String::from_utf8(good.clone()).unwrap();
    let (head, _) = text.split_once("Frames:").unwrap();
    let rows: Vec<&str> = text.lines().rev().take(2).collect();
    for ft in ["1e300", "0"] {
        let s = format!(
            "{head}Frames: 2\nFrame Time: {ft}\n{}\n{}\n",
            rows[1], rows[0]
        );
        v.push((format!("humanoid clip, Frame Time: {ft}"), s.into_bytes()));
    }
    // A cut that leaves a complete file (the last newline) is not hostile.
    v.extend(
        cuts(&good).into_iter().filter(|(_, b)| {
            mocapd::formats::bvh::Bvh::parse(&String::from_utf8_lossy(b)).is_err()
        }),
    );
    v
}

#[test]
fn hostile_bvh_files_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, bytes)) in hostile_bvh().into_iter().enumerate() {
        let f = write(&format!("bad{i}.bvh"), &bytes);
        let mut cmds = bvh_commands(&f);
        // The character loader reads the hierarchy only: a valid hierarchy with broken motion
        // still fails there (the whole file must parse), so every command applies.
        if label.starts_with("humanoid clip") {
            // Its hierarchy and motion parse; only the commands that play it must refuse.
            cmds.truncate(2);
        }
        problems.extend(expect_error(&format!("BVH {label}"), &f, &cmds));
    }
    report(problems);
}
