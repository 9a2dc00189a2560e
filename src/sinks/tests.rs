//! Unit tests of the sink queue policy and the VMC frame encoding.

use super::vmc::{to_unity_position, to_unity_rotation, FrameEncoder};
use super::*;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::BONES;
use rosc::{OscPacket, OscType};
use std::time::Duration;

/// A sink that takes nothing until released, then records every pose left in its queue.
struct Stuck {
    release: Arc<AtomicBool>,
    got: Arc<std::sync::Mutex<Vec<u64>>>,
}

impl Sink for Stuck {
    fn name(&self) -> String {
        "stuck".into()
    }
    fn run(&mut self, rx: &Receiver<SolvedPose>, _stop: &AtomicBool, _stats: &SinkStats) {
        while !self.release.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(1));
        }
        while let Ok(p) = rx.recv_timeout(Duration::from_millis(200)) {
            self.got.lock().unwrap().push(p.seq);
        }
    }
}

#[test]
fn a_full_queue_drops_the_oldest_and_never_blocks() {
    let release = Arc::new(AtomicBool::new(false));
    let got = Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut sinks = Sinks::new();
    let stats = sinks
        .spawn(
            Stuck {
                release: release.clone(),
                got: got.clone(),
            },
            4,
        )
        .unwrap();
    for seq in 0..100 {
        sinks.push(&SolvedPose {
            seq,
            ..SolvedPose::default()
        });
    }
    assert_eq!(stats.queued.load(Ordering::Relaxed), 100);
    assert_eq!(stats.dropped.load(Ordering::Relaxed), 96);
    release.store(true, Ordering::Relaxed);
    sinks.finish();
    assert_eq!(*got.lock().unwrap(), vec![96, 97, 98, 99]);
}

fn flatten(p: OscPacket, out: &mut Vec<rosc::OscMessage>) {
    match p {
        OscPacket::Message(m) => out.push(m),
        OscPacket::Bundle(b) => b.content.into_iter().for_each(|c| flatten(c, out)),
    }
}

#[test]
fn a_frame_is_every_bone_in_float32_bundles_under_the_limit() {
    let mut pose = SolvedPose {
        root: Vec3::new(0.1, 0.9, -0.2),
        t_us: 5_000_000,
        ..SolvedPose::default()
    };
    pose.local[3] = Quat::from_rotation_y(0.5);
    for max in [8192, 1024] {
        let mut enc = FrameEncoder::new(max);
        let grams = enc.datagrams(&pose).unwrap();
        assert!(grams.iter().all(|g| g.len() <= max), "{max}");
        if max == 1024 {
            assert!(grams.len() > 1);
        }
        let mut msgs = Vec::new();
        for g in &grams {
            flatten(rosc::decoder::decode_udp(g).unwrap().1, &mut msgs);
        }
        let bones: Vec<&str> = msgs
            .iter()
            .filter(|m| m.addr == "/VMC/Ext/Bone/Pos")
            .filter_map(|m| match &m.args[0] {
                OscType::String(s) => Some(s.as_str()),
                _ => None,
            })
            .collect();
        assert_eq!(bones, BONES.to_vec());
        assert!(msgs
            .iter()
            .flat_map(|m| &m.args)
            .all(|a| matches!(a, OscType::String(_) | OscType::Float(_) | OscType::Int(_))));
        let hips = msgs
            .iter()
            .find(|m| m.args.first() == Some(&OscType::String("Hips".into())))
            .unwrap();
        assert_eq!(
            hips.args[1..4],
            [
                OscType::Float(-0.1),
                OscType::Float(0.9),
                OscType::Float(-0.2)
            ]
        );
        assert_eq!(msgs.last().unwrap().addr, "/VMC/Ext/T");
    }
}

#[test]
fn unity_frame_mirrors_x() {
    assert_eq!(
        to_unity_position(Vec3::new(1.0, 2.0, 3.0)),
        [-1.0, 2.0, 3.0]
    );
    // A turn about Y (left-handed: the sign flips) and about X (kept).
    let q = Quat::from_rotation_y(0.3);
    let u = to_unity_rotation(q);
    assert_eq!(u, [0.0, -q.y, 0.0, q.w]);
    let q = Quat::from_rotation_x(0.3);
    assert_eq!(to_unity_rotation(q), [q.x, 0.0, 0.0, q.w]);
}

#[test]
fn the_template_encoding_is_the_rosc_encoding_byte_for_byte() {
    // A few poses: rest, turned bones, a moved root, unnormalized rotations, time going on (the first frame's
    // time is the origin of /VMC/Ext/T).
    let mut poses = Vec::new();
    for k in 0..5u64 {
        let mut p = SolvedPose {
            root: Vec3::new(0.1 * k as f32, 0.9 + 0.01 * k as f32, -0.2),
            t_us: 7_000_000 + k * 1_234_567,
            ..SolvedPose::default()
        };
        for (i, q) in p.local.iter_mut().enumerate() {
            let a = 0.1 * (i as f32 + k as f32);
            *q = Quat::from_euler(glam::EulerRot::YXZ, a, -0.5 * a, 0.25 * a)
                * (1.0 + 0.1 * k as f32);
        }
        poses.push(p);
    }
    for max in [8192, 1024, 300] {
        let (mut fast, mut reference) = (FrameEncoder::new(max), FrameEncoder::new(max));
        for (k, p) in poses.iter().enumerate() {
            let want = reference.datagrams(p).unwrap();
            let got = fast.encode(p).unwrap();
            assert_eq!(got, want.as_slice(), "max {max}, pose {k}");
        }
    }
}
