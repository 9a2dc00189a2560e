//! The pose payload and whole takes (raw bytes, poses, JSON) round-trip.

use super::*;
use crate::support::Rng;
use glam::{Quat, Vec3};
use mocapd::recording::{decode_pose, encode_pose, Take, POSE_HEADER_LEN};

#[test]
fn pose_payload_round_trips_and_rejects_bad_lengths() {
    let mut rng = Rng::new(7);
    let pose = random_pose(&mut rng, 42);
    let mut buf = Vec::new();
    encode_pose(
        pose.seq,
        pose.t_us,
        pose.flags,
        pose.root,
        &pose.rotations,
        &mut buf,
    );
    assert_eq!(buf.len(), POSE_HEADER_LEN + 16 * JOINTS);
    // w comes first on the wire.
    assert_eq!(
        &buf[POSE_HEADER_LEN..POSE_HEADER_LEN + 4],
        pose.rotations[0].w.to_le_bytes()
    );
    assert_eq!(decode_pose(&buf).unwrap(), pose);

    // Reuse: the buffer is cleared, not appended to, and not reallocated when big enough.
    let capacity = buf.capacity();
    encode_pose(1, 2, 1, Vec3::ZERO, &pose.rotations[..3], &mut buf);
    assert_eq!(buf.len(), POSE_HEADER_LEN + 16 * 3);
    assert_eq!(buf.capacity(), capacity);
    let small = decode_pose(&buf).unwrap();
    assert_eq!((small.seq, small.t_us, small.flags), (1, 2, 1));
    assert_eq!(small.rotations, &pose.rotations[..3]);

    for cut in 0..buf.len() {
        assert!(decode_pose(&buf[..cut]).is_err(), "cut at {cut}");
    }
    let mut longer = buf.clone();
    longer.push(0);
    assert!(decode_pose(&longer).is_err());
    let mut huge_n = buf.clone();
    huge_n[32..34].copy_from_slice(&u16::MAX.to_le_bytes());
    assert!(decode_pose(&huge_n).is_err());
    encode_pose(0, 0, 0, Vec3::ZERO, &[], &mut buf);
    assert_eq!(decode_pose(&buf).unwrap().rotations, Vec::<Quat>::new());
}

#[test]
fn take_round_trips_raw_bytes_poses_and_json() {
    let ops = fixture(1, 2000);
    let path = temp_path("round-trip");
    let summary = write_ops(&path, &ops, |_, _| {}).finish().unwrap();
    assert_eq!(summary.messages, ops.len() as u64);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
    assert!(summary.chunks >= 2, "{} chunks", summary.chunks);
    assert_eq!(summary.start_ns, T0);

    let take = Take::open(&path).unwrap();
    let want = expected(&ops, false);
    assert_eq!(want.solved.len(), 2000);
    assert!(want.devices.iter().all(|d| d.raw.len() >= 2000));
    assert_take(&take, &want);
    remove(&[&path]);
}
