//! Shared test helpers: the capture file, hex parsing, a tiny PRNG and message summaries.

use mocap_drivers::exo1::{DecodeError, Message, StreamDecoder};

pub(crate) const CAPTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/captures/exo1-walk.bin"
);

pub(crate) fn capture() -> Vec<u8> {
    std::fs::read(CAPTURE).expect("read exo1-walk.bin")
}

pub(crate) fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
        .collect()
}

/// xorshift64*: deterministic, good enough for fault injection.
pub(crate) struct Rng(pub u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    pub(crate) fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// A 64-bit LCG (Knuth's MMIX constants) handing out its high bits: the glove tests' fuzz streams.
pub(crate) struct Lcg(pub u64);

impl Lcg {
    pub(crate) fn next(&mut self) -> u32 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 33) as u32
    }
    pub(crate) fn below(&mut self, n: u32) -> u32 {
        self.next() % n
    }
    /// A sensor value in `0..=max`.
    pub(crate) fn value(&mut self, max: u16) -> u16 {
        self.below(u32::from(max) + 1) as u16
    }
}

/// An owned copy of a decoded message (or error), for comparing runs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Owned {
    Msg(String),
    Sample(mocap_drivers::exo1::Sample),
    Err(DecodeError),
}

pub(crate) fn own(m: Result<Message<'_>, DecodeError>) -> Owned {
    match m {
        Ok(Message::Sample(s)) => Owned::Sample(s),
        Ok(m) => Owned::Msg(format!("{m:?}")),
        Err(e) => Owned::Err(e),
    }
}

/// Decodes `bytes` pushed in chunks of `chunk` bytes.
pub(crate) fn decode_chunked(bytes: &[u8], chunk: usize) -> (Vec<Owned>, StreamDecoder) {
    let mut d = StreamDecoder::new();
    let mut out = Vec::new();
    for c in bytes.chunks(chunk) {
        d.push(c, |m| out.push(own(m)));
    }
    (out, d)
}
