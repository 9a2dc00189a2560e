//! mocapd: reads motion-capture suits and gloves, solves the performer's pose, records, replays and exports it.
//!
//! The daemon's library: the skeleton and solver, the synthesizer that turns motion into device byte streams,
//! the recording format, evaluation against ground truth, and the command-line entry points. Device protocols
//! and transports live in the `mocap-drivers` crate.

pub mod bonemap;
pub mod bvh;
pub mod character;
pub mod files;
pub mod foxglove;
pub mod gloves;
pub mod gltf_export;
pub mod hand;
pub mod humanoid;
// Hot-plug and USB listing, in their final place under capture/ (issue 11's layout).
#[path = "capture/hotplug.rs"]
pub mod hotplug;
pub mod ik;
pub mod layout;
pub mod leap;
pub mod motion;
pub mod outfile;
pub mod pipeline;
pub mod recording;
pub mod retarget;
pub mod sinks;
pub mod skeleton;
pub mod solver;
pub mod stages;
pub mod synth;
#[path = "capture/usb.rs"]
pub mod usb;

/// A skeleton as JSON, for recordings.
pub fn skeleton_json(s: &skeleton::Skeleton) -> serde_json::Value {
    serde_json::to_value(s).expect("skeleton serialises")
}
pub mod cli;
pub mod config;
pub mod eval;
pub mod export;
pub mod fbx;
pub mod live;
