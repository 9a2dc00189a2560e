//! A glove unplugged and plugged in again: its link in the watched folder removed, then made again to a new
//! pty. The glove thread reopens it on the folder's event; the take's glove samples are the synthesized
//! stream's (solved alike), with the one gap of the unplug, and the live poses after the reconnect carry the
//! hand of the new connection's samples.

use super::{interrupt, temp_dir, wait_until};
use crate::support::glove::GloveRig;
use crate::support::suit::VirtualSuit;
use mocap_drivers::exo1::{default_layout, EmulatorConfig};
use mocap_drivers::{GloveModel, Hand, SerialTransport};
use mocap_solve::hand::{finger_bone, HandAngles};
use mocap_solve::solver::BONES;
use mocapd::capture;
use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{self, GloveSynth, SynthOptions, SynthOutput};
use mocapd::recording::Take;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A session with a CyberGlove on the right hand (a Leap grab clip), the suit at 250 Hz.
fn synthesize_with_glove(seconds: f32) -> SynthOutput {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/motion");
    let clip = "cmu_max_jumping_jacks.bvh";
    let bvh = Bvh::from_path(&data.join(clip)).unwrap();
    let mut gs = GloveSynth::new(GloveModel::CyberGlove22);
    gs.right = Some(mocapd::formats::leap::load(&data.join("hand/leap_grab.json")).unwrap());
    let mut descriptor = default_layout();
    descriptor.ident.rate_hz = 250;
    let opts = SynthOptions {
        rate_hz: 250,
        seconds: Some(seconds),
        descriptor,
        gloves: Some(gs),
        ..SynthOptions::default()
    };
    synth::synthesize(&bvh, clip, &opts).unwrap()
}

/// The finger bones' local rotations `a` gives the right hand.
fn fingers(a: &HandAngles) -> Vec<glam::Quat> {
    let mut local = [glam::Quat::IDENTITY; BONES];
    a.write_local(Hand::Right, &mut local);
    (0..5)
        .flat_map(|f| (0..3).map(move |s| finger_bone(Hand::Right, f, s)))
        .map(|b| local[b])
        .collect()
}

fn same_angles(a: &HandAngles, b: &HandAngles) -> bool {
    (0..5).all(|f| (0..3).all(|k| (a.flex[f][k] - b.flex[f][k]).abs() <= 1e-5))
        && (0..5).all(|f| (a.abd[f] - b.abd[f]).abs() <= 1e-5)
}

/// A plugged virtual glove: its stop flag, its thread, and our handle on the device end (held while plugged: a
/// pty's master reads as hung up while no device end is open).
type Plugged = (
    Arc<AtomicBool>,
    std::thread::JoinHandle<()>,
    serialport::TTYPort,
);

/// A virtual glove on a new pty, linked into the folder as `link`, playing `values` from `next` on.
fn plug(link: &Path, values: &Arc<Vec<Vec<u16>>>, next: &Arc<AtomicUsize>) -> Plugged {
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let pts = serialport::SerialPort::name(&slave).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (values, next) = (values.clone(), next.clone());
    let source = move |out: &mut [u16]| {
        let k = next.fetch_add(1, Ordering::Relaxed);
        let v = &values[k % values.len()];
        let n = out.len().min(v.len());
        out[..n].copy_from_slice(&v[..n]);
        true
    };
    let thread = GloveRig::new(GloveModel::CyberGlove22).at(100.0).spawn(
        SerialTransport::from_tty(master),
        source,
        stop.clone(),
    );
    std::os::unix::fs::symlink(&pts, link).unwrap();
    (stop, thread, slave)
}

/// Pulls the plug: the glove stops and its end of the pty closes (the daemon's reads hang up), the link goes.
fn unplug(link: &Path, (stop, thread, slave): Plugged) {
    stop.store(true, Ordering::Relaxed);
    thread.join().unwrap();
    drop(slave);
    std::fs::remove_file(link).unwrap();
}

#[test]
fn a_glove_relinked_in_its_watched_folder_reconnects_and_its_hand_goes_on() {
    let dir = temp_dir("glove");
    let s = synthesize_with_glove(20.0);
    let synth_path = dir.join("synth.mcap");
    synth::write_take(&s, &synth_path, "tests/hotplug/gloves.rs").unwrap();
    let synth_take = Take::open(&synth_path).unwrap();
    // The calibration of the whole synthesized take, stored: every glove sample then solves on its own, live
    // and in a replay alike.
    let cal = mocapd::offline::resolve(&synth_take, None)
        .unwrap()
        .calibration
        .unwrap();
    assert_eq!(cal.gloves.len(), 1);
    let cal_path = dir.join("cal.json");
    std::fs::write(&cal_path, cal.to_json().to_string()).unwrap();
    let cal = mocap_solve::solver::Calibration::from_json(&cal.to_json()).unwrap();
    let truth = mocapd::offline::resolve(&synth_take, Some(cal.clone())).unwrap();
    let truth = &truth.gloves[0].solved;
    let g = &mocap_solve::pipeline::glove_devices(&synth_take)[0];
    let values = Arc::new(capture::glove_session(&synth_take, g).unwrap());
    assert_eq!(values.len(), truth.len());

    let _alone = crate::support::alone(); // a mocapd process on ptys of ours
    let (descriptor, samples) =
        capture::suit_session(s.chunks.iter().map(|(_, b)| b.as_slice())).unwrap();
    let cfg = EmulatorConfig {
        descriptor,
        realtime: true,
        boot_log: true,
        t0_us: s.options.suit_t0_us,
        status_every_s: 1.0,
    };
    let (suit_master, suit_slave) = serialport::TTYPort::pair().unwrap();
    let suit_pts = serialport::SerialPort::name(&suit_slave).unwrap();
    let suit = VirtualSuit::spawn(SerialTransport::from_tty(suit_master), samples, true, cfg);
    let gloves = dir.join("gloves");
    std::fs::create_dir_all(&gloves).unwrap();
    let link = gloves.join("glove0");
    let take_path = dir.join("take.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--exo", &suit_pts, "--seconds", "300", "--glove"])
        .arg(format!("cyberglove22:{}:right", link.display()))
        .arg("--calibration")
        .arg(&cal_path)
        .arg("--record")
        .arg(&take_path)
        .current_dir(&dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(suit_slave);
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    let connected = format!("connected on {}", link.display());
    let count = |l: &[String], what: &str| l.iter().filter(|x| x.contains(what)).count();

    let next = Arc::new(AtomicUsize::new(0));
    let glove = plug(&link, &values, &next);
    let first = wait_until(&lines, 120, |l| count(l, &connected) >= 1);
    std::thread::sleep(Duration::from_secs(3));
    unplug(&link, glove);
    let retrying = format!(
        "unplugged; retrying as soon as it appears (inotify on {}",
        gloves.display()
    );
    let unplugged = wait_until(&lines, 60, |l| count(l, &retrying) >= 1);
    std::thread::sleep(Duration::from_millis(500));
    let replugged_ns = crate::support::wall_ns();
    let glove = plug(&link, &values, &next);
    let second = wait_until(&lines, 60, |l| count(l, &connected) >= 2);
    std::thread::sleep(Duration::from_secs(3));
    let status = interrupt(&mut child);
    unplug(&link, glove);
    let _ = suit.finish();
    let stderr = lines.lock().unwrap().join("\n");
    assert!(first, "the glove never connected:\n{stderr}");
    assert!(unplugged, "no unplug seen, or not watched:\n{stderr}");
    assert!(second, "the glove never reconnected:\n{stderr}");
    assert!(status.success(), "exit {status:?}:\n{stderr}");

    // The take's glove samples, solved with the stored calibration, are the synthesized stream's in order:
    // one run before the unplug, one after, continuing where the first stopped (a few samples in flight when
    // the pty closed may be lost).
    let take = Take::open(&take_path).unwrap();
    let live = mocapd::offline::resolve(&take, Some(cal)).unwrap();
    assert_eq!(live.gloves.len(), 1, "{stderr}");
    let (samples, garbage, source) = (
        live.gloves[0].samples,
        live.gloves[0].garbage,
        live.gloves[0]
            .calibration
            .as_ref()
            .map(|c| c.source.clone()),
    );
    let live = &live.gloves[0].solved;
    let mut at = Vec::with_capacity(live.len());
    let mut j = 0;
    for h in live {
        while j < truth.len() && !same_angles(&truth[j].angles, &h.angles) {
            j += 1;
        }
        assert!(
            j < truth.len(),
            "live glove sample {} (of {}) is not the synthesized stream's next",
            h.seq,
            live.len()
        );
        at.push(j);
        j += 1;
    }
    let before = live.iter().filter(|h| h.rx_ns < replugged_ns).count();
    let after = live.len() - before;
    assert!(
        before > 100 && after > 100,
        "{before} + {after} samples solved of {samples} ({garbage} bytes garbage, calibration {source:?}):\n{stderr}"
    );
    let jumps: Vec<usize> = at
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d != 1)
        .collect();
    assert!(
        jumps.len() <= 1 && jumps.iter().all(|d| *d <= 20),
        "the stream has gaps {jumps:?} besides the unplug's"
    );
    // The live poses after the reconnect carry the new connection's hand: each one's right fingers are those of
    // a sample received since.
    let since = live[before].rx_ns + 50_000_000;
    let hands: Vec<Vec<glam::Quat>> = live[before..].iter().map(|h| fingers(&h.angles)).collect();
    let right: Vec<usize> = (0..5)
        .flat_map(|f| (0..3).map(move |s| finger_bone(Hand::Right, f, s)))
        .collect();
    let mut checked = 0;
    for (p, t) in take.solved.iter().zip(&take.solved_log_ns) {
        if *t < since {
            continue;
        }
        let ok = hands.iter().any(|h| {
            right.iter().zip(h).all(|(b, q)| {
                (glam::Vec4::from(p.rotations[*b]) - glam::Vec4::from(*q))
                    .abs()
                    .max_element()
                    <= 1e-5
            })
        });
        assert!(
            ok,
            "pose {} has a hand no sample since the reconnect gave",
            p.seq
        );
        checked += 1;
    }
    assert!(checked > 250, "{checked} poses after the reconnect");
    let _ = std::fs::remove_dir_all(&dir);
}
