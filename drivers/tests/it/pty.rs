//! Emulator ↔ driver over a pseudo-terminal pair through the real serial backend: handshake, samples in order with the source's values, PING → ClockOffset.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mocap_drivers::exo1::*;
use mocap_drivers::{SerialTransport, TransportError};
use serialport::TTYPort;

/// The words the test source produces for sample `k`.
fn words_for(k: u64, n: usize) -> [u16; MAX_CHANNELS] {
    let mut w = [0u16; MAX_CHANNELS];
    for (i, x) in w[..n].iter_mut().enumerate() {
        *x = ((k * 37 + i as u64 * 11) & 0x3fff) as u16
            | if (k + i as u64) % 97 == 0 {
                WORD_MAG
            } else {
                0
            };
    }
    w
}

fn run_pair(realtime: bool, t0_us: u32, n_samples: u64) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let layout = default_layout();
    let n = layout.channels.len();
    let mut k = 0u64;
    let source = move |s: &mut Sample| {
        if k >= n_samples {
            return false;
        }
        s.n = n as u8;
        s.words = words_for(k, n);
        s.quat = Some([16384, 0, 0, k as i16]);
        s.feet = Some((k % 16) as u8);
        k += 1;
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let cfg = EmulatorConfig {
        descriptor: layout.clone(),
        realtime,
        boot_log: true,
        t0_us,
        status_every_s: 0.5,
    };
    let emu_stop = stop.clone();
    let emu = std::thread::Builder::new()
        .name("exo1-emulator".into())
        .spawn(move || {
            let mut emu = SuitEmulator::new(SerialTransport::from_tty(slave), source, cfg);
            let r = emu.run(&emu_stop);
            // Return the emulator so the pty slave stays open until joined.
            (r, emu)
        })
        .unwrap();

    let cfg = DriverConfig {
        rate_hz: Some(500),
        ..DriverConfig::default()
    };
    let mut drv = ExoDriver::new(SerialTransport::from_tty(master), cfg);
    let mut got: Vec<(u64, u64, Sample)> = Vec::new();
    let mut descriptors = Vec::new();
    let (mut streaming, mut offsets, mut logs, mut statuses) = (0, Vec::new(), Vec::new(), 0);
    let deadline = Instant::now() + Duration::from_secs(120);
    while (got.len() < n_samples as usize || offsets.is_empty()) && Instant::now() < deadline {
        let r = drv.poll(Duration::from_millis(50), &mut |e| match e {
            DriverEvent::Descriptor(d) => descriptors.push(d.clone()),
            DriverEvent::Streaming => streaming += 1,
            DriverEvent::Sample {
                sample,
                seq,
                t_us,
                lost,
            } => {
                assert_eq!(lost, 0);
                got.push((seq, t_us, *sample))
            }
            DriverEvent::ClockOffset { offset_us, rtt_us } => offsets.push((offset_us, rtt_us)),
            DriverEvent::Log(l) => logs.push(l.to_owned()),
            DriverEvent::Status(_) => statuses += 1,
            DriverEvent::DecodeError(e) => panic!("decode error {e:?}"),
            _ => {}
        });
        match r {
            Ok(()) => {}
            Err(DriverError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
    }
    stop.store(true, Ordering::Relaxed);
    let (r, emu) = emu.join().unwrap();
    let stats = r.expect("emulator ran");
    drop(emu);

    assert_eq!(descriptors, vec![layout.clone()]);
    assert_eq!(streaming, 1);
    assert_eq!(logs, vec!["boot ok".to_owned()]);
    assert!(!offsets.is_empty(), "PING answered with PONG");
    assert_eq!(
        got.len(),
        n_samples as usize,
        "emulator {stats:?}, driver {:?}",
        drv.stats()
    );
    let first_t = got[0].1;
    for (k, (seq, t_us, s)) in got.iter().enumerate() {
        let k = k as u64;
        assert_eq!(*seq, k);
        assert_eq!(u64::from(s.seq), k);
        assert_eq!(s.words, words_for(k, s.n as usize));
        assert_eq!(s.quat, Some([16384, 0, 0, k as i16]));
        assert_eq!(s.feet, Some((k % 16) as u8));
        // 500 Hz: 2 ms per sample on the (unwrapped) suit clock.
        assert_eq!(*t_us, first_t + k * 2_000);
    }
    assert_eq!(stats.samples, n_samples);
    assert!(stats.hellos >= 1 && stats.starts >= 1 && stats.pings >= 1);
    assert_eq!(drv.stats().decode.errors, 0);
    assert!(drv.stats().mag_words > 0);
    if realtime {
        assert!(statuses >= 1);
    }
}

#[test]
fn emulator_and_driver_over_pty_realtime() {
    run_pair(true, 1_000, 600);
}

#[test]
fn emulator_and_driver_over_pty_fast_with_clock_wrap() {
    // The suit clock starts 0.3 s before wrapping.
    run_pair(false, u32::MAX - 300_000, 2_000);
}
