//! The rig of the "a sink that cannot keep up costs the capture nothing" tests (VMC, ROS 2): 4 s of jumping jacks
//! from a 1000 Hz suit over a pty, recorded, every pose pushed into the caller's sinks; the capture's report and
//! the take, checked to hold every sample.

use super::suit::VirtualSuit;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::SerialTransport;
use mocapd::capture::{self, CaptureOptions, CaptureReport};
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, SynthOptions};
use mocapd::recording::Take;
use mocapd::sinks::Sinks;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// Captures the session into `sinks` (`realtime`: the suit paced at 1000 Hz, else as fast as the pty goes),
/// recording `take_path`; asserts that no sample was lost or dropped by the recorder and that the take holds
/// every pose, in order.
pub(crate) fn capture_1000_hz(
    sinks: &mut Sinks,
    realtime: bool,
    take_path: &Path,
) -> (CaptureReport, Take) {
    let bvh = Bvh::from_path(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/motion/cmu_max_jumping_jacks.bvh"),
    )
    .unwrap();
    let mut descriptor = default_layout();
    descriptor.ident.rate_hz = 1000;
    let opts = SynthOptions {
        rate_hz: 1000,
        seconds: Some(4.0),
        descriptor,
        ..SynthOptions::default()
    };
    let s = synth::synthesize(&bvh, "jumping jacks", &opts).unwrap();
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    let expected = samples.len();
    let cfg = EmulatorConfig {
        descriptor,
        realtime,
        boot_log: true,
        t0_us: s.options.suit_t0_us,
        status_every_s: 1.0,
    };
    let (host, emulator) = VirtualSuit::on_pty(samples, false, cfg);
    let opts = CaptureOptions {
        record: Some(take_path.to_path_buf()),
        seconds: Some(120.0),
        quiet: true,
        port: "pty".into(),
        sink_stats: sinks.stats(),
        ..CaptureOptions::default()
    };
    let done = AtomicBool::new(false);
    let mut poses = 0usize;
    let report = capture::capture(SerialTransport::from_tty(host), &opts, &done, &mut |p| {
        sinks.push(p);
        poses += 1;
        if poses == expected {
            done.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    emulator.finish();
    assert_eq!(report.samples, expected as u64, "{report:?}");
    assert_eq!(
        (report.lost_samples, report.recorder_drops),
        (0, 0),
        "{report:?}"
    );
    let take = Take::open(take_path).unwrap();
    assert_eq!(take.solved.len(), expected, "every pose recorded");
    assert!(take.solved.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    (report, take)
}
