//! Root motion: the hips' translation from the planted foot switches and the legs' kinematics.

use super::BONES;
use crate::humanoid::{self, idx, Proportions};
use crate::skeleton::Skeleton;
use glam::{Quat, Vec3};

/// Contact point of each foot switch: (bone, point in that bone's frame). Order: left heel, left toe, right heel,
/// right toe (the suit's bit order).
pub fn contact_points(p: &Proportions) -> [(usize, Vec3); 4] {
    let (heel, ball) = humanoid::contact_points(p);
    [
        (idx::L_FOOT, heel),
        (idx::L_TOES, ball),
        (idx::R_FOOT, heel),
        (idx::R_TOES, ball),
    ]
}

/// Positions of the 25 body bones' heads with the root at the origin.
pub fn body_positions(skel: &Skeleton, world: &[Quat; BONES], out: &mut [Vec3; 25]) {
    for (b, j) in skel.joints().iter().enumerate().take(25) {
        out[b] = match j.parent {
            None => Vec3::ZERO,
            Some(p) => out[p] + world[p] * j.offset,
        };
    }
}

/// Root translation from foot contacts and leg kinematics: a planted contact point does not move, so while any
/// point stays planted the root moves opposite to that point's motion relative to the root; planted points are
/// held to the floor (y = 0); with no contact the root flies ballistically.
#[derive(Debug, Clone)]
pub struct RootSolver {
    points: [(usize, Vec3); 4],
    prev_offsets: [Vec3; 4],
    prev_feet: u8,
    root: Vec3,
    vel: Vec3,
    last_t: Option<u64>,
    started: bool,
}

impl RootSolver {
    pub fn new(p: &Proportions) -> Self {
        RootSolver {
            points: contact_points(p),
            prev_offsets: [Vec3::ZERO; 4],
            prev_feet: 0,
            root: Vec3::ZERO,
            vel: Vec3::ZERO,
            last_t: None,
            started: false,
        }
    }

    /// Forget which points were planted (after a gap), keep position.
    pub fn reset_contacts(&mut self) {
        self.prev_feet = 0;
        self.last_t = None;
    }

    pub fn update(&mut self, skel: &Skeleton, world: &[Quat; BONES], feet: u8, t_us: u64) -> Vec3 {
        let mut pos = [Vec3::ZERO; 25];
        body_positions(skel, world, &mut pos);
        let mut off = [Vec3::ZERO; 4];
        for (k, (bone, p)) in self.points.iter().enumerate() {
            off[k] = pos[*bone] + world[*bone] * *p;
        }
        let dt = match self.last_t {
            Some(t) => (t_us.saturating_sub(t) as f32 * 1e-6).clamp(0.0, 0.5),
            None => 0.0,
        };
        if !self.started {
            let lowest = if feet & 0xF != 0 {
                (0..4)
                    .filter(|k| feet & (1 << k) != 0)
                    .map(|k| off[k].y)
                    .fold(f32::INFINITY, f32::min)
            } else {
                off.iter().map(|o| o.y).fold(f32::INFINITY, f32::min)
            };
            self.root = Vec3::new(0.0, -lowest, 0.0);
            self.started = true;
        } else {
            let kept = feet & self.prev_feet & 0xF;
            let before = self.root;
            // The lowest planted point is the one really on the floor; points rolling off it weigh less.
            let low = (0..4)
                .filter(|k| feet & (1 << k) != 0)
                .map(|k| off[k].y)
                .fold(f32::INFINITY, f32::min);
            if kept != 0 {
                let mut delta = Vec3::ZERO;
                let mut n = 0.0;
                for (k, o) in off.iter().enumerate() {
                    if kept & (1 << k) != 0 {
                        let w = (-(o.y - low).max(0.0) / 0.01).exp();
                        delta += (self.prev_offsets[k] - *o) * w;
                        n += w;
                    }
                }
                self.root += delta / n;
            } else {
                if feet & 0xF == 0 {
                    self.vel.y -= 9.81 * dt;
                }
                self.root += self.vel * dt;
            }
            if feet & 0xF != 0 {
                // The lowest planted point stands on the floor.
                let alpha = (dt / 0.03).min(1.0);
                self.root.y += (-low - self.root.y) * alpha;
            }
            if dt > 0.0 && feet & 0xF != 0 {
                let v = (self.root - before) / dt;
                let a = (dt / 0.05).min(1.0);
                self.vel = self.vel.lerp(v, a);
            }
            // Nothing goes through the floor; a body resting on it without a planted switch slides to a stop.
            let lowest = off
                .iter()
                .map(|o| self.root.y + o.y)
                .fold(f32::INFINITY, f32::min);
            if lowest < 0.0 {
                self.root.y -= lowest;
                if self.vel.y < 0.0 {
                    self.vel.y = 0.0;
                }
                if feet & 0xF == 0 {
                    let decay = (-dt / 0.3).exp();
                    self.vel.x *= decay;
                    self.vel.z *= decay;
                }
            }
        }
        self.prev_offsets = off;
        self.prev_feet = feet;
        self.last_t = Some(t_us);
        self.root
    }
}
