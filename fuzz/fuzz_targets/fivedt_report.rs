//! 5DT Ultra reports: `decode_report` for both models and `serial_of` never panic; a decoded
//! report leaves values within full scale and zeros beyond the sensor count.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocap_drivers::fivedt::{decode_report, serial_of, REPORT_LEN};
use mocap_drivers::glove::{GloveModel, GloveSample, MAX_SENSORS};

fuzz_target!(|data: &[u8]| {
    let _ = serial_of(data);
    // Every 64-byte window (and the whole input, usually of the wrong length).
    let mut windows: Vec<&[u8]> = data.chunks(REPORT_LEN).collect();
    windows.push(data);
    for w in windows {
        for model in [
            GloveModel::FiveDt14,
            GloveModel::FiveDt5,
            GloveModel::CyberGlove22,
            GloveModel::OpenGloves,
        ] {
            let mut s = GloveSample::new(GloveModel::FiveDt14, 4095);
            s.values = [0xFFFF; MAX_SENSORS];
            let before = s;
            match decode_report(w, model, &mut s) {
                Ok(()) => {
                    assert_eq!(s.model, model);
                    let n = s.n as usize;
                    assert!(n <= MAX_SENSORS);
                    assert!(s.values[..n].iter().all(|&v| v <= s.full_scale));
                    assert!(s.values[n..].iter().all(|&v| v == 0));
                }
                Err(_) => assert_eq!(s, before, "out changed on error"),
            }
        }
    }
});
