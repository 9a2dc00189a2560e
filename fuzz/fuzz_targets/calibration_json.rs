//! `--calibration` files: `offline::parse_calibration` of any bytes never panics; an accepted
//! calibration builds the performer skeleton from its proportions.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(stored) = mocapd::offline::parse_calibration(text) else {
        return;
    };
    if let Some(body) = &stored.body {
        let s = mocap_solve::humanoid::skeleton(&body.proportions);
        assert!(!s.is_empty());
    }
});
