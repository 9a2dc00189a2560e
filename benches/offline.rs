//! The offline commands on long takes: `replay`, `replay --export OUT.bvh`, `export --out OUT.bvh` (a take
//! with recorded poses), `replay --character C --export OUT.glb` and `OUT.bvh` (CesiumMan) and `eval` (a take
//! with ground truth) on takes of 10 s, 134 s and one hour, written into a temporary folder by
//! [`mocapd::offline::synth::write_long_take`]. For each: wall time, times real time, and the peak resident memory of
//! the `mocapd` process (`/usr/bin/time`'s maximum resident set, or without it its VmHWM read from /proc while
//! it runs). With `MOCAPD_BASELINE=/path/to/mocapd`
//! (e.g. the binary of an older tree) the same commands run with that binary in the same rounds, and the
//! report gives the ratios. A take with two OpenGloves (and ground truth) of each length runs `replay`,
//! `replay --export OUT.bvh`, `replay --out COPY`, `export` and `eval` too. Last, each command's peak on the
//! longest take over its peak on the shortest (memory that grows with the take shows there).
//!
//! Run with `cargo bench --bench offline` (`MOCAPD_BENCH_SECONDS=10,134,3600` sets the take lengths;
//! `MOCAPD_BENCH_DIR=DIR` writes the takes there and keeps them).

use mocapd::formats::bvh::Bvh;
use mocapd::offline::synth::{write_long_take, GloveSynth, LongTake, SynthOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/motion/cmu_max_131_01_mj_walk.bvh"
);

/// The character of the `--character` rows.
const CHARACTER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/characters/CesiumMan.glb"
);

/// Rounds per command (best of).
const ROUNDS: usize = 3;

/// What `/usr/bin/time` prints the peak resident memory after (see [`command`]).
const PEAK: &str = "mocapd-peak-kb ";

/// The command running `bin` with `args`: under `/usr/bin/time` when there is one, whose figure is the peak
/// the kernel kept for the process (sampling VmHWM misses the last milliseconds of a short run: the 10 s
/// take's exports peak as they end).
fn command(bin: &Path, args: &[std::ffi::OsString]) -> Command {
    let time = Path::new("/usr/bin/time");
    if time.exists() {
        let mut c = Command::new(time);
        c.arg("-f").arg(format!("{PEAK}%M")).arg(bin).args(args);
        c
    } else {
        let mut c = Command::new(bin);
        c.args(args);
        c
    }
}

/// Runs `cmd` to completion; its wall time and peak resident memory (kB: `/usr/bin/time`'s, else VmHWM
/// sampled every 2 ms), or the last line of its error output if it failed.
fn measured(cmd: &mut Command) -> Result<(Duration, u64), String> {
    let t = Instant::now();
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn mocapd");
    let status = format!("/proc/{}/status", child.id());
    let mut peak = 0u64;
    loop {
        if let Ok(s) = std::fs::read_to_string(&status) {
            if let Some(kb) = s
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            {
                peak = peak.max(kb);
            }
        }
        if let Some(st) = child.try_wait().expect("wait") {
            let elapsed = t.elapsed();
            let mut err = String::new();
            use std::io::Read;
            if let Some(mut e) = child.stderr.take() {
                let _ = e.read_to_string(&mut err);
            }
            let timed = err
                .lines()
                .find_map(|l| l.strip_prefix(PEAK))
                .and_then(|v| v.trim().parse::<u64>().ok());
            if !st.success() {
                let mut own = err
                    .lines()
                    .filter(|l| !l.starts_with(PEAK) && !l.starts_with("Command exited"));
                return Err(own.next_back().unwrap_or("failed").to_owned());
            }
            return Ok((elapsed, timed.unwrap_or(peak)));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Where the takes go, and whether they are kept.
fn take_dir() -> (PathBuf, bool) {
    let (d, keep) = match std::env::var_os("MOCAPD_BENCH_DIR") {
        Some(d) => (PathBuf::from(d), true),
        None => (
            std::env::temp_dir().join(format!("mocapd-bench-offline-{}", std::process::id())),
            false,
        ),
    };
    std::fs::create_dir_all(&d).expect("take folder");
    (d, keep)
}

type Run = Result<(Duration, u64), String>;

struct Row {
    what: String,
    seconds: f64,
    new: (Duration, u64),
    old: Option<Run>,
}

/// The best time and the highest peak of the runs, or the first failure.
fn best(runs: &[Run]) -> Run {
    let ok: Vec<(Duration, u64)> = runs.iter().cloned().collect::<Result<_, _>>()?;
    Ok((
        ok.iter().map(|r| r.0).min().ok_or("no runs")?,
        ok.iter().map(|r| r.1).max().ok_or("no runs")?,
    ))
}

fn main() {
    let lengths: Vec<f64> = std::env::var("MOCAPD_BENCH_SECONDS")
        .unwrap_or_else(|_| "10,134,3600".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let baseline = std::env::var_os("MOCAPD_BASELINE").map(PathBuf::from);
    let ours = PathBuf::from(env!("CARGO_BIN_EXE_mocapd"));
    let (dir, keep) = take_dir();
    let clip = Bvh::from_path(Path::new(CLIP)).expect("clip");
    let opts = SynthOptions::default();
    let hand = |f: &str| {
        mocapd::formats::leap::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/data/motion/hand")
                .join(f),
        )
        .expect("hand clip")
    };
    let glove_opts = SynthOptions {
        gloves: Some(GloveSynth {
            left: Some(hand("leap_grab.json")),
            right: Some(hand("leap_HandSplay-110fps.json")),
            ..GloveSynth::new(mocap_drivers::GloveModel::OpenGloves)
        }),
        ..opts.clone()
    };
    let mut rows = Vec::new();
    for &secs in &lengths {
        let raw = dir.join(format!("take-{secs}s.mcap"));
        let solved = dir.join(format!("take-{secs}s-solved.mcap"));
        // A kept folder from an earlier run: its takes are made again (a take is never overwritten in place).
        for p in [&raw, &solved] {
            let _ = std::fs::remove_file(p);
        }
        let t = Instant::now();
        write_long_take(&clip, "walk", &opts, secs, LongTake::default(), &raw).expect("take");
        write_long_take(
            &clip,
            "walk",
            &opts,
            secs,
            LongTake {
                solved: true,
                truth: false,
            },
            &solved,
        )
        .expect("take");
        let truth = dir.join(format!("take-{secs}s-truth.mcap"));
        let _ = std::fs::remove_file(&truth);
        write_long_take(
            &clip,
            "walk",
            &opts,
            secs,
            LongTake {
                solved: false,
                truth: true,
            },
            &truth,
        )
        .expect("take");
        eprintln!(
            "wrote {secs} s takes ({} and {} bytes) in {:.1} s",
            std::fs::metadata(&raw).map(|m| m.len()).unwrap_or(0),
            std::fs::metadata(&solved).map(|m| m.len()).unwrap_or(0),
            t.elapsed().as_secs_f64()
        );
        let gloved = dir.join(format!("take-{secs}s-gloves.mcap"));
        let _ = std::fs::remove_file(&gloved);
        let with_truth = LongTake {
            solved: false,
            truth: true,
        };
        write_long_take(&clip, "walk", &glove_opts, secs, with_truth, &gloved).expect("take");
        let out = dir.join("out.bvh");
        let glb = dir.join("out.glb");
        let copy = dir.join("copy.mcap");
        let character: std::ffi::OsString = CHARACTER.into();
        let commands: Vec<(&str, Vec<std::ffi::OsString>)> = vec![
            ("replay", vec!["replay".into(), raw.clone().into()]),
            (
                "replay --export OUT.bvh",
                vec![
                    "replay".into(),
                    raw.clone().into(),
                    "--export".into(),
                    out.clone().into(),
                ],
            ),
            (
                "export --out OUT.bvh (recorded poses)",
                vec![
                    "export".into(),
                    solved.clone().into(),
                    "--out".into(),
                    out.clone().into(),
                ],
            ),
            (
                "replay --character C --export OUT.glb",
                vec![
                    "replay".into(),
                    raw.clone().into(),
                    "--character".into(),
                    character.clone(),
                    "--export".into(),
                    glb.clone().into(),
                ],
            ),
            (
                "replay --character C --export OUT.bvh",
                vec![
                    "replay".into(),
                    raw.clone().into(),
                    "--character".into(),
                    character.clone(),
                    "--export".into(),
                    out.clone().into(),
                ],
            ),
            (
                "eval (re-solved, with truth)",
                vec!["eval".into(), truth.clone().into()],
            ),
            (
                "replay --out COPY",
                vec![
                    "replay".into(),
                    raw.clone().into(),
                    "--out".into(),
                    copy.clone().into(),
                ],
            ),
            (
                "replay (gloves)",
                vec!["replay".into(), gloved.clone().into()],
            ),
            (
                "replay --export OUT.bvh (gloves)",
                vec![
                    "replay".into(),
                    gloved.clone().into(),
                    "--export".into(),
                    out.clone().into(),
                ],
            ),
            (
                "replay --out COPY (gloves)",
                vec![
                    "replay".into(),
                    gloved.clone().into(),
                    "--out".into(),
                    copy.clone().into(),
                ],
            ),
            (
                "export --out OUT.bvh (gloves, re-solved)",
                vec![
                    "export".into(),
                    gloved.clone().into(),
                    "--out".into(),
                    out.clone().into(),
                ],
            ),
            ("eval (gloves)", vec!["eval".into(), gloved.clone().into()]),
        ];
        for (what, args) in commands {
            let mut new = Vec::new();
            let mut old = Vec::new();
            for round in 0..ROUNDS {
                let mut bins = vec![(&ours, &mut new)];
                if let Some(b) = &baseline {
                    bins.push((b, &mut old));
                }
                if round % 2 == 1 {
                    bins.reverse();
                }
                for (bin, runs) in bins {
                    // A baseline that failed (or a long take on it) is not run again.
                    let again = runs.last().is_none_or(|r: &Run| r.is_ok())
                        && (round == 0 || bin == &ours || secs <= 600.0);
                    if again {
                        // A take is never overwritten: the copy of the run before goes first.
                        let _ = std::fs::remove_file(&copy);
                        runs.push(measured(&mut command(bin, &args)));
                    }
                }
            }
            rows.push(Row {
                what: what.into(),
                seconds: secs,
                new: best(&new).unwrap_or_else(|e| panic!("{what} on the {secs} s take: {e}")),
                old: (!old.is_empty()).then(|| best(&old)),
            });
        }
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&glb);
        let _ = std::fs::remove_file(&copy);
        if !keep {
            for p in [&raw, &solved, &truth, &gloved] {
                let _ = std::fs::remove_file(p);
            }
        }
    }
    println!(
        "== offline commands, best of {ROUNDS} (time) and peak RSS{}",
        if baseline.is_some() {
            "; baseline = MOCAPD_BASELINE, same rounds"
        } else {
            ""
        }
    );
    for r in &rows {
        let x = r.seconds / r.new.0.as_secs_f64();
        print!(
            "{:>6} s take  {:<40} {:>8.3} s {:>8.0}× real time {:>7.1} MB",
            r.seconds,
            r.what,
            r.new.0.as_secs_f64(),
            x,
            r.new.1 as f64 / 1024.0
        );
        if let Some(Err(e)) = &r.old {
            print!("  | baseline failed: {e}");
        }
        if let Some(Ok(o)) = r.old {
            print!(
                "  | baseline {:>8.3} s {:>7.1} MB  (time ×{:.2}, memory ×{:.2})",
                o.0.as_secs_f64(),
                o.1 as f64 / 1024.0,
                r.new.0.as_secs_f64() / o.0.as_secs_f64(),
                r.new.1 as f64 / o.1.max(1) as f64
            );
        }
        println!();
    }
    // Each command's peak on the longest take over its peak on the shortest (and the baseline's).
    let (short, long) = (
        lengths.iter().copied().fold(f64::INFINITY, f64::min),
        lengths.iter().copied().fold(0.0, f64::max),
    );
    if long > short {
        println!("== peak RSS, {long} s take over {short} s take");
        for r in rows.iter().filter(|r| r.seconds == long) {
            let Some(s) = rows.iter().find(|s| s.seconds == short && s.what == r.what) else {
                continue;
            };
            print!(
                "{:<40} {:>7.1} MB / {:>7.1} MB = ×{:.3}",
                r.what,
                r.new.1 as f64 / 1024.0,
                s.new.1 as f64 / 1024.0,
                r.new.1 as f64 / s.new.1.max(1) as f64
            );
            if let (Some(Ok(lo)), Some(Ok(so))) = (&r.old, &s.old) {
                print!(
                    "  | baseline {:>7.1} MB / {:>7.1} MB = ×{:.3}",
                    lo.1 as f64 / 1024.0,
                    so.1 as f64 / 1024.0,
                    lo.1 as f64 / so.1.max(1) as f64
                );
            }
            println!();
        }
    }
    if !keep {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
