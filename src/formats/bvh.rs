//! BVH (Biovision Hierarchy) motion files: a strict, allocation-bounded reader, a canonical writer,
//! forward kinematics, and Euler-angle <-> quaternion conversion for every rotation order.
//!
//! Conventions:
//! - Rotation channels compose in their declared order with column vectors:
//!   `CHANNELS 3 Zrotation Xrotation Yrotation` means `R = Rz · Rx · Ry`. Angles are degrees.
//! - Position channels *replace* the matching OFFSET component (Blender / bvhio semantics).
//! - World transforms: `world_rot = parent_rot · local_rot`,
//!   `world_pos = parent_pos + parent_rot · local_translation`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use glam::{DMat3, DQuat, DVec3, Quat, Vec3};

mod euler;
mod parse;
use euler::{axis_quat, nearest_wrap, normalize_or_identity, wrap180};
pub use euler::{euler_to_quat, quat_to_euler};

/// Most joints a file may declare.
pub const MAX_JOINTS: usize = 1024;
/// Most channels one joint may declare.
pub const MAX_CHANNELS_PER_JOINT: usize = 6;

/// One animated degree of freedom of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// The name used in BVH files.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// Parse a channel name (case-insensitive).
    pub fn from_name(s: &str) -> Option<Channel> {
        const ALL: [Channel; 6] = [
            Channel::Xposition,
            Channel::Yposition,
            Channel::Zposition,
            Channel::Xrotation,
            Channel::Yrotation,
            Channel::Zrotation,
        ];
        ALL.into_iter().find(|c| c.name().eq_ignore_ascii_case(s))
    }

    /// True for the three rotation channels.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    /// True for the three position channels.
    pub fn is_position(self) -> bool {
        !self.is_rotation()
    }

    /// Axis index: 0 = X, 1 = Y, 2 = Z.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    /// The channels we write for a joint: the root's position then its rotation in `order`, other joints' rotation.
    pub fn for_joint(root: bool, order: [Channel; 3]) -> Vec<Channel> {
        if root {
            let [a, b, c] = order;
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                a,
                b,
                c,
            ]
        } else {
            order.to_vec()
        }
    }

    fn rotation_for_axis(axis: usize) -> Channel {
        [Channel::Xrotation, Channel::Yrotation, Channel::Zrotation][axis]
    }

    fn position_for_axis(axis: usize) -> Channel {
        [Channel::Xposition, Channel::Yposition, Channel::Zposition][axis]
    }
}

/// One joint of the hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    /// Index of the parent joint in [`Bvh::joints`]; `None` for the root.
    pub parent: Option<usize>,
    pub offset: Vec3,
    pub channels: Vec<Channel>,
    /// End Site OFFSET if this joint has one. A joint with several End Sites keeps the first
    /// (the others are counted in [`ParseInfo::extra_end_sites`]).
    pub end_site: Option<Vec3>,
    /// Index of its first channel in a frame row.
    pub channel_offset: usize,
}

/// A parsed BVH file.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// Depth-first file order: parents before children. Joint 0 is the single root.
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Row-major: `frames.len() == num_frames * num_channels`.
    pub frames: Vec<f32>,
    pub num_channels: usize,
}

/// A parse error: the 1-based line it was found on and a one-line message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct BvhError {
    pub line: usize,
    pub message: String,
}

/// Things the reader tolerated but dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParseInfo {
    /// End Site blocks beyond the first on the same joint (their offsets are dropped).
    pub extra_end_sites: usize,
}

impl Bvh {
    /// Read and parse a BVH file.
    pub fn from_path(path: &Path) -> anyhow::Result<Bvh> {
        let text = crate::formats::files::read_text(path, crate::formats::files::MAX_BVH_BYTES)?;
        Bvh::parse(&text).with_context(|| format!("{}: not a valid BVH file", path.display()))
    }

    pub fn num_frames(&self) -> usize {
        self.frames
            .len()
            .checked_div(self.num_channels)
            .unwrap_or(0)
    }

    /// The channel values of frame `i`. Panics if `i` is out of range.
    pub fn frame(&self, i: usize) -> &[f32] {
        &self.frames[i * self.num_channels..(i + 1) * self.num_channels]
    }

    fn joint_values(&self, frame: usize, joint: usize) -> (&BvhJoint, &[f32]) {
        let j = &self.joints[joint];
        let row = self.frame(frame);
        (
            j,
            &row[j.channel_offset..j.channel_offset + j.channels.len()],
        )
    }

    /// The local rotation of joint `joint` at frame `frame`: the product of its rotation channels
    /// in their declared order (`Zrotation Xrotation Yrotation` means `Rz·Rx·Ry`, column vectors).
    pub fn local_rotation(&self, frame: usize, joint: usize) -> Quat {
        let (j, vals) = self.joint_values(frame, joint);
        let mut q = DQuat::IDENTITY;
        for (c, v) in j.channels.iter().zip(vals) {
            if c.is_rotation() {
                q *= axis_quat(c.axis(), (*v as f64).to_radians());
            }
        }
        q.as_quat()
    }

    /// The local translation of a joint: its OFFSET, with any position channels replacing the
    /// corresponding component.
    pub fn local_translation(&self, frame: usize, joint: usize) -> Vec3 {
        let (j, vals) = self.joint_values(frame, joint);
        let mut t = j.offset;
        for (c, v) in j.channels.iter().zip(vals) {
            if c.is_position() {
                t[c.axis()] = *v;
            }
        }
        t
    }

    /// World (joint) transforms at `frame` by forward kinematics: `(rotation, position)` per joint.
    pub fn world_pose(&self, frame: usize, out: &mut Vec<(Quat, Vec3)>) {
        out.clear();
        out.reserve(self.joints.len());
        for (i, j) in self.joints.iter().enumerate() {
            let r = self.local_rotation(frame, i);
            let t = self.local_translation(frame, i);
            let w = match j.parent {
                Some(p) if p < out.len() => {
                    let (pr, pt) = out[p];
                    ((pr * r).normalize(), pt + pr * t)
                }
                _ => (r, t),
            };
            out.push(w);
        }
    }

    /// Set the rotation channels of a joint at a frame from a quaternion, in the joint's declared
    /// order, choosing the Euler solution nearest `prev` so curves never flip.
    ///
    /// `prev` is either the joint's previous rotation-channel values (declared order, degrees) or a
    /// whole previous frame row (`num_channels` values). Joints with three rotation channels are
    /// set exactly; joints with one or two are set to the best approximation (swing dropped);
    /// joints without rotation channels are left untouched.
    pub fn set_local_rotation(
        &mut self,
        frame: usize,
        joint: usize,
        q: Quat,
        prev: Option<&[f32]>,
    ) {
        let j = &self.joints[joint];
        let rot_idx: Vec<usize> = (0..j.channels.len())
            .filter(|&k| j.channels[k].is_rotation())
            .collect();
        if rot_idx.is_empty() {
            return;
        }
        let prev_rot: Option<Vec<f32>> = prev.and_then(|p| {
            if p.len() == rot_idx.len() {
                Some(p.to_vec())
            } else if p.len() == self.num_channels {
                Some(rot_idx.iter().map(|&k| p[j.channel_offset + k]).collect())
            } else {
                None
            }
        });
        let axes: Vec<usize> = rot_idx.iter().map(|&k| j.channels[k].axis()).collect();
        // Complete the order with the missing axes (their angles are dropped afterwards).
        let mut order = axes.clone();
        for a in 0..3 {
            if !order.contains(&a) {
                order.push(a);
            }
        }
        let order_ch = [
            Channel::rotation_for_axis(order[0]),
            Channel::rotation_for_axis(order[1]),
            Channel::rotation_for_axis(order[2]),
        ];
        let angles = if axes.len() == 1 {
            // Twist about the single axis (swing-twist decomposition).
            let q = normalize_or_identity(q.as_dquat());
            let v = DVec3::new(q.x, q.y, q.z)[axes[0]];
            let mut a = (2.0 * v.atan2(q.w)).to_degrees();
            if let Some(p) = &prev_rot {
                a = nearest_wrap(a, p[0] as f64);
            } else {
                a = wrap180(a);
            }
            [a as f32, 0.0, 0.0]
        } else {
            let p3 = prev_rot.map(|p| {
                let mut a = [0.0f32; 3];
                a[..p.len()].copy_from_slice(&p);
                a
            });
            quat_to_euler(q, order_ch, p3)
        };
        let off = self.joints[joint].channel_offset;
        let row = frame * self.num_channels + off;
        for (n, &k) in rot_idx.iter().enumerate() {
            self.frames[row + k] = angles[n];
        }
    }

    /// Write canonical BVH text.
    ///
    /// Rules: one ROOT whose OFFSET is `0 0 0` and which carries 6 channels (positions first, then
    /// its rotations; missing rotation axes are appended with value 0) holding the absolute root
    /// position; other joints keep their channels; LF line ends, tab indentation; values as plain
    /// decimals with 6 fraction digits (so a second round trip is byte-identical); End Sites kept;
    /// whitespace in names replaced by `_`.
    ///
    /// `joints` must be in depth-first order with each parent before its children.
    pub fn write(&self) -> String {
        let n = self.joints.len();
        let mut s = String::with_capacity(256 + n * 96 + self.frames.len() * 11);
        s.push_str("HIERARCHY\n");
        let root_channels = self.joints.first().map(root_written_channels);
        let mut stack: Vec<usize> = Vec::new();
        let close = |s: &mut String, stack: &mut Vec<usize>, joints: &[BvhJoint]| {
            let j = stack.pop().expect("open joint");
            let depth = stack.len();
            if let Some(e) = joints[j].end_site {
                indent(s, depth + 1);
                s.push_str("End Site\n");
                indent(s, depth + 1);
                s.push_str("{\n");
                indent(s, depth + 2);
                push_vec3(s, "OFFSET", e);
                indent(s, depth + 1);
                s.push_str("}\n");
            }
            indent(s, depth);
            s.push_str("}\n");
        };
        for (i, j) in self.joints.iter().enumerate() {
            if i == 0 {
                s.push_str("ROOT ");
            } else {
                let parent = j.parent.unwrap_or(0);
                debug_assert!(
                    parent < i && stack.contains(&parent),
                    "joints not depth-first"
                );
                while stack.len() > 1 && *stack.last().unwrap() != parent {
                    close(&mut s, &mut stack, &self.joints);
                }
                indent(&mut s, stack.len());
                s.push_str("JOINT ");
            }
            s.push_str(&clean_name(&j.name, i));
            s.push('\n');
            indent(&mut s, stack.len());
            s.push_str("{\n");
            let d = stack.len() + 1;
            indent(&mut s, d);
            push_vec3(&mut s, "OFFSET", if i == 0 { Vec3::ZERO } else { j.offset });
            indent(&mut s, d);
            let chans = if i == 0 {
                root_channels.as_deref().unwrap_or(&[])
            } else {
                &j.channels[..]
            };
            let _ = write!(s, "CHANNELS {}", chans.len());
            for c in chans {
                s.push(' ');
                s.push_str(c.name());
            }
            s.push('\n');
            stack.push(i);
        }
        while !stack.is_empty() {
            close(&mut s, &mut stack, &self.joints);
        }
        s.push_str("MOTION\n");
        let _ = writeln!(s, "Frames: {}", self.num_frames());
        s.push_str("Frame Time: ");
        s.push_str(&fmt_frame_time(self.frame_time));
        s.push('\n');
        self.write_frames(&mut s);
        s
    }

    /// The frames' lines, what follows the `Frame Time` line of [`Bvh::write`], appended to `s` (a streamed
    /// writer reuses one `s` for every chunk of frames).
    pub fn write_frames(&self, s: &mut String) {
        let root_channels = self.joints.first().map(root_written_channels);
        for f in 0..self.num_frames() {
            let row = self.frame(f);
            let mut first = true;
            for (i, j) in self.joints.iter().enumerate() {
                let vals = &row[j.channel_offset..j.channel_offset + j.channels.len()];
                if i == 0 {
                    let t = self.local_translation(f, 0);
                    for c in root_channels.as_deref().unwrap_or(&[]) {
                        let v = if c.is_position() {
                            t[c.axis()]
                        } else {
                            j.channels
                                .iter()
                                .position(|x| x == c)
                                .map_or(0.0, |k| vals[k])
                        };
                        push_value(s, &mut first, v);
                    }
                } else {
                    for &v in vals {
                        push_value(s, &mut first, v);
                    }
                }
            }
            s.push('\n');
        }
    }
}

/// The root's channels as written: Xposition Yposition Zposition, then its rotations in declared
/// order, then any missing rotation axes.
fn root_written_channels(j: &BvhJoint) -> Vec<Channel> {
    let mut v: Vec<Channel> = (0..3).map(Channel::position_for_axis).collect();
    v.extend(j.channels.iter().copied().filter(|c| c.is_rotation()));
    for a in 0..3 {
        let c = Channel::rotation_for_axis(a);
        if !v.contains(&c) {
            v.push(c);
        }
    }
    v
}

fn clean_name(name: &str, i: usize) -> String {
    let n: String = name
        .chars()
        .map(|c| {
            if c.is_whitespace() || c == '{' || c == '}' {
                '_'
            } else {
                c
            }
        })
        .collect();
    if n.is_empty() {
        format!("joint{i}")
    } else {
        n
    }
}

fn indent(s: &mut String, depth: usize) {
    for _ in 0..depth {
        s.push('\t');
    }
}

fn fmt_f32(v: f32) -> String {
    let v = if v.is_finite() { v } else { 0.0 };
    let s = format!("{v:.6}");
    if s == "-0.000000" {
        "0.000000".to_owned()
    } else {
        s
    }
}

fn push_value(s: &mut String, first: &mut bool, v: f32) {
    if !*first {
        s.push(' ');
    }
    *first = false;
    s.push_str(&fmt_f32(v));
}

fn push_vec3(s: &mut String, key: &str, v: Vec3) {
    let _ = writeln!(
        s,
        "{key} {} {} {}",
        fmt_f32(v.x),
        fmt_f32(v.y),
        fmt_f32(v.z)
    );
}

fn fmt_frame_time(t: f64) -> String {
    let t = if t.is_finite() && t >= 0.0 { t } else { 0.0 };
    let mut s = format!("{t:.10}");
    while s.ends_with('0') && !s.ends_with(".0") {
        s.pop();
    }
    s
}
