//! EXO-1 framing: `StreamDecoder` over any chunking gives the same messages and counters as one
//! push and as `decode_frame` on each `0x00`-terminated frame; no panic on any bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocap_drivers::exo1::{decode_frame, DecodeStats, StreamDecoder, MAX_ENCODED};
use mocapd_fuzz::{chunking, chunks};

fn run<'a>(parts: impl Iterator<Item = &'a [u8]>) -> (Vec<String>, DecodeStats, usize) {
    let mut d = StreamDecoder::new();
    let mut out = Vec::new();
    for p in parts {
        d.push(p, |r| out.push(format!("{r:?}")));
    }
    (out, *d.stats(), d.pending())
}

fuzz_target!(|data: &[u8]| {
    let (sizes, payload) = chunking(data, 300);
    let whole = run(std::iter::once(payload));
    let chunked = run(chunks(&sizes, payload));
    assert_eq!(whole, chunked, "output depends on the chunking");
    let bytewise = run(payload.chunks(1));
    assert_eq!(
        whole, bytewise,
        "output depends on the chunking (byte by byte)"
    );

    // Each terminated, non-empty frame decodes alone exactly as the stream decoded it.
    let mut scratch = [0u8; MAX_ENCODED];
    let mut single = Vec::new();
    let mut segs: Vec<&[u8]> = payload.split(|&b| b == 0).collect();
    segs.pop(); // the unterminated tail
    for seg in segs.into_iter().filter(|s| !s.is_empty()) {
        single.push(format!("{:?}", decode_frame(seg, &mut scratch)));
    }
    assert_eq!(whole.0, single, "stream and single-frame decoding differ");
    let s = whole.1;
    assert_eq!(s.frames + s.errors, whole.0.len() as u64);
    assert_eq!(s.bytes, payload.len() as u64);
    assert!(s.discarded_bytes <= s.bytes);
});
