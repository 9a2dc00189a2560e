//! `ExoDriver` over a `ReplayTransport` of the input (chunked by the first byte): the handshake
//! state machine, seq/clock unwrapping and reboot detection never panic, and the driver hands
//! out every byte it read, exactly as read.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use mocap_drivers::exo1::{DriverConfig, DriverError, DriverEvent, ExoDriver};
use mocap_drivers::{ReplayChunk, ReplayTransport, TransportError};
use mocapd_fuzz::{chunking, chunks};

fuzz_target!(|data: &[u8]| {
    let (sizes, payload) = chunking(data, 2048);
    let replay: Vec<ReplayChunk> = chunks(&sizes, payload)
        .enumerate()
        .map(|(i, c)| ReplayChunk {
            rx_time_ns: 1_000_000 * i as u64,
            data: c.to_vec(),
        })
        .collect();
    let n_chunks = replay.len();
    let mut drv = ExoDriver::new(ReplayTransport::new(replay), DriverConfig::default());
    let mut raw = Vec::new();
    let mut polls = 0usize;
    loop {
        polls += 1;
        assert!(
            polls <= 4 * n_chunks + 100,
            "driver does not finish the replay"
        );
        let r = drv.poll(Duration::ZERO, &mut |e| {
            if let DriverEvent::Raw { bytes, .. } = e {
                raw.extend_from_slice(bytes)
            }
        });
        match r {
            Err(DriverError::Transport(TransportError::Disconnected)) => break,
            Ok(()) | Err(_) => {}
        }
    }
    assert_eq!(raw, payload, "raw bytes differ from what was read");
});
