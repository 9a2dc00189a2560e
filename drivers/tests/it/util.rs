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
