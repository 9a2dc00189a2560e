//! Sinks: a VMC receiver that goes away and comes back.

use super::*;

// ---------------------------------------------------------------------------------------------
// Sinks: a VMC receiver that goes away and comes back.

#[test]
fn vmc_receiver_vanishes_and_comes_back() {
    use mocapd::sinks::{vmc, Sinks, SINK_QUEUE};
    use std::net::UdpSocket;
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("faults", "vmc");
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = receiver.local_addr().unwrap();
    let mut sinks = Sinks::new();
    sinks
        .spawn(
            vmc::VmcSender::new(vmc::VmcConfig::new(&addr.to_string(), 200.0).unwrap()).unwrap(),
            SINK_QUEUE,
        )
        .unwrap();
    let stats = sinks.stats();
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let n = 2000;
    let suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        s.samples[..n].to_vec(),
        emulator_cfg(1_000, true),
        clean(),
        false,
    );
    // The receiver: reads a while, closes its socket (the sender gets ICMP port unreachable), comes back.
    let st = stats[0].clone();
    let receiving = std::thread::spawn(move || {
        let mut buf = [0u8; 9000];
        receiver
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut before = 0;
        while before < 20 {
            receiver.recv(&mut buf).unwrap();
            before += 1;
        }
        drop(receiver);
        let deadline = Instant::now() + Duration::from_secs(20);
        while st.errors.load(Ordering::Relaxed) == 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        let errors_while_gone = st.errors.load(Ordering::Relaxed);
        let back = UdpSocket::bind(addr).unwrap();
        back.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut after = 0;
        while after < 20 {
            back.recv(&mut buf).unwrap();
            after += 1;
        }
        (before, errors_while_gone, after)
    });
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        solver: stored(&s.calibration),
        sink_stats: stats.clone(),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    let last = n as u64 - 1;
    let report = capture::capture(SerialTransport::from_tty(host), &opts, &done, &mut |p| {
        sinks.push(p);
        if p.seq == last {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let (before, errors, after) = receiving.join().unwrap();
    sinks.finish();
    let mut suit = suit;
    let wire = suit.wire();
    suit.unplug();
    let take = Take::open(&take_path).unwrap();
    check_take(
        "vmc vanishes",
        &take,
        &report,
        &[Conn {
            wire: &wire,
            skip: 0,
            offset: Some(0),
        }],
    );
    assert_eq!(report.samples, n as u64);
    assert!(
        errors > 0,
        "send errors counted while the receiver was gone"
    );
    assert_eq!((before, after), (20, 20));
    eprintln!(
        "vmc: {}; errors while gone {errors}; 20 datagrams before and after",
        stats[0].summary()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
