//! The offline path: a recorded take replayed (re-solved from its raw bytes), exported (BVH, FBX, on a
//! character), evaluated against its ground truth, and the synthesizer that writes takes from motion clips.
//!
//! Replay semantics live in [`replay`] (the mid-stream calibration rule, the rate a take recorded, the
//! streamed suit solve); the commands in [`commands`] and [`character`]; the timeline and BVH layout in
//! [`export`], the streamed BVH text in [`bvh_out`]. `replay` and `export` stream the take and write as
//! they go (memory does not grow with the take; see [`commands`] for what still reads a take whole).

pub mod bvh_out;
pub mod character;
pub mod commands;
mod copy;
pub mod eval;
pub mod export;
mod glove_stream;
pub mod replay;
mod sorted_spill;
mod spill;
pub mod synth;

pub use commands::{eval_take, export_take, replay, synth_take, ReplayRequest};
pub use export::TimedPose;
pub use replay::{
    feet_of, load_calibration, parse_calibration, performer_of, resolve, resolve_with, take_frames,
    StoredCalibration, DEFAULT_RATE_HZ,
};
