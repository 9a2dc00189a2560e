//! Retarget quality: foot skate, contact height, end-effector error and joint-limit violations, for the
//! character and for the performer's own motion beside it.
//!
//! Fed frame by frame after [`Retargeter::step`] (the goals say which feet are in contact and which point of
//! each is planted), on the same frames and contacts for both sides:
//! * **foot skate**: horizontal speed of the planted point (the heel while the heel is down, the ball (toes
//!   joint) while only the ball is: [`super::FootPoints`]) between consecutive planted frames, mm/s
//!   (character units converted to mm); also over every contact frame (planted or not: the performer's foot
//!   down but moving), of the foot's lower point;
//! * **contact height**: that point's height in contact against its standing height (the heel: the floor;
//!   the ball: its T-pose height; the character's own, or the performer's), absolute error in mm;
//! * **end-effector error** relative to the limb's length: the character's planted points against their
//!   anchors (`|reached − goal| / leg`, feet in contact) and wrists against the reach goals (shoulder to
//!   wrist against the scaled reach, `/ arm`, every frame); for the performer, who sets the goals, the planted point's 3D distance from where it planted
//!   (on the floor) over the leg's length (hands: none);
//! * **joint-limit violations**: joint-frames outside their limits by more than [`LIMIT_TOLERANCE`]: the
//!   character's rig joints against the template limits mapped through the bone map ([`super::Rig`]), the
//!   performer's bones against the template's own.

use super::rig::{limit_excess, Rig, LIMIT_TOLERANCE};
use super::{CharacterPose, IkStats, LimitsInfo, Pivot, RetargetInput, Retargeter};
use crate::formats::character::{Character, CharacterSource};
use glam::{Mat4, Vec3};
use mocap_solve::humanoid::{idx, BONES};
use mocap_solve::skeleton::Pose;
use mocap_solve::stats::{Samples, Stats};
use serde::Serialize;
use std::fmt::Write as _;

/// The length unit of a character's world, in metres: glTF is metres; a BVH's unit is the one that makes the
/// figure's height most plausible (as for clips), with its name.
pub fn metres_per_unit(c: &Character) -> (f32, &'static str) {
    if matches!(c.source, CharacterSource::Gltf { .. }) {
        return (1.0, "m");
    }
    let (lo, hi) = c
        .joints
        .iter()
        .map(|j| j.bind_position().y)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
    let h = (hi - lo).max(1e-9);
    crate::retarget::motion::UNITS
        .iter()
        .map(|&(n, s)| (s, n))
        .min_by(|a, b| ((h * a.0 / 1.5).ln().abs()).total_cmp(&(h * b.0 / 1.5).ln().abs()))
        .expect("units")
}

/// One side's figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MotionQuality {
    /// Planted frames.
    pub foot_skate_mm_s: Stats,
    /// Every contact frame (the lower of heel and ball).
    pub foot_skate_contact_mm_s: Stats,
    pub contact_height_mm: Stats,
    /// Feet in contact: `|reached − goal| / leg length` (the performer: drift from the plant / leg length).
    pub foot_error_rel: Stats,
    /// Hands: `|reached − goal| / arm length` (none for the performer, whose reach defines the goals).
    pub hand_error_rel: Option<Stats>,
    /// Joint-frames outside their limits, of those checked.
    pub limit_violations: usize,
    pub joint_frames_checked: usize,
    pub worst_violation_deg: f32,
    pub worst_violation_joint: Option<String>,
}

/// The figures of one retarget, the performer's beside the character's.
#[derive(Debug, Clone, Serialize)]
pub struct QualityReport {
    pub character: String,
    pub frames: usize,
    /// Frames with the left and right foot in contact (down), and planted (down and still).
    pub contact_frames: [usize; 2],
    pub planted_frames: [usize; 2],
    /// Millimetres per character unit.
    pub mm_per_unit: f32,
    /// The performer's motion (the retarget's input).
    pub source: MotionQuality,
    /// The character's.
    pub character_quality: MotionQuality,
    /// How the character's joint limits were obtained.
    pub limits: LimitsInfo,
    /// What the IK stage did, if one ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ik: Option<IkStats>,
}

fn fmt_stats(s: &Stats, prec: usize) -> String {
    format!(
        "{:>8.prec$} {:>8.prec$} {:>8.prec$}",
        s.mean,
        s.p95,
        s.max,
        prec = prec
    )
}

impl QualityReport {
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "retarget quality on {} ({} frames; left / right foot in contact {} / {} frames, planted {} / {}; {} mm per unit)",
            self.character,
            self.frames,
            self.contact_frames[0],
            self.contact_frames[1],
            self.planted_frames[0],
            self.planted_frames[1],
            self.mm_per_unit
        );
        let _ = writeln!(
            s,
            "  {:<28} {:>26}   {:>26}",
            "(mean p95 max)", "performer", "character"
        );
        let (a, b) = (&self.source, &self.character_quality);
        let _ = writeln!(
            s,
            "  {:<28} {}   {}",
            "foot skate planted, mm/s",
            fmt_stats(&a.foot_skate_mm_s, 2),
            fmt_stats(&b.foot_skate_mm_s, 2)
        );
        let _ = writeln!(
            s,
            "  {:<28} {}   {}",
            "foot skate in contact, mm/s",
            fmt_stats(&a.foot_skate_contact_mm_s, 2),
            fmt_stats(&b.foot_skate_contact_mm_s, 2)
        );
        let _ = writeln!(
            s,
            "  {:<28} {}   {}",
            "contact height error, mm",
            fmt_stats(&a.contact_height_mm, 2),
            fmt_stats(&b.contact_height_mm, 2)
        );
        let _ = writeln!(
            s,
            "  {:<28} {}   {}",
            "foot goal error / leg",
            fmt_stats(&a.foot_error_rel, 5),
            fmt_stats(&b.foot_error_rel, 5)
        );
        let hands = |q: &MotionQuality| match &q.hand_error_rel {
            Some(h) => fmt_stats(h, 5),
            None => format!("{:>26}", "-"),
        };
        let _ = writeln!(
            s,
            "  {:<28} {}   {}",
            "hand goal error / arm",
            hands(a),
            hands(b)
        );
        let viol = |q: &MotionQuality| {
            format!(
                "{} of {}{}",
                q.limit_violations,
                q.joint_frames_checked,
                match &q.worst_violation_joint {
                    Some(j) if q.limit_violations > 0 =>
                        format!(" (worst {:.1}° {j})", q.worst_violation_deg),
                    _ => String::new(),
                }
            )
        };
        let _ = writeln!(
            s,
            "  {:<28} {:>26}   {:>26}",
            "joint-limit violations",
            viol(a),
            viol(b)
        );
        let _ = writeln!(s, "  {}", self.limits.to_text());
        if let Some(ik) = &self.ik {
            let _ = writeln!(
                s,
                "  IK: {} frames, {} two-bone solves, {} DLS refinements ({} short of the goal), {} joints clamped to limits after the transfer, hips lowered for reach in {} frames (at most {:.1} mm)",
                ik.frames, ik.two_bone, ik.dls, ik.dls_short, ik.clamped_joints, ik.hip_drop_frames, ik.max_hip_drop * self.mm_per_unit
            );
        }
        s
    }
}

/// Makes the sets a meter's per-frame figures wait in (see [`QualityMeter::with_samples`]).
pub type MakeSamples<'a> = dyn FnMut() -> Box<dyn Samples> + 'a;

#[derive(Debug)]
struct Acc {
    skate: Box<dyn Samples>,
    skate_contact: Box<dyn Samples>,
    height: Box<dyn Samples>,
    feet: Box<dyn Samples>,
    hands: Box<dyn Samples>,
    violations: usize,
    checked: usize,
    worst: f32,
    worst_joint: Option<String>,
}

impl Acc {
    fn new(make: &mut MakeSamples<'_>) -> Acc {
        Acc {
            skate: make(),
            skate_contact: make(),
            height: make(),
            feet: make(),
            hands: make(),
            violations: 0,
            checked: 0,
            worst: 0.0,
            worst_joint: None,
        }
    }

    fn report(&self, hands: bool) -> MotionQuality {
        MotionQuality {
            foot_skate_mm_s: self.skate.stats(),
            foot_skate_contact_mm_s: self.skate_contact.stats(),
            contact_height_mm: self.height.stats(),
            foot_error_rel: self.feet.stats(),
            hand_error_rel: hands.then(|| self.hands.stats()),
            limit_violations: self.violations,
            joint_frames_checked: self.checked,
            worst_violation_deg: self.worst.to_degrees(),
            worst_violation_joint: self.worst_joint.clone(),
        }
    }
}

/// A foot's heel and ball points at one frame.
#[derive(Debug, Clone, Copy)]
struct Foot([Vec3; 2]);

impl Foot {
    fn point(&self, p: Pivot) -> Vec3 {
        self.0[p as usize]
    }
}

fn horizontal(a: Vec3, b: Vec3) -> f32 {
    Vec3::new(a.x - b.x, 0.0, a.z - b.z).length()
}

/// Accumulates the quality figures of a retarget, frame by frame.
#[derive(Debug)]
pub struct QualityMeter {
    name: String,
    rig: Rig,
    mm_per_unit: f32,
    leg: [f32; 2],
    arm: [f32; 2],
    src_leg: [f32; 2],
    frames: usize,
    contact_frames: [usize; 2],
    planted_frames: [usize; 2],
    prev_contact: [Option<(Foot, Foot)>; 2],
    prev: [Option<Foot>; 2],
    src_prev: [Option<Foot>; 2],
    src_plant: [Option<(Pivot, Vec3)>; 2],
    ours: Acc,
    src: Acc,
    fk: Vec<Mat4>,
    rig_pose: Pose,
}

impl QualityMeter {
    /// A meter for retargets by `r`; `frames` is a capacity hint.
    pub fn new(r: &Retargeter, frames: usize) -> QualityMeter {
        QualityMeter::with_samples(r, &mut || Box::new(Vec::<f32>::with_capacity(frames)))
    }

    /// A meter whose per-frame figures wait for their statistics in the sets `make` makes (e.g. on disk,
    /// so a take of any length is measured in the same memory).
    pub fn with_samples(r: &Retargeter, make: &mut MakeSamples<'_>) -> QualityMeter {
        let c = r.character();
        let m = &r.map().bones;
        let mut fk = Vec::new();
        let t = r.t_pose();
        c.forward(&t.local, None, &mut fk);
        let p = |j: usize| fk[j].w_axis.truncate();
        let len = |a: usize, b: usize, e: usize| match (m[a], m[b], m[e]) {
            (Some(a), Some(b), Some(e)) => (p(b) - p(a)).length() + (p(e) - p(b)).length(),
            _ => 1.0,
        };
        let src = r.source().joints();
        let src_len = |b: usize, e: usize| src[b].offset.length() + src[e].offset.length();
        QualityMeter {
            name: c.name.clone(),
            rig: r.rig().clone(),
            mm_per_unit: metres_per_unit(c).0 * 1000.0,
            leg: [
                len(idx::L_UPPER_LEG, idx::L_LOWER_LEG, idx::L_FOOT),
                len(idx::R_UPPER_LEG, idx::R_LOWER_LEG, idx::R_FOOT),
            ],
            arm: [
                len(idx::L_UPPER_ARM, idx::L_LOWER_ARM, idx::L_HAND),
                len(idx::R_UPPER_ARM, idx::R_LOWER_ARM, idx::R_HAND),
            ],
            src_leg: [
                src_len(idx::L_LOWER_LEG, idx::L_FOOT),
                src_len(idx::R_LOWER_LEG, idx::R_FOOT),
            ],
            frames: 0,
            contact_frames: [0; 2],
            planted_frames: [0; 2],
            prev_contact: [None; 2],
            prev: [None; 2],
            src_prev: [None; 2],
            src_plant: [None; 2],
            ours: Acc::new(make),
            src: Acc::new(make),
            fk,
            rig_pose: Pose::rest(c.len()),
        }
    }

    /// Overrides the character's unit (mm per unit), e.g. for a BVH whose unit is known.
    pub fn set_mm_per_unit(&mut self, mm: f32) {
        self.mm_per_unit = mm;
    }

    /// Adds the frame `r` last stepped: `input` what it was given, `pose` its output.
    pub fn push(&mut self, r: &Retargeter, input: &RetargetInput<'_>, pose: &CharacterPose) {
        self.frames += 1;
        let c = r.character();
        c.forward(
            &pose.local,
            Some((pose.translated_joint, pose.translation)),
            &mut self.fk,
        );
        let fk = &self.fk;
        let at = |j: usize| fk[j].w_axis.truncate();
        let goals = r.goals();
        let dt = input.dt.max(1e-9);
        let mm = self.mm_per_unit;
        for k in 0..2 {
            let (Some(g), Some(fp)) = (goals.feet[k], r.foot_points(k)) else {
                continue;
            };
            let foot = Foot([
                fp.heel.at(&fk[fp.heel.joint]),
                fp.ball.at(&fk[fp.ball.joint]),
            ]);
            let (sf, st) = if k == 0 {
                (idx::L_FOOT, idx::L_TOES)
            } else {
                (idx::R_FOOT, idx::R_TOES)
            };
            let (heel_point, ball_stand) = r.source_foot(k);
            let src = &r.src_fk;
            let src_foot = Foot([
                src[sf].position + src[sf].rotation * heel_point,
                src[st].position,
            ]);
            if !g.contact {
                self.prev_contact[k] = None;
            } else {
                self.contact_frames[k] += 1;
                // The lower point of each side's foot, against its standing height.
                let ours_i = usize::from(
                    foot.0[1].y - fp.ball.standing_y < foot.0[0].y - fp.heel.standing_y,
                );
                let src_i = usize::from(src_foot.0[1].y - ball_stand < src_foot.0[0].y);
                if let Some((po, ps)) = self.prev_contact[k] {
                    self.ours
                        .skate_contact
                        .push(horizontal(foot.0[ours_i], po.0[ours_i]) / dt * mm);
                    self.src
                        .skate_contact
                        .push(horizontal(src_foot.0[src_i], ps.0[src_i]) / dt * 1000.0);
                }
                self.prev_contact[k] = Some((foot, src_foot));
            }
            let Some(a) = g.anchor else {
                self.prev[k] = None;
                self.src_prev[k] = None;
                self.src_plant[k] = None;
                continue;
            };
            self.planted_frames[k] += 1;
            // The character.
            let here = foot.point(a.pivot);
            if let Some(prev) = self.prev[k] {
                self.ours
                    .skate
                    .push(horizontal(here, prev.point(a.pivot)) / dt * mm);
            }
            self.ours
                .height
                .push((here.y - a.point.standing_y).abs() * mm);
            self.ours
                .feet
                .push((here - a.position).length() / self.leg[k].max(1e-9));
            self.prev[k] = Some(foot);
            // The performer, on the same contacts.
            let here = src_foot.point(a.pivot);
            if let Some(prev) = self.src_prev[k] {
                self.src
                    .skate
                    .push(horizontal(here, prev.point(a.pivot)) / dt * 1000.0);
            }
            let stand = match a.pivot {
                Pivot::Heel => 0.0,
                Pivot::Ball => ball_stand,
            };
            self.src.height.push((here.y - stand).abs() * 1000.0);
            let plant = match self.src_plant[k] {
                Some((p, at)) if p == a.pivot => at,
                _ => {
                    let at = Vec3::new(here.x, stand, here.z);
                    self.src_plant[k] = Some((a.pivot, at));
                    at
                }
            };
            self.src
                .feet
                .push((here - plant).length() / self.src_leg[k].max(1e-9));
            self.src_prev[k] = Some(src_foot);
        }
        for k in 0..2 {
            if let Some(g) = goals.hands[k] {
                // Relative to the shoulder: the goal is the scaled reach from it (the hips may have come down).
                let reached = at(g.joints[2]) - at(g.joints[0]);
                self.ours
                    .hands
                    .push((reached - (g.target - g.upper)).length() / self.arm[k].max(1e-9));
            }
        }
        // Limits: the character's rig joints, the performer's bones.
        self.rig.to_rig(
            &pose.local,
            (pose.translated_joint, pose.translation),
            &mut self.rig_pose,
        );
        let v = self.rig.violations(&self.rig_pose);
        self.ours.violations += v.count;
        self.ours.checked += v.checked;
        if v.worst > self.ours.worst {
            self.ours.worst = v.worst;
            self.ours.worst_joint = v.worst_joint.map(|j| c.joints[j].name.clone());
        }
        for (b, j) in r.source().joints().iter().enumerate() {
            let Some(l) = j.limits else { continue };
            self.src.checked += 1;
            let e = limit_excess(input.local[b], &l);
            if e > LIMIT_TOLERANCE {
                self.src.violations += 1;
            }
            if e > self.src.worst {
                self.src.worst = e;
                self.src.worst_joint = Some(BONES[b].to_string());
            }
        }
    }

    /// The figures so far (`ik`: the stage's counters, if one ran).
    pub fn report(&self, ik: Option<&IkStats>) -> QualityReport {
        QualityReport {
            character: self.name.clone(),
            frames: self.frames,
            contact_frames: self.contact_frames,
            planted_frames: self.planted_frames,
            mm_per_unit: self.mm_per_unit,
            source: self.src.report(false),
            character_quality: self.ours.report(true),
            limits: self.rig.limits_info().clone(),
            ik: ik.copied(),
        }
    }
}
