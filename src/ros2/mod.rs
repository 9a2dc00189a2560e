//! ROS 2 over DDS: the performer published as `sensor_msgs/JointState`, `/tf` and a URDF `robot_description`
//! (the [`sink`]), the same read back by `run --from-ros2` ([`source`]), and the take's ROS 2 channels
//! ([`Ros2Encoder`]), on RustDDS (pure Rust: no ROS 2 installation to build or run).
//!
//! **Names and frames.** Under `<namespace>/<performer>/` (default `/mocap/performer/`). Links and frames are the
//! HumanBodyBones names prefixed by the performer (`ana/LeftUpperArm`); the world is Z up, X forward (REP 103):
//! `world` → `ana/root` (a fixed rotation from our Y-up, Z-forward frame, [`to_ros`]) → `ana/Hips` (the root
//! position and the hips' rotation) → every bone. A bone's rotation relative to its parent is three revolute
//! joints in the URDF, `ana/<Bone>_rz`, `_ry`, `_rx` (Z, then Y, then X: intrinsic ZYX Euler angles, in the bone's
//! own T-pose frame), with two massless links between them (`ana/<Bone>_rz`, `ana/<Bone>_ry`); `/tf` carries
//! every link of the URDF, so RViz draws the model without `robot_state_publisher`, and one that runs gives the
//! same transforms. The suit's channels are `encoders`, a second JointState of the calibrated stage angles and
//! lengths named `ana/<bone>_<stage>` / `ana/<bone>_length` after the suit's descriptor ([`sink::EncoderChannels`]).

pub mod msg;
pub mod sink;
pub mod source;
pub mod take;
pub mod urdf;

use crate::sinks::body::Body;
use glam::{EulerRot, Quat, Vec3};
use mocap_solve::humanoid::BONES;
use msg::{Header, JointState, Quaternion, TfMessage, Time, Transform, TransformStamped, Vector3};

/// The namespace by default.
pub const DEFAULT_NAMESPACE: &str = "/mocap";
/// The performer's name by default.
pub const DEFAULT_PERFORMER: &str = "performer";
/// Poses per second by default.
pub const DEFAULT_RATE_HZ: f32 = 100.0;
/// The world frame (shared by every performer).
pub const WORLD_FRAME: &str = "world";

/// Our frame (X left, Y up, Z forward) in ROS's (X forward, Y left, Z up): x→y, y→z, z→x, 120° about (1,1,1).
pub fn to_ros() -> Quat {
    Quat::from_xyzw(0.5, 0.5, 0.5, 0.5)
}

/// The three revolute angles (Z, Y, X) of a bone's local rotation; `Rz(z)·Ry(y)·Rx(x) = q`.
pub fn joint_angles(q: Quat) -> [f64; 3] {
    let (z, y, x) = q.normalize().to_euler(EulerRot::ZYX);
    [f64::from(z), f64::from(y), f64::from(x)]
}

/// The bones a skeleton has (the hips and every bone with a parent), in HumanBodyBones order.
pub fn bones_of(body: &Body) -> Vec<usize> {
    (0..BONES.len())
        .filter(|&i| i == 0 || body.parent[i].is_some())
        .collect()
}

/// A performer's topic prefix: `<namespace>/<performer>` without a trailing slash.
pub fn prefix(namespace: &str, performer: &str) -> String {
    let ns = namespace.trim_end_matches('/');
    let ns = if ns.starts_with('/') || ns.is_empty() {
        ns.to_string()
    } else {
        format!("/{ns}")
    };
    format!("{ns}/{performer}")
}

/// The DDS topic of a ROS 2 topic (`rt` + the absolute name).
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt{ros_topic}")
}

/// The DDS topic of ROS 2 topic `ros_topic` (no key) with its type and QoS, on `dp`.
pub(crate) fn dds_topic_on(
    dp: &rustdds::DomainParticipant,
    ros_topic: &str,
    type_name: &str,
    qos: &rustdds::QosPolicies,
) -> anyhow::Result<rustdds::Topic> {
    use anyhow::Context;
    dp.create_topic(
        dds_topic(ros_topic),
        type_name.to_string(),
        qos,
        rustdds::TopicKind::NoKey,
    )
    .map_err(|e| anyhow::anyhow!("{e:?}"))
    .with_context(|| format!("DDS topic {ros_topic}"))
}

/// Builds the JointState and TFMessage of poses on one skeleton; the names are made once.
pub struct Ros2Encoder {
    pub performer: String,
    pub body: Body,
    bones: Vec<usize>,
    frames: Vec<[String; 3]>,
    parent_frames: Vec<String>,
    root_frame: String,
    joint_names: Vec<String>,
}

impl Ros2Encoder {
    pub fn new(performer: &str, body: Body) -> Self {
        let bones = bones_of(&body);
        let frame = |i: usize| format!("{performer}/{}", BONES[i]);
        let frames = bones
            .iter()
            .map(|&i| {
                [
                    format!("{}_rz", frame(i)),
                    format!("{}_ry", frame(i)),
                    frame(i),
                ]
            })
            .collect();
        let root_frame = format!("{performer}/root");
        let parent_frames = bones
            .iter()
            .map(|&i| match body.parent[i] {
                Some(p) => frame(p),
                None => root_frame.clone(),
            })
            .collect();
        let joint_names = bones
            .iter()
            .skip(1)
            .flat_map(|&i| ["_rz", "_ry", "_rx"].map(|s| format!("{}{s}", frame(i))))
            .collect();
        Ros2Encoder {
            performer: performer.to_string(),
            body,
            bones,
            frames,
            parent_frames,
            root_frame,
            joint_names,
        }
    }

    /// Joint names, in the order of [`Self::joint_state`]'s positions.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// The bones published (HumanBodyBones indices; the hips first).
    pub fn bones(&self) -> &[usize] {
        &self.bones
    }

    /// The URDF of this skeleton.
    pub fn urdf(&self) -> String {
        urdf::urdf(&self.performer, &self.body)
    }

    /// The solved joints (every bone but the hips, whose pose is the floating `root` → `Hips` transform).
    pub fn joint_state(&self, stamp_ns: u64, local: &[Quat; BONES.len()]) -> JointState {
        let mut position = Vec::with_capacity(self.joint_names.len());
        for &i in self.bones.iter().skip(1) {
            position.extend_from_slice(&joint_angles(local[i]));
        }
        JointState {
            header: Header {
                stamp: Time::from_ns(stamp_ns),
                frame_id: String::new(),
            },
            name: self.joint_names.clone(),
            position,
            velocity: Vec::new(),
            effort: Vec::new(),
        }
    }

    /// `world` → `root` → `Hips` → every link of the URDF.
    pub fn tf(&self, stamp_ns: u64, root: Vec3, local: &[Quat; BONES.len()]) -> TfMessage {
        let stamp = Time::from_ns(stamp_ns);
        let ts = |parent: &str, child: &str, t: Vec3, q: Quat| TransformStamped {
            header: Header {
                stamp,
                frame_id: parent.to_string(),
            },
            child_frame_id: child.to_string(),
            transform: transform(t, q),
        };
        let mut out = Vec::with_capacity(2 + 3 * self.bones.len());
        out.push(ts(WORLD_FRAME, &self.root_frame, Vec3::ZERO, to_ros()));
        out.push(ts(
            &self.root_frame,
            &self.frames[0][2],
            root,
            local[0].normalize(),
        ));
        for (k, &i) in self.bones.iter().enumerate().skip(1) {
            let [z, y, x] = joint_angles(local[i]).map(|a| a as f32);
            let [fz, fy, f] = &self.frames[k];
            out.push(ts(
                &self.parent_frames[k],
                fz,
                self.body.offset[i],
                Quat::from_rotation_z(z),
            ));
            out.push(ts(fz, fy, Vec3::ZERO, Quat::from_rotation_y(y)));
            out.push(ts(fy, f, Vec3::ZERO, Quat::from_rotation_x(x)));
        }
        TfMessage { transforms: out }
    }
}

fn transform(t: Vec3, q: Quat) -> Transform {
    let f = |v: f32| if v.is_finite() { f64::from(v) } else { 0.0 };
    Transform {
        translation: Vector3 {
            x: f(t.x),
            y: f(t.y),
            z: f(t.z),
        },
        rotation: Quaternion {
            x: f(q.x),
            y: f(q.y),
            z: f(q.z),
            w: f(q.w),
        },
    }
}

/// Maps a pose's device clock onto host time: anchored at the first pose (host now − pose time), again when the
/// device clock restarts or jumps by more than a second against the host's.
#[derive(Debug, Default, Clone)]
pub struct Stamper {
    offset_ns: Option<i128>,
}

impl Stamper {
    pub fn stamp(&mut self, t_us: u64, host_now_ns: u64) -> u64 {
        let t_ns = i128::from(t_us) * 1000;
        let now = i128::from(host_now_ns);
        let off = match self.offset_ns {
            Some(o) if ((t_ns + o) - now).abs() < 1_000_000_000 => o,
            _ => now - t_ns,
        };
        self.offset_ns = Some(off);
        u64::try_from(t_ns + off).unwrap_or(host_now_ns)
    }
}

/// Host time, ns since the UNIX epoch.
pub fn host_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn to_ros_maps_forward_left_up() {
        let q = to_ros();
        assert!((q * Vec3::Z - Vec3::X).length() < 1e-6, "forward");
        assert!((q * Vec3::X - Vec3::Y).length() < 1e-6, "left");
        assert!((q * Vec3::Y - Vec3::Z).length() < 1e-6, "up");
    }

    #[test]
    fn joint_angles_recompose_the_rotation() {
        for q in [
            Quat::from_rotation_x(0.3) * Quat::from_rotation_y(-1.2) * Quat::from_rotation_z(2.0),
            Quat::from_rotation_y(1.5),
            Quat::IDENTITY,
        ] {
            let [z, y, x] = joint_angles(q).map(|a| a as f32);
            let back =
                Quat::from_rotation_z(z) * Quat::from_rotation_y(y) * Quat::from_rotation_x(x);
            assert!(back.dot(q).abs() > 1.0 - 1e-6, "{q:?} -> {back:?}");
        }
    }

    #[test]
    fn tf_chain_reaches_the_solved_joint_positions() {
        let body = Body::template();
        let enc = Ros2Encoder::new("ana", body.clone());
        let mut local = [Quat::IDENTITY; BONES.len()];
        local[mocap_solve::humanoid::idx::L_UPPER_ARM] = Quat::from_rotation_z(-1.0);
        local[mocap_solve::humanoid::idx::SPINE] = Quat::from_rotation_x(0.4);
        let root = Vec3::new(0.1, 0.95, 0.2);
        let mut world = [Quat::IDENTITY; BONES.len()];
        for i in 0..BONES.len() {
            world[i] = match body.parent[i] {
                Some(p) => world[p] * local[i],
                None => local[i],
            };
        }
        let want = body.positions(root, &world);
        // Compose the published transforms by frame name.
        let tf = enc.tf(0, root, &local);
        let mut at: std::collections::HashMap<String, (Vec3, Quat)> = Default::default();
        at.insert(WORLD_FRAME.into(), (Vec3::ZERO, Quat::IDENTITY));
        for t in &tf.transforms {
            let (pp, pq) = at[&t.header.frame_id];
            let tr = t.transform.translation;
            let r = t.transform.rotation;
            let v = Vec3::new(tr.x as f32, tr.y as f32, tr.z as f32);
            let q = Quat::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32);
            at.insert(t.child_frame_id.clone(), (pp + pq * v, pq * q));
        }
        for &i in enc.bones() {
            let got = at[&format!("ana/{}", BONES[i])].0;
            let want = to_ros() * want[i];
            assert!(
                (got - want).length() < 1e-5,
                "{}: {got} vs {want}",
                BONES[i]
            );
        }
        assert_eq!(enc.joint_names().len(), 3 * (enc.bones().len() - 1));
        assert_eq!(
            enc.joint_state(0, &local).position.len(),
            enc.joint_names().len()
        );
    }

    #[test]
    fn stamper_follows_the_device_clock_and_reanchors_on_a_restart() {
        let mut s = Stamper::default();
        assert_eq!(s.stamp(1_000, 5_000_000_000), 5_000_000_000);
        assert_eq!(s.stamp(2_000, 5_000_900_000), 5_001_000_000);
        assert_eq!(s.stamp(0, 7_000_000_000), 7_000_000_000, "restart");
    }

    #[test]
    fn prefix_is_absolute() {
        assert_eq!(prefix("/mocap", "ana"), "/mocap/ana");
        assert_eq!(prefix("mocap/", "ana"), "/mocap/ana");
        assert_eq!(
            dds_topic("/mocap/ana/joint_states"),
            "rt/mocap/ana/joint_states"
        );
    }
}
