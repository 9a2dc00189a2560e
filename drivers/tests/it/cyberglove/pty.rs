//! CyberGlove emulator ↔ driver over a pty: 18/22 sensors, handshake, live drain, polling, fallbacks, the shadow variant, 16-bit.

use super::*;

#[derive(Debug, Default)]
struct Run {
    infos: Vec<GloveInfo>,
    /// (seq, values, skipped, full_scale)
    samples: Vec<(u64, Vec<u16>, u64, u16)>,
    raw: Vec<u8>,
    garbage: usize,
    stats: CyberStats,
    emu: EmulatorStats,
    format: Option<RecordFormat>,
}

/// Runs an emulator with `cfg` producing `n` records against a driver until the driver hands
/// out record `n - 1` (or 60 s pass). `wait_first`: records the emulator must have produced
/// before the driver opens (a glove left streaming).
fn run_pty(
    cfg: EmulatorConfig,
    n: u64,
    expect: GloveModel,
    live: bool,
    wait_first: u64,
    setup: impl FnOnce(CyberGloveDriver<SerialTransport>) -> CyberGloveDriver<SerialTransport>,
) -> Run {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let produced = Arc::new(AtomicU64::new(0));
    let counter = produced.clone();
    let full = if cfg.sixteen_bit { 4094 } else { 254 };
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        if k >= n {
            return false;
        }
        out.copy_from_slice(&values_for(k, out.len(), full));
        k += 1;
        counter.store(k, Ordering::Relaxed);
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::Builder::new()
        .name("cyberglove-emulator".into())
        .spawn(move || {
            let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
            let r = emu.run(&emu_stop);
            // Return the emulator so the pty slave stays open until joined.
            (r, emu)
        })
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while produced.load(Ordering::Relaxed) < wait_first && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }

    let mut drv = setup(CyberGloveDriver::new(
        SerialTransport::from_tty(master),
        expect,
        live,
    ));
    let mut run = Run::default();
    let mut done = false;
    while !done && Instant::now() < deadline {
        let r = drv.poll(Duration::from_millis(50), &mut |e| match e {
            GloveEvent::Raw { bytes, .. } => run.raw.extend_from_slice(bytes),
            GloveEvent::Info(i) => run.infos.push(i.clone()),
            GloveEvent::Sample {
                sample, skipped, ..
            } => {
                let v = sample.values().to_vec();
                done |= k_of(&v) == n - 1;
                run.samples
                    .push((sample.seq, v, skipped, sample.full_scale));
            }
            GloveEvent::Garbage(g) => run.garbage += g,
        });
        match r {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
    }
    stop.store(true, Ordering::Relaxed);
    let (r, emu) = emu.join().unwrap();
    run.emu = r.expect("emulator ran");
    drop(emu);
    run.stats = *drv.stats();
    run.format = Some(drv.format());
    assert!(
        done,
        "record {} never arrived: driver {:?}, emulator {:?}, {} samples",
        n - 1,
        run.stats,
        run.emu,
        run.samples.len()
    );
    run
}

/// A driver that waits long for the handshake answers, so a loaded machine cannot make an
/// answering glove look mute.
fn patient(d: CyberGloveDriver<SerialTransport>) -> CyberGloveDriver<SerialTransport> {
    d.handshake_timeout(Duration::from_secs(20))
}

/// Every sample carries the source's values for its record; the records are in order.
fn check_values(run: &Run, sensors: usize, full: u16, consecutive: bool) -> Vec<u64> {
    let ks: Vec<u64> = run.samples.iter().map(|s| k_of(&s.1)).collect();
    for (s, &k) in run.samples.iter().zip(&ks) {
        assert_eq!(s.1.len(), sensors);
        assert_eq!(s.1, values_for(k, sensors, full), "record {k}");
        assert_eq!(s.3, full);
    }
    for w in ks.windows(2) {
        if consecutive {
            assert_eq!(w[1], w[0] + 1, "records in order, none missing");
        } else {
            assert!(w[1] > w[0], "records in order");
        }
    }
    ks
}

#[test]
fn pty_stream_22_handshake_then_every_record_in_order() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        realtime: true,
        rate_hz: 200.0,
        // The handshake switches both off.
        status_byte: true,
        timestamp: true,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 300, GloveModel::CyberGlove22, false, 0, patient);
    let ks = check_values(&run, 22, 254, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.samples.len(), 300);
    assert_eq!(run.infos.len(), 1, "{:?}", run.infos);
    let info = &run.infos[0];
    assert_eq!(info.model, GloveModel::CyberGlove22);
    assert_eq!(info.version.as_deref(), Some("2.1"));
    assert_eq!(info.full_scale, 254);
    assert_eq!(run.stats.handshakes, 1);
    assert_eq!(run.stats.handshake_fallbacks, 0);
    assert_eq!(run.garbage, 0);
    assert_eq!(run.stats.rejected, 0);
    assert_eq!(run.format, Some(fmt(22, false, 0, false)));
    assert!(run.emu.sets >= 2, "U 0 and D 0: {:?}", run.emu);
    assert_eq!(run.emu.starts, 1);
    for (i, s) in run.samples.iter().enumerate() {
        assert_eq!((s.0, s.2), (i as u64, 0));
    }

    // The recording replays through a fresh driver to the same samples and info.
    let mut drv = CyberGloveDriver::new(
        ReplayTransport::from_bytes(&run.raw, 97),
        GloveModel::CyberGlove18,
        false,
    );
    let (mut infos, mut samples) = (Vec::new(), Vec::new());
    while drv
        .poll(Duration::ZERO, &mut |e| match e {
            GloveEvent::Info(i) => infos.push(i.clone()),
            GloveEvent::Sample { sample, .. } => samples.push(sample.values().to_vec()),
            _ => {}
        })
        .is_ok()
    {}
    assert_eq!(infos, run.infos);
    let live: Vec<Vec<u16>> = run.samples.iter().map(|s| s.1.clone()).collect();
    assert_eq!(samples, live);
    assert!(drv.into_transport().writes().starts_with(STOP));
}

#[test]
fn pty_stream_fast_every_record_in_order() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        realtime: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 3000, GloveModel::CyberGlove18, false, 0, patient);
    let ks = check_values(&run, 18, 254, true);
    assert_eq!((ks.first(), run.samples.len()), (Some(&0), 3000));
    assert_eq!(run.emu.dropped, 0);
    assert_eq!(run.stats.rejected, 0);
}

#[test]
fn pty_stream_18_live_drains_to_newest() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        realtime: true,
        rate_hz: 250.0,
        ..EmulatorConfig::default()
    };
    // The operator named the wrong model: the glove's `?S` answer wins.
    let run = run_pty(cfg, 400, GloveModel::CyberGlove22, true, 0, patient);
    let ks = check_values(&run, 18, 254, false);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove18);
    // seq counts every record; `skipped` the ones not handed out.
    for (s, &k) in run.samples.iter().zip(&ks) {
        assert_eq!(s.0, k);
    }
    let skipped: u64 = run.samples.iter().map(|s| s.2).sum();
    assert_eq!(run.samples.len() as u64 + skipped, 400);
    assert_eq!(run.stats.skipped, skipped);
    assert_eq!(run.stats.samples, 400);
    let mut prev = None;
    for s in &run.samples {
        if let Some(p) = prev {
            assert_eq!(s.0, p + 1 + s.2, "skipped counts the gap");
        }
        prev = Some(s.0);
    }
}

#[test]
fn pty_poll_mode_round_trip() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        realtime: true,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 60, GloveModel::CyberGlove22, false, 0, |d| {
        patient(d).polling(true)
    });
    let ks = check_values(&run, 22, 254, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.samples.len(), 60);
    assert_eq!(run.emu.starts, 0, "never streamed");
    assert!(run.emu.polls >= 60);
    assert!(run.stats.polls_sent >= 60);
    assert_eq!(run.stats.handshakes, 1);
}

#[test]
fn pty_raw_poll_query_and_set_round_trip() {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        status_byte: true,
        timestamp: true,
        version: [1, 2, 3, 0],
        ..EmulatorConfig::default()
    };
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        out.copy_from_slice(&values_for(k, out.len(), 254));
        k += 1;
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
        let r = emu.run(&emu_stop);
        (r, emu)
    });
    let mut host = SerialTransport::from_tty(master);
    let mut dec = CyberDecoder::new(fmt(18, true, 0, true));
    let mut items = Vec::new();
    let mut exchange = |host: &mut SerialTransport, cmd: &[u8], want: usize| {
        host.write(cmd).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        while got.len() < want && Instant::now() < deadline {
            let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
            dec.push(&buf[..n], &mut |i| match i {
                CyberItem::Record {
                    values,
                    status,
                    timestamp,
                } => got.push(rec(values, status, timestamp.map(|_| 0))),
                CyberItem::Reply { cmd, value } => got.push(Item::Reply(cmd, value.to_vec())),
                CyberItem::Error(e) => got.push(Item::Err(e)),
                CyberItem::Garbage(n) => panic!("{n} garbage bytes"),
            });
        }
        items.push(got);
    };
    exchange(&mut host, b"G", 1);
    exchange(&mut host, b"?S?U?D?V", 4);
    exchange(&mut host, b"T\x00\x09\x02\x00?T", 2);
    exchange(&mut host, b"G", 1);
    exchange(&mut host, b"U\x00?U", 2);
    stop.store(true, Ordering::Relaxed);
    let (r, _emu) = emu.join().unwrap();
    let stats = r.unwrap();
    assert_eq!(
        items[0],
        vec![rec(&values_for(0, 18, 254), Some(EMULATOR_STATUS), Some(0))]
    );
    assert_eq!(
        items[1],
        vec![
            Item::Reply(b'S', vec![18]),
            Item::Reply(b'U', vec![1]),
            Item::Reply(b'D', vec![1]),
            Item::Reply(b'V', vec![1, 2, 3]),
        ]
    );
    assert_eq!(
        items[2],
        vec![
            Item::Reply(b'T', vec![]),
            Item::Reply(b'T', vec![0, 9, 2, 0])
        ]
    );
    assert_eq!(
        items[3],
        vec![rec(&values_for(1, 18, 254), Some(EMULATOR_STATUS), Some(0))]
    );
    assert_eq!(
        items[4],
        vec![Item::Reply(b'U', vec![]), Item::Reply(b'U', vec![0])]
    );
    assert_eq!((stats.polls, stats.queries, stats.sets), (2, 6, 2));
}

#[test]
fn pty_mute_glove_falls_back_to_configured_model() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove18,
        rate_hz: 200.0,
        answer_queries: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 150, GloveModel::CyberGlove18, true, 0, |d| d);
    check_values(&run, 18, 254, false);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.handshakes, 0);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove18);
    assert_eq!(run.infos[0].version, None);
    assert!(run.emu.ignored >= 1);
}

#[test]
fn pty_streaming_mute_glove_is_identified_from_its_records() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 200.0,
        answer_queries: false,
        streaming: true,
        ..EmulatorConfig::default()
    };
    // Configured as an 18-sensor glove, the stream says 22.
    let run = run_pty(cfg, 400, GloveModel::CyberGlove18, true, 5, |d| d);
    check_values(&run, 22, 254, false);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.identified_from_records, 1);
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].model, GloveModel::CyberGlove22);
    // Streaming at power-up, then the driver's S (and more, should a loaded machine stall it).
    assert!(run.emu.starts >= 2, "{:?}", run.emu);
}

#[test]
fn pty_shadow_variant_is_redetected_after_fallback() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 250.0,
        status_byte: true,
        extra: 2,
        answer_queries: false,
        ..EmulatorConfig::default()
    };
    let run = run_pty(cfg, 300, GloveModel::CyberGlove22, false, 0, |d| d);
    check_values(&run, 22, 254, true);
    assert_eq!(run.stats.handshake_fallbacks, 1);
    assert_eq!(run.stats.format_changes, 1);
    assert_eq!(run.format, Some(fmt(22, true, 2, false)));
    assert_eq!(run.format.unwrap().record_len(), 27);
    assert!(run.garbage > 0);
}

#[test]
fn pty_sixteen_bit_stream() {
    let cfg = EmulatorConfig {
        model: GloveModel::CyberGlove22,
        rate_hz: 200.0,
        ..EmulatorConfig::default()
    };
    // `values_for` with the 16-bit full scale: the source is told through `sixteen_bit` only
    // for the run helper, so build it by hand here.
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let n = 200u64;
    let mut k = 0u64;
    let source = move |out: &mut [u16]| {
        if k >= n {
            return false;
        }
        out.copy_from_slice(&values_for(k, out.len(), 4094));
        k += 1;
        true
    };
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
        let r = emu.run(&emu_stop);
        (r, emu)
    });
    let mut drv = CyberGloveDriver::new(
        SerialTransport::from_tty(master),
        GloveModel::CyberGlove22,
        false,
    )
    .handshake_timeout(Duration::from_secs(20))
    .sixteen_bit(true);
    let mut run = Run::default();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut done = false;
    while !done && Instant::now() < deadline {
        drv.poll(Duration::from_millis(50), &mut |e| match e {
            GloveEvent::Info(i) => run.infos.push(i.clone()),
            GloveEvent::Sample {
                sample, skipped, ..
            } => {
                let v = sample.values().to_vec();
                done |= k_of(&v) == n - 1;
                run.samples
                    .push((sample.seq, v, skipped, sample.full_scale));
            }
            GloveEvent::Garbage(g) => run.garbage += g,
            GloveEvent::Raw { .. } => {}
        })
        .unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    let (r, _emu) = emu.join().unwrap();
    r.unwrap();
    assert!(done, "{:?}", drv.stats());
    let ks = check_values(&run, 22, 4094, true);
    assert_eq!(ks.first(), Some(&0));
    assert_eq!(run.infos.len(), 1);
    assert_eq!(run.infos[0].full_scale, 4094);
    assert!(drv.format().sixteen_bit);
    assert_eq!(run.garbage, 0);
    assert!(run.samples.iter().any(|s| s.1.iter().any(|&v| v > 254)));
}
