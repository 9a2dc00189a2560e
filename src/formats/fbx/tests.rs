//! Unit tests of the FBX writer: the node tree, the curves and the skin it writes.

use super::*;
use crate::formats::bvh::BvhJoint;
use std::io::Cursor;

#[test]
fn rotation_orders_name_the_axis_applied_first() {
    use Channel::*;
    // BVH "Zrotation Xrotation Yrotation" is Rz·Rx·Ry: Y applied first, then X, then Z = eEulerYXZ (3).
    let cases = [
        ([Zrotation, Xrotation, Yrotation], Some(3)),
        ([Zrotation, Yrotation, Xrotation], Some(0)),
        ([Xrotation, Yrotation, Zrotation], Some(5)),
        ([Yrotation, Xrotation, Zrotation], Some(4)),
        ([Xrotation, Zrotation, Yrotation], Some(2)),
        ([Yrotation, Zrotation, Xrotation], Some(1)),
        ([Xrotation, Xrotation, Yrotation], None),
    ];
    for (order, want) in cases {
        assert_eq!(rotation_order(order), want, "{order:?}");
    }
}

#[test]
fn encodes_a_readable_node_tree() {
    use Channel::*;
    let bvh = Bvh {
        joints: vec![
            BvhJoint {
                name: "Hips".into(),
                parent: None,
                offset: glam::Vec3::ZERO,
                channels: vec![
                    Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation,
                ],
                end_site: None,
                channel_offset: 0,
            },
            BvhJoint {
                name: "Spine".into(),
                parent: Some(0),
                offset: glam::Vec3::new(0.0, 0.1, 0.0),
                channels: vec![Zrotation, Xrotation, Yrotation],
                end_site: Some(glam::Vec3::Y),
                channel_offset: 6,
            },
        ],
        frame_time: 1.0 / 60.0,
        frames: vec![
            0.0, 1.0, 0.0, 10.0, 20.0, 30.0, 1.0, 2.0, 3.0, 0.1, 1.0, 0.0, 11.0, 21.0, 31.0, 4.0,
            5.0, 6.0,
        ],
        num_channels: 9,
    };
    let bytes = encode(&bvh, &FbxOptions::metres(), "t").unwrap();
    assert!(bytes.starts_with(b"Kaydara FBX Binary  \x00\x1a\x00"));
    assert_eq!(u32::from_le_bytes(bytes[23..27].try_into().unwrap()), 7400);
    // Read back with fbxcel's own pull parser: the top-level nodes and the curves' key counts.
    use fbxcel::pull_parser::v7400::Event;
    let mut parser = match fbxcel::pull_parser::any::AnyParser::from_seekable_reader(Cursor::new(
        bytes.as_slice(),
    )) {
        Ok(fbxcel::pull_parser::any::AnyParser::V7400(p)) => p,
        Ok(_) | Err(_) => panic!("not a 7.4 FBX"),
    };
    let mut top = Vec::new();
    let mut depth = 0;
    let mut curves = 0;
    loop {
        match parser.next_event().unwrap() {
            Event::StartNode(node) => {
                if depth == 0 {
                    top.push(node.name().to_owned());
                }
                if node.name() == "AnimationCurve" {
                    curves += 1;
                }
                depth += 1;
            }
            Event::EndNode => depth -= 1,
            Event::EndFbx(f) => {
                f.unwrap();
                break;
            }
        }
    }
    assert_eq!(
        top,
        [
            "FBXHeaderExtension",
            "Creator",
            "GlobalSettings",
            "Documents",
            "References",
            "Definitions",
            "Objects",
            "Connections",
            "Takes"
        ]
    );
    // Hips: rotation + translation; Spine: rotation; 3 curves each.
    assert_eq!(curves, 9);
}

#[test]
fn a_character_streamed_is_the_whole_take_to_the_byte() {
    use crate::formats::character::{Character, CharacterPose};
    let c = Character::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/characters/CesiumMan.glb"
    )))
    .unwrap();
    let hips = (0..c.len())
        .find(|&j| c.children(j).count() > 1)
        .unwrap_or(0);
    let poses: Vec<CharacterPose> = (0..40)
        .map(|f| {
            let a = f as f32 * 0.05;
            CharacterPose {
                local: c
                    .joints
                    .iter()
                    .enumerate()
                    .map(|(j, jt)| {
                        jt.rest.rotation * glam::Quat::from_rotation_x(a * (j % 3) as f32 * 0.3)
                    })
                    .collect(),
                translated_joint: hips,
                translation: glam::Vec3::new(0.01 * f as f32, 1.0, 0.0),
            }
        })
        .collect();
    let d = std::env::temp_dir().join(format!("mocapd-fbx-character-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let (whole, streamed) = (d.join("whole.fbx"), d.join("streamed.fbx"));
    crate::retarget::write_character_take(&c, &poses, 1.0 / 60.0, "walk", &whole).unwrap();
    let mut s = CharacterFbxStream::create(&streamed, poses.len(), 1.0 / 60.0, "walk").unwrap();
    for p in &poses {
        s.push(&c, p).unwrap();
    }
    assert!(
        s.push(&c, &poses[0]).is_err(),
        "a pose past the announced count"
    );
    let info = s.finish().unwrap();
    let (w, st) = (
        std::fs::read(&whole).unwrap(),
        std::fs::read(&streamed).unwrap(),
    );
    let _ = std::fs::remove_dir_all(&d);
    assert!(w.len() > 1000);
    assert!(
        w == st,
        "streamed character FBX differs from the whole take's"
    );
    assert!(info
        .unbound
        .iter()
        .all(|n| c.joints.iter().any(|j| &j.name == n)));
}
