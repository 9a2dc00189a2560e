//! CyberGlove streams: `CyberDecoder` in the record format the first two bytes choose (sensor
//! count, status byte, extra bytes, timestamp, 16-bit stream), over any chunking, gives the same
//! items (garbage summed) and counters as one push; `detect_format` never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mocap_drivers::cyberglove::{detect_format, CyberDecoder, CyberItem, CyberStats, RecordFormat};
use mocapd_fuzz::{chunking, chunks};

fn run<'a>(
    format: RecordFormat,
    parts: impl Iterator<Item = &'a [u8]>,
) -> (Vec<String>, CyberStats) {
    let mut d = CyberDecoder::new(format);
    let mut out = Vec::new();
    let mut garbage = 0usize;
    for p in parts {
        d.push(p, &mut |item| match item {
            CyberItem::Garbage(n) => garbage += n,
            other => {
                if garbage > 0 {
                    out.push(format!("Garbage({garbage})"));
                    garbage = 0;
                }
                out.push(format!("{other:?}"));
            }
        });
    }
    if garbage > 0 {
        out.push(format!("Garbage({garbage})"));
    }
    (out, *d.stats())
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let (flags, sensors) = (data[0], data[1]);
    let format = RecordFormat {
        sensors: match flags & 3 {
            0 => 18,
            1 => 22,
            _ => sensors,
        },
        status_byte: flags & 4 != 0,
        extra: if flags & 8 != 0 {
            2
        } else {
            (flags >> 4) & 0xF
        },
        timestamp: flags & 0x40 != 0,
        sixteen_bit: flags & 0x80 != 0,
    };
    let (sizes, payload) = chunking(&data[2..], 128);
    let _ = detect_format(payload);
    let whole = run(format, std::iter::once(payload));
    let chunked = run(format, chunks(&sizes, payload));
    assert_eq!(whole, chunked, "output depends on the chunking");
    let bytewise = run(format, payload.chunks(1));
    assert_eq!(
        whole, bytewise,
        "output depends on the chunking (byte by byte)"
    );
    assert_eq!(whole.1.bytes, payload.len() as u64);
});
