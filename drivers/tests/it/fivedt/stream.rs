//! 5DT: the recorded DG05UR stream with garbage through the driver, live drain-to-newest, garbage counting, HID enumeration and the hardware tier.

use super::*;

// The recorded stream: good DG5 reports and garbage chunks, one HID read per chunk.
//
// File format of `dg5ur-stream.bin` (see tests/data/5dt/README.md): records of
// `rx_time_ns: u64 LE`, `len: u16 LE`, then `len` bytes, one record per read.

const STREAM_FILE: &str = "dg5ur-stream.bin";
const T0_NS: u64 = 1_791_331_200_000_000_000;
const PERIOD_NS: u64 = 13_333_333;

/// What one chunk of the stream is expected to do.
#[derive(Debug, Clone, PartialEq)]
enum Want {
    /// Good reports with these values, in order.
    Good(Vec<[u16; 5]>),
    /// Rejected whole (Garbage of the chunk's length).
    Bad,
    /// Several reports: `Some(values)` good, `None` rejected.
    Multi(Vec<Option<[u16; 5]>>),
}

/// Builds the stream deterministically: (chunks, what each one is).
fn stream() -> (Vec<Vec<u8>>, Vec<Want>) {
    let mut rng = Lcg(2026);
    let mut fingers = || -> [u16; 5] {
        // Each finger in its own part of the span, as a real glove's are.
        [969, 2109, 1318, 1891, 1477].map(|open| open + rng.below(1000) as u16)
    };
    let good = |v: [u16; 5]| encode(GloveModel::FiveDt5, &v, CAPTURED_SERIAL);
    let mut chunks = Vec::new();
    let mut want = Vec::new();
    let mut push = |c: Vec<u8>, w: Want| {
        chunks.push(c);
        want.push(w);
    };
    push(captured(), Want::Good(vec![CAPTURED_VALUES]));
    let v = fingers();
    push(good(v), Want::Good(vec![v]));
    // A short chunk.
    push(good(fingers())[..10].to_vec(), Want::Bad);
    let v = fingers();
    push(good(v), Want::Good(vec![v]));
    // 63 bytes: a report cut by one byte, then the whole report.
    let v = fingers();
    push(good(v)[..63].to_vec(), Want::Bad);
    push(good(v), Want::Good(vec![v]));
    // Thumb 4096 in both copies: out of range.
    let mut r = good(fingers());
    r[..4].copy_from_slice(&[0x10, 0x00, 0x10, 0x00]);
    push(r, Want::Bad);
    let v = fingers();
    push(good(v), Want::Good(vec![v]));
    // Broken DG5 duplicate (middle), then a non-zero pad word (ring).
    let mut r = good(fingers());
    r[15] ^= 0x01;
    push(r, Want::Bad);
    let mut r = good(fingers());
    r[23] = 0x80;
    push(r, Want::Bad);
    // A 65-byte read with the unnumbered report id 0 in front: decoded.
    let v = fingers();
    let mut r = vec![0u8];
    r.extend(good(v));
    push(r, Want::Good(vec![v]));
    // 65 bytes that do not start with 0: garbage.
    let mut r = vec![0x01u8];
    r.extend(good(fingers()));
    push(r, Want::Bad);
    // Two coalesced reports, then three with a broken one between.
    let (a, b) = (fingers(), fingers());
    push([good(a), good(b)].concat(), Want::Good(vec![a, b]));
    let (a, c) = (fingers(), fingers());
    let mut broken = good(fingers());
    broken[3] ^= 0x40;
    push(
        [good(a), broken, good(c)].concat(),
        Want::Multi(vec![Some(a), None, Some(c)]),
    );
    let v = fingers();
    push(good(v), Want::Good(vec![v]));
    // 100 bytes of noise.
    let mut noise_rng = Lcg(99);
    let noise: Vec<u8> = (0..100).map(|_| noise_rng.next() as u8).collect();
    push(noise, Want::Bad);
    let v = fingers();
    push(good(v), Want::Good(vec![v]));
    (chunks, want)
}

fn write_stream(chunks: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, c) in chunks.iter().enumerate() {
        out.extend((T0_NS + i as u64 * PERIOD_NS).to_le_bytes());
        out.extend((c.len() as u16).to_le_bytes());
        out.extend(c);
    }
    out
}

fn read_stream(bytes: &[u8]) -> Vec<ReplayChunk> {
    let mut chunks = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let rx_time_ns = u64::from_le_bytes(rest[..8].try_into().unwrap());
        let len = u16::from_le_bytes(rest[8..10].try_into().unwrap()) as usize;
        chunks.push(ReplayChunk {
            rx_time_ns,
            data: rest[10..10 + len].to_vec(),
        });
        rest = &rest[10 + len..];
    }
    chunks
}

/// An owned copy of a driver event.
#[derive(Debug, Clone, PartialEq)]
enum Ev {
    Raw(Vec<u8>, u64),
    Info(GloveInfo),
    Sample {
        seq: u64,
        values: Vec<u16>,
        rx: u64,
        skipped: u64,
    },
    Garbage(usize),
}

fn own(e: GloveEvent<'_>) -> Ev {
    match e {
        GloveEvent::Raw { bytes, rx_time_ns } => Ev::Raw(bytes.to_vec(), rx_time_ns),
        GloveEvent::Info(i) => Ev::Info(i.clone()),
        GloveEvent::Sample {
            sample,
            rx_time_ns,
            skipped,
        } => Ev::Sample {
            seq: sample.seq,
            values: sample.values().to_vec(),
            rx: rx_time_ns,
            skipped,
        },
        GloveEvent::Garbage(n) => Ev::Garbage(n),
    }
}

/// Polls until the transport runs out; events per poll.
fn run<D: GloveDriver>(drv: &mut D) -> Vec<Vec<Ev>> {
    let mut polls = Vec::new();
    for _ in 0..10_000 {
        let mut evs = Vec::new();
        let r = drv.poll(Duration::from_millis(1), &mut |e| evs.push(own(e)));
        polls.push(evs);
        match r {
            Ok(()) => {}
            Err(GloveError::Transport(TransportError::Disconnected)) => return polls,
            Err(e) => panic!("{e:?}"),
        }
    }
    panic!("the replay never ended");
}

#[test]
fn recorded_stream_file_is_the_generated_one() {
    let (chunks, _) = stream();
    let bytes = write_stream(&chunks);
    let path = format!("{DATA}/{STREAM_FILE}");
    if std::env::var_os("UPDATE_5DT_DATA").is_some() {
        std::fs::write(&path, &bytes).unwrap();
    }
    assert!(
        data_file(STREAM_FILE) == bytes,
        "{path} differs from the generator (UPDATE_5DT_DATA=1 rewrites it)"
    );
}

#[test]
fn recorded_stream_through_the_driver() {
    let (_, want) = stream();
    let chunks = read_stream(&data_file(STREAM_FILE));
    assert_eq!(chunks.len(), want.len());
    let info = GloveInfo {
        model: GloveModel::FiveDt5,
        hand: Some(Hand::Right),
        serial: Some(CAPTURED_SERIAL.to_owned()),
        version: None,
        full_scale: 4095,
    };
    // Expected events: each chunk is one poll (replay mode reads once per poll).
    let mut expect = Vec::new();
    let mut seq = 0u64;
    let (mut good, mut bad) = (0u64, 0u64);
    for (c, w) in chunks.iter().zip(&want) {
        let mut evs = vec![Ev::Raw(c.data.clone(), c.rx_time_ns)];
        let mut sample = |v: &[u16; 5], evs: &mut Vec<Ev>| {
            if seq == 0 {
                evs.push(Ev::Info(info.clone()));
            }
            evs.push(Ev::Sample {
                seq,
                values: v.to_vec(),
                rx: c.rx_time_ns,
                skipped: 0,
            });
            seq += 1;
        };
        match w {
            Want::Good(vs) => vs.iter().for_each(|v| sample(v, &mut evs)),
            Want::Bad => {
                evs.push(Ev::Garbage(c.data.len()));
                bad += 1;
            }
            Want::Multi(vs) => {
                for v in vs {
                    match v {
                        Some(v) => sample(v, &mut evs),
                        None => {
                            evs.push(Ev::Garbage(REPORT_LEN));
                            bad += 1;
                        }
                    }
                }
            }
        }
        good = seq;
        expect.push(evs);
    }
    expect.push(Vec::new()); // the poll that finds the replay exhausted

    let mut drv = FiveDtDriver::new(
        ReplayTransport::new(chunks.clone()),
        GloveModel::FiveDt5,
        Some(Hand::Right),
        false,
    );
    assert!(drv.info().is_none());
    let polls = run(&mut drv);
    assert_eq!(polls.len(), expect.len());
    for (i, (got, want)) in polls.iter().zip(&expect).enumerate() {
        assert_eq!(got, want, "poll {i}");
    }
    assert_eq!(drv.info(), Some(&info));
    assert_eq!(drv.model(), GloveModel::FiveDt5);
    let st = *drv.stats();
    assert_eq!((good, bad), (12, 8));
    assert_eq!(st.reads, chunks.len() as u64);
    assert_eq!((st.samples, st.skipped), (good, 0));
    assert_eq!(st.reports, good + bad);
    assert_eq!(st.reports, st.samples + st.bad_reports.total());
    assert_eq!(
        st.bad_reports,
        BadReports {
            wrong_length: 4,
            out_of_range: 1,
            duplicate_mismatch: 2,
            nonzero_pad: 1,
        }
    );
    assert_eq!((st.prefixed_reads, st.multi_report_reads), (1, 2));
    assert_eq!(st.garbage_bytes, 10 + 63 + 64 + 64 + 64 + 65 + 64 + 100);
    assert_eq!(st.last_error, Some(ReportError::WrongLength { len: 100 }));
    // Raw carries every byte read, exactly.
    let raw: Vec<u8> = polls
        .iter()
        .flatten()
        .filter_map(|e| match e {
            Ev::Raw(b, _) => Some(b.clone()),
            _ => None,
        })
        .flatten()
        .collect();
    let all: Vec<u8> = chunks.iter().flat_map(|c| c.data.clone()).collect();
    assert_eq!(raw, all);
    assert!(drv.into_transport().is_exhausted());
}

#[test]
fn the_whole_stream_in_one_file_chunking_keeps_report_boundaries() {
    // Only the good single reports, concatenated and replayed in reads of 640 bytes (the driver
    // reads at most 1024): every read is a whole number of reports.
    let (chunks, want) = stream();
    let good: Vec<u8> = chunks
        .iter()
        .zip(&want)
        .filter(|(c, w)| matches!(w, Want::Good(_)) && c.len() % REPORT_LEN == 0)
        .flat_map(|(c, _)| c.clone())
        .collect();
    let n = (good.len() / REPORT_LEN) as u64;
    for chunk in [64, 640, 4096] {
        let mut drv = FiveDtDriver::new(
            ReplayTransport::from_bytes(&good, chunk),
            GloveModel::FiveDt5,
            None,
            false,
        );
        let seqs: Vec<u64> = run(&mut drv)
            .into_iter()
            .flatten()
            .filter_map(|e| match e {
                Ev::Sample { seq, .. } => Some(seq),
                _ => None,
            })
            .collect();
        assert_eq!(seqs, (0..n).collect::<Vec<_>>(), "chunk {chunk}");
        assert_eq!(drv.stats().bad_reports.total(), 0);
        assert_eq!(drv.info().unwrap().hand, None);
    }
}

#[test]
fn live_drains_to_the_newest_report() {
    let mut rng = Lcg(14);
    let values: Vec<Vec<u16>> = (0..10)
        .map(|_| (0..14).map(|_| rng.value(4095)).collect())
        .collect();
    let mut chunks: Vec<ReplayChunk> = values
        .iter()
        .enumerate()
        .map(|(i, v)| ReplayChunk {
            rx_time_ns: 1_000 + i as u64,
            data: encode(GloveModel::FiveDt14, v, "DG14UL-0001"),
        })
        .collect();
    // Nothing more queued: the drain stops at this Ok(0) read.
    chunks.push(ReplayChunk {
        rx_time_ns: 0,
        data: Vec::new(),
    });
    let mut drv = FiveDtDriver::new(
        ReplayTransport::new(chunks),
        GloveModel::FiveDt14,
        Some(Hand::Left),
        true,
    );
    let mut evs = Vec::new();
    drv.poll(Duration::from_millis(5), &mut |e| evs.push(own(e)))
        .unwrap();
    let raws = evs.iter().filter(|e| matches!(e, Ev::Raw(..))).count();
    let samples: Vec<&Ev> = evs
        .iter()
        .filter(|e| matches!(e, Ev::Sample { .. }))
        .collect();
    assert_eq!(raws, 10);
    assert_eq!(
        samples,
        [&Ev::Sample {
            seq: 9,
            values: values[9].clone(),
            rx: 1_009,
            skipped: 9
        }]
    );
    assert!(
        matches!(&evs[1], Ev::Info(i) if i.serial.as_deref() == Some("DG14UL-0001")
        && i.hand == Some(Hand::Left) && i.model == GloveModel::FiveDt14)
    );
    assert!(matches!(evs.last(), Some(Ev::Sample { .. })));
    assert_eq!((drv.stats().samples, drv.stats().skipped), (10, 9));
    // The replay is over: the next poll fails with nothing to hand out.
    let mut more = 0;
    let r = drv.poll(Duration::ZERO, &mut |_| more += 1);
    assert!(matches!(
        r,
        Err(GloveError::Transport(TransportError::Disconnected))
    ));
    assert_eq!(more, 0);
}

#[test]
fn live_hands_out_the_newest_good_sample_before_a_disconnect() {
    let mut chunks: Vec<ReplayChunk> = (0..4u16)
        .map(|i| ReplayChunk {
            rx_time_ns: 10 + u64::from(i),
            data: encode(GloveModel::FiveDt5, &[i; 5], "DG05UL"),
        })
        .collect();
    // The newest read is garbage and two reports came coalesced.
    chunks[3].data.truncate(40);
    chunks[1].data = [chunks[1].data.clone(), chunks[2].data.clone()].concat();
    chunks.remove(2);
    let mut drv = FiveDtDriver::new(
        ReplayTransport::new(chunks),
        GloveModel::FiveDt5,
        Some(Hand::Left),
        true,
    );
    let mut evs = Vec::new();
    let r = drv.poll(Duration::ZERO, &mut |e| evs.push(own(e)));
    assert!(matches!(
        r,
        Err(GloveError::Transport(TransportError::Disconnected))
    ));
    let tail: Vec<Ev> = evs
        .into_iter()
        .filter(|e| !matches!(e, Ev::Raw(..) | Ev::Info(_)))
        .collect();
    assert_eq!(
        tail,
        [
            Ev::Garbage(40),
            Ev::Sample {
                seq: 2,
                values: vec![2; 5],
                rx: 11,
                skipped: 2
            }
        ]
    );
}

#[test]
fn live_poll_times_out_quietly_and_replay_reads_once_per_poll() {
    let report = encode(GloveModel::FiveDt5, &[7; 5], "DG05UR");
    let chunks = vec![
        ReplayChunk {
            rx_time_ns: 5,
            data: Vec::new(),
        },
        ReplayChunk {
            rx_time_ns: 6,
            data: report.clone(),
        },
        ReplayChunk {
            rx_time_ns: 7,
            data: report,
        },
    ];
    let mut live = FiveDtDriver::new(
        ReplayTransport::new(chunks.clone()),
        GloveModel::FiveDt5,
        None,
        true,
    );
    let mut n = 0;
    live.poll(Duration::ZERO, &mut |_| n += 1).unwrap();
    assert_eq!((n, live.stats().reads), (0, 0));
    let mut replay = FiveDtDriver::new(
        ReplayTransport::new(chunks),
        GloveModel::FiveDt5,
        None,
        false,
    );
    for reads in [0, 1, 2] {
        replay.poll(Duration::ZERO, &mut |_| {}).unwrap();
        assert_eq!(replay.stats().reads, reads);
    }
}

#[test]
fn a_model_that_is_not_5dt_is_refused() {
    let mut drv = FiveDtDriver::new(
        ReplayTransport::new(Vec::new()),
        GloveModel::CyberGlove22,
        None,
        false,
    );
    let r = drv.poll(Duration::ZERO, &mut |_| panic!("no events"));
    assert!(matches!(r, Err(GloveError::Unsupported(_))));
}

#[test]
fn random_garbage_never_panics_and_is_all_counted() {
    let mut rng = Lcg(7);
    let good = encode(GloveModel::FiveDt5, &CAPTURED_VALUES, CAPTURED_SERIAL);
    let chunks: Vec<ReplayChunk> = (0..2000)
        .map(|i| {
            let mut data = if rng.below(2) == 0 {
                good.clone()
            } else {
                (0..rng.below(200)).map(|_| rng.next() as u8).collect()
            };
            if !data.is_empty() && rng.below(4) == 0 {
                let at = rng.below(data.len() as u32) as usize;
                data[at] ^= 1 << rng.below(8);
            }
            ReplayChunk {
                rx_time_ns: i,
                data,
            }
        })
        .collect();
    for live in [false, true] {
        let mut drv = FiveDtDriver::new(
            ReplayTransport::new(chunks.clone()),
            GloveModel::FiveDt5,
            None,
            live,
        );
        let polls = run(&mut drv);
        let st = drv.stats();
        assert_eq!(st.reports, st.samples + st.bad_reports.total());
        assert!(st.samples > 500 && st.bad_reports.total() > 500, "{st:?}");
        let handed: u64 = polls
            .iter()
            .flatten()
            .map(|e| match e {
                Ev::Sample { skipped, .. } => 1 + skipped,
                _ => 0,
            })
            .sum();
        assert_eq!(handed, st.samples);
        // A flipped bit in the serial or the status word still decodes; in a value it must not
        // give anything but a 12-bit value.
        for e in polls.iter().flatten() {
            if let Ev::Sample { values, .. } = e {
                assert!(values.iter().all(|&v| v <= FULL_SCALE));
            }
        }
    }
}

#[test]
fn enumerate_does_not_panic() {
    match hid::enumerate() {
        Ok(list) => {
            for d in &list {
                assert!(!d.path.is_empty(), "{d:?}");
            }
            if !list.iter().any(|d| d.vendor_id == VENDOR_ID) {
                let r = hid::HidTransport::open_first(VENDOR_ID, |_| true);
                assert!(
                    matches!(r, Err(hid::HidError::NotFound { vendor }) if vendor == VENDOR_ID)
                );
            }
        }
        // A typed error is acceptable on a machine without HID support, a panic is not.
        Err(e) => eprintln!("enumerate: {e}"),
    }
}

/// Hardware tier: `MOCAP_HW_5DT=/dev/hidrawN` (a 5DT Ultra glove) runs the driver live for a
/// second; without it the test does nothing.
#[test]
fn hardware_5dt_glove_if_present() {
    let Some(path) = std::env::var_os("MOCAP_HW_5DT") else {
        return;
    };
    let path = path.to_string_lossy().into_owned();
    let info = hid::enumerate()
        .unwrap()
        .into_iter()
        .find(|d| d.path == path)
        .unwrap_or_else(|| panic!("{path} is not a HID device"));
    assert_eq!(info.vendor_id, VENDOR_ID);
    let (model, hand, _) = identify(info.product_id);
    let t = hid::HidTransport::open_path(&path).unwrap();
    let mut drv = FiveDtDriver::new(t, model, Some(hand), true);
    let mut samples = 0u64;
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        drv.poll(Duration::from_millis(50), &mut |e| {
            if let GloveEvent::Sample { skipped, .. } = e {
                samples += 1 + skipped;
            }
        })
        .unwrap();
    }
    assert!(samples >= 50, "{samples} samples in 1 s at 75 Hz");
    assert_eq!(drv.stats().bad_reports.total(), 0, "{:?}", drv.stats());
}
