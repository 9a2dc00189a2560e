//! Link faults: one suit over a pty pair, the daemon on the master end: a stream opened mid-frame, bit errors and
//! dropped bytes, sequence gaps, a clock wrap, MAG/STALE words, LOG/STATUS between samples, damaged or lost
//! descriptors.

use super::*;
use crate::support::Rng;

// ---------------------------------------------------------------------------------------------
// Link faults: one suit over a pty pair, the daemon on the master end.

struct LinkRun {
    take: Take,
    report: CaptureReport,
    wire: Wire,
    skip: usize,
    emulator: EmulatorStats,
}

/// Plays `samples[..n]` through `plan` into a live capture with the clean calibration stored; with `mid_stream` the
/// suit is already streaming (started by an earlier host) and the daemon opens the port in the middle of a frame.
fn run_link(test: &str, n: usize, t0_us: u32, plan: Plan, mid_stream: bool) -> LinkRun {
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("faults", test);
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let mut host = SerialTransport::from_tty(host);
    let mut suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        s.samples[..n].to_vec(),
        emulator_cfg(t0_us, !mid_stream),
        plan,
        false,
    );
    let mut skip = 0;
    if mid_stream {
        // An earlier host started the stream and went away; whatever it read is gone. Stop inside a frame.
        host.write(&frame_of(&Message::Start { rate_hz: RATE }))
            .unwrap();
        let mut buf = [0u8; 37];
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let inside = {
                let w = suit.wire.lock().unwrap();
                skip >= 3000
                    && w.frames
                        .iter()
                        .any(|f| f.sample.is_some() && f.at < skip && skip < f.at + f.len)
            };
            if inside || Instant::now() > deadline {
                break;
            }
            let want = if skip >= 3000 { 1 } else { buf.len() };
            skip += host
                .read(&mut buf[..want], Duration::from_millis(50))
                .unwrap();
        }
    }
    if mid_stream {
        // Samples pile up before the daemon reads: it meets a stream without IDENT.
        std::thread::sleep(Duration::from_millis(100));
    }
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        solver: stored(&s.calibration),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    // The suit numbers its samples from 0: the last one is n - 1.
    let last = n as u64 - 1;
    let report = capture::capture(host, &opts, &done, &mut |p| {
        if p.seq == last {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let emulator = suit.unplug();
    let wire = suit.wire();
    let take = Take::open(&take_path).unwrap();
    assert!(!take.recovered);
    let _ = std::fs::remove_dir_all(&dir);
    LinkRun {
        take,
        report,
        wire,
        skip,
        emulator,
    }
}

impl LinkRun {
    fn check(&self, what: &str) {
        check_take(
            what,
            &self.take,
            &self.report,
            &[Conn {
                wire: &self.wire,
                skip: self.skip,
                offset: Some(0),
            }],
        );
    }

    fn samples_sent(&self) -> usize {
        self.wire.samples().count()
    }
}

/// Faults only between the 50th sample frame and the 30th before the end, so that the first and last samples
/// frame the losses (a loss at either end leaves no seq gap to count it by).
struct Window {
    k: usize,
    n: usize,
}

impl Window {
    fn new(n: usize) -> Self {
        Window { k: 0, n }
    }
    /// Call once per frame; true inside the window.
    fn inside(&mut self, m: &Message<'_>) -> bool {
        let Message::Sample(_) = m else {
            return self.k > 50 && self.k + 30 < self.n;
        };
        self.k += 1;
        self.k > 50 && self.k + 30 < self.n
    }
}

#[test]
fn opened_mid_frame_in_a_running_stream() {
    let r = run_link("midstream", 1200, 5_000, clean(), true);
    r.check("mid-stream");
    assert!(r.skip > 0);
    // The daemon saw samples without IDENT, asked (HELLO), and solved nothing before the descriptor.
    assert!(r.emulator.hellos >= 1, "{:?}", r.emulator);
    assert!(r.report.discarded_samples > 0, "{:?}", r.report);
    assert!(r.report.decode_errors <= 1, "{:?}", r.report);
    let first_pose = r.take.solved.first().expect("poses").seq;
    assert!(first_pose > 0);
    assert_eq!(r.take.devices[0].descriptors.len(), 1);
    eprintln!(
        "mid-stream: opened {} bytes in, {} samples discarded before the descriptor, {} solved",
        r.skip, r.report.discarded_samples, r.report.samples
    );
}

#[test]
fn bit_errors_one_in_a_thousand_bytes() {
    let n = 1500;
    let mut win = Window::new(n);
    let mut rng = Rng::new(0x5EED_0001);
    let flips = Arc::new(AtomicUsize::new(0));
    let f = flips.clone();
    let plan: Plan = Box::new(move |m, data, out| {
        let inside = win.inside(m);
        let start = out.len();
        out.extend_from_slice(data);
        if !inside {
            return true;
        }
        let mut ok = true;
        for b in &mut out[start..] {
            if rng.below(1000) == 0 {
                *b ^= 1 << rng.below(8);
                f.fetch_add(1, Ordering::Relaxed);
                ok = false;
            }
        }
        ok
    });
    let r = run_link("bitflips", n, 1_000, plan, false);
    r.check("bit errors");
    let flips = flips.load(Ordering::Relaxed) as u64;
    assert!(flips > 50, "{flips} flips");
    assert!(r.report.decode_errors > 0 && r.report.lost_samples > 0);
    eprintln!(
        "bit errors: {flips} bits flipped in {} sample frames, {} frames rejected, {} samples lost and filled, {} solved",
        r.samples_sent(),
        r.report.decode_errors,
        r.report.lost_samples,
        r.report.samples
    );
}

#[test]
fn dropped_bytes_one_in_a_thousand() {
    let n = 1500;
    let mut win = Window::new(n);
    let mut rng = Rng::new(0x5EED_0002);
    let drops = Arc::new(AtomicUsize::new(0));
    let d = drops.clone();
    let plan: Plan = Box::new(move |m, data, out| {
        if !win.inside(m) {
            out.extend_from_slice(data);
            return true;
        }
        let before = out.len();
        out.extend(data.iter().copied().filter(|_| rng.below(1000) != 0));
        let dropped = data.len() - (out.len() - before);
        d.fetch_add(dropped, Ordering::Relaxed);
        dropped == 0
    });
    let r = run_link("drops", n, 1_000, plan, false);
    r.check("dropped bytes");
    let drops = drops.load(Ordering::Relaxed);
    assert!(drops > 50, "{drops} bytes dropped");
    assert!(r.report.decode_errors > 0 && r.report.lost_samples > 0);
    eprintln!(
        "dropped bytes: {drops} bytes dropped, {} frames rejected, {} samples lost and filled",
        r.report.decode_errors, r.report.lost_samples
    );
}

#[test]
fn sequence_gaps_are_filled_and_flagged() {
    let n = 1500;
    // Whole samples lost on the way: runs of 1, 3, 10 and 40.
    let lose = |k: usize| {
        (200..201).contains(&k)
            || (400..403).contains(&k)
            || (700..710).contains(&k)
            || (1000..1040).contains(&k)
    };
    let mut k = 0;
    let plan: Plan = Box::new(move |m, data, out| {
        if let Message::Sample(_) = m {
            k += 1;
            if lose(k - 1) {
                return false;
            }
        }
        out.extend_from_slice(data);
        true
    });
    let r = run_link("gaps", n, 1_000, plan, false);
    r.check("seq gaps");
    assert_eq!(r.report.lost_samples, 54, "{:?}", r.report);
    assert_eq!(r.report.decode_errors, 0);
    let filled: Vec<u64> = r
        .take
        .solved
        .iter()
        .filter(|p| p.flags & POSE_FLAG_FILLED != 0)
        .map(|p| p.seq)
        .collect();
    let want: Vec<u64> = (0..n as u64).filter(|k| lose(*k as usize)).collect();
    assert_eq!(
        filled, want,
        "the filled poses are exactly the lost samples"
    );
}

#[test]
fn suit_clock_wraps_mid_take() {
    // The suit clock wraps 1 s into the stream.
    let r = run_link("clockwrap", 1200, u32::MAX - 1_000_000, clean(), false);
    r.check("clock wrap");
    let p = &r.take.solved;
    assert!(p.first().unwrap().t_us < u64::from(u32::MAX));
    assert!(p.last().unwrap().t_us > u64::from(u32::MAX));
    for w in p.windows(2) {
        assert_eq!(w[1].t_us - w[0].t_us, 1_000_000 / u64::from(RATE));
    }
    assert_eq!((r.report.lost_samples, r.report.decode_errors), (0, 0));
}

#[test]
fn mag_and_stale_words_keep_the_last_good_value() {
    // Channel 27 is the left knee (LeftLowerLeg's only stage): STALE on every 10th sample, MAG on the 5th of ten.
    let knee = mocap_solve::humanoid::idx::L_LOWER_LEG;
    let mut k = 0u64;
    let plan: Plan = Box::new(move |m, data, out| {
        let Message::Sample(s) = m else {
            out.extend_from_slice(data);
            return true;
        };
        k += 1;
        let mut s = *s;
        match (k - 1) % 10 {
            0 if k > 1 => s.words[27] |= WORD_STALE,
            5 => s.words[27] = (s.words[27] ^ 0x155) | WORD_MAG,
            _ => {}
        }
        out.extend(frame_of(&Message::Sample(s)));
        true
    });
    let r = run_link("magstale", 1000, 1_000, plan, false);
    // Without the clean comparison (the held knee differs from the clean one by design); it is done below.
    check_take(
        "MAG and STALE",
        &r.take,
        &r.report,
        &[Conn {
            wire: &r.wire,
            skip: 0,
            offset: None,
        }],
    );
    let take = &r.take;
    let s = session();
    let mut held = 0;
    for w in take.solved.windows(2) {
        let (prev, p) = (&w[0], &w[1]);
        let clean = &s.reference[p.seq as usize];
        for (b, (q, c)) in p.rotations.iter().zip(&clean.local).enumerate() {
            let d = (glam::Vec4::from(*q) - glam::Vec4::from(*c))
                .abs()
                .max_element();
            if b == knee && matches!(p.seq % 10, 0 | 5) {
                assert_eq!(
                    *q, prev.rotations[b],
                    "seq {}: a MAG or STALE knee keeps the last good value",
                    p.seq
                );
                held += 1;
            } else {
                assert!(d <= 1e-5, "seq {} bone {b}: {q} vs clean {c}", p.seq);
            }
        }
    }
    assert!(held >= 180, "{held} held knee values");
    assert_eq!(
        (
            r.report.samples,
            r.report.lost_samples,
            r.report.decode_errors
        ),
        (1000, 0, 0)
    );
}

#[test]
fn log_and_status_interleaved_with_samples() {
    let mut k = 0u64;
    let plan: Plan = Box::new(move |m, data, out| {
        out.extend_from_slice(data);
        if let Message::Sample(_) = m {
            k += 1;
            if k % 7 == 0 {
                out.extend(frame_of(&Message::Log("encoder 27: magnet weak")));
            }
            if k % 11 == 0 {
                out.extend(frame_of(&Message::Status(Status {
                    battery_mv: 3800,
                    temp_c10: 350,
                    dropped: 0,
                    rx_errors: 0,
                })));
            }
        }
        true
    });
    let r = run_link("interleaved", 1200, 1_000, plan, false);
    r.check("LOG and STATUS interleaved");
    assert_eq!(
        (
            r.report.samples,
            r.report.lost_samples,
            r.report.decode_errors
        ),
        (1200, 0, 0)
    );
    let samples = r
        .wire
        .frames
        .iter()
        .filter(|f| f.kind == msg_type::SAMPLE)
        .count();
    assert_eq!(samples, 1200);
}

#[test]
fn corrupted_channel_descriptor_is_asked_for_again() {
    // The first CHANNEL 5 and the first two IDENTs (the boot one and the first answer to HELLO) are damaged.
    let (mut channel5, mut idents) = (0, 0);
    let plan: Plan = Box::new(move |m, data, out| {
        let start = out.len();
        out.extend_from_slice(data);
        let damage = match m {
            Message::Channel(c) if c.index == 5 => {
                channel5 += 1;
                channel5 == 1
            }
            Message::Ident(_) => {
                idents += 1;
                idents <= 2
            }
            _ => false,
        };
        if damage {
            out[start + 3] ^= 0x20;
        }
        !damage
    });
    let r = run_link("descriptor", 800, 1_000, plan, false);
    r.check("corrupted descriptor");
    // Asked again: more than one HELLO reached the suit, and the descriptor in the take is complete.
    assert!(r.emulator.hellos >= 2, "{:?}", r.emulator);
    let d = &r.take.devices[0].descriptors;
    assert_eq!(d.len(), 1);
    assert_eq!(
        d[0],
        mocap_solve::layout::descriptor_json(&session().descriptor),
        "the descriptor recorded is the whole layout"
    );
    assert!(r.report.decode_errors >= 3);
    assert_eq!(r.report.samples, 800);
}

#[test]
fn missing_descriptor_messages_are_asked_for_again() {
    // The boot IDENT and CHANNEL 12 of the first answer never arrive.
    let mut channel12 = 0;
    let mut idents = 0;
    let plan: Plan = Box::new(move |m, data, out| {
        let lose = match m {
            Message::Ident(_) => {
                idents += 1;
                idents == 1
            }
            Message::Channel(c) if c.index == 12 => {
                channel12 += 1;
                channel12 == 1
            }
            _ => false,
        };
        if !lose {
            out.extend_from_slice(data);
        }
        !lose
    });
    let r = run_link("missingdesc", 800, 1_000, plan, false);
    r.check("missing descriptor");
    assert!(r.emulator.hellos >= 2, "{:?}", r.emulator);
    assert_eq!(r.report.decode_errors, 0);
    assert_eq!(r.report.samples, 800);
}
