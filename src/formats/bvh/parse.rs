//! The BVH reader: tokens with their line numbers, a cursor over them, the HIERARCHY section (joints, offsets,
//! channels, End Sites; bounded by [`MAX_JOINTS`] and [`MAX_CHANNELS_PER_JOINT`]) and the MOTION section (frame
//! count, frame time, one row of finite numbers per frame). Every error names its line.

use super::*;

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
