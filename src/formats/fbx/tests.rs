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

/// A root with position and rotation channels and one rotating child with an end site.
fn hips_and_spine() -> Vec<BvhJoint> {
    use Channel::*;
    vec![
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
    ]
}

#[test]
fn encodes_a_readable_node_tree() {
    let bvh = Bvh {
        joints: hips_and_spine(),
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

/// `bvh` as FBX, key arrays of `small` bytes and more streamed (`usize::MAX`: every array through fbxcel).
fn encode_with(bvh: &Bvh, small: usize) -> Vec<u8> {
    let out = array::Shared::new(Cursor::new(Vec::new()));
    let mut s = FbxStream::new(
        &header_of(bvh),
        bvh.num_frames(),
        FbxOptions::metres(),
        "t",
        Box::new(out.clone()),
        Box::new(Cursor::new(Vec::new())),
    )
    .unwrap();
    s.small_array_bytes = small;
    for f in 0..bvh.num_frames() {
        s.push(bvh.frame(f)).unwrap();
    }
    s.finish().unwrap();
    out.into_inner().unwrap().into_inner()
}

/// Every node of an FBX in file order: its depth, name and decoded attributes.
type Nodes = Vec<(usize, String, Vec<fbxcel::low::v7400::AttributeValue>)>;

fn decoded(bytes: &[u8]) -> Nodes {
    use fbxcel::pull_parser::v7400::attribute::loaders::DirectLoader;
    use fbxcel::pull_parser::v7400::Event;
    let mut parser =
        match fbxcel::pull_parser::any::AnyParser::from_seekable_reader(Cursor::new(bytes)) {
            Ok(fbxcel::pull_parser::any::AnyParser::V7400(p)) => p,
            Ok(_) | Err(_) => panic!("not a 7.4 FBX"),
        };
    let (mut nodes, mut depth) = (Vec::new(), 0);
    loop {
        match parser.next_event().unwrap() {
            Event::StartNode(node) => {
                let name = node.name().to_owned();
                let mut attrs = node.attributes();
                let mut values = Vec::new();
                while let Some(v) = attrs.load_next(DirectLoader).unwrap() {
                    values.push(v);
                }
                nodes.push((depth, name, values));
                depth += 1;
            }
            Event::EndNode => depth -= 1,
            Event::EndFbx(f) => {
                f.unwrap();
                return nodes;
            }
        }
    }
}

#[test]
fn long_curves_stream_to_the_same_nodes_and_keys() {
    use fbxcel::low::v7400::AttributeValue;
    let frames = 9000; // 72 kB of times, 36 kB of values per curve: both streamed
    let joints = hips_and_spine();
    let values: Vec<f32> = (0..frames * 9)
        .map(|i| ((i as f32 * 0.37).sin() * 40.0 * (1 + i % 9) as f32).round() / 8.0)
        .collect();
    let bvh = Bvh {
        joints,
        frame_time: 1.0 / 240.0,
        frames: values,
        num_channels: 9,
    };
    let (streamed, whole) = (
        encode(&bvh, &FbxOptions::metres(), "t").unwrap(),
        encode_with(&bvh, usize::MAX),
    );
    assert_ne!(streamed, whole, "the long curves were not streamed");
    let (a, b) = (decoded(&streamed), decoded(&whole));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!(x == y, "node {} ({}) differs", x.1, x.0);
    }
    // The keys themselves: every frame's time, and the Spine's Z rotation (its declared order, values as
    // they are) frame by frame.
    let arrays = |name: &str| -> Vec<&AttributeValue> {
        a.iter().filter(|n| n.1 == name).map(|n| &n.2[0]).collect()
    };
    let times = arrays("KeyTime");
    assert_eq!(times.len(), 9);
    let want: Vec<i64> = (0..frames).map(|f| ktime(f as f64 / 240.0)).collect();
    assert!(times
        .iter()
        .all(|t| **t == AttributeValue::ArrI64(want.clone())));
    // Curves: Hips rotation x, y, z; Hips translation x, y, z; Spine rotation x, y, z.
    let spine_z: Vec<f32> = (0..frames).map(|f| bvh.frame(f)[6]).collect();
    assert_eq!(*arrays("KeyValueFloat")[8], AttributeValue::ArrF32(spine_z));
    // A short take is written as before, to the byte.
    let short = Bvh {
        frames: bvh.frames[..100 * 9].to_vec(),
        ..bvh
    };
    assert_eq!(
        encode(&short, &FbxOptions::metres(), "t").unwrap(),
        encode_with(&short, usize::MAX)
    );
}
