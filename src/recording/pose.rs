//! The `mocapd.pose.v1` payload: one skeleton pose, little-endian, fixed header then rotations.
//!
//! `seq u64, t_us u64, flags u32, root_x f32, root_y f32, root_z f32, n u16,
//! n × (w f32, x f32, y f32, z f32)`: local joint rotations in skeleton order.

use anyhow::{bail, Result};
use glam::{Quat, Vec3};

/// `flags` bit 0: the pose was filled in (interpolated) rather than solved from a fresh sample.
pub const POSE_FLAG_FILLED: u32 = mocap_solve::solver::FLAG_FILLED;
/// `flags` bit 1: the timeline restarts at this pose (reconnect, suit reboot, or a gap too long to fill); `/events`
/// says why.
pub const POSE_FLAG_GAP: u32 = mocap_solve::solver::FLAG_GAP;
/// Bytes before the rotations: seq 8 + t_us 8 + flags 4 + root 12 + n 2.
pub const POSE_HEADER_LEN: usize = 34;
const ROTATION_LEN: usize = 16;

/// One decoded pose sample.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// Sample sequence number.
    pub seq: u64,
    /// Sample time in microseconds (the solver's clock).
    pub t_us: u64,
    /// Flags, see [`POSE_FLAG_FILLED`] and [`POSE_FLAG_GAP`].
    pub flags: u32,
    /// Root translation.
    pub root: Vec3,
    /// Local joint rotations, in skeleton order.
    pub rotations: Vec<Quat>,
}

/// Encodes one pose into `out` (cleared first). Allocates only if `out` is too small.
///
/// The count field is a `u16`: at most `u16::MAX` rotations are encoded and any further ones
/// are left out ([`super::TakeWriter::write_pose`] rejects such a pose instead).
pub fn encode_pose(
    seq: u64,
    t_us: u64,
    flags: u32,
    root: Vec3,
    rotations: &[Quat],
    out: &mut Vec<u8>,
) {
    let n = rotations.len().min(usize::from(u16::MAX));
    out.clear();
    out.reserve(POSE_HEADER_LEN + n * ROTATION_LEN);
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&t_us.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    for v in root.to_array() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&(n as u16).to_le_bytes());
    for q in &rotations[..n] {
        for v in [q.w, q.x, q.y, q.z] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// Decodes one `mocapd.pose.v1` payload. The length must match the rotation count exactly.
pub fn decode_pose(data: &[u8]) -> Result<PoseRecord> {
    let Some((header, body)) = data.split_first_chunk::<POSE_HEADER_LEN>() else {
        bail!(
            "pose payload is {} bytes, shorter than its {POSE_HEADER_LEN}-byte header",
            data.len()
        );
    };
    let u64_at = |i: usize| u64::from_le_bytes(header[i..i + 8].try_into().expect("8 bytes"));
    let f32_at = |i: usize| f32::from_le_bytes(header[i..i + 4].try_into().expect("4 bytes"));
    let n = usize::from(u16::from_le_bytes([header[32], header[33]]));
    if body.len() != n * ROTATION_LEN {
        bail!(
            "pose payload says {n} rotations ({} bytes) but has {} bytes after its header",
            n * ROTATION_LEN,
            body.len()
        );
    }
    let rotations = body
        .chunks_exact(ROTATION_LEN)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().expect("4 bytes"));
            Quat::from_xyzw(f(4), f(8), f(12), f(0))
        })
        .collect();
    Ok(PoseRecord {
        seq: u64_at(0),
        t_us: u64_at(8),
        flags: u32::from_le_bytes(header[16..20].try_into().expect("4 bytes")),
        root: Vec3::new(f32_at(20), f32_at(24), f32_at(28)),
        rotations,
    })
}
