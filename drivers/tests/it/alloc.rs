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
