//! The other direction (`run --from-ros2 /mocap/<performer>`): a DDS subscriber to what another mocapd
//! publishes, turning each `/tf` message of that performer back into a [`SolvedPose`] (root position, every
//! bone's local and world rotation), so a second machine drives its own sinks (retargeting, VMC, Rokoko, the
//! page, a take) from the network; and the performer's URDF from `robot_description`.
//!
//! Poses are rebuilt from `/tf` alone (it carries the root, which `joint_states` does not): the `root` → `Hips`
//! transform, and each bone's three revolute frames composed. Bones the publisher did not send stay at identity.

use super::msg::{self, StringMsg, TfMessage};
use super::sink::{latched_qos, participant, stream_qos, tf_qos};
use super::{dds_topic, DEFAULT_PERFORMER};
use crate::humanoid::{bone_index, BONES};
use crate::solver::SolvedPose;
use anyhow::Context;
use glam::{Quat, Vec3};
use rustdds::no_key::DataReader;
use rustdds::{CDRDeserializerAdapter, DomainParticipant, QosPolicies, TopicKind};
use serde::de::DeserializeOwned;

type Reader<T> = DataReader<T, CDRDeserializerAdapter<T>>;

/// A reader of `T` on the ROS 2 topic `ros_topic`.
pub fn reader<T: DeserializeOwned + 'static>(
    dp: &DomainParticipant,
    ros_topic: &str,
    type_name: &str,
    qos: &QosPolicies,
) -> anyhow::Result<Reader<T>> {
    let topic = dp
        .create_topic(
            dds_topic(ros_topic),
            type_name.to_string(),
            qos,
            TopicKind::NoKey,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("DDS topic {ros_topic}"))?;
    let sub = dp
        .create_subscriber(qos)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    sub.create_datareader_no_key::<T, CDRDeserializerAdapter<T>>(&topic, Some(qos.clone()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("DDS reader for {ros_topic}"))
}

/// One pose received, stamped (ns since the UNIX epoch, as published).
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub stamp_ns: u64,
    pub pose: SolvedPose,
}

/// A subscriber to one performer.
pub struct Ros2Source {
    pub performer: String,
    _dp: DomainParticipant,
    tf: Reader<TfMessage>,
    description: Reader<StringMsg>,
    joints: Reader<msg::JointState>,
    seq: u64,
}

/// The performer of a `--from-ros2` prefix (`/mocap/ana` → `ana`).
pub fn performer_of(prefix: &str) -> String {
    prefix
        .trim_end_matches('/')
        .rsplit('/')
        .next()
        .filter(|s| !s.is_empty())
        .unwrap_or(DEFAULT_PERFORMER)
        .to_string()
}

impl Ros2Source {
    /// Subscribes to `<prefix>/robot_description`, `<prefix>/joint_states` and the `/tf` frames of its performer.
    pub fn new(domain: u16, prefix: &str) -> anyhow::Result<Self> {
        let dp = participant(domain)?;
        let p = prefix.trim_end_matches('/');
        let tf = reader(&dp, "/tf", msg::TYPE_TF, &tf_qos())?;
        let description = reader(
            &dp,
            &format!("{p}/robot_description"),
            msg::TYPE_STRING,
            &latched_qos(),
        )?;
        let joints = reader(
            &dp,
            &format!("{p}/joint_states"),
            msg::TYPE_JOINT_STATE,
            &stream_qos(),
        )?;
        Ok(Ros2Source {
            performer: performer_of(p),
            _dp: dp,
            tf,
            description,
            joints,
            seq: 0,
        })
    }

    /// The newest URDF received, if one came since the last call.
    pub fn description(&mut self) -> Option<String> {
        let mut out = None;
        while let Ok(Some(s)) = self.description.take_next_sample() {
            out = Some(s.into_value().data);
        }
        out
    }

    /// The next `joint_states` message received, if any.
    pub fn joint_state(&mut self) -> Option<msg::JointState> {
        self.joints
            .take_next_sample()
            .ok()
            .flatten()
            .map(|s| s.into_value())
    }

    /// The next pose of this performer received on `/tf`, if any (other performers' messages are skipped).
    pub fn next_pose(&mut self) -> Option<Received> {
        while let Ok(Some(s)) = self.tf.take_next_sample() {
            let m = s.into_value();
            if let Some((stamp_ns, mut pose)) = pose_of(&self.performer, &m) {
                self.seq += 1;
                pose.seq = self.seq;
                return Some(Received { stamp_ns, pose });
            }
        }
        None
    }
}

fn quat(r: &msg::Quaternion) -> Quat {
    Quat::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32)
}

/// The pose of `performer` in one TFMessage (None when it has none of that performer's frames).
pub fn pose_of(performer: &str, m: &TfMessage) -> Option<(u64, SolvedPose)> {
    let mut pose = SolvedPose::default();
    let mut stages = [[Quat::IDENTITY; 3]; BONES.len()];
    let mut parents = [None; BONES.len()];
    let mut found = false;
    let mut stamp = 0;
    let head = format!("{performer}/");
    for t in &m.transforms {
        let Some(name) = t.child_frame_id.strip_prefix(&head) else {
            continue;
        };
        let (bone, stage) = if let Some(b) = name.strip_suffix("_rz") {
            (b, 0)
        } else if let Some(b) = name.strip_suffix("_ry") {
            (b, 1)
        } else {
            (name, 2)
        };
        let Some(i) = bone_index(bone) else { continue };
        let q = quat(&t.transform.rotation);
        if i == 0 && stage == 2 {
            let v = t.transform.translation;
            pose.root = Vec3::new(v.x as f32, v.y as f32, v.z as f32);
            pose.local[0] = q.normalize();
            stamp = t.header.stamp.as_ns();
            found = true;
        } else {
            stages[i][stage] = q;
            if stage == 0 {
                parents[i] = t.header.frame_id.strip_prefix(&head).and_then(bone_index);
            }
        }
    }
    if !found {
        return None;
    }
    for (i, [z, y, x]) in stages.iter().enumerate().skip(1) {
        pose.local[i] = (*z * *y * *x).normalize();
    }
    for (i, parent) in parents.iter().enumerate() {
        pose.world[i] = match *parent {
            Some(p) => (pose.world[p] * pose.local[i]).normalize(),
            None => pose.local[i],
        };
    }
    pose.t_us = stamp / 1000;
    Some((stamp, pose))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::Ros2Encoder;
    use crate::sinks::body::Body;

    #[test]
    fn a_published_tf_message_gives_the_pose_back() {
        let enc = Ros2Encoder::new("ana", Body::template());
        let mut local = [Quat::IDENTITY; BONES.len()];
        for (i, q) in local.iter_mut().enumerate() {
            *q = Quat::from_euler(glam::EulerRot::XYZ, 0.01 * i as f32, -0.3, 0.7).normalize();
        }
        let tf = enc.tf(1_234_000_000, Vec3::new(0.1, 0.9, -0.2), &local);
        assert!(pose_of("bo", &tf).is_none(), "another performer's frames");
        let (stamp, p) = pose_of("ana", &tf).expect("ana's pose");
        assert_eq!(stamp, 1_234_000_000);
        assert!((p.root - Vec3::new(0.1, 0.9, -0.2)).length() < 1e-6);
        for &i in enc.bones() {
            assert!(p.local[i].dot(local[i]).abs() > 1.0 - 1e-6, "{}", BONES[i]);
        }
        assert_eq!(performer_of("/mocap/ana/"), "ana");
    }
}
