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

/// A skeleton as JSON, for recordings.
pub fn skeleton_json(s: &mocap_solve::skeleton::Skeleton) -> serde_json::Value {
    serde_json::to_value(s).expect("skeleton serialises")
}
pub mod capture;
pub mod cli;
pub mod offline;
