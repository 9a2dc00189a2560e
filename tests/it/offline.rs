//! The offline commands stream: `replay`, `replay --export OUT.bvh` and `export` of a 10-minute take peak at
//! about the memory of a 10-second one (the `mocapd` process's VmHWM, read from /proc while it runs; the
//! bound is generous, the whole-take path needed some 1.4 MB per second of take), and the streamed files say
//! what the take holds: its real length in frames, the same bytes from the recorded poses as from the
//! re-solve.

use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{write_long_take, LongTake, SynthOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/motion/cmu_max_131_01_mj_walk.bvh"
);

fn temp_dir(name: &str) -> PathBuf {
    crate::support::temp_dir("offline", name)
}

/// Runs mocapd with `args`; its stderr and peak resident memory (kB).
fn run(args: &[&std::ffi::OsStr]) -> (String, u64) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = format!("/proc/{}/status", child.id());
    let mut peak = 0u64;
    let st = loop {
        if let Ok(s) = std::fs::read_to_string(&status) {
            if let Some(kb) = s
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            {
                peak = peak.max(kb);
            }
        }
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(st.success(), "mocapd {args:?}: {err}");
    (err, peak)
}

fn frames_of(bvh: &Path) -> usize {
    Bvh::from_path(bvh).unwrap().num_frames()
}

#[test]
fn a_ten_minute_take_replays_and_exports_in_the_memory_of_a_ten_second_one() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("memory");
    let clip = Bvh::from_path(Path::new(CLIP)).unwrap();
    let opts = SynthOptions::default();
    let rate = opts.rate_hz as f64;
    let mut peaks: Vec<(f64, [u64; 3])> = Vec::new();
    for secs in [10.0, 600.0] {
        let raw = dir.join(format!("raw-{secs}.mcap"));
        let solved = dir.join(format!("solved-{secs}.mcap"));
        write_long_take(&clip, "walk", &opts, secs, LongTake::default(), &raw).unwrap();
        write_long_take(
            &clip,
            "walk",
            &opts,
            secs,
            LongTake { solved: true },
            &solved,
        )
        .unwrap();
        let replayed = dir.join(format!("replayed-{secs}.bvh"));
        let exported = dir.join(format!("exported-{secs}.bvh"));
        let (text, replay) = run(&["replay".as_ref(), raw.as_os_str()]);
        assert!(text.contains(" poses from "), "{text}");
        let (_, replay_export) = run(&[
            "replay".as_ref(),
            raw.as_os_str(),
            "--export".as_ref(),
            replayed.as_os_str(),
        ]);
        let (text, export) = run(&[
            "export".as_ref(),
            solved.as_os_str(),
            "--out".as_ref(),
            exported.as_os_str(),
        ]);
        assert!(
            !text.contains("re-solving"),
            "{secs} s take: export did not read the recorded poses: {text}"
        );
        // The take's real length: every sample after the calibration hold, one frame each (within one
        // frame), and the recorded poses export to the very bytes the re-solve does.
        let frames = frames_of(&replayed) as f64;
        let hold = opts.hold_s as f64;
        assert!(
            frames <= secs * rate && frames >= (secs - hold - 2.0) * rate,
            "{secs} s take: {frames} frames"
        );
        assert_eq!(
            std::fs::read(&replayed).unwrap(),
            std::fs::read(&exported).unwrap(),
            "{secs} s take: export of the recorded poses and replay --export differ"
        );
        peaks.push((secs, [replay, replay_export, export]));
        for f in [&raw, &solved, &replayed, &exported] {
            let _ = std::fs::remove_file(f);
        }
    }
    let (short, long) = (peaks[0].1, peaks[1].1);
    for (i, what) in ["replay", "replay --export", "export"].iter().enumerate() {
        // Generous: half again the short take's peak (at least 20 MB) plus 16 MB; the whole-take path took
        // some 800 MB more for the ten minutes.
        let bound = short[i].max(20 * 1024) * 3 / 2 + 16 * 1024;
        eprintln!(
            "{what}: peak {} kB (10 s) vs {} kB (10 min)",
            short[i], long[i]
        );
        assert!(
            long[i] <= bound,
            "{what}: peak {} kB for 10 min against {} kB for 10 s",
            long[i],
            short[i]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
