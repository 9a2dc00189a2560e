//! The VMC protocol sender (OSC over UDP, we are the Performer): `/VMC/Ext/Root/Pos`, a `/VMC/Ext/Bone/Pos` per
//! HumanBodyBones bone, `/VMC/Ext/OK` and `/VMC/Ext/T` each frame, at most a set rate: each pose on arrival, the newest waiting one when the rate allows ([`super::pace`]).
//!
//! Frames: ours is right-handed, Y up, facing +Z with the performer's left at +X; Unity's is left-handed with +X
//! right. The conversion mirrors X: position (x,y,z) → (−x,y,z), rotation (x,y,z,w) → (x,−y,−z,w), which keeps
//! +Z forward and puts the performer's right at +X. Bone rotations are local in world-aligned T-pose frames, as a
//! VRM-normalized receiver expects. Arguments are `s`, `f` (float32) and `i` only. A frame goes out as bundles of
//! at most [`MAX_DATAGRAM`] bytes. The socket is non-blocking: a receiver that stops reading (or is not there)
//! costs counted send errors, never a stall.
//!
//! Root/Pos is the avatar root at the origin; the performer's place is the Hips bone's position (the solved root).
//! Other bones' positions are the rest offsets of a 1.75 m humanoid template (receivers apply rotations; EVMC4U
//! applies positions only with position sync on).

use super::udp::Sender;
use super::{Sink, SinkStats};
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{self, Proportions, BONES};
use mocap_solve::solver::SolvedPose;
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};

/// Where a VMC Marionette listens by default.
pub const DEFAULT_TARGET: &str = "127.0.0.1:39539";
/// Largest datagram sent (uOSC's UWP receive buffer is 8192 bytes).
pub const MAX_DATAGRAM: usize = 8192;
/// Frames per second by default.
pub const DEFAULT_RATE_HZ: f32 = 60.0;

/// How to send.
#[derive(Debug, Clone)]
pub struct VmcConfig {
    pub target: SocketAddr,
    pub rate_hz: f32,
    /// Bundles are split to stay at or under this many bytes.
    pub max_datagram: usize,
}

impl VmcConfig {
    /// `HOST:PORT` resolved, at `rate_hz`.
    pub fn new(target: &str, rate_hz: f32) -> anyhow::Result<Self> {
        let target = target
            .to_socket_addrs()
            .with_context(|| format!("VMC target {target:?}: not HOST:PORT"))?
            .next()
            .with_context(|| format!("VMC target {target:?}: no address"))?;
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
            anyhow::bail!("--vmc-rate {rate_hz}: give 0 < HZ <= 1000");
        }
        Ok(VmcConfig {
            target,
            rate_hz,
            max_datagram: MAX_DATAGRAM,
        })
    }
}

/// Our right-handed position in Unity's frame.
pub fn to_unity_position(p: Vec3) -> [f32; 3] {
    [-p.x, p.y, p.z]
}

/// Our right-handed rotation in Unity's frame, x y z w.
pub fn to_unity_rotation(q: Quat) -> [f32; 4] {
    [q.x, -q.y, -q.z, q.w]
}

fn pos_msg(addr: &str, name: &str, p: [f32; 3], q: [f32; 4]) -> OscMessage {
    let mut args = Vec::with_capacity(8);
    args.push(OscType::String(name.to_string()));
    args.extend(p.iter().chain(&q).map(|v| OscType::Float(*v)));
    OscMessage {
        addr: addr.to_string(),
        args,
    }
}

/// Encodes one frame's messages into datagrams: bundles of at most `max` bytes.
///
/// A frame's layout never changes (the same messages, names and argument types; only float values differ), so
/// [`FrameEncoder::encode`] builds the datagrams once and then only writes each frame's floats into them: no
/// allocation per frame. [`FrameEncoder::datagrams`] builds them with `rosc` each time, the reference it matches
/// byte for byte.
pub struct FrameEncoder {
    /// Each bone's rest offset from its parent (metres, our frame), in `BONES` order.
    offsets: [Vec3; BONES.len()],
    max: usize,
    t0_us: Option<u64>,
    template: Option<Template>,
}

/// A frame's datagrams, with where each float that changes is.
struct Template {
    grams: Vec<Vec<u8>>,
    /// Per bone (in `BONES` order): the datagram and byte offset of its position's first float (rotation follows).
    bones: [(usize, usize); BONES.len()],
    /// The datagram and byte offset of `/VMC/Ext/T`'s float.
    t: (usize, usize),
}

/// A bundle is "#bundle\0", an 8-byte timetag, then each element as a 4-byte size and its bytes.
const BUNDLE_HEADER: usize = 16;

/// The bundle header with timetag 1: "immediately" (receivers ignore it).
fn bundle_header() -> [u8; BUNDLE_HEADER] {
    let mut h = [0u8; BUNDLE_HEADER];
    h[..8].copy_from_slice(b"#bundle\0");
    h[12..].copy_from_slice(&1u32.to_be_bytes());
    h
}

impl FrameEncoder {
    pub fn new(max_datagram: usize) -> Self {
        let skel = humanoid::skeleton(&Proportions::for_height(1.75));
        let mut offsets = [Vec3::ZERO; BONES.len()];
        for (o, name) in offsets.iter_mut().zip(BONES) {
            if let Some(j) = skel.joints().iter().find(|j| j.name == name) {
                *o = j.offset;
            }
        }
        FrameEncoder {
            offsets,
            max: max_datagram.max(256),
            t0_us: None,
            template: None,
        }
    }

    /// The messages of one frame, in order: Root, every bone, OK, T.
    pub fn messages(&mut self, p: &SolvedPose) -> Vec<OscMessage> {
        let t0 = *self.t0_us.get_or_insert(p.t_us);
        self.messages_from(p, t0)
    }

    fn messages_from(&self, p: &SolvedPose, t0: u64) -> Vec<OscMessage> {
        let mut out = Vec::with_capacity(BONES.len() + 3);
        out.push(pos_msg(
            "/VMC/Ext/Root/Pos",
            "root",
            [0.0; 3],
            [0.0, 0.0, 0.0, 1.0],
        ));
        for (i, name) in BONES.iter().enumerate() {
            out.push(pos_msg(
                "/VMC/Ext/Bone/Pos",
                name,
                to_unity_position(self.position(i, p)),
                to_unity_rotation(p.local[i].normalize()),
            ));
        }
        out.push(OscMessage {
            addr: "/VMC/Ext/OK".into(),
            args: vec![OscType::Int(1)],
        });
        out.push(OscMessage {
            addr: "/VMC/Ext/T".into(),
            args: vec![OscType::Float(t_seconds(p.t_us, t0))],
        });
        out
    }

    /// Bone `i`'s position: the solved root for the Hips, the template's rest offset for the others.
    fn position(&self, i: usize, p: &SolvedPose) -> Vec3 {
        if i == 0 {
            p.root
        } else {
            self.offsets[i]
        }
    }

    /// One frame as encoded bundles, each at most the configured size, built with `rosc` (allocates; the
    /// reference [`encode`](Self::encode) matches).
    pub fn datagrams(&mut self, p: &SolvedPose) -> anyhow::Result<Vec<Vec<u8>>> {
        let mut out = Vec::new();
        let mut content: Vec<OscPacket> = Vec::new();
        let mut size = BUNDLE_HEADER;
        for m in self.messages(p) {
            let len = 4 + rosc::encoder::encode(&OscPacket::Message(m.clone()))
                .context("encoding an OSC message")?
                .len();
            if size + len > self.max && !content.is_empty() {
                out.push(bundle(std::mem::take(&mut content))?);
                size = BUNDLE_HEADER;
            }
            size += len;
            content.push(OscPacket::Message(m));
        }
        if !content.is_empty() {
            out.push(bundle(content)?);
        }
        Ok(out)
    }

    /// One frame as encoded bundles, the same bytes as [`datagrams`](Self::datagrams), written into buffers
    /// kept from the first frame (which builds them): no allocation per frame.
    pub fn encode(&mut self, p: &SolvedPose) -> anyhow::Result<&[Vec<u8>]> {
        let t0 = *self.t0_us.get_or_insert(p.t_us);
        if self.template.is_none() {
            self.template = Some(self.build_template(p, t0)?);
        }
        let positions: [Vec3; BONES.len()] = std::array::from_fn(|i| self.position(i, p));
        let tpl = self.template.as_mut().expect("built");
        for (i, &(g, at)) in tpl.bones.iter().enumerate() {
            let pos = to_unity_position(positions[i]);
            let rot = to_unity_rotation(p.local[i].normalize());
            let dst = &mut tpl.grams[g][at..at + 28];
            for (d, v) in dst.chunks_exact_mut(4).zip(pos.iter().chain(&rot)) {
                d.copy_from_slice(&v.to_be_bytes());
            }
        }
        let (g, at) = tpl.t;
        tpl.grams[g][at..at + 4].copy_from_slice(&t_seconds(p.t_us, t0).to_be_bytes());
        Ok(&tpl.grams)
    }

    /// The datagrams of `p`'s frame, assembled from each message's `rosc` encoding, with where the floats are.
    fn build_template(&self, p: &SolvedPose, t0: u64) -> anyhow::Result<Template> {
        let mut grams: Vec<Vec<u8>> = Vec::new();
        let mut places = Vec::with_capacity(BONES.len() + 3);
        let mut cur: Vec<u8> = Vec::new();
        for m in self.messages_from(p, t0) {
            let floats = m
                .args
                .iter()
                .filter(|a| matches!(a, OscType::Float(_)))
                .count();
            let bytes =
                rosc::encoder::encode(&OscPacket::Message(m)).context("encoding an OSC message")?;
            if cur.len() + 4 + bytes.len() > self.max && cur.len() > BUNDLE_HEADER {
                grams.push(std::mem::take(&mut cur));
            }
            if cur.is_empty() {
                cur.extend_from_slice(&bundle_header());
            }
            let size = i32::try_from(bytes.len()).context("an OSC message over 2 GiB")?;
            cur.extend_from_slice(&size.to_be_bytes());
            cur.extend_from_slice(&bytes);
            // The floats are the message's last arguments.
            places.push((grams.len(), cur.len() - 4 * floats));
        }
        grams.push(cur);
        // Messages: Root, each bone, OK, T.
        let bones = std::array::from_fn(|i| places[1 + i]);
        let t = places[BONES.len() + 2];
        Ok(Template { grams, bones, t })
    }
}

/// `/VMC/Ext/T`: seconds of suit time since the first frame.
fn t_seconds(t_us: u64, t0: u64) -> f32 {
    (t_us.saturating_sub(t0) as f64 * 1e-6) as f32
}

fn bundle(content: Vec<OscPacket>) -> anyhow::Result<Vec<u8>> {
    // Timetag 1: "immediately" (receivers ignore it).
    let b = OscPacket::Bundle(OscBundle {
        timetag: OscTime {
            seconds: 0,
            fractional: 1,
        },
        content,
    });
    rosc::encoder::encode(&b).context("encoding an OSC bundle")
}

/// The VMC sink.
pub struct VmcSender {
    cfg: VmcConfig,
    sender: Sender,
    enc: FrameEncoder,
}

impl VmcSender {
    /// Opens a non-blocking UDP socket for `cfg.target`.
    pub fn new(cfg: VmcConfig) -> anyhow::Result<Self> {
        Ok(VmcSender {
            enc: FrameEncoder::new(cfg.max_datagram),
            sender: Sender::new(cfg.target, "VMC")?,
            cfg,
        })
    }

    /// Sends one frame; true if every datagram went.
    fn send(&mut self, p: &SolvedPose, stats: &SinkStats) -> bool {
        let grams = match self.enc.encode(p) {
            Ok(g) => g,
            Err(_) => {
                stats.errors.fetch_add(1, Ordering::Relaxed);
                return false;
            }
        };
        let mut ok = true;
        for g in grams {
            ok &= self.sender.send(g, stats);
        }
        ok
    }
}

impl Sink for VmcSender {
    fn name(&self) -> String {
        "vmc".into()
    }

    fn run(
        &mut self,
        rx: &crossbeam_channel::Receiver<SolvedPose>,
        stop: &AtomicBool,
        stats: &SinkStats,
    ) {
        let rate = self.cfg.rate_hz;
        super::pace::run_paced(rate, rx, stop, stats, |p| self.send(p, stats));
    }
}
