//! mocap-solve: the model and the solve of mocapd; a solved pose depends only on device bytes and a calibration.
//!
//! The model is the skeleton ([`skeleton`]), the humanoid it is built as ([`humanoid`]), the hands ([`hand`]), a
//! suit's sensor layout ([`layout`]) and the joints' stages ([`stages`]); the solve is the suit solver
//! ([`solver`]), glove calibration and solve ([`gloves`]) and the pipeline that drives both from driver events
//! ([`pipeline`]). Nothing here opens a file, starts a thread or reads a wall clock: the daemon (`mocapd`) does
//! that and hands this crate bytes, receive times and calibrations. The compiler enforces it: this crate
//! depends on `mocap-drivers` and plain data crates only.

#![forbid(unsafe_code)]

pub mod gloves;
pub mod hand;
pub mod humanoid;
pub mod layout;
pub mod pipeline;
pub mod rng;
pub mod skeleton;
pub mod solver;
pub mod stages;
pub mod stats;
