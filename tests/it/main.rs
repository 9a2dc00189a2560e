//! The single integration-test binary of mocapd: one module per area, and the test support they share
//! ([`support`]: virtual suits and gloves on ptys, temp folders, the rng, the checkers).
//!
//! Faults through the real paths (`faults/`, each family checked by one invariant checker), the captured session,
//! accuracy on every clip, the command line, BVH, retargeting and bone mapping on the characters in `tests/data/`,
//! recordings and third-party readers (`tests/checkers/`), live capture, gloves and sinks over pseudo-terminals
//! with real clients, the studio config, FBX in Blender and ufbx, hostile input files through the CLI (what a
//! fuzzer finds becomes a case in `hostile`), and the architecture test. No hardware, no network beyond loopback.
//!
//! Real-time tests assert on content with generous timeouts, never on timing; pty tests whose unplug matters and
//! tests that spawn processes keep out of each other's way through [`support::ptys`] and [`support::forks`].

#![forbid(unsafe_code)]

mod accuracy;
mod architecture;
mod bonemap;
mod bvh;
mod capture;
mod cli;
mod config;
mod faults;
mod fbx;
mod hands;
mod hostile;
mod hotplug;
mod live;
mod live_gloves;
mod live_outputs;
mod offline;
mod outputs;
mod recording;
mod retarget;
mod retarget_quality;
mod ros2;
mod support;
mod vmc;
mod web;
