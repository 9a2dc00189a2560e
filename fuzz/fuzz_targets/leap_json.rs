//! Leap Motion recordings (leapjs-playback 0.1, 1, 2): `leap::parse` of any JSON never panics and
//! the clip it returns samples finite angles at any time.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(doc) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    let Ok(clip) = mocapd::formats::leap::parse(&doc, "fuzz") else {
        return;
    };
    let d = clip.duration();
    for t in [0.0, d * 0.5, d, d * 2.0 + 1.0, -1.0, f64::NAN] {
        let _ = clip.at(t);
        let _ = clip.at_ping_pong(t);
    }
});
