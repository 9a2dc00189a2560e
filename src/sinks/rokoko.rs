//! The Rokoko Studio Live sender: the pose as Studio's JSON v3 over UDP, one LZ4 frame per datagram, as Rokoko's
//! open-source plugins (Unreal Live Link, Unity, Blender, Maya, Cinema 4D) and Warudo receive it from Studio.
//!
//! What the receivers read (their sources): `version` (3; a `trackers` key would make Blender take it for v2, so
//! there is none), `fps`, `scene.timestamp` (seconds: the pose's time on the suit's clock), `scene.actors`, `scene.props` (empty); an actor's `name`
//! (the performer's), `color`, `meta` {`hasGloves`, `hasLeftGlove`, `hasRightGlove`, `hasBody`, `hasFace`} (Unity
//! animates only when `hasBody` or `hasGloves` is set; Blender drives the fingers only with `hasGloves`),
//! `dimensions` {`totalHeight`, `hipHeight`} (metres; Blender and Unity scale the hips' position by it) and
//! `body`: Studio's joint names (`hip`, `spine`, `chest` = UpperChest, `leftUpLeg`, `leftThumbMedial` =
//! Intermediate, ..., the toe ends and finger tips), each `position` {x,y,z} and `rotation` {x,y,z,w}.
//!
//! Frames: Unity's (ours mirrored in X, as VMC). A joint's position is its world position (forward kinematics of
//! the performer skeleton once calibrated, the 1.75 m template before); its rotation is the bone's world rotation
//! from the T-pose, mirrored, times Studio's own T-pose rotation for that bone (the reference pose every plugin
//! divides out again: Unity's `SmartsuitTPose`, Blender's `animation_lists`). A tip's rotation is its bone's.
//!
//! Datagrams: the JSON compressed as one LZ4 frame with the content size in its header (Unity's plugin sizes its
//! buffer from it), at most [`MAX_DATAGRAM`] bytes (Unreal and Blender receive into 32 KiB); a larger frame is
//! not sent and counts as an error. Rate: at most 100 Hz (Blender reads at most 100 datagrams a second).

use super::body::{unity_position, unity_rotation, BodySource};
use super::feed::LiveFeed;
use super::udp::Sender;
use super::{Sink, SinkStats};
use glam::Quat;
use mocap_solve::humanoid::bone_index;
use mocap_solve::solver::SolvedPose;
use std::fmt::Write as _;
use std::io::Write as _;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Where Rokoko's plugins listen by default.
pub const DEFAULT_TARGET: &str = "127.0.0.1:14043";
/// Largest datagram sent: Unreal's Live Link source and Blender receive into 32 KiB.
pub const MAX_DATAGRAM: usize = 32 * 1024;
/// Frames per second by default.
pub const DEFAULT_RATE_HZ: f32 = 60.0;
/// Fastest rate accepted: Blender's receiver reads at most 100 datagrams a second.
pub const MAX_RATE_HZ: f32 = 100.0;
/// The actor's name when the performer has none.
pub const DEFAULT_ACTOR: &str = "mocapd";

/// How to send.
#[derive(Debug, Clone)]
pub struct RokokoConfig {
    pub target: SocketAddr,
    pub rate_hz: f32,
    /// The actor's name: the performer's.
    pub actor: String,
}

impl RokokoConfig {
    pub fn new(target: &str, rate_hz: f32, actor: Option<&str>) -> anyhow::Result<Self> {
        let target = super::body::resolve(target, "Rokoko")?;
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_RATE_HZ) {
            anyhow::bail!(
                "--rokoko-rate {rate_hz}: give 0 < HZ <= {MAX_RATE_HZ} (Blender's receiver reads at most 100 datagrams a second)"
            );
        }
        Ok(RokokoConfig {
            target,
            rate_hz,
            actor: actor.unwrap_or(DEFAULT_ACTOR).to_owned(),
        })
    }
}

/// What a Studio joint carries: a bone's joint, or the end (tail) of a bone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Place {
    Joint(usize),
    Tip(usize),
}

/// A Studio joint: its name, where it is on our body, Studio's T-pose rotation for it (Unity frame, x y z w).
#[derive(Debug, Clone, Copy)]
pub struct StudioJoint {
    pub name: &'static str,
    pub place: Place,
    pub tpose: [f32; 4],
}

const H: f32 = std::f32::consts::FRAC_1_SQRT_2;
const UP: [f32; 4] = [0.0, 0.0, 1.0, 0.0];
const L_ARM: [f32; 4] = [-0.5, -0.5, 0.5, -0.5];
const R_ARM: [f32; 4] = [0.5, -0.5, 0.5, 0.5];
const L_LEG: [f32; 4] = [0.0, H, 0.0, H];
const R_LEG: [f32; 4] = [0.0, -H, 0.0, H];
const L_FOOT: [f32; 4] = [0.0, H, -H, 0.0];
const R_FOOT: [f32; 4] = [0.0, -H, H, 0.0];
const L_THUMB1: [f32; 4] = [-0.56098, -0.70106, 0.43046, -0.0923];
const L_THUMB: [f32; 4] = [-0.65328, -0.65328, 0.2706, -0.2706];
const R_THUMB1: [f32; 4] = [0.56099, -0.70106, 0.43046, 0.0923];
const R_THUMB: [f32; 4] = [0.65328, -0.65328, 0.2706, 0.2706];

/// Studio's finger joints (proximal, medial = our Intermediate, distal, tip) per finger of ours.
const FINGERS: [(&str, [&str; 4]); 10] = [
    (
        "LeftThumb",
        [
            "leftThumbProximal",
            "leftThumbMedial",
            "leftThumbDistal",
            "leftThumbTip",
        ],
    ),
    (
        "LeftIndex",
        [
            "leftIndexProximal",
            "leftIndexMedial",
            "leftIndexDistal",
            "leftIndexTip",
        ],
    ),
    (
        "LeftMiddle",
        [
            "leftMiddleProximal",
            "leftMiddleMedial",
            "leftMiddleDistal",
            "leftMiddleTip",
        ],
    ),
    (
        "LeftRing",
        [
            "leftRingProximal",
            "leftRingMedial",
            "leftRingDistal",
            "leftRingTip",
        ],
    ),
    (
        "LeftLittle",
        [
            "leftLittleProximal",
            "leftLittleMedial",
            "leftLittleDistal",
            "leftLittleTip",
        ],
    ),
    (
        "RightThumb",
        [
            "rightThumbProximal",
            "rightThumbMedial",
            "rightThumbDistal",
            "rightThumbTip",
        ],
    ),
    (
        "RightIndex",
        [
            "rightIndexProximal",
            "rightIndexMedial",
            "rightIndexDistal",
            "rightIndexTip",
        ],
    ),
    (
        "RightMiddle",
        [
            "rightMiddleProximal",
            "rightMiddleMedial",
            "rightMiddleDistal",
            "rightMiddleTip",
        ],
    ),
    (
        "RightRing",
        [
            "rightRingProximal",
            "rightRingMedial",
            "rightRingDistal",
            "rightRingTip",
        ],
    ),
    (
        "RightLittle",
        [
            "rightLittleProximal",
            "rightLittleMedial",
            "rightLittleDistal",
            "rightLittleTip",
        ],
    ),
];

/// Studio's body joints, in the order its JSON lists them, with the T-pose rotations of Studio's reference actor
/// (from Rokoko's Unity plugin `SmartsuitTPose` and Blender plugin `animation_lists`, which agree).
pub fn studio_joints() -> Vec<StudioJoint> {
    let b = |n: &str| bone_index(n).expect("a HumanBodyBones name");
    let mut v = vec![
        ("hip", Place::Joint(b("Hips")), [0.0, 0.0, 0.0, 1.0]),
        ("spine", Place::Joint(b("Spine")), UP),
        ("chest", Place::Joint(b("UpperChest")), UP),
        ("neck", Place::Joint(b("Neck")), UP),
        ("head", Place::Joint(b("Head")), UP),
        (
            "leftShoulder",
            Place::Joint(b("LeftShoulder")),
            [0.0, 0.0, H, -H],
        ),
        ("leftUpperArm", Place::Joint(b("LeftUpperArm")), L_ARM),
        ("leftLowerArm", Place::Joint(b("LeftLowerArm")), L_ARM),
        ("leftHand", Place::Joint(b("LeftHand")), L_ARM),
        (
            "rightShoulder",
            Place::Joint(b("RightShoulder")),
            [0.0, 0.0, H, H],
        ),
        ("rightUpperArm", Place::Joint(b("RightUpperArm")), R_ARM),
        ("rightLowerArm", Place::Joint(b("RightLowerArm")), R_ARM),
        ("rightHand", Place::Joint(b("RightHand")), R_ARM),
        ("leftUpLeg", Place::Joint(b("LeftUpperLeg")), L_LEG),
        ("leftLeg", Place::Joint(b("LeftLowerLeg")), L_LEG),
        ("leftFoot", Place::Joint(b("LeftFoot")), L_FOOT),
        ("leftToe", Place::Joint(b("LeftToes")), L_FOOT),
        ("leftToeEnd", Place::Tip(b("LeftToes")), L_FOOT),
        ("rightUpLeg", Place::Joint(b("RightUpperLeg")), R_LEG),
        ("rightLeg", Place::Joint(b("RightLowerLeg")), R_LEG),
        ("rightFoot", Place::Joint(b("RightFoot")), R_FOOT),
        ("rightToe", Place::Joint(b("RightToes")), R_FOOT),
        ("rightToeEnd", Place::Tip(b("RightToes")), R_FOOT),
    ];
    let mut fingers = Vec::new();
    for (ours, studio) in FINGERS {
        let left = ours.starts_with("Left");
        let (arm, thumb1, thumb) = if left {
            (L_ARM, L_THUMB1, L_THUMB)
        } else {
            (R_ARM, R_THUMB1, R_THUMB)
        };
        let is_thumb = ours.ends_with("Thumb");
        let t = |k: usize| match (is_thumb, k) {
            (true, 0) => thumb1,
            (true, _) => thumb,
            _ => arm,
        };
        let seg = |s: &str| b(&format!("{ours}{s}"));
        fingers.push((studio[0], Place::Joint(seg("Proximal")), t(0)));
        fingers.push((studio[1], Place::Joint(seg("Intermediate")), t(1)));
        fingers.push((studio[2], Place::Joint(seg("Distal")), t(2)));
        fingers.push((studio[3], Place::Tip(seg("Distal")), t(2)));
    }
    v.extend(fingers);
    v.into_iter()
        .map(|(name, place, tpose)| StudioJoint { name, place, tpose })
        .collect()
}

/// One frame of Studio JSON v3 into datagrams.
pub struct FrameEncoder {
    joints: Vec<StudioJoint>,
    tpose: Vec<Quat>,
    actor: String,
    fps: f32,
    json: String,
}

/// A finite number for JSON (receivers' parsers refuse NaN).
fn num(v: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

impl FrameEncoder {
    pub fn new(actor: &str, fps: f32) -> Self {
        let joints = studio_joints();
        let tpose = joints
            .iter()
            .map(|j| Quat::from_array(j.tpose).normalize())
            .collect();
        FrameEncoder {
            joints,
            tpose,
            actor: actor.to_owned(),
            fps,
            json: String::with_capacity(16 * 1024),
        }
    }

    /// The frame's JSON (valid until the next call).
    pub fn json(&mut self, p: &SolvedPose, body: &super::body::Body, gloves: (bool, bool)) -> &str {
        // The suit's clock in seconds: the receivers use its steps (Blender adds up the deltas).
        let t = p.t_us as f64 * 1e-6;
        let pos = body.positions(p.root, &p.world);
        let j = &mut self.json;
        j.clear();
        let name = serde_json::to_string(&self.actor).unwrap_or_else(|_| "\"mocapd\"".into());
        let _ = write!(
            j,
            "{{\"version\":3,\"fps\":{},\"scene\":{{\"timestamp\":{t},\"actors\":[{{\"name\":{name},\"color\":[255,128,0],\
             \"meta\":{{\"hasGloves\":{},\"hasLeftGlove\":{},\"hasRightGlove\":{},\"hasBody\":true,\"hasFace\":false}},\
             \"dimensions\":{{\"totalHeight\":{},\"hipHeight\":{}}},\"body\":{{",
            num(self.fps),
            gloves.0 || gloves.1,
            gloves.0,
            gloves.1,
            num(body.height),
            num(body.hip_height),
        );
        for (k, (sj, tp)) in self.joints.iter().zip(&self.tpose).enumerate() {
            let (bone, at) = match sj.place {
                Place::Joint(b) => (b, pos[b]),
                Place::Tip(b) => (b, body.tip(&pos, &p.world, b)),
            };
            let x = unity_position(at);
            let q = (unity_rotation(p.world[bone].normalize()) * *tp).normalize();
            let _ = write!(
                j,
                "{}\"{}\":{{\"position\":{{\"x\":{},\"y\":{},\"z\":{}}},\"rotation\":{{\"x\":{},\"y\":{},\"z\":{},\"w\":{}}}}}",
                if k == 0 { "" } else { "," },
                sj.name,
                num(x.x),
                num(x.y),
                num(x.z),
                num(q.x),
                num(q.y),
                num(q.z),
                num(q.w)
            );
        }
        j.push_str("}}],\"props\":[]}}");
        &self.json
    }

    /// The frame as one LZ4 frame with its content size in the header.
    pub fn datagram(
        &mut self,
        p: &SolvedPose,
        body: &super::body::Body,
        gloves: (bool, bool),
    ) -> anyhow::Result<Vec<u8>> {
        let json = self.json(p, body, gloves).as_bytes();
        let info = lz4_flex::frame::FrameInfo::new().content_size(Some(json.len() as u64));
        let mut enc = lz4_flex::frame::FrameEncoder::with_frame_info(
            info,
            Vec::with_capacity(json.len() / 2),
        );
        enc.write_all(json)?;
        Ok(enc.finish()?)
    }
}

/// The Rokoko Studio Live sink.
pub struct RokokoSender {
    cfg: RokokoConfig,
    sender: Sender,
    enc: FrameEncoder,
    body: BodySource,
}

impl RokokoSender {
    /// Opens a non-blocking UDP socket for `cfg.target`; the performer's skeleton and gloves come from `feed`.
    pub fn new(cfg: RokokoConfig, feed: Option<Arc<LiveFeed>>) -> anyhow::Result<Self> {
        Ok(RokokoSender {
            sender: Sender::new(cfg.target, "Rokoko")?,
            enc: FrameEncoder::new(&cfg.actor, cfg.rate_hz),
            body: BodySource::new(feed),
            cfg,
        })
    }
}

impl Sink for RokokoSender {
    fn name(&self) -> String {
        "rokoko".into()
    }

    fn run(
        &mut self,
        rx: &crossbeam_channel::Receiver<SolvedPose>,
        stop: &AtomicBool,
        stats: &SinkStats,
    ) {
        let (enc, body, sender) = (&mut self.enc, &mut self.body, &self.sender);
        super::pace::run_paced(self.cfg.rate_hz, rx, stop, stats, |p| {
            body.refresh();
            if !body.ready() {
                return false;
            }
            let gloves = body.gloves();
            match enc.datagram(p, &body.body, gloves) {
                Ok(d) if d.len() <= MAX_DATAGRAM => sender.send(&d, stats),
                _ => {
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    false
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sinks::body::Body;

    #[test]
    fn studio_joints_cover_the_plugins_names_once() {
        let joints = studio_joints();
        let names: Vec<&str> = joints.iter().map(|j| j.name).collect();
        // Blender's animation_lists (body and glove bones) and Unity's BodyFrame fields, tips and toe ends included.
        for n in [
            "hip",
            "spine",
            "chest",
            "neck",
            "head",
            "leftShoulder",
            "leftUpperArm",
            "leftLowerArm",
            "leftHand",
            "rightShoulder",
            "rightUpperArm",
            "rightLowerArm",
            "rightHand",
            "leftUpLeg",
            "leftLeg",
            "leftFoot",
            "leftToe",
            "leftToeEnd",
            "rightUpLeg",
            "rightLeg",
            "rightFoot",
            "rightToe",
            "rightToeEnd",
            "leftThumbProximal",
            "leftThumbMedial",
            "leftThumbDistal",
            "leftThumbTip",
            "leftLittleMedial",
            "rightIndexProximal",
            "rightRingDistal",
            "rightLittleTip",
        ] {
            assert_eq!(names.iter().filter(|x| **x == n).count(), 1, "{n}");
        }
        assert_eq!(joints.len(), 23 + 40);
        for j in &joints {
            let q = Quat::from_array(j.tpose);
            assert!((q.length() - 1.0).abs() < 1e-3, "{}: {q}", j.name);
        }
    }

    #[test]
    fn t_pose_sends_studios_own_t_pose_and_one_lz4_frame() {
        let body = Body::template();
        let mut enc = FrameEncoder::new("Ana", 60.0);
        let p = SolvedPose {
            root: glam::Vec3::new(0.5, body.hip_height, -0.25),
            ..SolvedPose::default()
        };
        let v: serde_json::Value =
            serde_json::from_str(enc.json(&p, &body, (false, true))).unwrap();
        assert_eq!(v["version"], 3);
        let actor = &v["scene"]["actors"][0];
        assert_eq!(actor["name"], "Ana");
        assert_eq!(actor["meta"]["hasGloves"], true);
        assert_eq!(actor["meta"]["hasLeftGlove"], false);
        let hip = &actor["body"]["hip"];
        assert!((hip["position"]["x"].as_f64().unwrap() + 0.5).abs() < 1e-6);
        for j in studio_joints() {
            let r = &actor["body"][j.name]["rotation"];
            let q = Quat::from_xyzw(
                r["x"].as_f64().unwrap() as f32,
                r["y"].as_f64().unwrap() as f32,
                r["z"].as_f64().unwrap() as f32,
                r["w"].as_f64().unwrap() as f32,
            );
            assert!(
                q.dot(Quat::from_array(j.tpose).normalize()).abs() > 1.0 - 1e-6,
                "{}",
                j.name
            );
        }
        let d = enc.datagram(&p, &body, (false, false)).unwrap();
        // LZ4 frame magic, FLG with the content-size bit, the size itself.
        assert_eq!(&d[..4], &[0x04, 0x22, 0x4d, 0x18]);
        assert_ne!(d[4] & 0x08, 0);
        let size = u64::from_le_bytes(d[6..14].try_into().unwrap());
        assert_eq!(size as usize, enc.json.len());
        assert!(d.len() < MAX_DATAGRAM);
    }
}
