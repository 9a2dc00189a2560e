//! The take's ROS 2 channels: each solved pose also as `tf2_msgs/TFMessage` on `<ns>/<performer>/tf` and
//! `sensor_msgs/JointState` on `<ns>/<performer>/joint_states` (`ros2msg` schemas, `cdr` messages), stamped
//! with the take's host time, so ROS 2 bag readers open a take without conversion (`ros2 bag play take.mcap
//! --remap /mocap/ana/tf:=/tf` replays it as the live stream). `/tf` itself stays the take's Foxglove JSON
//! channel. Encoded on the recorder's writer thread, never on the capture thread.

use super::msg;
use super::{
    joint_angles, prefix, to_ros, Ros2Encoder, DEFAULT_NAMESPACE, DEFAULT_PERFORMER, WORLD_FRAME,
};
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

    /// Writes one pose's two messages (encoded into the one reused buffer: nothing is allocated per pose).
    pub fn write(
        &mut self,
        w: &mut TakeWriter,
        time_ns: u64,
        root: Vec3,
        local: &[Quat; BONES.len()],
    ) -> anyhow::Result<()> {
        tf_cdr(&self.enc, time_ns, root, local, &mut self.buf);
        w.write_ros2(
            &self.tf_topic,
            "tf2_msgs/msg/TFMessage",
            &self.tf_def,
            time_ns,
            &self.buf,
        )?;
        joint_state_cdr(&self.enc, time_ns, local, &mut self.buf);
        w.write_ros2(
            &self.joints_topic,
            "sensor_msgs/msg/JointState",
            &self.joints_def,
            time_ns,
            &self.buf,
        )
    }
}

/// CDR, little endian, after the encapsulation header `00 01 00 00`: what [`msg::to_cdr`] makes of a message,
/// written field by field into a reused buffer instead of from a built message (alignment is counted from the
/// end of the header, as the serializer does).
struct Cdr<'a>(&'a mut Vec<u8>);

impl<'a> Cdr<'a> {
    fn start(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&[0, 1, 0, 0]);
        Cdr(buf)
    }

    fn align(&mut self, n: usize) {
        while (self.0.len() - 4) % n != 0 {
            self.0.push(0);
        }
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }

    /// `std_msgs/Header`.
    fn header(&mut self, stamp: msg::Time, frame_id: &str) {
        self.align(4);
        self.0.extend_from_slice(&stamp.sec.to_le_bytes());
        self.u32(stamp.nanosec);
        self.str(frame_id);
    }

    /// `geometry_msgs/TransformStamped`.
    fn transform(&mut self, stamp: msg::Time, parent: &str, child: &str, t: Vec3, q: Quat) {
        self.header(stamp, parent);
        self.str(child);
        let t = super::transform(t, q);
        for v in [t.translation.x, t.translation.y, t.translation.z] {
            self.f64(v);
        }
        for v in [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] {
            self.f64(v);
        }
    }
}

/// The CDR of [`Ros2Encoder::tf`], into `out`.
fn tf_cdr(
    e: &Ros2Encoder,
    stamp_ns: u64,
    root: Vec3,
    local: &[Quat; BONES.len()],
    out: &mut Vec<u8>,
) {
    let stamp = msg::Time::from_ns(stamp_ns);
    let mut c = Cdr::start(out);
    c.u32((2 + 3 * e.bones.len().saturating_sub(1)) as u32);
    c.transform(stamp, WORLD_FRAME, &e.root_frame, Vec3::ZERO, to_ros());
    c.transform(
        stamp,
        &e.root_frame,
        &e.frames[0][2],
        root,
        local[0].normalize(),
    );
    for (k, &i) in e.bones.iter().enumerate().skip(1) {
        let [z, y, x] = joint_angles(local[i]).map(|a| a as f32);
        let [fz, fy, f] = &e.frames[k];
        let zq = Quat::from_rotation_z(z);
        c.transform(stamp, &e.parent_frames[k], fz, e.body.offset[i], zq);
        c.transform(stamp, fz, fy, Vec3::ZERO, Quat::from_rotation_y(y));
        c.transform(stamp, fy, f, Vec3::ZERO, Quat::from_rotation_x(x));
    }
}

/// The CDR of [`Ros2Encoder::joint_state`], into `out`.
fn joint_state_cdr(e: &Ros2Encoder, stamp_ns: u64, local: &[Quat; BONES.len()], out: &mut Vec<u8>) {
    let mut c = Cdr::start(out);
    c.header(msg::Time::from_ns(stamp_ns), "");
    c.u32(e.joint_names.len() as u32);
    for n in &e.joint_names {
        c.str(n);
    }
    c.u32(3 * e.bones.len().saturating_sub(1) as u32);
    for &i in e.bones.iter().skip(1) {
        for a in joint_angles(local[i]) {
            c.f64(a);
        }
    }
    // velocity, effort: empty.
    c.u32(0);
    c.u32(0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_cdr_is_the_serializers_bytes() {
        let mut rng = mocap_solve::rng::Rng::new(7);
        for (performer, body) in [
            ("ana", Body::template()),
            (DEFAULT_PERFORMER, Body::template()),
        ] {
            let enc = Ros2Encoder::new(performer, body);
            let (mut got, mut want) = (Vec::new(), Vec::new());
            for n in 0..20u64 {
                let mut local = [Quat::IDENTITY; BONES.len()];
                for q in &mut local {
                    *q = Quat::from_euler(
                        glam::EulerRot::ZYX,
                        rng.range(-3.0, 3.0) as f32,
                        rng.range(-1.5, 1.5) as f32,
                        rng.range(-3.0, 3.0) as f32,
                    );
                }
                let root = Vec3::new(
                    rng.range(-2.0, 2.0) as f32,
                    rng.range(0.0, 2.0) as f32,
                    f32::NAN,
                );
                let stamp = 1_700_000_000_123_456_789 + n * 999_999_937;
                tf_cdr(&enc, stamp, root, &local, &mut got);
                msg::to_cdr(&enc.tf(stamp, root, &local), &mut want).unwrap();
                assert_eq!(got, want, "tf, pose {n}");
                joint_state_cdr(&enc, stamp, &local, &mut got);
                msg::to_cdr(&enc.joint_state(stamp, &local), &mut want).unwrap();
                assert_eq!(got, want, "joint_state, pose {n}");
            }
        }
    }
}
