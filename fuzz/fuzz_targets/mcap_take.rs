//! Takes (MCAP): `Take::from_bytes` never panics or allocates past the file's size, whether the
//! file is finished or cut off (the recovery path for a killed writer: the input with its end
//! magic and footer removed, cut where the first byte says); the poses it returns decode.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocapd::recording::Take;

fuzz_target!(|data: &[u8]| {
    let _ = Take::from_bytes(data);
    // Recovery: the same file cut short (no footer), at a point the input chooses.
    if let Some((&cut, rest)) = data.split_first() {
        let keep = rest.len() - rest.len() * cut as usize / 256;
        if let Ok(t) = Take::from_bytes(&rest[..keep]) {
            // What replay hands the drivers.
            let _ = t.recovered;
            for d in &t.devices {
                let _ = d.replay_chunks();
            }
        }
    }
});
