//! The offline commands stream: `replay`, `replay --export OUT.bvh`, `export`, `replay --character C
//! --export` (GLB, BVH and FBX), `eval`, and `replay` (with `--export`, `--character`, `--out`), `export`
//! and `eval` of a take with gloves, of a
//! 10-minute take peak at about the memory of a 10-second one (the `mocapd` process's VmHWM, read from /proc
//! while it runs; the bound is generous, the whole-take path needed some 1.4 MB per second of take), and the streamed files say what the take holds: its real length in
//! frames, the same bytes from the recorded poses as from the re-solve, a character animation of as many
//! frames, an evaluation of every sample after the clip's start.

use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{write_long_take, GloveSynth, LongTake, SynthOptions};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/motion/cmu_max_131_01_mj_walk.bvh"
);
const CHARACTER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/characters/CesiumMan.glb"
);

fn temp_dir(name: &str) -> crate::support::TempDir {
    crate::support::temp_dir("offline", name)
}

/// Runs mocapd with `args`; its stdout and stderr, and its peak resident memory (kB).
fn run(args: &[&std::ffi::OsStr]) -> (String, u64) {
    let out = std::env::temp_dir().join(format!(
        "mocapd-offline-stdout-{}-{}.txt",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos()
    ));
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .stdout(std::fs::File::create(&out).unwrap())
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
    let text = std::fs::read_to_string(&out).unwrap_or_default();
    let _ = std::fs::remove_file(&out);
    assert!(st.success(), "mocapd {args:?}: {err}");
    (format!("{text}{err}"), peak)
}

fn frames_of(bvh: &Path) -> usize {
    Bvh::from_path(bvh).unwrap().num_frames()
}

/// A GLB's frames: its animation's time accessor's count, after checking the file is whole (its header's
/// length) and the last time is that of the last frame at `rate`.
fn glb_frames(glb: &Path, rate: f64) -> usize {
    let b = std::fs::read(glb).unwrap();
    assert_eq!(&b[..4], b"glTF");
    let word = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap()) as usize;
    assert_eq!(word(8), b.len(), "{}: GLB length", glb.display());
    let json: serde_json::Value = serde_json::from_slice(&b[20..20 + word(12)]).unwrap();
    let bin_len = word(20 + word(12));
    assert_eq!(
        json["buffers"][0]["byteLength"].as_u64().unwrap() as usize,
        bin_len
    );
    // Ours is the last animation (the character keeps its own).
    let anim = json["animations"].as_array().unwrap().last().unwrap();
    let input = anim["samplers"][0]["input"].as_u64().unwrap() as usize;
    let times = &json["accessors"][input];
    let n = times["count"].as_u64().unwrap() as usize;
    let last = times["max"][0].as_f64().unwrap();
    assert!(
        (last - (n - 1) as f64 / rate).abs() < 1e-3 * last.max(1.0),
        "{}: last time {last} for {n} frames",
        glb.display()
    );
    // Every channel has a value per frame.
    for s in anim["samplers"].as_array().unwrap() {
        let out = &json["accessors"][s["output"].as_u64().unwrap() as usize];
        assert_eq!(out["count"].as_u64().unwrap() as usize, n);
    }
    n
}

/// An FBX's key count per curve (its `KeyTime` arrays, decoded), after reading it to its footer.
fn fbx_key_counts(fbx: &Path) -> Vec<usize> {
    use fbxcel::low::v7400::AttributeValue;
    use fbxcel::pull_parser::v7400::attribute::loaders::DirectLoader;
    use fbxcel::pull_parser::v7400::Event;
    let file = std::io::BufReader::new(std::fs::File::open(fbx).unwrap());
    let mut parser = match fbxcel::pull_parser::any::AnyParser::from_seekable_reader(file) {
        Ok(fbxcel::pull_parser::any::AnyParser::V7400(p)) => p,
        _ => panic!("{}: not a 7.4 FBX", fbx.display()),
    };
    let mut counts = Vec::new();
    loop {
        match parser.next_event().unwrap() {
            Event::StartNode(node) => {
                if node.name() == "KeyTime" {
                    match node.attributes().load_next(DirectLoader).unwrap() {
                        Some(AttributeValue::ArrI64(t)) => counts.push(t.len()),
                        v => panic!("{}: KeyTime holds {v:?}", fbx.display()),
                    }
                }
            }
            Event::EndNode => {}
            Event::EndFbx(f) => {
                f.unwrap();
                break;
            }
        }
    }
    counts
}

/// The sample count an `eval` report states.
fn eval_samples(text: &str) -> usize {
    text.lines()
        .find_map(|l| l.split_once(" samples from seq "))
        .and_then(|(n, _)| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no sample count in {text}"))
}

#[test]
fn a_ten_minute_take_replays_and_exports_in_the_memory_of_a_ten_second_one() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("memory");
    let clip = Bvh::from_path(Path::new(CLIP)).unwrap();
    let opts = SynthOptions::default();
    let rate = opts.rate_hz as f64;
    let hand = |f: &str| {
        mocapd::formats::leap::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/data/motion/hand")
                .join(f),
        )
        .unwrap()
    };
    let glove_opts = SynthOptions {
        gloves: Some(GloveSynth {
            left: Some(hand("leap_grab.json")),
            right: Some(hand("leap_HandSplay-110fps.json")),
            ..GloveSynth::new(mocap_drivers::GloveModel::OpenGloves)
        }),
        ..opts.clone()
    };
    let what = [
        "replay",
        "replay --export",
        "export",
        "replay --character --export OUT.glb",
        "replay --character --export OUT.bvh",
        "eval",
        "replay --out COPY",
        "replay (gloves)",
        "replay --export (gloves)",
        "replay --character --export OUT.glb --out COPY (gloves)",
        "export (gloves, re-solved)",
        "eval (gloves)",
        "replay --character --export OUT.fbx",
    ];
    let mut peaks: Vec<(f64, Vec<u64>)> = Vec::new();
    for secs in [10.0, 600.0] {
        let raw = dir.join(format!("raw-{secs}.mcap"));
        let solved = dir.join(format!("solved-{secs}.mcap"));
        let truth = dir.join(format!("truth-{secs}.mcap"));
        for (path, solved, truth) in [
            (&raw, false, false),
            (&solved, true, false),
            (&truth, false, true),
        ] {
            write_long_take(&clip, "walk", &opts, secs, LongTake { solved, truth }, path).unwrap();
        }
        let gloved = dir.join(format!("gloves-{secs}.mcap"));
        let with_truth = LongTake {
            truth: true,
            ..LongTake::default()
        };
        write_long_take(&clip, "walk", &glove_opts, secs, with_truth, &gloved).unwrap();
        let gloved_bvh = dir.join(format!("gloves-{secs}.bvh"));
        let replayed = dir.join(format!("replayed-{secs}.bvh"));
        let exported = dir.join(format!("exported-{secs}.bvh"));
        let glb = dir.join(format!("character-{secs}.glb"));
        let char_bvh = dir.join(format!("character-{secs}.bvh"));
        let char_fbx = dir.join(format!("character-{secs}.fbx"));
        let copy = dir.join(format!("copy-{secs}.mcap"));
        let copied = dir.join(format!("copied-{secs}.bvh"));
        let gloved_glb = dir.join(format!("gloves-character-{secs}.glb"));
        let gloved_copy = dir.join(format!("gloves-copy-{secs}.mcap"));
        let gloved_copied = dir.join(format!("gloves-copied-{secs}.bvh"));
        let gloved_exported = dir.join(format!("gloves-exported-{secs}.bvh"));
        let c = CHARACTER.as_ref();
        let cases: [Vec<&std::ffi::OsStr>; 13] = [
            vec!["replay".as_ref(), raw.as_os_str()],
            vec![
                "replay".as_ref(),
                raw.as_os_str(),
                "--export".as_ref(),
                replayed.as_os_str(),
            ],
            vec![
                "export".as_ref(),
                solved.as_os_str(),
                "--out".as_ref(),
                exported.as_os_str(),
            ],
            vec![
                "replay".as_ref(),
                raw.as_os_str(),
                "--character".as_ref(),
                c,
                "--export".as_ref(),
                glb.as_os_str(),
            ],
            vec![
                "replay".as_ref(),
                raw.as_os_str(),
                "--character".as_ref(),
                c,
                "--export".as_ref(),
                char_bvh.as_os_str(),
            ],
            vec!["eval".as_ref(), truth.as_os_str()],
            vec![
                "replay".as_ref(),
                raw.as_os_str(),
                "--out".as_ref(),
                copy.as_os_str(),
            ],
            vec!["replay".as_ref(), gloved.as_os_str()],
            vec![
                "replay".as_ref(),
                gloved.as_os_str(),
                "--export".as_ref(),
                gloved_bvh.as_os_str(),
            ],
            vec![
                "replay".as_ref(),
                gloved.as_os_str(),
                "--character".as_ref(),
                c,
                "--export".as_ref(),
                gloved_glb.as_os_str(),
                "--out".as_ref(),
                gloved_copy.as_os_str(),
            ],
            vec![
                "export".as_ref(),
                gloved.as_os_str(),
                "--out".as_ref(),
                gloved_exported.as_os_str(),
            ],
            vec!["eval".as_ref(), gloved.as_os_str()],
            vec![
                "replay".as_ref(),
                raw.as_os_str(),
                "--character".as_ref(),
                c,
                "--export".as_ref(),
                char_fbx.as_os_str(),
            ],
        ];
        let mut texts = Vec::new();
        let mut peak = Vec::new();
        for args in &cases {
            let (text, p) = run(args);
            texts.push(text);
            peak.push(p);
        }
        assert!(texts[0].contains(" poses from "), "{}", texts[0]);
        assert!(
            !texts[2].contains("re-solving"),
            "{secs} s take: export did not read the recorded poses: {}",
            texts[2]
        );
        // The take's real length: every sample after the calibration hold, one frame each (within one
        // frame), and the recorded poses export to the very bytes the re-solve does.
        let frames = frames_of(&replayed);
        let hold = opts.hold_s as f64;
        assert!(
            frames as f64 <= secs * rate && frames as f64 >= (secs - hold - 2.0) * rate,
            "{secs} s take: {frames} frames"
        );
        assert_eq!(
            std::fs::read(&replayed).unwrap(),
            std::fs::read(&exported).unwrap(),
            "{secs} s take: export of the recorded poses and replay --export differ"
        );
        // The character's animation: a frame per frame of the performer's.
        assert_eq!(glb_frames(&glb, rate), frames, "{secs} s take: GLB frames");
        assert_eq!(
            frames_of(&char_bvh),
            frames,
            "{secs} s take: character BVH frames"
        );
        assert!(
            texts[3].contains(&format!("{frames} frames at 240.0 Hz on CesiumMan")),
            "{}",
            texts[3]
        );
        let keys = fbx_key_counts(&char_fbx);
        assert!(
            !keys.is_empty() && keys.iter().all(|&k| k == frames),
            "{secs} s take: character FBX keys {keys:?} for {frames} frames"
        );
        // eval: every truth sample from the clip's start on that has a solved pose, within the hold.
        let samples = eval_samples(&texts[5]) as f64;
        assert!(
            samples <= secs * rate && samples >= (secs - hold - 2.0) * rate,
            "{secs} s take: eval of {samples} samples: {}",
            texts[5]
        );
        assert!(texts[5].contains("LeftUpperLeg"), "{}", texts[5]);
        // The copy holds the re-solved poses: exported, they are the replay's frames to the byte.
        let (text, _) = run(&[
            "export".as_ref(),
            copy.as_os_str(),
            "--out".as_ref(),
            copied.as_os_str(),
        ]);
        assert!(!text.contains("re-solving"), "{text}");
        assert_eq!(
            std::fs::read(&replayed).unwrap(),
            std::fs::read(&copied).unwrap(),
            "{secs} s take: the copy's poses export to other frames"
        );
        // The glove take: its real length, and both hands' fingers moving in the frames.
        assert!(texts[7].contains(" poses from "), "{}", texts[7]);
        let g = Bvh::from_path(&gloved_bvh).unwrap();
        let n = g.num_frames();
        assert!(
            n as f64 <= secs * rate && n as f64 >= (secs - hold - 6.0) * rate,
            "{secs} s glove take: {n} frames"
        );
        for name in ["LeftIndexProximal", "RightIndexProximal"] {
            let j = g
                .joints
                .iter()
                .position(|j| j.name == name)
                .unwrap_or_else(|| panic!("no joint {name}"));
            let first = g.local_rotation(0, j);
            assert!(
                (0..n).any(|f| g.local_rotation(f, j).angle_between(first) > 0.2),
                "{secs} s glove take: {name} never moves"
            );
        }
        drop(g);
        // The glove take on the character, a frame per frame; its copy and its re-solved export hold the
        // poses with the hands joined: the same frames to the byte.
        assert_eq!(glb_frames(&gloved_glb, rate), n, "{secs} s glove take: GLB");
        let (text, _) = run(&[
            "export".as_ref(),
            gloved_copy.as_os_str(),
            "--out".as_ref(),
            gloved_copied.as_os_str(),
        ]);
        assert!(!text.contains("re-solving"), "{text}");
        let gloved_frames = std::fs::read(&gloved_bvh).unwrap();
        for (what, f) in [
            ("the copy's export", &gloved_copied),
            ("the re-solved export", &gloved_exported),
        ] {
            assert!(
                std::fs::read(f).unwrap() == gloved_frames,
                "{secs} s glove take: {what} differs from replay --export"
            );
        }
        // eval: the body over the clip (after the gloves' calibration poses too), and a report per glove.
        let samples = eval_samples(&texts[11]) as f64;
        assert!(
            samples <= secs * rate && samples >= (secs - hold - 6.0) * rate,
            "{secs} s glove take: eval of {samples} samples: {}",
            texts[11]
        );
        for glove in ["(left, opengloves)", "(right, opengloves)"] {
            assert!(texts[11].contains(glove), "{}", texts[11]);
        }
        peaks.push((secs, peak));
        for f in [
            &raw,
            &solved,
            &truth,
            &replayed,
            &exported,
            &glb,
            &char_bvh,
            &char_fbx,
            &copy,
            &copied,
            &gloved,
            &gloved_bvh,
            &gloved_glb,
            &gloved_copy,
            &gloved_copied,
            &gloved_exported,
        ] {
            let _ = std::fs::remove_file(f);
        }
    }
    let (short, long) = (&peaks[0].1, &peaks[1].1);
    for (i, what) in what.iter().enumerate() {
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
