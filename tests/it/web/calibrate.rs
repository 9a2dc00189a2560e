//! A calibrate action retakes the suit's zeros from the next half second.

use super::*;
use crate::support::temp_dir;
use mocapd::recording::Take;
use mocapd::sinks::feed::Control;
use mocapd::sinks::web::WebConfig;
use std::time::{Duration, Instant};

#[test]
fn a_calibrate_action_retakes_the_suit_zeros_from_the_next_half_second() {
    let tmp = temp_dir("web", "recal");
    let take_path = tmp.join("recal.mcap");
    let (l, expected) = live(
        "cmu_max_jumping_jacks.bvh",
        250,
        4.0,
        false,
        WebConfig::new("127.0.0.1:0", None),
        Some(take_path.clone()),
        None,
    );
    // After the opening T-pose hold calibrated the suit, mid-jump: the new zeros are not the hold's.
    let deadline = Instant::now() + Duration::from_secs(60);
    while l.feed.status().and_then(|s| s.calibration).is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(800));
    assert!(l.feed.request(Control::Calibrate));
    let feed = l.feed.clone();
    let (report, poses, ..) = l.finish(true);
    assert_eq!(
        poses, expected as u64,
        "capture went on while recalibrating"
    );
    let c = report.calibration.expect("calibrated");
    assert_eq!(c.source, "recalibrated (t-pose)");
    let take = Take::open(&take_path).unwrap();
    assert!(
        take.events.iter().any(|e| e["kind"] == "recalibrate"),
        "{:?}",
        take.events
    );
    let last =
        mocap_solve::solver::Calibration::from_json(take.calibration.as_ref().unwrap()).unwrap();
    assert_eq!(
        (&last.zeros, last.source.as_str()),
        (&c.zeros, "recalibrated (t-pose)"),
        "the take has it"
    );
    // Replay calibrates from the take's opening hold: the zeros that were replaced.
    let hold = mocapd::offline::resolve(&take, None)
        .unwrap()
        .calibration
        .unwrap();
    assert_eq!(hold.source, "t-pose hold");
    assert_ne!(hold.zeros, c.zeros, "new zeros");
    assert_eq!(hold.lengths, c.lengths, "limb lengths kept");
    assert!(feed.status().unwrap().message.contains("hold the T-pose"));
    let _ = std::fs::remove_dir_all(&tmp);
}
