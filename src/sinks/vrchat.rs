//! The VRChat OSC trackers sender: full-body tracking for VRChat (PC and standalone headsets) without SteamVR, as
//! VRChat documents its OSC trackers: `/tracking/trackers/1..8/position` and `/rotation`, plus
//! `/tracking/trackers/head/position` and `/rotation` (the head, which VRChat uses to align the trackers' space
//! with the headset's), each three float32 arguments, in Unity's frame (ours mirrored in X, as VMC), metres,
//! rotations as Euler degrees applied Z, then X, then Y (Unity's `Quaternion.Euler`).
//!
//! Trackers sit on the joints: 1 hips, 2 chest (UpperChest), 3 and 4 the left and right ankles (Foot), 5 and 6
//! the knees (LowerLeg), 7 and 8 the elbows (LowerArm), each with its bone's world rotation; the head is the
//! point between the eyes with the head's rotation. Positions are forward kinematics of the performer skeleton
//! once calibrated (the 1.75 m template before). One OSC message per datagram (no bundles), float32 only; the
//! socket is non-blocking, so a receiver that is slow or gone costs counted send errors, never a stall.

use super::body::{unity_position, unity_rotation, Body, BodySource};
use super::feed::LiveFeed;
use super::udp::Sender;
use super::{Sink, SinkStats};
use crate::formats::bvh::{quat_to_euler, Channel};
use glam::{Quat, Vec3};
use mocap_solve::humanoid::bone_index;
use mocap_solve::solver::SolvedPose;
use rosc::{OscMessage, OscPacket, OscType};
use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Where VRChat listens for OSC by default.
pub const DEFAULT_TARGET: &str = "127.0.0.1:9000";
/// Frames per second by default.
pub const DEFAULT_RATE_HZ: f32 = 60.0;

/// How to send.
#[derive(Debug, Clone)]
pub struct VrchatConfig {
    pub target: SocketAddr,
    pub rate_hz: f32,
}

impl VrchatConfig {
    pub fn new(target: &str, rate_hz: f32) -> anyhow::Result<Self> {
        let target = super::body::resolve(target, "VRChat")?;
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
            anyhow::bail!("--vrchat-rate {rate_hz}: give 0 < HZ <= 1000");
        }
        Ok(VrchatConfig { target, rate_hz })
    }
}

/// A tracker: its OSC name (`1`..`8`, `head`), the bone whose rotation it carries, where it sits.
#[derive(Debug, Clone, Copy)]
pub struct Tracker {
    pub id: &'static str,
    pub bone: &'static str,
    /// Between the eyes (the head) rather than at the bone's joint.
    pub between_eyes: bool,
}

/// The trackers, in the order they are sent each frame.
pub const TRACKERS: [Tracker; 9] = [
    Tracker {
        id: "1",
        bone: "Hips",
        between_eyes: false,
    },
    Tracker {
        id: "2",
        bone: "UpperChest",
        between_eyes: false,
    },
    Tracker {
        id: "3",
        bone: "LeftFoot",
        between_eyes: false,
    },
    Tracker {
        id: "4",
        bone: "RightFoot",
        between_eyes: false,
    },
    Tracker {
        id: "5",
        bone: "LeftLowerLeg",
        between_eyes: false,
    },
    Tracker {
        id: "6",
        bone: "RightLowerLeg",
        between_eyes: false,
    },
    Tracker {
        id: "7",
        bone: "LeftLowerArm",
        between_eyes: false,
    },
    Tracker {
        id: "8",
        bone: "RightLowerArm",
        between_eyes: false,
    },
    Tracker {
        id: "head",
        bone: "Head",
        between_eyes: true,
    },
];

/// Unity's Euler angles (degrees, x y z) of a Unity-frame rotation: `q = Ry(y)·Rx(x)·Rz(z)`, Z applied first;
/// `prev` keeps consecutive frames on the same branch.
pub fn unity_euler(q: Quat, prev: Option<[f32; 3]>) -> [f32; 3] {
    let order = [Channel::Yrotation, Channel::Xrotation, Channel::Zrotation];
    let [y, x, z] = quat_to_euler(q, order, prev.map(|[x, y, z]| [y, x, z]));
    [x, y, z]
}

/// Each tracker's position (Unity frame, metres) and rotation (Unity Euler degrees) for a pose.
pub fn tracker_poses(
    p: &SolvedPose,
    body: &Body,
    prev: Option<&[[f32; 3]; TRACKERS.len()]>,
) -> [(Vec3, [f32; 3]); TRACKERS.len()] {
    let pos = body.positions(p.root, &p.world);
    let mut out = [(Vec3::ZERO, [0.0; 3]); TRACKERS.len()];
    for (k, t) in TRACKERS.iter().enumerate() {
        let b = bone_index(t.bone).expect("a HumanBodyBones name");
        let at = if t.between_eyes {
            let (l, r) = (bone_index("LeftEye"), bone_index("RightEye"));
            match (l, r) {
                (Some(l), Some(r)) => (pos[l] + pos[r]) * 0.5,
                _ => pos[b],
            }
        } else {
            pos[b]
        };
        let q = unity_rotation(p.world[b].normalize());
        out[k] = (unity_position(at), unity_euler(q, prev.map(|v| v[k])));
    }
    out
}

/// The VRChat sink.
pub struct VrchatSender {
    cfg: VrchatConfig,
    sender: Sender,
    body: BodySource,
    prev: Option<[[f32; 3]; TRACKERS.len()]>,
}

impl VrchatSender {
    pub fn new(cfg: VrchatConfig, feed: Option<Arc<LiveFeed>>) -> anyhow::Result<Self> {
        Ok(VrchatSender {
            sender: Sender::new(cfg.target, "VRChat")?,
            body: BodySource::new(feed),
            prev: None,
            cfg,
        })
    }
}

fn message(addr: String, v: [f32; 3]) -> Option<Vec<u8>> {
    let args = v
        .iter()
        .map(|x| OscType::Float(if x.is_finite() { *x } else { 0.0 }))
        .collect();
    rosc::encoder::encode(&OscPacket::Message(OscMessage { addr, args })).ok()
}

impl Sink for VrchatSender {
    fn name(&self) -> String {
        "vrchat".into()
    }

    fn run(
        &mut self,
        rx: &crossbeam_channel::Receiver<SolvedPose>,
        stop: &AtomicBool,
        stats: &SinkStats,
    ) {
        let (body, sender, prev) = (&mut self.body, &self.sender, &mut self.prev);
        super::pace::run_paced(self.cfg.rate_hz, rx, stop, stats, |p| {
            body.refresh();
            if !body.ready() {
                return false;
            }
            let poses = tracker_poses(p, &body.body, prev.as_ref());
            let mut angles = [[0.0; 3]; TRACKERS.len()];
            let mut ok = true;
            for (k, (t, (at, euler))) in TRACKERS.iter().zip(poses).enumerate() {
                angles[k] = euler;
                let base = format!("/tracking/trackers/{}", t.id);
                for (addr, v) in [
                    (format!("{base}/position"), at.to_array()),
                    (format!("{base}/rotation"), euler),
                ] {
                    match message(addr, v) {
                        Some(d) => ok &= sender.send(&d, stats),
                        None => ok = false,
                    }
                }
            }
            *prev = Some(angles);
            ok
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unity_euler_composes_z_then_x_then_y() {
        let cases = [
            [10.0f32, 20.0, 30.0],
            [-45.0, 170.0, 5.0],
            [80.0, -30.0, -120.0],
            [0.0, 0.0, 0.0],
        ];
        for [x, y, z] in cases {
            let q = Quat::from_rotation_y(y.to_radians())
                * Quat::from_rotation_x(x.to_radians())
                * Quat::from_rotation_z(z.to_radians());
            let e = unity_euler(q, None);
            let back = Quat::from_rotation_y(e[1].to_radians())
                * Quat::from_rotation_x(e[0].to_radians())
                * Quat::from_rotation_z(e[2].to_radians());
            assert!(back.dot(q).abs() > 1.0 - 1e-6, "{:?} -> {e:?}", [x, y, z]);
            assert!(
                (e[0] - x).abs() < 1e-3 && (e[2] - z).abs() < 1e-3 || x.abs() > 90.0,
                "{e:?}"
            );
        }
    }

    #[test]
    fn t_pose_trackers_sit_on_the_mirrored_joints() {
        let body = Body::template();
        let p = SolvedPose {
            root: Vec3::new(0.3, body.hip_height, 1.0),
            ..SolvedPose::default()
        };
        let t = tracker_poses(&p, &body, None);
        // Hips: X mirrored; the left foot (+X in our frame) is at -X in Unity's.
        assert!((t[0].0 - Vec3::new(-0.3, body.hip_height, 1.0)).length() < 1e-6);
        assert!(
            t[2].0.x < -0.3 && t[3].0.x > -0.3,
            "{:?} {:?}",
            t[2].0,
            t[3].0
        );
        assert!(
            t[8].0.y > 1.5 && t[8].0.z > 1.0,
            "head between the eyes, in front of the neck: {:?}",
            t[8].0
        );
        for (_, e) in t {
            assert_eq!(e, [0.0; 3]);
        }
    }
}
