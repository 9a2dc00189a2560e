//! Every fixture and six-channel clip parses with its documented counts and details.

use super::*;
use crate::support::six_channel;
use glam::Vec3;
use mocapd::formats::bvh::{Bvh, Channel};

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
