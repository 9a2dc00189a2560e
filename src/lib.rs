//! mocapd: reads motion-capture suits and gloves, solves the performer's pose, records, replays and exports it.
//!
//! The daemon's library: capture, sinks, the recording format, retargeting, file formats, the offline path
//! (replay, export, evaluation, synthesis) and the command-line entry points. The model and the solve are the
//! `mocap-solve` crate; device protocols and transports live in the `mocap-drivers` crate.

// The unit tests count allocations with a GlobalAlloc (src/retarget/ik/tests.rs); the library itself has no unsafe.
#![cfg_attr(not(test), forbid(unsafe_code))]

pub mod formats;
pub mod recording;
pub mod retarget;
pub mod ros2;
pub mod sinks;

// transitional path, removed at integration
pub use mocap_solve::{gloves, hand, humanoid, layout, pipeline, skeleton, solver, stages};
// transitional path, removed at integration
pub use formats::{bvh, character, fbx, files, foxglove, gltf_export, leap, outfile};
// transitional path, removed at integration
pub use retarget::{bonemap, ik, motion};

/// A skeleton as JSON, for recordings.
pub fn skeleton_json(s: &skeleton::Skeleton) -> serde_json::Value {
    serde_json::to_value(s).expect("skeleton serialises")
}
pub mod cli;
// transitional path, removed at integration
pub use cli::plan as config;
pub mod capture;
// transitional path, removed at integration
pub use capture as live;
pub mod offline;
// transitional path, removed at integration
pub use offline::{eval, export, synth};
