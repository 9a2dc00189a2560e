//! Leap Motion hand recordings (leapjs-playback JSON, formats 0.1, 1 and the packed format 2) to finger joint angles.
//!
//! Each frame gives, per finger, the joint positions in millimetres in the device frame (right-handed, Y up) and
//! the palm's normal and direction. The palm basis maps them into the left-canonical hand frame of
//! [`mocap_solve::hand`] (fingers +X, palm −Y, thumb side +Z; a right hand is mirrored), where each segment's
//! direction gives its joint angles. Leap's thumb has a zero-length metacarpal, so its three bones are the
//! anatomical metacarpal, proximal and distal phalanges: the humanoid's Thumb Proximal, Intermediate and Distal.

use anyhow::{bail, Context};
use glam::{Mat3, Quat, Vec3};
use mocap_drivers::Hand;
use mocap_solve::hand::{flexion_axis, hinge_angle, proximal_angles, rest_dir, HandAngles, MIDDLE};
use serde_json::Value;
use std::path::Path;

/// A hand clip: joint angles over time.
#[derive(Debug, Clone)]
pub struct HandClip {
    /// File stem.
    pub name: String,
    /// The hand the clip was recorded from.
    pub hand: Hand,
    /// Frame times, seconds from the first frame.
    pub times: Vec<f64>,
    pub frames: Vec<HandAngles>,
}

impl HandClip {
    /// Seconds from the first to the last frame.
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Angles at time `t` seconds (linear between frames, clamped at the ends).
    pub fn at(&self, t: f64) -> HandAngles {
        let n = self.frames.len();
        if n == 0 {
            return HandAngles::flat();
        }
        // Not after the start (NaN included): the first frame.
        if t.is_nan() || t <= 0.0 || n == 1 {
            return self.frames[0];
        }
        let i = self.times.partition_point(|&x| x <= t);
        if i == 0 {
            return self.frames[0];
        }
        if i >= n {
            return self.frames[n - 1];
        }
        let (t0, t1) = (self.times[i - 1], self.times[i]);
        let s = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        self.frames[i - 1].lerp(&self.frames[i], s as f32)
    }

    /// Angles at `t` when the clip plays forward and backward in turn (for bodies longer than the hand clip).
    pub fn at_ping_pong(&self, t: f64) -> HandAngles {
        let d = self.duration();
        if d <= 0.0 {
            return self.at(0.0);
        }
        let p = t.rem_euclid(2.0 * d);
        self.at(if p <= d { p } else { 2.0 * d - p })
    }
}

/// One frame's hand as positions (mm, device frame).
struct LeapHand {
    normal: Vec3,
    direction: Vec3,
    palm: Vec3,
    kind: Hand,
    /// Per finger (thumb..little): base (MCP; the thumb's CMC), PIP, DIP, tip.
    joints: [[Vec3; 4]; 5],
}

fn v3(v: &Value) -> Option<Vec3> {
    let a = v.as_array()?;
    if a.len() != 3 {
        return None;
    }
    Some(Vec3::new(
        a[0].as_f64()? as f32,
        a[1].as_f64()? as f32,
        a[2].as_f64()? as f32,
    ))
}

/// Reads a leapjs-playback recording.
pub fn load(path: &Path) -> anyhow::Result<HandClip> {
    let text = crate::formats::files::read_text(path, crate::formats::files::MAX_JSON_BYTES)?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    parse(&doc, &name).with_context(|| format!("{}: not a Leap hand recording", path.display()))
}

/// Parses a leapjs-playback document.
pub fn parse(doc: &Value, name: &str) -> anyhow::Result<HandClip> {
    let frames = doc
        .get("frames")
        .and_then(Value::as_array)
        .context("no \"frames\" array")?;
    let mut raw: Vec<(f64, LeapHand)> = Vec::with_capacity(frames.len());
    let packed = frames.first().map(Value::is_array).unwrap_or(false);
    if packed {
        let header = &frames[0];
        let hand_keys = keys_of(header, "hands")?;
        let ptr_keys = keys_of(header, "pointables")?;
        let ts_col = header
            .as_array()
            .and_then(|h| h.iter().position(|k| k.as_str() == Some("timestamp")))
            .context("packed header has no timestamp")?;
        let hands_col = header
            .as_array()
            .and_then(|h| h.iter().position(|k| k.get("hands").is_some()))
            .context("packed header has no hands")?;
        let ptr_col = header
            .as_array()
            .and_then(|h| h.iter().position(|k| k.get("pointables").is_some()))
            .context("packed header has no pointables")?;
        for f in &frames[1..] {
            let Some(row) = f.as_array() else { continue };
            let ts = row.get(ts_col).and_then(Value::as_f64).unwrap_or(0.0);
            let hands = row.get(hands_col).and_then(Value::as_array);
            let ptrs = row.get(ptr_col).and_then(Value::as_array);
            let (Some(hands), Some(ptrs)) = (hands, ptrs) else {
                continue;
            };
            let Some(h) = hands.first().and_then(Value::as_array) else {
                continue;
            };
            let get = |keys: &[String], row: &[Value], k: &str| -> Option<Value> {
                keys.iter()
                    .position(|x| x == k)
                    .and_then(|i| row.get(i).cloned())
            };
            let mut pts = Vec::new();
            for p in ptrs.iter().filter_map(Value::as_array) {
                let id = get(&ptr_keys, p, "id")
                    .and_then(|v| v.as_i64())
                    .unwrap_or(0);
                let pos = |k: &str| get(&ptr_keys, p, k).as_ref().and_then(v3);
                pts.push((
                    id.rem_euclid(10) as usize,
                    [
                        pos("mcpPosition"),
                        pos("pipPosition"),
                        pos("dipPosition"),
                        pos("tipPosition"),
                    ],
                ));
            }
            let hv = |k: &str| get(&hand_keys, h, k);
            if let Some(hand) = assemble(
                hv("palmNormal").as_ref().and_then(v3),
                hv("direction").as_ref().and_then(v3),
                hv("palmPosition").as_ref().and_then(v3),
                hv("type").and_then(|v| v.as_str().map(str::to_owned)),
                &pts,
            ) {
                raw.push((ts, hand));
            }
        }
    } else {
        for f in frames {
            let ts = f.get("timestamp").and_then(Value::as_f64).unwrap_or(0.0);
            let Some(h) = f
                .get("hands")
                .and_then(Value::as_array)
                .and_then(|h| h.first())
            else {
                continue;
            };
            let mut pts = Vec::new();
            for p in f
                .get("pointables")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
            {
                let ty = p
                    .get("type")
                    .and_then(Value::as_i64)
                    .or_else(|| {
                        p.get("id")
                            .and_then(Value::as_i64)
                            .map(|i| i.rem_euclid(10))
                    })
                    .unwrap_or(0) as usize;
                let pos = |k: &str| p.get(k).and_then(v3);
                pts.push((
                    ty,
                    [
                        pos("mcpPosition"),
                        pos("pipPosition"),
                        pos("dipPosition"),
                        pos("tipPosition"),
                    ],
                ));
            }
            if let Some(hand) = assemble(
                h.get("palmNormal").and_then(v3),
                h.get("direction").and_then(v3),
                h.get("palmPosition").and_then(v3),
                h.get("type").and_then(Value::as_str).map(str::to_owned),
                &pts,
            ) {
                raw.push((ts, hand));
            }
        }
    }
    if raw.len() < 2 {
        bail!("fewer than two frames with a complete hand");
    }
    // In time order (the lookup in `at` needs sorted times); a sorted file stays as it is.
    raw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let hand = raw[0].1.kind;
    let t0 = raw[0].0;
    let mut times = Vec::with_capacity(raw.len());
    let mut out = Vec::with_capacity(raw.len());
    for (ts, h) in &raw {
        times.push((ts - t0) / 1e6);
        out.push(angles_of(h));
    }
    // Abduction is measured from the hand's midline, the middle finger's axis (anatomical convention): turn
    // Leap's palm direction onto the middle finger's mean heading over the frames where it is fairly straight.
    let straight: Vec<f32> = out
        .iter()
        .filter(|a| a.flex[MIDDLE][0].abs() < 40f32.to_radians())
        .map(|a| a.abd[MIDDLE])
        .collect();
    if !straight.is_empty() {
        let off = straight.iter().sum::<f32>() / straight.len() as f32;
        for a in &mut out {
            for f in 0..5 {
                a.abd[f] -= off;
            }
        }
    }
    Ok(HandClip {
        name: name.to_owned(),
        hand,
        times,
        frames: out,
    })
}

fn keys_of(header: &Value, group: &str) -> anyhow::Result<Vec<String>> {
    let arr = header
        .as_array()
        .and_then(|h| h.iter().find_map(|k| k.get(group)))
        .and_then(Value::as_array)
        .and_then(|a| a.first())
        .and_then(Value::as_array)
        .with_context(|| format!("packed header has no {group} fields"))?;
    Ok(arr
        .iter()
        .filter_map(|k| k.as_str().map(str::to_owned))
        .collect())
}

#[allow(clippy::type_complexity)]
fn assemble(
    normal: Option<Vec3>,
    direction: Option<Vec3>,
    palm: Option<Vec3>,
    kind: Option<String>,
    pts: &[(usize, [Option<Vec3>; 4])],
) -> Option<LeapHand> {
    let kind = match kind.as_deref() {
        Some("left") => Hand::Left,
        _ => Hand::Right,
    };
    let mut joints = [[Vec3::ZERO; 4]; 5];
    let mut seen = [false; 5];
    for (ty, p) in pts {
        if *ty < 5 {
            for k in 0..4 {
                joints[*ty][k] = p[k]?;
            }
            seen[*ty] = true;
        }
    }
    if !seen.iter().all(|s| *s) {
        return None;
    }
    Some(LeapHand {
        normal: normal?,
        direction: direction?,
        palm: palm?,
        kind,
        joints,
    })
}

/// Joint angles of one Leap hand.
fn angles_of(h: &LeapHand) -> HandAngles {
    // Palm basis: d toward the fingers, n out of the palm, t toward the thumb.
    let d = h.direction.normalize();
    let n = (h.normal - d * h.normal.dot(d)).normalize();
    let t = match h.kind {
        Hand::Right => d.cross(n),
        Hand::Left => n.cross(d),
    };
    // Rows map device vectors to left-canonical hand coordinates (a reflection for a right hand).
    let to_hand = Mat3::from_cols(d, -n, t).transpose();
    let local = |v: Vec3| to_hand * (v - h.palm);
    let mut a = HandAngles::default();
    for f in 0..5 {
        let j = h.joints[f].map(local);
        let seg = [j[1] - j[0], j[2] - j[1], j[3] - j[2]];
        let (abd, flex0) = proximal_angles(f, seg[0]);
        a.abd[f] = abd;
        a.flex[f][0] = flex0;
        let ax = flexion_axis(f);
        let rest = rest_dir(f);
        let mut frame = Quat::from_axis_angle(mocap_solve::hand::ABDUCTION_AXIS, abd)
            * Quat::from_axis_angle(ax, flex0);
        for (s, sg) in seg.iter().enumerate().skip(1) {
            let dir = frame.inverse() * *sg;
            let ang = hinge_angle(ax, rest, dir);
            a.flex[f][s] = ang;
            frame *= Quat::from_axis_angle(ax, ang);
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/motion/hand")
            .join(name)
    }

    #[test]
    fn every_leap_clip_loads_with_plausible_angles() {
        for f in [
            "leap_grab.json",
            "leap_HandSplay-110fps.json",
            "leap_pinch-57fps.json",
        ] {
            let p = data(f);
            let clip = load(&p).unwrap();
            assert_eq!(clip.hand, Hand::Right);
            assert!(clip.frames.len() > 100, "{f}: {}", clip.frames.len());
            assert!(
                clip.duration() > 2.0 && clip.duration() < 4.0,
                "{f}: {}",
                clip.duration()
            );
            for a in &clip.frames {
                for fi in 1..5 {
                    for s in 0..3 {
                        let d = a.flex[fi][s].to_degrees();
                        assert!((-60.0..150.0).contains(&d), "{f}: finger {fi} seg {s} {d}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_grab_clip_closes_the_fingers() {
        let p = data("leap_grab.json");
        let clip = load(&p).unwrap();
        let total = |a: &HandAngles| {
            (1..5)
                .map(|f| a.flex[f].iter().sum::<f32>())
                .sum::<f32>()
                .to_degrees()
        };
        let first = total(&clip.frames[0]);
        let most = clip.frames.iter().map(total).fold(f32::MIN, f32::max);
        assert!(most > first + 200.0, "open {first}°, most closed {most}°");
    }
}
