//! The hot path does not allocate: a counting global allocator (per thread) around decoding and sample-only driver polls.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use mocap_drivers::exo1::*;
use mocap_drivers::ReplayTransport;

use crate::util::capture;

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

#[test]
fn stream_decoder_does_not_allocate() {
    let bytes = capture();
    let mut d = Box::new(StreamDecoder::new());
    let mut samples = 0u64;
    let before = allocs();
    for c in bytes.chunks(61) {
        d.push(c, |m| {
            samples += u64::from(matches!(m, Ok(Message::Sample(_))))
        });
    }
    assert_eq!(allocs() - before, 0);
    assert_eq!(samples, 1800);
    // The counter works.
    let v = std::hint::black_box(vec![1u8; 3]);
    assert!(allocs() > before && v.len() == 3);
}

#[test]
fn sample_polls_do_not_allocate() {
    let bytes = capture();
    let mut drv = ExoDriver::new(
        ReplayTransport::from_bytes(&bytes, 256),
        DriverConfig::default(),
    );
    let (mut sample_polls, mut samples) = (0, 0u64);
    loop {
        let mut only_samples = true;
        let mut n = 0u64;
        let before = allocs();
        let r = drv.poll(Duration::ZERO, &mut |e| match e {
            DriverEvent::Sample { .. } => n += 1,
            DriverEvent::Raw { .. } | DriverEvent::Status(_) => {}
            _ => only_samples = false,
        });
        let used = allocs() - before;
        if r.is_err() {
            break;
        }
        if only_samples && n > 0 {
            sample_polls += 1;
            samples += n;
            assert_eq!(used, 0, "a poll with {n} samples allocated");
        }
    }
    assert!(sample_polls > 100);
    assert!(samples > 1700);
}

#[test]
fn fivedt_polls_do_not_allocate_after_the_first_report() {
    use mocap_drivers::fivedt::{encode_report, FiveDtDriver, REPORT_LEN};
    use mocap_drivers::{GloveDriver, GloveEvent, GloveModel, ReplayChunk};

    let mut chunks = Vec::new();
    for i in 0..600u16 {
        let mut r = [0u8; REPORT_LEN];
        let v = [i % 4096, 1000 + i, 2000, 3000 - i, 4095];
        encode_report(GloveModel::FiveDt5, &v, "DG05UR02953051005051005", &mut r);
        let data = match i % 10 {
            3 => r[..40].to_vec(),                     // short
            5 => [&[0u8][..], &r[..]].concat(),        // leading report id 0
            7 => [r, r].concat(),                      // two coalesced
            8 => r.iter().map(|b| b ^ 0x55).collect(), // garbage
            _ => r.to_vec(),
        };
        chunks.push(ReplayChunk {
            rx_time_ns: 1 + u64::from(i),
            data,
        });
    }
    for live in [false, true] {
        let mut drv = FiveDtDriver::new(
            ReplayTransport::new(chunks.clone()),
            GloveModel::FiveDt5,
            None,
            live,
        );
        // The first poll builds the GloveInfo (its serial String): the one allowed allocation.
        let mut samples = 0u64;
        drv.poll(Duration::ZERO, &mut |e| {
            if let GloveEvent::Sample { skipped, .. } = e {
                samples += 1 + skipped;
            }
        })
        .unwrap();
        assert!(drv.info().is_some());
        let mut polls = 0u64;
        loop {
            let mut n = 0u64;
            let before = allocs();
            let r = drv.poll(Duration::ZERO, &mut |e| {
                if let GloveEvent::Sample { skipped, .. } = e {
                    n += 1 + skipped;
                }
            });
            let used = allocs() - before;
            assert_eq!(
                used, 0,
                "a 5DT poll with {n} samples allocated (live {live})"
            );
            samples += n;
            polls += 1;
            if r.is_err() {
                break;
            }
        }
        assert_eq!(samples, drv.stats().samples);
        assert!(samples > 500 && drv.stats().bad_reports.total() > 100);
        // Live polls drain up to MAX_DRAIN_READS reads each; replay polls read once.
        assert!(polls >= if live { 2 } else { 599 }, "{polls} polls");
    }
}

#[test]
fn cyberglove_decoding_and_sample_polls_do_not_allocate() {
    use mocap_drivers::cyberglove::{CyberDecoder, CyberGloveDriver, CyberItem, RecordFormat};
    use mocap_drivers::{GloveDriver, GloveEvent, GloveModel};

    let session = crate::cyberglove::replay_session(2000);
    let sixteen = crate::cyberglove::sixteen_bit_stream(1000);
    for (format, bytes, want) in [
        (
            RecordFormat::cyberglove(GloveModel::CyberGlove22),
            &session,
            2000,
        ),
        (
            RecordFormat::cyberglove_16bit(GloveModel::CyberGlove22),
            &sixteen,
            1000,
        ),
    ] {
        let mut d = Box::new(CyberDecoder::new(format));
        let mut records = 0u64;
        let before = allocs();
        for c in bytes.chunks(61) {
            d.push(c, &mut |i| {
                records += u64::from(matches!(i, CyberItem::Record { .. }))
            });
        }
        assert_eq!(allocs() - before, 0, "{format:?}");
        assert_eq!(records, want);
    }
    for live in [false, true] {
        let mut drv = CyberGloveDriver::new(
            ReplayTransport::from_bytes(&session, 240),
            GloveModel::CyberGlove22,
            live,
        );
        let (mut sample_polls, mut samples) = (0, 0u64);
        loop {
            let mut only_samples = true;
            let mut n = 0u64;
            let before = allocs();
            let r = drv.poll(Duration::ZERO, &mut |e| match e {
                GloveEvent::Sample { skipped, .. } => n += 1 + skipped,
                GloveEvent::Raw { .. } => {}
                _ => only_samples = false,
            });
            let used = allocs() - before;
            if r.is_err() {
                break;
            }
            if only_samples && n > 0 {
                sample_polls += 1;
                samples += n;
                assert_eq!(used, 0, "a poll with {n} samples allocated (live {live})");
            }
        }
        assert!(sample_polls > 100, "{sample_polls}");
        assert!(samples > 1900, "{samples}");
        assert_eq!(drv.stats().samples, 2000);
    }
}

#[test]
fn opengloves_lines_and_sample_polls_do_not_allocate() {
    use mocap_drivers::opengloves::{
        encode_command, encode_line, parse_line, Frame, HostCommand, LineDecoder, OpenGlovesDriver,
        MAX_COMMAND, MAX_ENCODED_LINE,
    };
    use mocap_drivers::{GloveDriver, GloveEvent, Transport, TransportError};

    /// Hands out a byte stream in fixed chunks and swallows the lock-step replies, without
    /// allocating (ReplayTransport records writes in a growing Vec).
    struct Feed {
        data: Vec<u8>,
        pos: usize,
        chunk: usize,
        written: usize,
    }
    impl Transport for Feed {
        fn read(&mut self, buf: &mut [u8], _: Duration) -> Result<usize, TransportError> {
            let rest = &self.data[self.pos..];
            if rest.is_empty() {
                return Err(TransportError::Disconnected);
            }
            let n = rest.len().min(self.chunk).min(buf.len());
            buf[..n].copy_from_slice(&rest[..n]);
            self.pos += n;
            Ok(n)
        }
        fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
            self.written += data.len();
            Ok(())
        }
    }

    let mut bytes = Vec::new();
    let mut line = [0u8; MAX_ENCODED_LINE];
    let mut cmd = [0u8; MAX_COMMAND];
    let mut frame = Frame::default();
    let before = allocs();
    for k in 0..2000u16 {
        let n = encode_line(
            &[k % 4096, 1, 2, 3, 4],
            Some(&[5; 5]),
            [2047, 2047],
            k % 4097,
            k & 0xff,
            &mut line,
        );
        parse_line(&line[..n - 1], 4095, &mut frame).unwrap();
        encode_command(&HostCommand::ForceFeedback([k; 5]), &mut cmd);
        let haptic = HostCommand::Haptic {
            freq: f32::from(k),
            duration: 0.25,
            amplitude: 1.0,
        };
        assert!(encode_command(&haptic, &mut cmd) > 0);
        bytes.extend_from_slice(&line[..n]);
    }
    // Only `bytes` grew.
    assert!(allocs() - before <= 20, "{}", allocs() - before);

    let mut d = Box::new(LineDecoder::new(4095));
    let mut frames = 0u64;
    let before = allocs();
    for c in bytes.chunks(37) {
        d.push(c, &mut |r| frames += u64::from(r.is_ok()));
    }
    assert_eq!(allocs() - before, 0);
    assert_eq!(frames, 2000);

    for live in [false, true] {
        let feed = Feed {
            data: bytes.clone(),
            pos: 0,
            chunk: 200,
            written: 0,
        };
        let mut drv = OpenGlovesDriver::new(feed, 4095, live);
        let (mut sample_polls, mut samples) = (0, 0u64);
        loop {
            let mut n = 0u64;
            let mut only_samples = true;
            if sample_polls % 50 == 7 {
                drv.queue(HostCommand::ForceFeedback([500; 5]));
            }
            let before = allocs();
            let r = drv.poll(Duration::ZERO, &mut |e| match e {
                GloveEvent::Sample { skipped, .. } => n += 1 + skipped,
                GloveEvent::Raw { .. } => {}
                _ => only_samples = false,
            });
            let used = allocs() - before;
            if only_samples && n > 0 {
                sample_polls += 1;
                samples += n;
                assert_eq!(
                    used, 0,
                    "an OpenGloves poll with {n} lines allocated (live {live})"
                );
            }
            if r.is_err() {
                break;
            }
        }
        assert_eq!(samples, 2000);
        assert!(
            sample_polls >= if live { 15 } else { 400 },
            "{sample_polls}"
        );
        assert_eq!(drv.stats().replies, 2000);
        assert!(drv.into_transport().written >= 2000);
    }
}
