//! glTF/GLB characters: `Character::from_gltf_bytes` never panics, hangs (node cycles) or
//! allocates past the input (accessor counts); a loaded character's joints are depth-first.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use mocapd::formats::character::Character;

fuzz_target!(|data: &[u8]| {
    // External buffers resolve next to a path that does not exist: only data URIs and GLB BIN load.
    let Ok(c) = Character::from_gltf_bytes(data, Path::new("/nonexistent/fuzz/character.glb"))
    else {
        return;
    };
    assert!(!c.joints.is_empty());
    for (i, j) in c.joints.iter().enumerate() {
        if let Some(p) = j.parent {
            assert!(p < i, "joint {i} before its parent {p}");
        }
    }
    let rot = c.bind_rotations();
    let mut out = Vec::new();
    c.forward(&rot, None, &mut out);
    assert_eq!(out.len(), c.joints.len());
    let _ = mocapd::retarget::bonemap::BoneMap::new(&c, None);
});
