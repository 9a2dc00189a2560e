//! The other direction (`run --from-ros2 /mocap/<performer>`): a DDS subscriber to what another mocapd
//! publishes, turning each `/tf` message of that performer back into a [`SolvedPose`] (root position, every
//! bone's local and world rotation), so a second machine drives its own sinks (retargeting, VMC, Rokoko, the
//! page, a take) from the network; and the performer's URDF from `robot_description`.
//!
//! Poses are rebuilt from `/tf` alone (it carries the root, which `joint_states` does not): the `root` → `Hips`
//! transform, and each bone's three revolute frames composed. Bones the publisher did not send stay at identity.

use super::msg::{self, StringMsg, TfMessage};
use super::sink::{latched_qos, participant, stream_qos, tf_qos};
use super::{dds_topic_on, DEFAULT_PERFORMER};
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{bone_index, BONES};
use mocap_solve::solver::SolvedPose;
use rustdds::no_key::DataReader;
use rustdds::{CDRDeserializerAdapter, DomainParticipant, QosPolicies};
use serde::de::DeserializeOwned;

type Reader<T> = DataReader<T, CDRDeserializerAdapter<T>>;

/// A reader of `T` on the ROS 2 topic `ros_topic`.
pub fn reader<T: DeserializeOwned + 'static>(
    dp: &DomainParticipant,
    ros_topic: &str,
    type_name: &str,
    qos: &QosPolicies,
) -> anyhow::Result<Reader<T>> {
    let topic = dds_topic_on(dp, ros_topic, type_name, qos)?;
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
    tf: Reader<TfMessage>,
    description: Reader<StringMsg>,
    joints: Reader<msg::JointState>,
    seq: u64,
    // Last: dropped after its readers.
    _dp: DomainParticipant,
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

/// The performer skeleton a URDF of [`super::urdf`] describes: the 1.75 m template with every bone's offset
/// from the URDF (the publisher's calibrated limb lengths), so the sinks draw and retarget with them.
pub fn skeleton_of_urdf(performer: &str, urdf: &str) -> mocap_solve::skeleton::Skeleton {
    let mut s =
        mocap_solve::humanoid::skeleton(&mocap_solve::humanoid::Proportions::for_height(1.75));
    for chunk in urdf.split("<joint name=\"").skip(1) {
        let Some(name) = chunk
            .split('"')
            .next()
            .and_then(|n| n.strip_prefix(performer))
            .and_then(|n| n.strip_prefix('/'))
            .and_then(|n| n.strip_suffix("_rz"))
        else {
            continue;
        };
        let xyz = chunk
            .split("<origin xyz=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .map(|v| {
                v.split_whitespace()
                    .filter_map(|x| x.parse::<f32>().ok())
                    .collect::<Vec<_>>()
            });
        if let (Some(j), Some([x, y, z])) = (s.index_of(name), xyz.as_deref()) {
            s.joints_mut()[j].offset = Vec3::new(*x, *y, *z);
        }
    }
    s
}

/// What `run --from-ros2` was asked for.
pub struct FromRos2 {
    pub prefix: String,
    pub domain: u16,
    pub seconds: Option<f32>,
    pub record: Option<std::path::PathBuf>,
    pub quiet: bool,
}

/// `run --from-ros2 PREFIX`: poses from another mocapd's `/tf` drive `sinks` and `live` (the retarget) and, with
/// `record`, a take (written on this thread: the network, not a device, paces it), until `seconds` or Ctrl-C.
/// The performer's skeleton comes from its `robot_description` (the sinks wait for it, as for a calibration).
pub fn run_from(
    o: &FromRos2,
    sinks: crate::sinks::Sinks,
    mut live: Option<crate::sinks::retarget::LiveRetarget>,
    stop: &std::sync::atomic::AtomicBool,
) -> anyhow::Result<()> {
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};
    let mut src = Ros2Source::new(o.domain, &o.prefix)?;
    if !o.quiet {
        eprintln!(
            "from-ros2: subscribed to {}/robot_description and /tf (frames {}/...) on DDS domain {}",
            o.prefix.trim_end_matches('/'),
            src.performer,
            o.domain
        );
    }
    let mut take = match &o.record {
        Some(p) => Some(crate::recording::TakeWriter::create(p)?),
        None => None,
    };
    let feed = sinks.feed();
    let t0 = Instant::now();
    let end = o.seconds.map(|s| t0 + Duration::from_secs_f32(s.max(0.0)));
    let (mut skeleton, mut poses, mut next_status) = (false, 0u64, t0 + Duration::from_secs(1));
    while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
        if let Some(urdf) = src.description() {
            let s = skeleton_of_urdf(&src.performer, &urdf);
            if let Some(f) = &feed {
                f.set_skeleton(&s);
            }
            if let (Some(w), false) = (take.as_mut(), skeleton) {
                w.write_json(
                    crate::recording::TOPIC_META,
                    host_ns(),
                    &serde_json::json!({ "kind": "from-ros2", "prefix": o.prefix, "performer_name": src.performer, "mocapd": env!("CARGO_PKG_VERSION") }),
                )?;
                w.write_json(
                    crate::recording::TOPIC_SKELETON,
                    host_ns(),
                    &crate::skeleton_json(&s),
                )?;
            }
            skeleton = true;
        }
        let mut any = false;
        while let Some(r) = src.next_pose() {
            any = true;
            if !skeleton {
                continue;
            }
            poses += 1;
            sinks.push(&r.pose);
            if let Some(l) = live.as_mut() {
                l.push(&r.pose);
            }
            if let Some(w) = take.as_mut() {
                let p = &r.pose;
                w.write_pose(
                    crate::recording::TOPIC_POSE_SOLVED,
                    r.stamp_ns,
                    p.seq,
                    p.t_us,
                    p.flags,
                    p.root,
                    &p.local,
                )?;
            }
        }
        if !any {
            std::thread::sleep(Duration::from_millis(1));
        }
        if !o.quiet && Instant::now() >= next_status {
            next_status += Duration::from_secs(1);
            let mut line = format!(
                "[{:6.1} s] from-ros2 {} | poses {poses}{}",
                t0.elapsed().as_secs_f32(),
                src.performer,
                if skeleton {
                    ""
                } else {
                    " | waiting for robot_description"
                }
            );
            for st in sinks.stats() {
                line += &format!(" | {}", st.summary());
            }
            eprintln!("{line}");
        }
    }
    for st in sinks.stats() {
        eprintln!("{}", st.summary());
    }
    sinks.finish();
    eprintln!("from-ros2: received {poses} poses of {}", src.performer);
    if let Some(w) = take {
        let s = w.finish()?;
        eprintln!(
            "wrote {} ({} messages, {} bytes)",
            s.path.display(),
            s.messages,
            s.bytes
        );
    }
    if let Some(l) = live {
        l.finish()?;
    }
    Ok(())
}

fn host_ns() -> u64 {
    super::host_now_ns()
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

    #[test]
    fn the_urdf_gives_the_skeleton_offsets_back() {
        let mut skel =
            mocap_solve::humanoid::skeleton(&mocap_solve::humanoid::Proportions::for_height(1.9));
        let arm = skel.index_of("LeftLowerArm").unwrap();
        skel.joints_mut()[arm].offset *= 1.1;
        let body = Body::new(&skel);
        let back = skeleton_of_urdf("ana", &crate::ros2::urdf::urdf("ana", &body));
        for (a, b) in skel.joints().iter().zip(back.joints()).skip(1) {
            assert!((a.offset - b.offset).length() < 1e-6, "{}", a.name);
        }
    }
}
