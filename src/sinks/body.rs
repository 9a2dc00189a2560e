//! What the body-stream sinks (Rokoko Studio Live, VRChat trackers) share: the performer's skeleton (the 1.75 m
//! humanoid template until the capture publishes the calibrated one on the live feed) and the joints' world
//! positions of a pose by forward kinematics, plus the UDP socket they send from.

use super::feed::LiveFeed;
use anyhow::Context;
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{self, Proportions, BONES};
use mocap_solve::skeleton::Skeleton;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// The body in HumanBodyBones order: parent, rest offset and bone tail of every bone.
#[derive(Debug, Clone)]
pub struct Body {
    pub parent: [Option<usize>; BONES.len()],
    pub offset: [Vec3; BONES.len()],
    pub tail: [Vec3; BONES.len()],
    /// The hips above the lowest point of the feet in the T-pose (metres).
    pub hip_height: f32,
    /// The T-pose's height, feet to the top of the head (metres).
    pub height: f32,
}

impl Body {
    /// The body of a humanoid skeleton (bones it lacks stay at the parent's joint).
    pub fn new(skel: &Skeleton) -> Self {
        let mut b = Body {
            parent: [None; BONES.len()],
            offset: [Vec3::ZERO; BONES.len()],
            tail: [Vec3::ZERO; BONES.len()],
            hip_height: 0.0,
            height: 0.0,
        };
        for (i, name) in BONES.iter().enumerate() {
            let Some(j) = skel.index_of(name) else {
                continue;
            };
            let joint = &skel.joints()[j];
            b.offset[i] = joint.offset;
            b.tail[i] = joint.tail;
            b.parent[i] = joint
                .parent
                .and_then(|p| humanoid::bone_index(&skel.joints()[p].name));
        }
        // T-pose: every bone frame is world-aligned, so rest positions are sums of offsets.
        let rest = b.positions(Vec3::ZERO, &[Quat::IDENTITY; BONES.len()]);
        let (mut lo, mut hi) = (0.0f32, 0.0f32);
        for (p, t) in rest.iter().zip(&b.tail) {
            lo = lo.min(p.y).min(p.y + t.y);
            hi = hi.max(p.y).max(p.y + t.y);
        }
        b.hip_height = -lo;
        b.height = hi - lo;
        b
    }

    /// The 1.75 m template VMC uses too.
    pub fn template() -> Self {
        Body::new(&humanoid::skeleton(&Proportions::for_height(1.75)))
    }

    /// World position of every joint for the root position and world rotations of a pose.
    pub fn positions(&self, root: Vec3, world: &[Quat; BONES.len()]) -> [Vec3; BONES.len()] {
        let mut out = [Vec3::ZERO; BONES.len()];
        for i in 0..BONES.len() {
            out[i] = match self.parent[i] {
                Some(p) => out[p] + world[p] * self.offset[i],
                None => root,
            };
        }
        out
    }

    /// Where bone `i` ends (its tail) in the world.
    pub fn tip(
        &self,
        positions: &[Vec3; BONES.len()],
        world: &[Quat; BONES.len()],
        i: usize,
    ) -> Vec3 {
        positions[i] + world[i] * self.tail[i]
    }
}

/// The body a sink draws with: the performer's skeleton as the capture publishes it on the live feed (after the
/// calibration, which the first poses can beat by a moment: until it is there the sink sends nothing), or the
/// template when there is no feed (a sink driven directly, as in tests).
pub struct BodySource {
    feed: Option<Arc<LiveFeed>>,
    seen: u64,
    has_performer: bool,
    pub body: Body,
}

impl BodySource {
    pub fn new(feed: Option<Arc<LiveFeed>>) -> Self {
        BodySource {
            feed,
            seen: 0,
            has_performer: false,
            body: Body::template(),
        }
    }

    /// Takes the feed's newer skeleton, if there is one (called once per frame on the sink's thread).
    pub fn refresh(&mut self) {
        let Some(f) = &self.feed else { return };
        let seq = f.skeleton_seq.load(Ordering::Acquire);
        if seq != self.seen {
            self.seen = seq;
            if let Some(s) = f.skeleton() {
                self.body = Body::new(&s);
                self.has_performer = true;
            }
        }
    }

    /// Whether poses can be drawn: with a feed, once the performer's skeleton came.
    pub fn ready(&self) -> bool {
        self.feed.is_none() || self.has_performer
    }

    /// The capture's gloves (left, right), from the feed's device names.
    pub fn gloves(&self) -> (bool, bool) {
        let names = self.feed.as_ref().map(|f| f.devices()).unwrap_or_default();
        (
            names.iter().any(|n| n == "glove-left"),
            names.iter().any(|n| n == "glove-right"),
        )
    }
}

/// `HOST:PORT` resolved, for the sink named `what`.
pub fn resolve(target: &str, what: &str) -> anyhow::Result<SocketAddr> {
    target
        .to_socket_addrs()
        .with_context(|| format!("{what} target {target:?}: not HOST:PORT"))?
        .next()
        .with_context(|| format!("{what} target {target:?}: no address"))
}

/// Our right-handed vector in Unity's left-handed frame (X mirrored), as the VMC sender converts.
pub fn unity_position(p: Vec3) -> Vec3 {
    Vec3::new(-p.x, p.y, p.z)
}

/// Our rotation in Unity's frame (X mirrored): (x, y, z, w) -> (x, -y, -z, w).
pub fn unity_rotation(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_body_stands_on_the_floor_with_its_hips_up() {
        let b = Body::template();
        assert!(b.hip_height > 0.8 && b.hip_height < 1.1, "{}", b.hip_height);
        assert!(b.height > 1.6 && b.height < 1.9, "{}", b.height);
        // A rotated upper arm moves the hand but not the shoulder.
        let mut world = [Quat::IDENTITY; BONES.len()];
        let rest = b.positions(Vec3::new(0.0, 1.0, 0.0), &world);
        world[humanoid::idx::L_UPPER_ARM] = Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2);
        world[humanoid::idx::L_LOWER_ARM] = world[humanoid::idx::L_UPPER_ARM];
        world[humanoid::idx::L_HAND] = world[humanoid::idx::L_UPPER_ARM];
        let down = b.positions(Vec3::new(0.0, 1.0, 0.0), &world);
        let (ua, hand) = (humanoid::idx::L_UPPER_ARM, humanoid::idx::L_HAND);
        assert!((down[ua] - rest[ua]).length() < 1e-6);
        let arm = rest[hand] - rest[ua];
        assert!((down[hand] - down[ua] - Vec3::new(0.0, -arm.length(), 0.0)).length() < 1e-5);
    }
}
