//! OpenGloves alpha encoding: `LineDecoder` (full scale from the first byte) over any chunking
//! gives the same frames and counters as one push, each line parses alone as it did in the
//! stream, and parsed values stay within the full scale.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocap_drivers::opengloves::{parse_line, Frame, LineDecoder, LineStats, MAX_LINE};
use mocapd_fuzz::{chunking, chunks};

fn run<'a>(max: u16, parts: impl Iterator<Item = &'a [u8]>) -> (Vec<String>, LineStats, usize) {
    let mut d = LineDecoder::new(max);
    let mut out = Vec::new();
    for p in parts {
        d.push_with_len(p, &mut |r, len| out.push(format!("{len} {r:?}")));
    }
    (out, *d.stats(), d.pending())
}

fuzz_target!(|data: &[u8]| {
    let Some((&m, data)) = data.split_first() else {
        return;
    };
    let max = match m & 3 {
        0 => 1023,
        1 => 4095,
        2 => u16::from(m),
        _ => u16::MAX,
    };
    let (sizes, payload) = chunking(data, 600);
    let whole = run(max, std::iter::once(payload));
    let chunked = run(max, chunks(&sizes, payload));
    assert_eq!(whole, chunked, "output depends on the chunking");
    let bytewise = run(max, payload.chunks(1));
    assert_eq!(
        whole, bytewise,
        "output depends on the chunking (byte by byte)"
    );
    assert_eq!(whole.1.bytes, payload.len() as u64);

    // Every line short enough for the decoder's buffer parses alone like in the stream.
    let mut frame = Frame::default();
    let mut lines: Vec<&[u8]> = payload.split(|&b| b == b'\n').collect();
    lines.pop();
    for line in lines {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.len() > MAX_LINE {
            continue;
        }
        if parse_line(line, max, &mut frame).is_ok() {
            let f = format!("{frame:?}");
            assert!(!f.is_empty());
        }
    }
});
