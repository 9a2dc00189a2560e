//! Regressions found by the fuzzers (`fuzz/`), run through the library.

use std::path::Path;

/// gltf_character: a mesh primitive whose POSITION names a missing accessor panicked in
/// gltf-json 1.4.1's validation hook (`mesh.rs:151`, index out of bounds).
pub(super) const MESH_BAD_POSITION: &str = r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":1}}]}]}"#;

#[test]
fn fuzz_gltf_mesh_position_out_of_range() {
    let e = mocapd::formats::character::Character::from_gltf_bytes(
        MESH_BAD_POSITION.as_bytes(),
        Path::new("x.gltf"),
    )
    .unwrap_err();
    assert!(
        format!("{e:#}").contains("accessor 1 does not exist"),
        "{e:#}"
    );
}

/// leap_json: `HandClip::at` underflowed an index (`i - 1` with `i == 0`) for a time that is not
/// after the start without being `<= 0` (NaN); frames out of time order are sorted.
#[test]
fn fuzz_leap_clip_at_nan_time() {
    let frame = |ts: f64| {
        let p = |x: f64| serde_json::json!([x, 0.0, 0.0]);
        let finger = |ty: usize| {
            serde_json::json!({"handId": 1, "type": ty, "carpPosition": p(0.0), "mcpPosition": p(10.0),
                "pipPosition": p(20.0), "dipPosition": p(30.0), "tipPosition": p(40.0)})
        };
        serde_json::json!({"timestamp": ts,
            "hands": [{"id": 1, "type": "right", "palmNormal": [0.0, -1.0, 0.0], "direction": [0.0, 0.0, -1.0],
                "palmPosition": [0.0, 200.0, 0.0]}],
            "pointables": (0..5).map(finger).collect::<Vec<_>>()})
    };
    let doc = serde_json::json!({"metadata": {"formatVersion": 1}, "frames": [frame(2e6), frame(0.0), frame(1e6)]});
    let clip = mocapd::formats::leap::parse(&doc, "nan").expect("a clip");
    assert_eq!(clip.duration(), 2.0);
    for t in [f64::NAN, -1.0, 0.0, 0.5, 1.5, 2.0, 9.0, f64::INFINITY] {
        let _ = clip.at(t);
        let _ = clip.at_ping_pong(t);
    }
}
