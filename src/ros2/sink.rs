//! The ROS 2 publisher sink (`--ros2`): a sink like the others (its own thread behind the drop-oldest queue of
//! [`crate::sinks::Sinks`], paced by [`crate::sinks::pace`], counted in [`SinkStats`]) that publishes on one DDS
//! participant, under `<namespace>/<performer>/`:
//! - `joint_states` (`sensor_msgs/JointState`): best effort, keep last 1;
//! - `/tf` (`tf2_msgs/TFMessage`, shared by every performer, frames prefixed): reliable, volatile, keep last 1
//!   (reliable because tf2 listeners, RViz's among them, ask for it and take nothing from a best-effort writer);
//!   never blocks: a reader that stops acknowledging fills the writer's window and the sends fail, counted in
//!   `errors`, until discovery drops it;
//! - `robot_description` (`std_msgs/String`, the URDF of [`super::urdf`]): reliable, transient local, keep last 1,
//!   so a subscriber that joins late gets it; published again when the calibration changes the skeleton;
//! - `encoders` (`sensor_msgs/JointState`): each suit channel's calibrated value ([`SolvedPose::encoders`]: a
//!   rotary stage's angle in radians, a linear channel's length in metres) named `<performer>/<channel>` after
//!   the descriptor ([`mocap_solve::layout::encoder_channel_name`]), for mapping the exoskeleton's joints onto a
//!   robot's one to one; best effort, keep last 1; only while the capture names the channels (a suit, not
//!   `--from-ros2`);
//! - `diagnostics` (`diagnostic_msgs/DiagnosticArray`): per device rate, lost samples, battery and latency from
//!   the capture's status, once a second, best effort.
//!
//! Stamps are the pose's device time mapped onto host time ([`super::Stamper`]). DDS writes of a best-effort
//! writer never block (RustDDS drops a sample under socket congestion instead), so a subscriber that stalls or
//! vanishes costs nothing upstream; the queue in front of this thread is what keeps capture from waiting on it.

use super::msg::{self, DiagnosticArray, DiagnosticStatus, Header, KeyValue, StringMsg, Time};
use super::{dds_topic_on, host_now_ns, prefix, Ros2Encoder, Stamper};
use crate::sinks::body::BodySource;
use crate::sinks::feed::LiveFeed;
use crate::sinks::{Sink, SinkStats};
use anyhow::Context;
use mocap_solve::solver::SolvedPose;
use rustdds::no_key::DataWriter;
use rustdds::policy::{Durability, History, Reliability};
use rustdds::{CDRSerializerAdapter, DomainParticipant, QosPolicies, QosPolicyBuilder};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How to publish.
#[derive(Debug, Clone)]
pub struct Ros2Config {
    /// The DDS domain (ROS_DOMAIN_ID), 0..=232.
    pub domain: u16,
    /// Topic namespace (`/mocap`).
    pub namespace: String,
    /// Under `<namespace>/<performer>/`; frames prefixed `<performer>/`.
    pub performer: String,
    pub rate_hz: f32,
}

impl Ros2Config {
    pub fn new(
        domain: u16,
        namespace: Option<&str>,
        performer: Option<&str>,
        rate_hz: f32,
    ) -> anyhow::Result<Self> {
        if domain > 232 {
            anyhow::bail!("--ros2-domain {domain}: DDS domains are 0..=232");
        }
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
            anyhow::bail!("--ros2-rate {rate_hz}: give 0 < HZ <= 1000");
        }
        let performer = performer.unwrap_or(super::DEFAULT_PERFORMER).to_string();
        let ok = |s: &str| {
            !s.is_empty()
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        };
        if !ok(&performer) || performer.contains('/') {
            anyhow::bail!("performer name {performer:?}: ROS 2 names take letters, digits and _");
        }
        let namespace = namespace.unwrap_or(super::DEFAULT_NAMESPACE).to_string();
        if !namespace.is_empty() && !ok(&namespace) {
            anyhow::bail!("ROS 2 namespace {namespace:?}: letters, digits, _ and /");
        }
        Ok(Ros2Config {
            domain,
            namespace,
            performer,
            rate_hz,
        })
    }

    /// `<namespace>/<performer>`.
    pub fn prefix(&self) -> String {
        prefix(&self.namespace, &self.performer)
    }
}

type Writer<T> = DataWriter<T, CDRSerializerAdapter<T>>;

/// QoS of the streams: best effort, keep last 1.
pub fn stream_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// QoS of `/tf`: reliable, volatile, keep last 1, writes never wait.
pub fn tf_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::ZERO,
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// QoS of `robot_description`: reliable, transient local, keep last 1.
pub fn latched_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::ZERO,
        })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// A participant on `domain` (RustDDS also announces itself to 127.0.0.1's discovery ports, so processes on one
/// host find each other without multicast).
pub fn participant(domain: u16) -> anyhow::Result<DomainParticipant> {
    rustdds::DomainParticipantBuilder::new(domain)
        .build()
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("starting a DDS participant on domain {domain}"))
}

/// A writer of `T` on the ROS 2 topic `ros_topic`.
pub fn writer<T: Serialize>(
    dp: &DomainParticipant,
    ros_topic: &str,
    type_name: &str,
    qos: &QosPolicies,
) -> anyhow::Result<Writer<T>> {
    let topic = dds_topic_on(dp, ros_topic, type_name, qos)?;
    let publisher = dp
        .create_publisher(qos)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    publisher
        .create_datawriter_no_key::<T, CDRSerializerAdapter<T>>(&topic, Some(qos.clone()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("DDS writer for {ros_topic}"))
}

/// Builds the `encoders` JointState of the suit's channels; the names are made once per descriptor.
#[derive(Debug, Default, Clone)]
pub struct EncoderChannels {
    /// `<performer>/<channel name>`, in descriptor order.
    pub names: Vec<String>,
    /// Channel index of each name.
    pub index: Vec<usize>,
}

impl EncoderChannels {
    pub fn new(performer: &str, channels: &[(usize, String)]) -> Self {
        EncoderChannels {
            names: channels
                .iter()
                .map(|(_, n)| format!("{performer}/{n}"))
                .collect(),
            index: channels.iter().map(|(i, _)| *i).collect(),
        }
    }

    /// The calibrated values of `encoders` ([`SolvedPose::encoders`]) by name.
    pub fn joint_state(&self, stamp_ns: u64, encoders: &[f32]) -> msg::JointState {
        msg::JointState {
            header: Header {
                stamp: Time::from_ns(stamp_ns),
                frame_id: String::new(),
            },
            name: self.names.clone(),
            position: self
                .index
                .iter()
                .map(|&i| encoders.get(i).copied().unwrap_or(0.0) as f64)
                .collect(),
            velocity: Vec::new(),
            effort: Vec::new(),
        }
    }
}

/// The ROS 2 sink.
pub struct Ros2Sink {
    cfg: Ros2Config,
    joints: Writer<msg::JointState>,
    encoders: Writer<msg::JointState>,
    tf: Writer<msg::TfMessage>,
    description: Writer<StringMsg>,
    diagnostics: Writer<DiagnosticArray>,
    body: BodySource,
    feed: Option<Arc<LiveFeed>>,
    // Last: dropped after its writers (its event loop runs on RustDDS's own thread).
    _dp: DomainParticipant,
}

impl Ros2Sink {
    pub fn new(cfg: Ros2Config, feed: Option<Arc<LiveFeed>>) -> anyhow::Result<Self> {
        let dp = participant(cfg.domain)?;
        let p = cfg.prefix();
        let joints = writer(
            &dp,
            &format!("{p}/joint_states"),
            msg::TYPE_JOINT_STATE,
            &stream_qos(),
        )?;
        let encoders = writer(
            &dp,
            &format!("{p}/encoders"),
            msg::TYPE_JOINT_STATE,
            &stream_qos(),
        )?;
        let tf = writer(&dp, "/tf", msg::TYPE_TF, &tf_qos())?;
        let description = writer(
            &dp,
            &format!("{p}/robot_description"),
            msg::TYPE_STRING,
            &latched_qos(),
        )?;
        let diagnostics = writer(
            &dp,
            &format!("{p}/diagnostics"),
            msg::TYPE_DIAGNOSTICS,
            &stream_qos(),
        )?;
        Ok(Ros2Sink {
            cfg,
            _dp: dp,
            joints,
            encoders,
            tf,
            description,
            diagnostics,
            body: BodySource::new(feed.clone()),
            feed,
        })
    }

    /// [`Self::new`], saying on stderr what it publishes and how a ROS 2 user sees it.
    pub fn start(cfg: Ros2Config, feed: Option<Arc<LiveFeed>>) -> anyhow::Result<Self> {
        let s = Self::new(cfg, feed)?;
        let p = s.cfg.prefix();
        eprintln!(
            "ros2: DDS domain {} at {} Hz: {p}/joint_states, {p}/encoders, {p}/robot_description (URDF), {p}/diagnostics, /tf (frames {}/...)",
            s.cfg.domain, s.cfg.rate_hz, s.cfg.performer
        );
        eprintln!(
            "ros2: RViz: fixed frame `world`, RobotModel from topic {p}/robot_description; Foxglove: foxglove_bridge, 3D panel"
        );
        Ok(s)
    }

    fn diagnostics_now(&self) -> Option<DiagnosticArray> {
        let status = self.feed.as_ref()?.status()?;
        let kv = |k: &str, v: String| KeyValue {
            key: k.into(),
            value: v,
        };
        let opt = |v: Option<f32>| v.map(|x| format!("{x:.2}")).unwrap_or_default();
        let status = status
            .devices
            .iter()
            .map(|d| DiagnosticStatus {
                level: if !d.connected {
                    2
                } else {
                    u8::from(d.lost > 0)
                },
                name: format!("{}/{}", self.cfg.performer, d.name),
                message: d.state.clone(),
                hardware_id: d.kind.clone(),
                values: vec![
                    kv("rate_hz", format!("{:.1}", d.rate_hz)),
                    kv("samples", d.samples.to_string()),
                    kv("lost", d.lost.to_string()),
                    kv("decode_errors", d.decode_errors.to_string()),
                    kv(
                        "battery_mv",
                        d.battery_mv.map(|b| b.to_string()).unwrap_or_default(),
                    ),
                    kv("latency_p50_ms", opt(d.latency_p50_ms)),
                    kv("latency_max_ms", opt(d.latency_max_ms)),
                ],
            })
            .collect();
        Some(DiagnosticArray {
            header: Header {
                stamp: Time::from_ns(host_now_ns()),
                frame_id: String::new(),
            },
            status,
        })
    }
}

impl Sink for Ros2Sink {
    fn name(&self) -> String {
        "ros2".into()
    }

    fn run(
        &mut self,
        rx: &crossbeam_channel::Receiver<SolvedPose>,
        stop: &AtomicBool,
        stats: &SinkStats,
    ) {
        let mut stamper = Stamper::default();
        let mut enc: Option<Ros2Encoder> = None;
        let mut skeleton_seen = u64::MAX;
        let mut channels_seen = u64::MAX;
        let mut channels = EncoderChannels::default();
        let mut next_diag = Instant::now();
        let rate = self.cfg.rate_hz;
        let this = &mut *self;
        crate::sinks::pace::run_paced(rate, rx, stop, stats, |p| {
            this.body.refresh();
            if !this.body.ready() {
                return false;
            }
            let seq = this
                .feed
                .as_ref()
                .map(|f| f.skeleton_seq.load(Ordering::Acquire))
                .unwrap_or(0);
            if enc.is_none() || seq != skeleton_seen {
                skeleton_seen = seq;
                let e = Ros2Encoder::new(&this.cfg.performer, this.body.body.clone());
                if this
                    .description
                    .write(StringMsg { data: e.urdf() }, None)
                    .is_err()
                {
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                }
                enc = Some(e);
            }
            let e = enc.as_ref().expect("encoder");
            let stamp = stamper.stamp(p.t_us, host_now_ns());
            let mut ok = true;
            if this
                .joints
                .write(e.joint_state(stamp, &p.local), None)
                .is_err()
            {
                ok = false;
            }
            if this.tf.write(e.tf(stamp, p.root, &p.local), None).is_err() {
                ok = false;
            }
            if let Some(f) = &this.feed {
                let seq = f.encoder_channels_seq.load(Ordering::Acquire);
                if seq != channels_seen {
                    channels_seen = seq;
                    channels = EncoderChannels::new(&this.cfg.performer, &f.encoder_channels());
                }
            }
            if !channels.names.is_empty()
                && this
                    .encoders
                    .write(channels.joint_state(stamp, &p.encoders), None)
                    .is_err()
            {
                ok = false;
            }
            if !ok {
                stats.errors.fetch_add(1, Ordering::Relaxed);
            }
            if Instant::now() >= next_diag {
                next_diag = Instant::now() + Duration::from_secs(1);
                if let Some(d) = this.diagnostics_now() {
                    let _ = this.diagnostics.write(d, None);
                }
            }
            ok
        });
    }
}
