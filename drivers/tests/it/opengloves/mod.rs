//! OpenGloves: grammar vectors from `tests/data/opengloves`, encode/parse round trips, host commands, garbage and resynchronisation, the driver over replays, the emulator's firmware behaviour, and emulator ↔ driver over a pty with force-feedback lock-step.

mod driver;
mod garbage;
mod grammar;

use crate::util::Lcg;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mocap_drivers::opengloves::*;
use mocap_drivers::{
    GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand, ReplayChunk,
    ReplayTransport, SerialTransport, Transport, TransportError,
};
use serialport::TTYPort;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/opengloves/");

fn data(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}{name}")).unwrap_or_else(|e| panic!("{name}: {e}"))
}

type Line = Result<Frame, LineError>;

/// Every `\n`-terminated line of `bytes` through `parse_line`.
fn parse_all(bytes: &[u8], max: u16) -> Vec<Line> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while let Some(i) = rest.iter().position(|&b| b == b'\n') {
        let mut f = Frame::default();
        out.push(parse_line(&rest[..i], max, &mut f).map(|()| f));
        rest = &rest[i + 1..];
    }
    out
}

fn decode_chunked(bytes: &[u8], max: u16, chunk: usize) -> (Vec<Line>, LineStats) {
    let mut d = LineDecoder::new(max);
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        d.push(c, &mut |r| out.push(r.copied()));
    }
    (out, *d.stats())
}

fn some5(v: [u16; 5]) -> [Option<u16>; 5] {
    v.map(Some)
}

fn the_example(max: u16) -> Frame {
    let c = |v: u16| v.min(max);
    Frame {
        curl: some5([0, 3100, 2900, 120, 0].map(c)),
        joy: [Some(c(2047)); 2],
        trigger: Some(c(2154)),
        buttons: button::TRIGGER | button::GRAB,
        clamped: if max < 3100 { 5 } else { 0 },
        ..Frame::default()
    }
}
