//! Foxglove's well-known schemas as we publish them, live (the web sink) and in takes (the recorder): a solved
//! pose as `foxglove.FrameTransforms`, plus our own `mocap.SensorValues` and `mocap.Status` JSON schemas.
//!
//! Frames: Foxglove is Z up, right-handed; our humanoid frame is Y up, metres, facing +Z. A fixed `world` →
//! `root` transform (+90° about X, taking our +Y to Foxglove's +Z) stands the performer upright; then `root` →
//! `Hips` carries the solved root position and the hips' rotation, and every other bone is `parent` → `bone`
//! with its rest offset (the performer skeleton) and its local rotation. Frame ids are HumanBodyBones names.
//! The encoder writes into a reused buffer: no allocation per pose once warm.

use glam::{Quat, Vec3};
use mocap_solve::humanoid::BONES;
use mocap_solve::skeleton::Skeleton;
use std::io::Write;

/// Schema name of the transforms channel (must match exactly for Foxglove's 3D panel).
pub const FRAME_TRANSFORMS: &str = "foxglove.FrameTransforms";
/// Topic of the transforms, live and in takes.
pub const TOPIC_TF: &str = "/tf";
/// The frame above everything (Z up).
pub const WORLD_FRAME: &str = "world";
/// The humanoid's Y-up frame under `world`.
pub const ROOT_FRAME: &str = "root";
/// Transforms per pose: world→root plus one per bone.
pub const TRANSFORMS: usize = BONES.len() + 1;

/// JSON Schema of `foxglove.FrameTransforms` (the fields Foxglove's schema requires).
pub const FRAME_TRANSFORMS_SCHEMA: &str = r##"{
  "title": "foxglove.FrameTransforms",
  "description": "An array of FrameTransform messages",
  "$comment": "Generated from FrameTransforms by @foxglove/message-schemas; written by mocapd",
  "type": "object",
  "properties": {
    "transforms": {
      "type": "array",
      "items": {
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
          "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
              "sec": { "type": "integer", "minimum": 0 },
              "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
            },
            "description": "Timestamp of transform"
          },
          "parent_frame_id": { "type": "string", "description": "Name of the parent frame" },
          "child_frame_id": { "type": "string", "description": "Name of the child frame" },
          "translation": {
            "title": "foxglove.Vector3",
            "description": "Translation component of the transform",
            "type": "object",
            "properties": {
              "x": { "type": "number" },
              "y": { "type": "number" },
              "z": { "type": "number" }
            }
          },
          "rotation": {
            "title": "foxglove.Quaternion",
            "description": "Rotation component of the transform",
            "type": "object",
            "properties": {
              "x": { "type": "number" },
              "y": { "type": "number" },
              "z": { "type": "number" },
              "w": { "type": "number" }
            }
          }
        }
      },
      "description": "Array of transforms"
    }
  }
}"##;

/// Schema name of a device's raw sensor channel.
pub const SENSOR_VALUES: &str = "mocap.SensorValues";
/// JSON Schema of `mocap.SensorValues`.
pub const SENSOR_VALUES_SCHEMA: &str = r##"{
  "title": "mocap.SensorValues",
  "description": "The newest raw sample of one device: channel words (suit: bits 0..13 value, bit 14 MAG, bit 15 STALE) or glove sensor counts",
  "type": "object",
  "properties": {
    "timestamp": { "type": "object", "properties": { "sec": { "type": "integer" }, "nsec": { "type": "integer" } } },
    "device": { "type": "string" },
    "seq": { "type": "integer" },
    "t_us": { "type": "integer", "description": "device clock (suit µs) or 0" },
    "values": { "type": "array", "items": { "type": "integer" } },
    "quat": { "type": ["array", "null"], "items": { "type": "integer" }, "description": "pelvis w,x,y,z Q14" },
    "feet": { "type": ["integer", "null"], "description": "foot switch bits" }
  }
}"##;

/// Schema name of the device status channel.
pub const STATUS: &str = "mocap.Status";
/// JSON Schema of `mocap.Status`.
pub const STATUS_SCHEMA: &str = r##"{
  "title": "mocap.Status",
  "description": "Capture status once per interval: per device rate, lost samples, decode errors, battery, latency; sinks' counters; recording",
  "type": "object",
  "properties": {
    "elapsed_s": { "type": "number" },
    "poses": { "type": "integer" },
    "devices": { "type": "array", "items": { "type": "object" } },
    "sinks": { "type": "array", "items": { "type": "object" } },
    "recording": { "type": ["string", "null"] },
    "recorder_drops": { "type": "integer" },
    "performer": { "type": ["string", "null"] }
  }
}"##;

/// The rotation that stands our Y-up humanoid upright in Foxglove's Z-up world (+90° about X).
pub fn y_up_to_z_up() -> Quat {
    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
}

/// Writes `FrameTransforms` JSON for solved poses on one skeleton.
pub struct TfEncoder {
    parents: [Option<usize>; BONES.len()],
    offsets: [Vec3; BONES.len()],
    buf: Vec<u8>,
    /// `{"timestamp":{…},"parent_frame_id":"`, the opening every transform of one pose shares (reused).
    head: Vec<u8>,
}

impl TfEncoder {
    /// Bone offsets and parents from `skel` (joints in HumanBodyBones order, as the solver's).
    pub fn new(skel: &Skeleton) -> Self {
        let mut parents = [None; BONES.len()];
        let mut offsets = [Vec3::ZERO; BONES.len()];
        for (i, name) in BONES.iter().enumerate() {
            if let Some(j) = skel.joints().iter().find(|j| j.name == *name) {
                offsets[i] = j.offset;
                parents[i] = j
                    .parent
                    .and_then(|p| skel.joints().get(p))
                    .and_then(|pj| BONES.iter().position(|b| *b == pj.name));
            }
        }
        TfEncoder {
            parents,
            offsets,
            buf: Vec::with_capacity(16 * 1024),
            head: Vec::with_capacity(64),
        }
    }

    /// The template skeleton of a 1.75 m performer (before a calibration gives the real one).
    pub fn template() -> Self {
        Self::new(&mocap_solve::humanoid::skeleton(
            &mocap_solve::humanoid::Proportions::for_height(1.75),
        ))
    }

    /// One pose as `foxglove.FrameTransforms` JSON, stamped `time_ns` (ns since the UNIX epoch).
    pub fn encode(&mut self, time_ns: u64, root: Vec3, local: &[Quat; BONES.len()]) -> &[u8] {
        let (sec, nsec) = (time_ns / 1_000_000_000, time_ns % 1_000_000_000);
        let head = &mut self.head;
        head.clear();
        let _ = write!(
            head,
            "{{\"timestamp\":{{\"sec\":{sec},\"nsec\":{nsec}}},\"parent_frame_id\":\""
        );
        let b = &mut self.buf;
        b.clear();
        b.extend_from_slice(b"{\"transforms\":[");
        let up = y_up_to_z_up();
        write_tf(b, head, WORLD_FRAME, ROOT_FRAME, Vec3::ZERO, up);
        for (i, name) in BONES.iter().enumerate() {
            let (parent, t) = match (i, self.parents[i]) {
                (0, _) => (ROOT_FRAME, root),
                (_, Some(p)) => (BONES[p], self.offsets[i]),
                (_, None) => (ROOT_FRAME, self.offsets[i]),
            };
            b.push(b',');
            write_tf(b, head, parent, name, t, local[i].normalize());
        }
        b.extend_from_slice(b"]}");
        &self.buf
    }
}

/// The shortest text that reads back as `v` (zmij, as serde_json's own; a non-finite value, which JSON cannot
/// hold, as 0), instead of `write!`'s float formatting, which was about a fifth of the recorder's CPU at 1 kHz:
/// the recorder writes 392 numbers per pose into `/tf`.
fn num(b: &mut Vec<u8>, v: f32) {
    let v = if v.is_finite() { v } else { 0.0 };
    b.extend_from_slice(zmij::Buffer::new().format_finite(v).as_bytes());
}

fn write_tf(b: &mut Vec<u8>, head: &[u8], parent: &str, child: &str, t: Vec3, q: Quat) {
    b.extend_from_slice(head);
    b.extend_from_slice(parent.as_bytes());
    b.extend_from_slice(b"\",\"child_frame_id\":\"");
    b.extend_from_slice(child.as_bytes());
    b.extend_from_slice(b"\",\"translation\":{\"x\":");
    num(b, t.x);
    b.extend_from_slice(b",\"y\":");
    num(b, t.y);
    b.extend_from_slice(b",\"z\":");
    num(b, t.z);
    b.extend_from_slice(b"},\"rotation\":{\"x\":");
    num(b, q.x);
    b.extend_from_slice(b",\"y\":");
    num(b, q.y);
    b.extend_from_slice(b",\"z\":");
    num(b, q.z);
    b.extend_from_slice(b",\"w\":");
    num(b, q.w);
    b.extend_from_slice(b"}}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_transforms_hold_every_bone_upright() {
        let mut enc = TfEncoder::template();
        let mut local = [Quat::IDENTITY; BONES.len()];
        local[10] = Quat::from_rotation_z(0.3);
        let json = enc
            .encode(1_700_000_000_123_456_789, Vec3::new(0.0, 0.9, 0.1), &local)
            .to_vec();
        let v: serde_json::Value = serde_json::from_slice(&json).unwrap();
        let t = v["transforms"].as_array().unwrap();
        assert_eq!(t.len(), TRANSFORMS);
        assert_eq!(t[0]["parent_frame_id"], WORLD_FRAME);
        assert_eq!(t[1]["child_frame_id"], "Hips");
        assert_eq!(t[1]["parent_frame_id"], ROOT_FRAME);
        assert_eq!(t[1]["translation"]["y"].as_f64().unwrap() as f32, 0.9);
        assert_eq!(t[0]["timestamp"]["sec"], 1_700_000_000);
        assert_eq!(t[0]["timestamp"]["nsec"], 123_456_789);
        let names: Vec<&str> = t[1..]
            .iter()
            .map(|x| x["child_frame_id"].as_str().unwrap())
            .collect();
        assert_eq!(names, BONES.to_vec());
        // LeftUpperArm hangs off LeftShoulder.
        assert_eq!(t[11]["parent_frame_id"], "LeftShoulder");
        // world→root takes our +Y to +Z.
        let up = y_up_to_z_up() * Vec3::Y;
        assert!((up - Vec3::Z).length() < 1e-6);
        // The schema is JSON.
        let s: serde_json::Value = serde_json::from_str(FRAME_TRANSFORMS_SCHEMA).unwrap();
        assert_eq!(s["title"], FRAME_TRANSFORMS);
        for s in [SENSOR_VALUES_SCHEMA, STATUS_SCHEMA] {
            serde_json::from_str::<serde_json::Value>(s).unwrap();
        }
    }

    /// Chaining the transforms (as Foxglove does) puts every joint where our forward kinematics does, turned
    /// upright.
    #[test]
    fn chained_transforms_match_forward_kinematics() {
        let skel =
            mocap_solve::humanoid::skeleton(&mocap_solve::humanoid::Proportions::for_height(1.62));
        let mut enc = TfEncoder::new(&skel);
        let mut local = [Quat::IDENTITY; BONES.len()];
        for (i, q) in local.iter_mut().enumerate() {
            *q = Quat::from_euler(glam::EulerRot::XYZ, 0.1 * i as f32, -0.05 * i as f32, 0.3);
        }
        let root = Vec3::new(0.2, 0.85, -0.4);
        let v: serde_json::Value = serde_json::from_slice(enc.encode(1, root, &local)).unwrap();
        let mut frames: std::collections::HashMap<String, (Vec3, Quat)> = Default::default();
        frames.insert(WORLD_FRAME.into(), (Vec3::ZERO, Quat::IDENTITY));
        let f = |x: &serde_json::Value| x.as_f64().unwrap() as f32;
        for t in v["transforms"].as_array().unwrap() {
            let (pp, pq) = frames[t["parent_frame_id"].as_str().unwrap()];
            let tr = &t["translation"];
            let ro = &t["rotation"];
            let tv = Vec3::new(f(&tr["x"]), f(&tr["y"]), f(&tr["z"]));
            let q = Quat::from_xyzw(f(&ro["x"]), f(&ro["y"]), f(&ro["z"]), f(&ro["w"]));
            frames.insert(
                t["child_frame_id"].as_str().unwrap().into(),
                (pp + pq * tv, pq * q),
            );
        }
        let mut pose = mocap_solve::skeleton::Pose::rest(skel.len());
        pose.rotations.copy_from_slice(&local);
        pose.translations[0] = root - skel.joints()[0].offset;
        let mut world = Vec::new();
        skel.forward(&pose, &mut world);
        let up = y_up_to_z_up();
        for (j, w) in skel.joints().iter().zip(&world) {
            let (p, _) = frames[&j.name];
            assert!(
                (p - up * w.position).length() < 1e-4,
                "{}: {p} vs {}",
                j.name,
                up * w.position
            );
        }
    }
}
