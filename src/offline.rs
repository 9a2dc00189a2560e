//! The offline path: a recorded take replayed (re-solved from its raw bytes), exported (BVH, FBX, on a
//! character), evaluated against its ground truth, and the synthesizer that writes takes from motion clips.

pub mod eval;
pub mod export;
pub mod synth;
