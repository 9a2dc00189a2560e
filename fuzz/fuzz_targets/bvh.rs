//! BVH: the reader never panics or allocates past the input's size; a parsed clip writes back and
//! re-parses to the same hierarchy and frame count, its second write is byte-identical, and the
//! motion conversion (joint mapping, units, up axis) and the BVH character never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocapd::formats::bvh::Bvh;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(bvh) = Bvh::parse(&text) else {
        return;
    };
    assert_eq!(bvh.frames.len(), bvh.num_frames() * bvh.num_channels);
    let written = bvh.write();
    let again = Bvh::parse(&written).expect("our own output parses");
    assert_eq!(again.joints.len(), bvh.joints.len());
    assert_eq!(again.num_frames(), bvh.num_frames());
    assert_eq!(again.write(), written, "second write differs");
    let mut pose = Vec::new();
    if bvh.num_frames() > 0 {
        bvh.world_pose(bvh.num_frames() - 1, &mut pose);
    }
    let _ = mocapd::formats::character::Character::from_bvh(&bvh);
    if let Ok(m) = mocapd::retarget::motion::from_bvh(&bvh, "fuzz", mocapd::retarget::motion::Hinges::default()) {
        let mut out = [glam::Quat::IDENTITY; 55];
        for f in 0..m.frames().min(4) {
            m.local(f, &mut out);
        }
    }
});
