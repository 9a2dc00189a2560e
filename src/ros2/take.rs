//! The take's ROS 2 channels: each solved pose also as `tf2_msgs/TFMessage` on `<ns>/<performer>/tf` and
//! `sensor_msgs/JointState` on `<ns>/<performer>/joint_states` (`ros2msg` schemas, `cdr` messages), stamped
//! with the take's host time, so ROS 2 bag readers open a take without conversion (`ros2 bag play take.mcap
//! --remap /mocap/ana/tf:=/tf` replays it as the live stream). `/tf` itself stays the take's Foxglove JSON
//! channel. Encoded on the recorder's writer thread, never on the capture thread.

use super::msg::{self, to_cdr};
use super::{prefix, Ros2Encoder, DEFAULT_NAMESPACE, DEFAULT_PERFORMER};
use crate::recording::TakeWriter;
use crate::sinks::body::Body;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::BONES;
use mocap_solve::skeleton::Skeleton;

/// Encodes poses for [`TakeWriter::write_ros2`].
pub struct TakeEncoder {
    enc: Ros2Encoder,
    tf_topic: String,
    joints_topic: String,
    tf_def: String,
    joints_def: String,
    buf: Vec<u8>,
}

impl Default for TakeEncoder {
    fn default() -> Self {
        Self::new(DEFAULT_PERFORMER, Body::template())
    }
}

impl crate::recording::recorder::PoseChannels for TakeEncoder {
    fn set_skeleton(&mut self, s: &Skeleton) {
        TakeEncoder::set_skeleton(self, s)
    }
    fn set_performer(&mut self, name: &str) {
        TakeEncoder::set_performer(self, name)
    }
    fn write(
        &mut self,
        w: &mut TakeWriter,
        time_ns: u64,
        root: Vec3,
        local: &[Quat; BONES.len()],
    ) -> anyhow::Result<()> {
        TakeEncoder::write(self, w, time_ns, root, local)
    }
}

impl TakeEncoder {
    pub fn new(performer: &str, body: Body) -> Self {
        let p = prefix(DEFAULT_NAMESPACE, performer);
        TakeEncoder {
            enc: Ros2Encoder::new(performer, body),
            tf_topic: format!("{p}/tf"),
            joints_topic: format!("{p}/joint_states"),
            tf_def: msg::tf_definition(),
            joints_def: msg::joint_state_definition(),
            buf: Vec::with_capacity(32 * 1024),
        }
    }

    /// The performer's calibrated skeleton (the take's `/skeleton`).
    pub fn set_skeleton(&mut self, s: &Skeleton) {
        *self = Self::new(&self.enc.performer.clone(), Body::new(s));
    }

    /// The performer's name (the take's `/meta` `performer_name`), if it is a valid ROS 2 name.
    pub fn set_performer(&mut self, name: &str) {
        if !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            *self = Self::new(name, self.enc.body.clone());
        }
    }

    /// Writes one pose's two messages.
    pub fn write(
        &mut self,
        w: &mut TakeWriter,
        time_ns: u64,
        root: Vec3,
        local: &[Quat; BONES.len()],
    ) -> anyhow::Result<()> {
        to_cdr(&self.enc.tf(time_ns, root, local), &mut self.buf)?;
        w.write_ros2(
            &self.tf_topic,
            "tf2_msgs/msg/TFMessage",
            &self.tf_def,
            time_ns,
            &self.buf,
        )?;
        to_cdr(&self.enc.joint_state(time_ns, local), &mut self.buf)?;
        w.write_ros2(
            &self.joints_topic,
            "sensor_msgs/msg/JointState",
            &self.joints_def,
            time_ns,
            &self.buf,
        )
    }
}
