//! The writer: write-read-write is stable and keeps the motion; its rules on a nonzero root offset.

use super::*;
use glam::Vec3;
use mocapd::formats::bvh::Bvh;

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
