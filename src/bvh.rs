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

fn err(line: usize, message: impl Into<String>) -> BvhError {
    let mut message: String = message.into();
    message = message.replace(['\r', '\n'], " ");
    BvhError { line, message }
}

/// A token for error messages: quoted, bounded length.
fn show(tok: &str) -> String {
    let t: String = tok.chars().take(40).collect();
    if t.len() < tok.len() {
        format!("{t:?}...")
    } else {
        format!("{t:?}")
    }
}

#[derive(Clone, Copy)]
struct Tok<'a> {
    line: usize,
    text: &'a str,
}

fn kw(t: &Tok<'_>, k: &str) -> bool {
    t.text.eq_ignore_ascii_case(k)
}

fn parse_f32(tok: &str, line: usize, what: &str) -> Result<f32, BvhError> {
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(err(
            line,
            format!("{what}: {} is not a finite number", show(tok)),
        )),
        Err(_) => Err(err(line, format!("{what}: {} is not a number", show(tok)))),
    }
}

struct Cursor<'a> {
    toks: Vec<Tok<'a>>,
    pos: usize,
    last_line: usize,
}

impl<'a> Cursor<'a> {
    fn next(&mut self, expecting: &str) -> Result<Tok<'a>, BvhError> {
        match self.toks.get(self.pos) {
            Some(t) => {
                self.pos += 1;
                Ok(*t)
            }
            None => Err(err(
                self.last_line,
                format!("unexpected end of file, expected {expecting}"),
            )),
        }
    }

    fn peek(&self) -> Option<Tok<'a>> {
        self.toks.get(self.pos).copied()
    }

    /// The rest of the current line's tokens (up to a `{`), joined with spaces.
    fn rest_of_line(&mut self, line: usize) -> String {
        let mut parts = Vec::new();
        while let Some(t) = self.peek() {
            if t.line != line || t.text == "{" {
                break;
            }
            parts.push(t.text);
            self.pos += 1;
        }
        parts.join(" ")
    }

    fn expect(&mut self, k: &str) -> Result<Tok<'a>, BvhError> {
        let t = self.next(&format!("\"{k}\""))?;
        if kw(&t, k) {
            Ok(t)
        } else {
            Err(err(
                t.line,
                format!("expected \"{k}\", found {}", show(t.text)),
            ))
        }
    }

    fn vec3(&mut self, what: &str) -> Result<Vec3, BvhError> {
        let mut v = [0.0f32; 3];
        for c in &mut v {
            let t = self.next(&format!("{what} value"))?;
            *c = parse_f32(t.text, t.line, what)?;
        }
        Ok(Vec3::from_array(v))
    }
}

impl Bvh {
    /// Parse BVH text.
    pub fn parse(text: &str) -> Result<Bvh, BvhError> {
        Self::parse_with_info(text).map(|(b, _)| b)
    }

    /// Parse BVH text, also reporting what was tolerated and dropped.
    pub fn parse_with_info(text: &str) -> Result<(Bvh, ParseInfo), BvhError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines: Vec<&str> = text
            .split('\n')
            .map(|l| l.strip_suffix('\r').unwrap_or(l))
            .collect();

        // Tokenise the hierarchy, up to the MOTION line.
        let mut toks = Vec::new();
        let mut motion_line = None;
        'lines: for (i, l) in lines.iter().enumerate() {
            for (col, w) in l.split_whitespace().enumerate() {
                if w.eq_ignore_ascii_case("MOTION") {
                    if col != 0 || l.split_whitespace().count() != 1 {
                        return Err(err(i + 1, "MOTION must be alone on its line"));
                    }
                    motion_line = Some(i);
                    break 'lines;
                }
                toks.push(Tok {
                    line: i + 1,
                    text: w,
                });
            }
        }
        let last_line = match motion_line {
            Some(m) => m + 1,
            None => lines.len().max(1),
        };
        let mut cur = Cursor {
            toks,
            pos: 0,
            last_line,
        };
        let mut info = ParseInfo::default();
        let joints = parse_hierarchy(&mut cur, &mut info)?;
        if let Some(t) = cur.peek() {
            if kw(&t, "ROOT") {
                return Err(err(t.line, "more than one ROOT is not supported"));
            }
            return Err(err(
                t.line,
                format!("unexpected {} after the hierarchy", show(t.text)),
            ));
        }
        let Some(motion_line) = motion_line else {
            return Err(err(last_line, "missing MOTION section"));
        };
        let num_channels = joints.iter().map(|j| j.channels.len()).sum::<usize>();
        if num_channels == 0 {
            return Err(err(motion_line + 1, "the hierarchy declares no channels"));
        }

        // MOTION section, line by line.
        let mut idx = motion_line + 1;
        let next_nonblank = |idx: &mut usize, what: &str| -> Result<(usize, &str), BvhError> {
            while *idx < lines.len() {
                let l = lines[*idx].trim();
                *idx += 1;
                if !l.is_empty() {
                    return Ok((*idx, l));
                }
            }
            Err(err(
                lines.len(),
                format!("unexpected end of file, expected {what}"),
            ))
        };
        let (ln, l) = next_nonblank(&mut idx, "\"Frames:\"")?;
        let num_frames: usize = {
            let v = strip_key(l, &["Frames"])
                .ok_or_else(|| err(ln, format!("expected \"Frames:\", found {}", show(l))))?;
            v.parse::<u64>()
                .ok()
                .and_then(|v| usize::try_from(v).ok())
                .ok_or_else(|| err(ln, format!("bad frame count {}", show(v))))?
        };
        let (ln, l) = next_nonblank(&mut idx, "\"Frame Time:\"")?;
        let frame_time: f64 = {
            let v = strip_key(l, &["Frame", "Time"])
                .ok_or_else(|| err(ln, format!("expected \"Frame Time:\", found {}", show(l))))?;
            match v.parse::<f64>() {
                Ok(t) if t.is_finite() && t >= 0.0 => t,
                _ => return Err(err(ln, format!("bad frame time {}", show(v)))),
            }
        };
        let total = num_frames
            .checked_mul(num_channels)
            .ok_or_else(|| err(ln, format!("Frames: {num_frames} is too large")))?;
        // Each value takes at least two bytes ("0 "), so the rest of the text bounds the data.
        let remaining: usize = lines[idx.min(lines.len())..]
            .iter()
            .map(|l| l.len() + 1)
            .sum();
        let mut frames = Vec::with_capacity(total.min(remaining / 2 + 1));
        let mut rows = 0usize;
        for (i, l) in lines.iter().enumerate().skip(idx) {
            let ln = i + 1;
            if l.trim().is_empty() {
                continue;
            }
            if rows == num_frames {
                return Err(err(
                    ln,
                    format!("more frame rows than the declared Frames: {num_frames}"),
                ));
            }
            let before = frames.len();
            for w in l.split_whitespace() {
                if frames.len() - before == num_channels {
                    let n = l.split_whitespace().count();
                    return Err(err(
                        ln,
                        format!("frame row has {n} values, expected {num_channels}"),
                    ));
                }
                frames.push(parse_f32(w, ln, "frame value")?);
            }
            let n = frames.len() - before;
            if n != num_channels {
                return Err(err(
                    ln,
                    format!("frame row has {n} values, expected {num_channels}"),
                ));
            }
            rows += 1;
        }
        if rows != num_frames {
            return Err(err(
                lines.len(),
                format!("file ends after {rows} of {num_frames} declared frames"),
            ));
        }
        Ok((
            Bvh {
                joints,
                frame_time,
                frames,
                num_channels,
            },
            info,
        ))
    }

    /// Read and parse a BVH file.
    pub fn from_path(path: &Path) -> anyhow::Result<Bvh> {
        let text = crate::files::read_text(path, crate::files::MAX_BVH_BYTES)?;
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
                        push_value(&mut s, &mut first, v);
                    }
                } else {
                    for &v in vals {
                        push_value(&mut s, &mut first, v);
                    }
                }
            }
            s.push('\n');
        }
        s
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

/// `"Frames: 12"` with keys `["Frames"]` → `"12"`. Tolerates tabs, missing spaces, any case.
fn strip_key<'a>(line: &'a str, keys: &[&str]) -> Option<&'a str> {
    let mut rest = line.trim_start();
    for k in keys {
        let head = rest.get(..k.len())?;
        if !head.eq_ignore_ascii_case(k) {
            return None;
        }
        rest = rest[k.len()..].trim_start();
    }
    let rest = rest.strip_prefix(':')?.trim();
    if rest.is_empty() || rest.split_whitespace().count() != 1 {
        return None;
    }
    Some(rest)
}

fn parse_hierarchy(cur: &mut Cursor<'_>, info: &mut ParseInfo) -> Result<Vec<BvhJoint>, BvhError> {
    cur.expect("HIERARCHY")?;
    let t = cur.expect("ROOT")?;
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut channel_count = 0usize;
    // Stack of open joints; the hierarchy ends when it empties.
    let mut stack: Vec<usize> = Vec::new();

    let open = |cur: &mut Cursor<'_>,
                line: usize,
                parent: Option<usize>,
                joints: &mut Vec<BvhJoint>,
                stack: &mut Vec<usize>|
     -> Result<(), BvhError> {
        if joints.len() >= MAX_JOINTS {
            return Err(err(line, format!("more than {MAX_JOINTS} joints")));
        }
        let name = cur.rest_of_line(line);
        if name.is_empty() {
            return Err(err(line, "joint has no name"));
        }
        cur.expect("{")?;
        joints.push(BvhJoint {
            name,
            parent,
            offset: Vec3::ZERO,
            channels: Vec::new(),
            end_site: None,
            channel_offset: 0,
        });
        stack.push(joints.len() - 1);
        Ok(())
    };
    open(cur, t.line, None, &mut joints, &mut stack)?;
    let mut seen_offset: Vec<bool> = vec![false];
    let mut seen_channels: Vec<bool> = vec![false];

    while let Some(&top) = stack.last() {
        let t = cur.next("a joint keyword or \"}\"")?;
        if kw(&t, "OFFSET") {
            if seen_offset[top] {
                return Err(err(t.line, "joint has two OFFSET lines"));
            }
            seen_offset[top] = true;
            joints[top].offset = cur.vec3("OFFSET")?;
        } else if kw(&t, "CHANNELS") {
            if seen_channels[top] {
                return Err(err(t.line, "joint has two CHANNELS lines"));
            }
            seen_channels[top] = true;
            let nt = cur.next("channel count")?;
            let n: usize = nt
                .text
                .parse()
                .map_err(|_| err(nt.line, format!("bad channel count {}", show(nt.text))))?;
            if n > MAX_CHANNELS_PER_JOINT {
                return Err(err(
                    nt.line,
                    format!("{n} channels on one joint (at most {MAX_CHANNELS_PER_JOINT})"),
                ));
            }
            let mut chans = Vec::with_capacity(n);
            for _ in 0..n {
                let ct = cur.next("a channel name")?;
                let c = Channel::from_name(ct.text)
                    .ok_or_else(|| err(ct.line, format!("unknown channel {}", show(ct.text))))?;
                if chans.contains(&c) {
                    return Err(err(ct.line, format!("duplicate channel {}", c.name())));
                }
                chans.push(c);
            }
            joints[top].channel_offset = channel_count;
            channel_count += n;
            joints[top].channels = chans;
        } else if kw(&t, "JOINT") {
            if !seen_offset[top] {
                return Err(err(t.line, "JOINT before its parent's OFFSET"));
            }
            open(cur, t.line, Some(top), &mut joints, &mut stack)?;
            seen_offset.push(false);
            seen_channels.push(false);
        } else if kw(&t, "End") {
            cur.expect("Site")?;
            let _name = cur.rest_of_line(t.line);
            cur.expect("{")?;
            cur.expect("OFFSET")?;
            let e = cur.vec3("End Site OFFSET")?;
            cur.expect("}")?;
            if joints[top].end_site.is_some() {
                info.extra_end_sites += 1;
            } else {
                joints[top].end_site = Some(e);
            }
        } else if t.text == "}" {
            if !seen_offset[top] {
                return Err(err(
                    t.line,
                    format!("joint {} has no OFFSET", show(&joints[top].name)),
                ));
            }
            stack.pop();
        } else if kw(&t, "ROOT") {
            return Err(err(t.line, "ROOT inside a joint (unbalanced braces?)"));
        } else {
            return Err(err(t.line, format!("unexpected {}", show(t.text))));
        }
    }
    // Channel offsets: joints without channels get the running offset too (file order).
    let mut off = 0;
    for j in &mut joints {
        j.channel_offset = off;
        off += j.channels.len();
    }
    debug_assert_eq!(off, channel_count);
    Ok(joints)
}

// ---------------------------------------------------------------------------------------------
// Euler angles

fn axis_quat(axis: usize, rad: f64) -> DQuat {
    match axis {
        0 => DQuat::from_rotation_x(rad),
        1 => DQuat::from_rotation_y(rad),
        _ => DQuat::from_rotation_z(rad),
    }
}

fn axis_mat(axis: usize, rad: f64) -> DMat3 {
    match axis {
        0 => DMat3::from_rotation_x(rad),
        1 => DMat3::from_rotation_y(rad),
        _ => DMat3::from_rotation_z(rad),
    }
}

fn normalize_or_identity(q: DQuat) -> DQuat {
    let l = q.length();
    if l.is_finite() && l > 1e-12 {
        q / l
    } else {
        DQuat::IDENTITY
    }
}

/// Element at row `r`, column `c`.
fn el(m: &DMat3, r: usize, c: usize) -> f64 {
    m.col(c)[r]
}

fn wrap180(a: f64) -> f64 {
    let mut a = a % 360.0;
    if a > 180.0 {
        a -= 360.0;
    } else if a <= -180.0 {
        a += 360.0;
    }
    a
}

/// `a` plus a multiple of 360 nearest to `target`.
fn nearest_wrap(a: f64, target: f64) -> f64 {
    a + ((target - a) / 360.0).round() * 360.0
}

fn order_axes(order: [Channel; 3]) -> [usize; 3] {
    let axes = order.map(|c| c.axis());
    assert!(
        order.iter().all(|c| c.is_rotation())
            && axes[0] != axes[1]
            && axes[1] != axes[2]
            && axes[0] != axes[2],
        "rotation order must be three distinct rotation channels, got {order:?}"
    );
    axes
}

/// Compose Euler angles (degrees) in `order`: `R = R_order[0] · R_order[1] · R_order[2]`.
pub fn euler_to_quat(angles_deg: [f32; 3], order: [Channel; 3]) -> Quat {
    let axes = order_axes(order);
    let mut q = DQuat::IDENTITY;
    for (a, v) in axes.iter().zip(angles_deg) {
        q *= axis_quat(*a, (v as f64).to_radians());
    }
    q.as_quat()
}

/// Decompose a quaternion into Euler angles (degrees) for `order` (three distinct rotation
/// channels), so that `euler_to_quat(result, order)` reproduces `q`. With `prev`, the solution
/// (of the two branches, plus multiples of 360°) nearest to `prev` is chosen; at gimbal lock the
/// last angle is held at its previous value (0 without `prev`). Without `prev` the middle angle is
/// in [-90, 90] and the others in (-180, 180].
pub fn quat_to_euler(q: Quat, order: [Channel; 3], prev: Option<[f32; 3]>) -> [f32; 3] {
    let [i, j, k] = order_axes(order);
    // Parity: +1 for cyclic orders (XYZ, YZX, ZXY), -1 otherwise.
    let s = if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 };
    let m = DMat3::from_quat(normalize_or_identity(q.as_dquat()));
    let prev = prev.map(|p| p.map(|v| v as f64));

    // Row i of R = row i of Rj(b)·Rk(c) = [cb·cc, -s·cb·sc, s·sb] at columns (i, j, k).
    let rii = el(&m, i, i);
    let rij = el(&m, i, j);
    let cb = rii.hypot(rij);
    // One candidate for c in gimbal lock, else two (no allocation: this runs for every joint of every frame).
    let (candidates, n_candidates) = if cb < 1e-6 {
        ([prev.map_or(0.0, |p| p[2]).to_radians(), 0.0], 1)
    } else {
        let c = (-s * rij).atan2(rii);
        ([c, c + std::f64::consts::PI], 2)
    };

    let solve = |c: f64| -> [f64; 3] {
        // N = R · Rk(c)^T = Ri(a) · Rj(b).
        let n = m * axis_mat(k, c).transpose();
        // Column j of N = Ri(a)·e_j = cos a·e_j + s·sin a·e_k.
        let a = (s * el(&n, k, j)).atan2(el(&n, j, j));
        // Row i of N = row i of Rj(b) = [cos b at i, s·sin b at k].
        let b = (s * el(&n, i, k)).atan2(el(&n, i, i));
        [a.to_degrees(), b.to_degrees(), c.to_degrees()]
    };

    let mut best: Option<([f64; 3], f64)> = None;
    for &c in &candidates[..n_candidates] {
        let mut e = solve(c);
        let cost = match prev {
            Some(p) => {
                for n in 0..3 {
                    e[n] = nearest_wrap(e[n], p[n]);
                }
                (0..3).map(|n| (e[n] - p[n]).powi(2)).sum::<f64>()
            }
            None => {
                for v in &mut e {
                    *v = wrap180(*v);
                }
                // Prefer the branch with |b| <= 90.
                if e[1].abs() <= 90.0 + 1e-9 {
                    0.0
                } else {
                    1.0
                }
            }
        };
        if best.as_ref().is_none_or(|(_, bc)| cost < *bc) {
            best = Some((e, cost));
        }
    }
    let e = best.map(|(e, _)| e).unwrap_or([0.0; 3]);
    [e[0] as f32, e[1] as f32, e[2] as f32]
}
