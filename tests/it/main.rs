//! The single integration-test binary of mocapd: one module per area, and the test support they share
//! ([`support`]: virtual suits and gloves on ptys, temp folders, the rng, the checkers).
//!
//! Real-time tests assert on content with generous timeouts, never on timing; pty tests whose unplug matters and
//! tests that spawn processes keep out of each other's way through [`support::ptys`] and [`support::forks`].

#![forbid(unsafe_code)]

mod accuracy;
mod bonemap;
mod bvh;
mod capture;
mod cli;
mod config;
mod faults;
mod fbx;
mod hands;
mod hostile;
mod live;
mod live_gloves;
mod live_outputs;
mod recording;
mod retarget;
mod retarget_quality;
mod support;
mod vmc;
mod web;
