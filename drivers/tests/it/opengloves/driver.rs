//! OpenGloves driver and emulator: replays, live drain-to-newest, firmware-safe commands, the emulator's firmware behaviour, and emulator ↔ driver over a pty with force-feedback lock-step.

use super::garbage::random_line;
use super::*;

/// What a driver handed out.
#[derive(Default)]
struct Seen {
    raw: Vec<u8>,
    samples: Vec<(GloveSample, u64, u64)>,
    garbage: Vec<usize>,
    infos: Vec<GloveInfo>,
}

impl Seen {
    fn record(&mut self, e: GloveEvent<'_>) {
        match e {
            GloveEvent::Raw { bytes, .. } => self.raw.extend_from_slice(bytes),
            GloveEvent::Sample {
                sample,
                rx_time_ns,
                skipped,
            } => self.samples.push((*sample, rx_time_ns, skipped)),
            GloveEvent::Garbage(n) => self.garbage.push(n),
            GloveEvent::Info(i) => self.infos.push(i.clone()),
        }
    }
}

/// Polls until the replay runs out.
fn drain<T: Transport>(drv: &mut OpenGlovesDriver<T>, timeout: Duration) -> Seen {
    let mut seen = Seen::default();
    loop {
        match drv.poll(timeout, &mut |e| seen.record(e)) {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => return seen,
            Err(e) => panic!("{e:?}"),
        }
    }
}

#[test]
fn replay_driver_hands_out_every_line_and_replies_to_each() {
    let mut bytes = data("keys.bin");
    bytes.extend(data("errors.bin"));
    bytes.extend(data("esp32-4095.bin"));
    bytes.extend(data("info.bin"));
    let mut drv = OpenGlovesDriver::new(ReplayTransport::from_bytes(&bytes, 5), 4095, false);
    assert_eq!(drv.model(), GloveModel::OpenGloves);
    assert_eq!(drv.info().unwrap().hand, None);
    assert_eq!(drv.info().unwrap().full_scale, 4095);
    let seen = drain(&mut drv, Duration::ZERO);
    assert_eq!(seen.raw, bytes);
    let samples: Vec<GloveSample> = seen.samples.iter().map(|s| s.0).collect();
    assert_eq!(samples.len(), 8);
    for (k, s) in samples.iter().enumerate() {
        assert_eq!(s.seq, k as u64);
        assert_eq!(
            (s.model, s.n, s.full_scale),
            (GloveModel::OpenGloves, 10, 4095)
        );
        assert_eq!(s.device_t_us, None);
    }
    assert!(seen.samples.iter().all(|s| s.2 == 0));
    assert_eq!(samples[0].values(), [100, 200, 300, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(samples[0].present, 0b111);
    assert_eq!(samples[1].values(), [1, 2, 3, 4, 5, 2047, 100, 0, 4095, 1]);
    assert_eq!(samples[1].present, 0x3ff);
    // Per-joint curls only: a sample with nothing of GloveSample's channels present.
    assert_eq!(samples[2].present, 0);
    assert_eq!(
        samples[7].values(),
        [4095, 4095, 0, 2047, 1, 2047, 2047, 2047, 2047, 2047]
    );
    assert_eq!(samples[7].present, 0x3ff);
    assert_eq!(seen.garbage.len(), 16);
    assert_eq!(seen.garbage.iter().sum::<usize>(), data("errors.bin").len());
    let hands: Vec<Option<Hand>> = seen.infos.iter().map(|i| i.hand).collect();
    assert_eq!(hands, [Some(Hand::Right), Some(Hand::Left), None]);
    assert_eq!(seen.infos[0].version.as_deref(), Some("5"));
    assert_eq!(seen.infos[2].version.as_deref(), Some("7"));
    assert_eq!(drv.info(), seen.infos.last());
    let lines = 7 + 16 + 1 + 3;
    let stats = *drv.stats();
    assert_eq!(
        (stats.replies, stats.samples, stats.handed_out),
        (lines, 8, 8)
    );
    assert_eq!((stats.infos, stats.lines.errors, stats.kicks), (3, 16, 0));
    assert_eq!(drv.into_transport().writes(), vec![b'\n'; lines as usize]);
}

#[test]
fn live_driver_hands_out_the_newest_line_and_still_replies_to_every_line() {
    let mut rng = Lcg(3);
    let mut chunks = Vec::new();
    let mut expected = Vec::new();
    for c in 0..10u64 {
        let mut data = Vec::new();
        for _ in 0..25 {
            expected.push(random_line(&mut rng, 4095, &mut data));
        }
        chunks.push(ReplayChunk {
            rx_time_ns: 1_000_000_000 + c * 30_000_000,
            data,
        });
    }
    let transport = ReplayTransport::new(chunks).realtime();
    let mut drv = OpenGlovesDriver::new(transport, 4095, true);
    assert!(drv.is_live());
    let mut seen = Seen::default();
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        match drv.poll(Duration::from_millis(500), &mut |e| seen.record(e)) {
            Ok(()) => {}
            // The last poll drains into the end of the replay, after handing out its sample.
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
        if seen.samples.len() == 1 && !drv.has_queued() && drv.stats().commands == 0 {
            drv.queue(HostCommand::ForceFeedback([1, 2, 3, 4, 5]));
        }
    }
    assert_eq!(seen.samples.len(), 10);
    for (c, (s, rx, skipped)) in seen.samples.iter().enumerate() {
        let newest = 25 * c as u64 + 24;
        assert_eq!((s.seq, *skipped), (newest, 24));
        assert_eq!(*rx, 1_000_000_000 + c as u64 * 30_000_000);
        let f = &expected[newest as usize];
        let want: Vec<u16> = f.curl.iter().chain(&f.splay).map(|v| v.unwrap()).collect();
        assert_eq!(s.values(), want);
    }
    let stats = *drv.stats();
    assert_eq!(
        (stats.samples, stats.handed_out, stats.skipped),
        (250, 10, 240)
    );
    assert_eq!(stats.replies, 250);
    let writes = drv.into_transport().writes().to_vec();
    let mut want = vec![b'\n'; 25];
    want.extend_from_slice(b"A1B2C3D4E5\n");
    want.extend(vec![b'\n'; 224]);
    assert_eq!(writes, want);
}

#[test]
fn queued_commands_go_out_in_firmware_safe_lines() {
    let line = b"A1B2C3D4E5F0G0P0\n".to_vec();
    let chunks = (0..6)
        .map(|_| ReplayChunk {
            rx_time_ns: 0,
            data: line.clone(),
        })
        .collect();
    let mut drv = OpenGlovesDriver::new(ReplayTransport::new(chunks), 0, false);
    assert_eq!(drv.full_scale(), DEFAULT_FULL_SCALE);
    let poll = |drv: &mut OpenGlovesDriver<ReplayTransport>| {
        drv.poll(Duration::ZERO, &mut |_| {}).unwrap();
    };
    // Nothing received yet: the queue is kicked out at once, `(ZA)` alone (the firmware would
    // read `A)` in `(ZA)Z` as a thumb limit of 0); `Z` follows with the first reply.
    drv.queue(HostCommand::StopStreaming);
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    poll(&mut drv); // kick, line 1
    poll(&mut drv); // line 2
                    // Behind force feedback, everything fits in one line.
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    drv.queue(HostCommand::ForceFeedback([9, 9, 9, 9, 9]));
    drv.queue(HostCommand::ForceFeedback([1, 2, 3, 4, 5]));
    poll(&mut drv); // line 3
                    // Behind a haptic, `(ZA)` waits for the next line.
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::Haptic {
        freq: 1.0,
        duration: 2.0,
        amplitude: 0.5,
    });
    poll(&mut drv); // line 4
    poll(&mut drv); // line 5
    drv.queue(HostCommand::StopStreaming);
    drv.queue(HostCommand::InfoRequest);
    poll(&mut drv); // line 6
    assert!(!drv.has_queued());
    let stats = *drv.stats();
    assert_eq!((stats.kicks, stats.replies), (1, 6));
    let writes = drv.into_transport().writes().to_vec();
    let want: &[u8] = b"(ZA)\nZ\n\nA1B2C3D4E5(ZA)Z\nF1.00G2.00H0.50\n(ZA)\n(ZZ)Z\n";
    assert_eq!(
        String::from_utf8_lossy(&writes),
        String::from_utf8_lossy(want)
    );
    assert_eq!(stats.commands, 9);
}

/// The emulator's source for line `k`: distinct values in range, splay and buttons too.
fn emu_values(k: u64, max: u16) -> EmuFrame {
    let m = u64::from(max) + 1;
    EmuFrame {
        curl: std::array::from_fn(|i| ((k * 37 + i as u64 * 811) % m) as u16),
        splay: std::array::from_fn(|i| ((k * 13 + i as u64 * 97 + 5) % m) as u16),
        joy: [(k % m) as u16, ((k * 3) % m) as u16],
        trigger: None,
        buttons: (k % 256) as u16,
    }
}

fn emu_source(n: u64, max: u16) -> impl FnMut(&mut EmuFrame) -> bool + Send {
    let mut k = 0;
    move |f: &mut EmuFrame| {
        if k >= n {
            return false;
        }
        *f = emu_values(k, max);
        k += 1;
        true
    }
}

#[test]
fn emulator_decodes_replies_like_the_firmware() {
    // 152 bytes: readBytesUntil hands out 100, then the rest.
    let long = [b"A1".as_slice(), &[b'Q'; 147], b"B9\n"].concat();
    let replies: [&[u8]; 10] = [
        b"A100B200C300D400E500\n",
        b"\n",
        b"F10.00G0.50H1.00\n",
        b"(ZA)\n",
        b"Z\n",
        b"ZSaveTravel\n",
        // What the driver never sends: the firmware reads `A)` as a thumb limit of 0.
        b"(ZA)Z\n",
        // A negative limit is ignored.
        b"A-5B7\n",
        &long,
        b"",
    ];
    let chunks = replies
        .iter()
        .map(|r| ReplayChunk {
            rx_time_ns: 0,
            data: r.to_vec(),
        })
        .collect();
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let mut emu = GloveEmulator::new(ReplayTransport::new(chunks), emu_source(10, 4095), cfg);
    let stats = emu.run(&AtomicBool::new(false)).unwrap();
    assert_eq!(stats.lines, 10);
    assert_eq!(stats.replies, 10, "{stats:?}");
    assert_eq!(stats.reply_timeouts, 0);
    assert_eq!(
        stats.force_feedback,
        [Some(1), Some(9), Some(300), Some(400), Some(500)]
    );
    assert_eq!(stats.force_feedback_lines, 5);
    assert_eq!(stats.special_commands, 1);
    assert_eq!(stats.last_special, Some(SpecialCommand::SaveTravel));
    assert_eq!((stats.starts, stats.info_requests), (0, 0));
    let writes = emu.into_transport().writes().to_vec();
    let frames: Vec<Frame> = parse_all(&writes, 4095)
        .into_iter()
        .map(Result::unwrap)
        .collect();
    assert_eq!(frames.len(), 10);
    for (k, f) in frames.iter().enumerate() {
        let v = emu_values(k as u64, 4095);
        assert_eq!(f.curl, some5(v.curl));
        assert_eq!(f.splay, [None; 5]);
        assert_eq!(f.joy, v.joy.map(Some));
        assert_eq!(f.buttons, v.buttons);
        assert_eq!(f.trigger, Some(EmuFrame::firmware_trigger(v.curl[1], 4095)));
    }
}

#[test]
fn emulator_without_force_feedback_never_reads_replies() {
    let mut chunks = vec![ReplayChunk {
        rx_time_ns: 0,
        data: b"A1B2C3D4E5\n".to_vec(),
    }];
    // Empty reads keep the replay alive until the source ends.
    chunks.extend((0..5).map(|_| ReplayChunk {
        rx_time_ns: 0,
        data: Vec::new(),
    }));
    let cfg = EmulatorConfig {
        realtime: false,
        send_splay: true,
        ..EmulatorConfig::default()
    };
    let mut emu = GloveEmulator::new(ReplayTransport::new(chunks), emu_source(3, 4095), cfg);
    let stats = emu.run(&AtomicBool::new(false)).unwrap();
    assert_eq!(
        (stats.lines, stats.replies, stats.ignored_bytes),
        (3, 0, 11)
    );
    assert_eq!(stats.force_feedback, [None; 5]);
    let writes = emu.into_transport().writes().to_vec();
    let frames = parse_all(&writes, 4095);
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[2].unwrap().splay, some5(emu_values(2, 4095).splay));
}

type EmuThread = JoinHandle<(Result<EmulatorStats, TransportError>, SerialTransport)>;

/// Starts an emulator of `n` lines on the slave end of a pty pair; returns it, the master end
/// and the stop flag.
fn spawn_emulator(cfg: EmulatorConfig, n: u64) -> (EmuThread, TTYPort, Arc<AtomicBool>) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let stop = Arc::new(AtomicBool::new(false));
    let emu_stop = stop.clone();
    let source = emu_source(n, cfg.full_scale);
    let handle = std::thread::Builder::new()
        .name("opengloves-emulator".into())
        .spawn(move || {
            let mut emu = GloveEmulator::new(SerialTransport::from_tty(slave), source, cfg);
            let r = emu.run(&emu_stop);
            // Hand the slave back so the pty stays open until joined.
            (r, emu.into_transport())
        })
        .unwrap();
    (handle, master, stop)
}

fn join(emu: EmuThread, stop: &AtomicBool) -> EmulatorStats {
    stop.store(true, Ordering::Relaxed);
    let (r, _slave) = emu.join().expect("emulator thread");
    r.expect("emulator ran")
}

/// Polls `drv` until the emulator is done and `done(seen)` holds, or 60 s pass.
fn run_driver<T: Transport>(
    drv: &mut OpenGlovesDriver<T>,
    emu: &EmuThread,
    mut done: impl FnMut(&Seen) -> bool,
    mut each: impl FnMut(&mut OpenGlovesDriver<T>, &Seen),
) -> Seen {
    let mut seen = Seen::default();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !(emu.is_finished() && done(&seen)) && Instant::now() < deadline {
        match drv.poll(Duration::from_millis(20), &mut |e| seen.record(e)) {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => break,
            Err(e) => panic!("{e:?}"),
        }
        each(drv, &seen);
    }
    seen
}

fn assert_values(s: &GloveSample, with_splay: bool) {
    let v = emu_values(s.seq, s.full_scale);
    assert_eq!(s.values()[..5], v.curl, "seq {}", s.seq);
    if with_splay {
        assert_eq!(s.values()[5..], v.splay, "seq {}", s.seq);
        assert_eq!(s.present, 0x3ff);
    } else {
        assert_eq!(s.present, 0x1f);
    }
}

#[test]
fn lock_step_over_pty_keeps_the_emulator_streaming() {
    const N: u64 = 400;
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        send_splay: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), 4095, false);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.len() as u64 >= N,
        |drv, seen| {
            if seen.samples.len() >= 100 && drv.stats().commands == 0 && !drv.has_queued() {
                drv.queue(HostCommand::ForceFeedback([100, 200, 300, 400, 500]));
            }
        },
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty(), "{:?}", seen.garbage);
    assert_eq!(seen.samples.len() as u64, N, "emulator {stats:?}");
    for (k, (s, _, skipped)) in seen.samples.iter().enumerate() {
        assert_eq!((s.seq, *skipped), (k as u64, 0));
        assert_values(s, true);
    }
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, 0, "{stats:?}");
    assert_eq!(stats.replies, N);
    assert_eq!(
        stats.force_feedback,
        [Some(100), Some(200), Some(300), Some(400), Some(500)]
    );
    assert_eq!(stats.force_feedback_lines, 1);
    assert_eq!(drv.stats().replies, N);
    assert_eq!(drv.stats().commands, 1);
}

#[test]
fn live_driver_over_pty_in_real_time() {
    const N: u64 = 300;
    let cfg = EmulatorConfig {
        full_scale: ANALOG_MAX_AVR,
        rate_hz: 250.0,
        realtime: true,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), ANALOG_MAX_AVR, true);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.iter().map(|s| 1 + s.2).sum::<u64>() >= N,
        |_, _| {},
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty());
    let mut last = None;
    for (s, _, _) in &seen.samples {
        assert!(last < Some(s.seq), "in order");
        last = Some(s.seq);
        assert_eq!(s.full_scale, 1023);
        assert_values(s, false);
    }
    let handed = seen.samples.len() as u64;
    let skipped: u64 = seen.samples.iter().map(|s| s.2).sum();
    assert_eq!(handed + skipped, N, "emulator {stats:?}");
    assert_eq!(last, Some(N - 1));
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, 0, "{stats:?}");
    assert_eq!(drv.stats().replies, N);
}

#[test]
fn silent_host_throttles_a_force_feedback_glove() {
    const N: u64 = 3;
    let cfg = EmulatorConfig {
        realtime: false,
        force_feedback: true,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut host = SerialTransport::from_tty(master);
    let mut rx = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !emu.is_finished() && Instant::now() < deadline {
        let mut buf = [0u8; 256];
        let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
        rx.extend_from_slice(&buf[..n]);
    }
    let stats = join(emu, &stop);
    // Every line waited the full Stream timeout for a reply that never came.
    assert_eq!(stats.lines, N);
    assert_eq!(stats.reply_timeouts, N, "{stats:?}");
    assert_eq!(stats.replies, 0);
    assert_eq!(parse_all(&rx, 4095).len() as u64, N);
}

#[test]
fn silent_host_does_not_slow_a_glove_without_force_feedback() {
    const N: u64 = 50;
    let cfg = EmulatorConfig {
        realtime: false,
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut host = SerialTransport::from_tty(master);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut rx = Vec::new();
    while !emu.is_finished() && Instant::now() < deadline {
        let mut buf = [0u8; 4096];
        let n = host.read(&mut buf, Duration::from_millis(50)).unwrap();
        rx.extend_from_slice(&buf[..n]);
    }
    let stats = join(emu, &stop);
    assert_eq!((stats.lines, stats.reply_timeouts), (N, 0));
    // Drain what is still in the pty.
    let mut buf = [0u8; 4096];
    while let Ok(n @ 1..) = host.read(&mut buf, Duration::from_millis(100)) {
        rx.extend_from_slice(&buf[..n]);
    }
    assert_eq!(parse_all(&rx, 4095).len() as u64, N);
}

#[test]
fn protocol_firmware_waits_for_start_and_answers_info_over_pty() {
    const N: u64 = 200;
    let cfg = EmulatorConfig {
        rate_hz: 200.0,
        realtime: true,
        protocol_commands: true,
        info: Info {
            version: Some(3),
            device_type: Some(0),
            hand: Some(0),
        },
        ..EmulatorConfig::default()
    };
    let (emu, master, stop) = spawn_emulator(cfg, N);
    let mut drv = OpenGlovesDriver::new(SerialTransport::from_tty(master), 4095, false);
    drv.queue(HostCommand::StartStreaming);
    drv.queue(HostCommand::InfoRequest);
    let seen = run_driver(
        &mut drv,
        &emu,
        |seen| seen.samples.len() as u64 >= N,
        |_, _| {},
    );
    let stats = join(emu, &stop);
    assert!(seen.garbage.is_empty());
    assert_eq!(seen.samples.len() as u64, N, "emulator {stats:?}");
    for (s, _, _) in &seen.samples {
        assert_values(s, false);
    }
    assert_eq!(seen.infos.len(), 1);
    assert_eq!(seen.infos[0].hand, Some(Hand::Left));
    assert_eq!(seen.infos[0].version.as_deref(), Some("3"));
    assert_eq!(drv.info().unwrap().hand, Some(Hand::Left));
    assert_eq!((stats.starts, stats.info_requests, stats.stops), (1, 1, 0));
    assert_eq!(drv.stats().kicks, 1);
    assert_eq!(drv.stats().infos, 1);
}
