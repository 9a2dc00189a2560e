//! Unplug and replug: the daemon opens the port by path (a symlink to a pty's device end, as udev makes them); the
//! suit emulator sits on the master end. The same path, another path, two unplugs, a foreign suit, a reboot.

use super::*;

// ---------------------------------------------------------------------------------------------
// Unplug and replug: the daemon opens the port by path (a symlink to a pty's device end, as udev makes them); the
// suit emulator sits on the master end.

/// What the sink saw.
#[derive(Default)]
struct Seen {
    poses: Vec<(Instant, SolvedPose)>,
}

struct ReplugRun {
    take: Take,
    /// The take's file.
    file: Vec<u8>,
    report: CaptureReport,
    wires: Vec<Wire>,
    /// The clean sample each connection starts at.
    offsets: Vec<usize>,
    /// Clean samples played, over all connections.
    samples: usize,
    /// From the port reappearing to the first pose after it (the longest of the reconnects).
    reconnect: Duration,
    poses: Vec<(Instant, SolvedPose)>,
}

/// The suit's clock when it is plugged in.
#[derive(Clone, Copy)]
enum Clock {
    /// A new boot: its clock starts at this µs.
    Boot(u32),
    /// Not rebooted (only unplugged): its clock went on running.
    Continues,
}

/// One connection of a replug run: the port name, the suit's clock, how many of the clean samples (the next
/// ones) it plays.
struct Plug {
    name: &'static str,
    clock: Clock,
    samples: usize,
}

/// Suit A plays `samples[..first]`, is unplugged, and suit B (a new boot: new clock, `t0_b`) plays
/// `samples[first..first + second]` on `second_name`; `extra` may plug other ports before B.
fn replug(
    test: &str,
    spec_of: impl Fn(&Path) -> String,
    second_name: &'static str,
    extra: impl FnOnce(&Path) -> Vec<Plugged> + Send + 'static,
) -> ReplugRun {
    let plugs = vec![
        Plug {
            name: "suit0",
            clock: Clock::Boot(7_000),
            samples: 900,
        },
        Plug {
            name: second_name,
            clock: Clock::Boot(3_000_000_000),
            samples: 600,
        },
    ];
    replugs(test, spec_of, plugs, extra)
}

/// The suit plays each of `plugs` in turn (the first plugged in at the start, each next one half a second after
/// the previous one is unplugged, once its poses are in); `extra` may plug other ports before the second.
fn replugs(
    test: &str,
    spec_of: impl Fn(&Path) -> String,
    plugs: Vec<Plug>,
    extra: impl FnOnce(&Path) -> Vec<Plugged> + Send + 'static,
) -> ReplugRun {
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("faults", test);
    let mut offsets = vec![0usize];
    for p in &plugs {
        offsets.push(offsets.last().unwrap() + p.samples);
    }
    let total = offsets.pop().unwrap();
    assert!(total <= s.samples.len());
    let Clock::Boot(t0) = plugs[0].clock else {
        panic!("the first connection is a boot")
    };
    let (a, a_at) = plug(
        &dir,
        plugs[0].name,
        s.samples[..plugs[0].samples].to_vec(),
        emulator_cfg(t0, true),
    );
    let spec = spec_of(&dir);
    let mut ports = SuitPorts::new(&spec);
    let (t, _) = ports.open(capture::BAUD).unwrap();
    let seen = Arc::new(Mutex::new(Seen::default()));
    let done = Arc::new(AtomicBool::new(false));
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: std::env::var_os("FAULTS_VERBOSE").is_none(),
        port: spec.clone(),
        ..CaptureOptions::default()
    };
    // The studio side: unplug each connection once its poses are in, plug the next half a second later.
    let (seen2, done2, dir2, offsets2) = (
        seen.clone(),
        done.clone(),
        dir.to_path_buf(),
        offsets.clone(),
    );
    let studio = std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(40);
        // Until the sink has seen `n` poses, the last one numbered `last` (each boot numbers from 0).
        let wait = |n: usize, last: u64| {
            while Instant::now() < deadline {
                let s = seen2.lock().unwrap();
                if s.poses.len() >= n && s.poses.last().is_some_and(|(_, p)| p.seq == last) {
                    break;
                }
                drop(s);
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        let (mut current, mut booted, mut t0) = (a, a_at, t0);
        let mut wires = Vec::new();
        let mut backs = Vec::new();
        let mut extra = Some(extra);
        let mut others = Vec::new();
        for (i, p) in plugs.iter().enumerate().skip(1) {
            wait(offsets2[i], plugs[i - 1].samples as u64 - 1);
            wires.push(current.unplug());
            std::thread::sleep(Duration::from_millis(500));
            if let Some(extra) = extra.take() {
                others = extra(&dir2);
            }
            t0 = match p.clock {
                Clock::Boot(t) => t,
                Clock::Continues => t0.wrapping_add(booted.elapsed().as_micros() as u32),
            };
            let mut cfg = emulator_cfg(t0, true);
            cfg.descriptor = session().descriptor.clone();
            let from = offsets2[i];
            let (next, back) = plug(
                &dir2,
                p.name,
                session().samples[from..from + p.samples].to_vec(),
                cfg,
            );
            if matches!(p.clock, Clock::Boot(_)) {
                booted = back;
            }
            backs.push(back);
            current = next;
        }
        wait(total, plugs.last().unwrap().samples as u64 - 1);
        std::thread::sleep(Duration::from_millis(200));
        done2.store(true, Ordering::Relaxed);
        (wires, current, backs, others)
    });
    // `run`'s own reopen.
    let mut open = capture::reopen_suit(ports, opts.quiet);
    let seen3 = seen.clone();
    let report = capture::capture_reconnecting(t, &mut open, &opts, &done, &mut |p| {
        seen3.lock().unwrap().poses.push((Instant::now(), *p));
    })
    .unwrap();
    let (mut wires, last, backs, others) = studio.join().unwrap();
    wires.push(last.unplug());
    drop(others);
    let poses = std::mem::take(&mut seen.lock().unwrap().poses);
    let reconnect = backs
        .iter()
        .zip(&offsets[1..])
        .map(|(back, &from)| {
            let after = poses.get(from).expect("poses after the replug").0;
            after.saturating_duration_since(*back)
        })
        .max()
        .unwrap_or_default();
    let take = Take::open(&take_path).unwrap();
    let file = std::fs::read(&take_path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    ReplugRun {
        take,
        file,
        report,
        wires,
        offsets,
        samples: total,
        reconnect,
        poses,
    }
}

impl ReplugRun {
    fn check(&self, what: &str) {
        let conns: Vec<Conn<'_>> = self
            .wires
            .iter()
            .zip(&self.offsets)
            .map(|(wire, &offset)| Conn {
                wire,
                skip: 0,
                offset: Some(offset),
            })
            .collect();
        check_take(what, &self.take, &self.report, &conns);
        let reconnects = self.wires.len() - 1;
        assert_eq!(
            self.report.reconnects, reconnects as u64,
            "{what}: {:?}",
            self.report
        );
        assert!(
            self.reconnect < RECONNECT_BOUND,
            "{what}: reconnected {:?} after the port came back",
            self.reconnect
        );
        // The calibration is the first connection's T-pose hold, kept: the take holds one, the clean replay's.
        let cal = Calibration::from_json(self.take.calibration.as_ref().unwrap()).unwrap();
        assert_eq!(cal, session().calibration, "{what}");
        assert_eq!(self.report.calibration.as_ref(), Some(&cal));
        // The gap is marked: /events and the flag on the first pose after it.
        let kinds = event_kinds(&self.take);
        assert!(
            kinds.iter().any(|k| k == "disconnected") && kinds.iter().any(|k| k == "reconnected"),
            "{what}: {kinds:?}"
        );
        let gap: Vec<&PoseRecord> = self
            .take
            .solved
            .iter()
            .filter(|p| p.flags & POSE_FLAG_GAP != 0)
            .collect();
        assert_eq!(gap.len(), reconnects, "{what}");
        assert!(
            gap.iter().all(|p| p.seq == 0),
            "{what}: each boot restarts the seq"
        );
        assert_eq!(self.poses.len(), self.samples, "{what}");
        // The take replays into the poses it was captured with, across the replug.
        let again =
            mocap_solve::pipeline::replay(&self.take, "exo", SolverConfig::default(), |_, _| {})
                .unwrap();
        assert_eq!(again.poses.len(), self.take.solved.len(), "{what}: replay");
        for (r, p) in again.poses.iter().zip(&self.take.solved) {
            assert_eq!(
                (r.seq, r.t_us, r.flags),
                (p.seq, p.t_us, p.flags),
                "{what}: replay"
            );
            assert_eq!(
                &r.local[..],
                &p.rotations[..],
                "{what}: replay seq {}",
                p.seq
            );
        }
        eprintln!(
            "{what}: reconnected {:.0} ms after the port came back; {} poses, calibration kept ({})",
            self.reconnect.as_secs_f64() * 1e3,
            self.poses.len(),
            cal.source
        );
    }
}

#[test]
fn suit_replugged_under_the_same_path() {
    let r = replug(
        "samepath",
        |d| d.join("suit0").to_string_lossy().into_owned(),
        "suit0",
        |_| Vec::new(),
    );
    r.check("same path");
}

#[test]
fn suit_replugged_under_another_path_found_by_glob() {
    let r = replug(
        "otherpath",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        "suit1",
        |_| Vec::new(),
    );
    r.check("another path");
    assert!(r.report.other_suits.is_empty());
}

#[test]
fn a_take_across_two_unplugs_exports_at_its_real_length() {
    // Unplugged twice for half a second: back on the same port rebooted (its clock restarting far below where it
    // was), then under a new name, not rebooted (its clock went on).
    let plugs = vec![
        Plug {
            name: "suit0",
            clock: Clock::Boot(2_000_000_000),
            samples: 600,
        },
        Plug {
            name: "suit0",
            clock: Clock::Boot(5_000),
            samples: 450,
        },
        Plug {
            name: "suit1",
            clock: Clock::Continues,
            samples: 450,
        },
    ];
    let r = replugs(
        "twounplugs",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        plugs,
        |_| Vec::new(),
    );
    r.check("two unplugs");
    let take = &r.take;
    // Each pose's real time, µs after the first frame the suit sent: the suit paces its samples by its own clock,
    // so within a connection a sample's time is the connection's offset (earliest send time − suit time) plus its
    // suit time.
    let origin = r.wires[0].frames[0].sent;
    let mut conn = 0usize;
    let mut conn_of = Vec::new();
    let mut real_us = Vec::new();
    let offsets: Vec<f64> = r
        .wires
        .iter()
        .map(|w| {
            w.samples()
                .map(|(f, _, t)| f.sent.duration_since(origin).as_secs_f64() * 1e6 - f64::from(t))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    for (i, p) in take.solved.iter().enumerate() {
        if i > 0 && p.flags & POSE_FLAG_GAP != 0 {
            conn += 1;
        }
        let (_, _, t) = r.wires[conn]
            .samples()
            .find(|&(_, seq, t)| u64::from(seq) == p.seq && u64::from(t) == p.t_us & 0xffff_ffff)
            .unwrap_or_else(|| panic!("pose {i} (seq {}) is a sample of connection {conn}", p.seq));
        conn_of.push(conn);
        real_us.push(offsets[conn] + f64::from(t));
    }
    assert_eq!(conn, 2, "three connections");
    let skel: mocap_solve::skeleton::Skeleton =
        serde_json::from_value(take.skeleton.clone().expect("skeleton")).unwrap();
    let rate = f64::from(RATE);
    let frame_us = 1e6 / rate;
    let length_us = real_us.last().unwrap() - real_us[0];
    let dir = temp_dir("faults", "twounplugs-export");
    let take_path = dir.join("take.mcap");
    std::fs::write(&take_path, &r.file).unwrap();
    // An angle (rad) a BVH frame may differ from the pose it holds: the file's 4 decimals of a degree, and f32
    // Euler angles near gimbal lock (0.04° seen).
    const TOL: f32 = 1.5e-3;
    for (how, args) in [
        ("export", vec!["export", "take.mcap", "--out", "export.bvh"]),
        (
            "replay --export",
            vec!["replay", "take.mcap", "--export", "replay.bvh"],
        ),
    ] {
        let out = {
            let _forks = forks();
            Command::new(env!("CARGO_BIN_EXE_mocapd"))
                .args(&args)
                .current_dir(&dir)
                .output()
                .unwrap()
        };
        assert!(
            out.status.success(),
            "{how}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bvh = Bvh::from_path(&dir.join(args[3])).unwrap();
        assert!(
            (bvh.frame_time - 1.0 / rate).abs() < 1e-9,
            "{how}: frame time {}",
            bvh.frame_time
        );
        let n = bvh.num_frames();
        let file_us = (n - 1) as f64 * frame_us;
        eprintln!(
            "{how}: {n} frames ({:.4} s) for a take of {:.4} s ({} poses)",
            file_us / 1e6,
            length_us / 1e6,
            take.solved.len()
        );
        assert!(
            (file_us - length_us).abs() <= frame_us,
            "{how}: the file lasts {file_us:.0} µs, the take {length_us:.0} µs"
        );
        let joint: Vec<usize> = skel
            .joints()
            .iter()
            .map(|j| {
                bvh.joints
                    .iter()
                    .position(|b| b.name == j.name)
                    .expect(&j.name)
            })
            .collect();
        let err = |f: usize, p: &PoseRecord| -> f32 {
            joint
                .iter()
                .zip(&p.rotations)
                .map(|(&k, q)| bvh.local_rotation(f, k).angle_between(*q))
                .fold(0.0, f32::max)
        };
        // Every pose is in the file within one frame of its real time.
        let mut placed = Vec::new();
        for (i, p) in take.solved.iter().enumerate() {
            let e = (real_us[i] - real_us[0]) / frame_us;
            let lo = (e - 1.0).ceil().max(0.0) as usize;
            let hi = ((e + 1.0).floor() as usize).min(n - 1);
            let best = (lo..=hi)
                .min_by(|&a, &b| err(a, p).total_cmp(&err(b, p)))
                .unwrap_or_else(|| panic!("{how}: pose {i} at frame {e:.1}, past the file's end"));
            let wide = (lo.saturating_sub(20)..(hi + 20).min(n - 1))
                .min_by(|&a, &b| err(a, p).total_cmp(&err(b, p)))
                .unwrap();
            assert!(
                err(best, p) <= TOL,
                "{how}: pose {i} (connection {}, seq {}) is not within a frame of frame {e:.2}: {:.4}° off at best (frame {wide}: {:.4}°)",
                conn_of[i],
                p.seq,
                err(best, p).to_degrees(),
                err(wide, p).to_degrees()
            );
            placed.push(e.round() as usize);
        }
        // That check can fail: were a connection after a gap placed two frames later, most of its poses would not
        // match (the first one opens on the T-pose hold).
        for c in 1..=2 {
            let (all, off) = take
                .solved
                .iter()
                .zip(&placed)
                .zip(&conn_of)
                .filter(|&(_, &k)| k == c)
                .fold((0, 0), |(all, off), ((p, &f), _)| {
                    (all + 1, off + usize::from(f + 2 < n && err(f + 2, p) > TOL))
                });
            eprintln!(
                "{how}: {off} of the {all} poses of connection {c} would be off two frames later"
            );
            assert!(
                off > all / 2,
                "{how}: connection {c}: too slow to tell frames apart"
            );
        }
        // The gaps hold the last pose before them.
        for c in 1..=2 {
            let last = conn_of.iter().rposition(|&k| k == c - 1).unwrap();
            let first = last + 1;
            let held = placed[last] + 2..placed[first] - 1;
            assert!(
                held.len() > 100,
                "{how}: gap {c} lasts {} frames",
                held.len()
            );
            for f in held {
                assert!(
                    err(f, &take.solved[last]) <= TOL,
                    "{how}: frame {f} in gap {c} is not the held pose"
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_different_suit_on_the_new_path_is_reported_not_recorded() {
    // After the unplug, another suit (serial EXO1-000777) appears as suit1 before ours comes back as suit2.
    let r = replug(
        "othersuit",
        |d| d.join("suit*").to_string_lossy().into_owned(),
        "suit2",
        |dir| {
            let mut cfg = emulator_cfg(1_000, true);
            cfg.descriptor.ident.serial = nul_pad("EXO1-000777");
            let (p, _) = plug(dir, "suit1", session().samples.clone(), cfg);
            // Give the daemon time to find it before ours is back.
            std::thread::sleep(Duration::from_millis(600));
            vec![p]
        },
    );
    r.check("a different suit");
    assert_eq!(r.report.other_suits, vec!["EXO1-000777".to_string()]);
    let other: Vec<&serde_json::Value> = r
        .take
        .events
        .iter()
        .filter(|e| e["kind"] == "other suit")
        .collect();
    assert_eq!(other.len(), 1, "{:?}", r.take.events);
    assert_eq!(other[0]["serial"], "EXO1-000777");
    // The other suit's port is opened again every REOPEN_EVERY while it sits there: none of those is a
    // reconnect, in the report or in `/events` (one `reconnected`: ours coming back).
    let reconnected = r
        .take
        .events
        .iter()
        .filter(|e| e["kind"] == "reconnected")
        .count();
    assert_eq!(reconnected, 1, "{:?}", r.take.events);
    assert_eq!(reconnected as u64, r.report.reconnects);
    assert_eq!(other[0]["expected"], "EXO1-000001");
    // Nothing of the other suit in the take: one descriptor per connection of ours, all of our serial.
    let d = &r.take.devices[0].descriptors;
    assert_eq!(d.len(), 2);
    assert!(
        d.iter().all(|d| d["ident"]["serial"] == "EXO1-000001"),
        "{d:?}"
    );
}

#[test]
fn suit_reboots_with_a_new_clock_on_the_same_port() {
    // No unplug: the suit resets (firmware watchdog) and boots again with a new clock; the driver sees IDENT
    // mid-stream.
    let s = session();
    let _ptys = ptys();
    let dir = temp_dir("faults", "reboot");
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let first = 900usize;
    let wire = Arc::new(Mutex::new(Wire::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let progress = Arc::new(AtomicUsize::new(0));
    let (w, st, pr) = (wire.clone(), stop.clone(), progress.clone());
    let suit = std::thread::spawn(move || {
        let s = session();
        let tap = Tap {
            inner: SerialTransport::from_tty(dev),
            plan: clean(),
            wire: w,
            wait_for_host: false,
            heard: false,
        };
        let mut emu = SuitEmulator::new(
            tap,
            VecSource::new(s.samples[..first].to_vec(), false),
            emulator_cfg(7_000, true),
        );
        emu.run(&st).unwrap();
        while pr.load(Ordering::Relaxed) < first && !st.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        // Reboot: same port, new clock, seq from 0.
        let tap = emu.into_transport();
        let mut emu = SuitEmulator::new(
            tap,
            VecSource::new(s.samples[first..first + 600].to_vec(), false),
            emulator_cfg(2_500_000_000, true),
        );
        let stats = emu.run(&st).unwrap();
        while !st.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        stats
    });
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    let mut n = 0usize;
    let report = capture::capture(SerialTransport::from_tty(host), &opts, &done, &mut |_| {
        n += 1;
        progress.store(n, Ordering::Relaxed);
        if n == 1500 {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    stop.store(true, Ordering::Relaxed);
    let second = suit.join().unwrap();
    assert_eq!(second.samples, 600);
    let wire = wire.lock().unwrap().clone();
    let take = Take::open(&take_path).unwrap();
    // One wire, two boots: check it as two connections split at the second boot's first frame.
    let split = wire
        .frames
        .iter()
        .filter(|f| f.kind == msg_type::LOG)
        .nth(1)
        .expect("second boot")
        .at;
    let first_wire = Wire {
        bytes: wire.bytes[..split].to_vec(),
        frames: wire
            .frames
            .iter()
            .copied()
            .filter(|f| f.at < split)
            .collect(),
    };
    check_take(
        "reboot",
        &take,
        &report,
        &[
            Conn {
                wire: &first_wire,
                skip: 0,
                offset: Some(0),
            },
            Conn {
                wire: &wire,
                skip: split,
                offset: Some(first),
            },
        ],
    );
    assert!(event_kinds(&take).contains(&"rebooted".to_string()));
    let cal = Calibration::from_json(take.calibration.as_ref().unwrap()).unwrap();
    assert_eq!(cal, s.calibration, "calibration kept through the reboot");
    let _ = std::fs::remove_dir_all(&dir);
}
