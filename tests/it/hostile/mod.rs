//! Hostile and truncated input files through the command line (issue 6): every reader the CLI
//! exposes (BVH, glTF/GLB, MCAP takes, calibration JSON, bone map TOML, Leap JSON) is fed empty,
//! cut, wrong-magic, absurd-count, deeply nested, non-UTF-8 and non-finite inputs. Each run must
//! exit with a non-zero code (not a signal: no panic, abort or OOM kill), print exactly one line on
//! stderr that starts with `error: ` and names the file, and finish well within a timeout.
//! Regressions found by the fuzzers (`fuzz/`) are at the end, run through the library.
//!
//! `cargo test --release --test hostile -- --nocapture` prints the input → message table.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod bvh;
mod fuzz;
mod gltf;
mod inputs;
mod takes;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
const TIMEOUT: Duration = Duration::from_secs(60);

fn motion(name: &str) -> String {
    format!("{DATA}/motion/{name}")
}

fn character(name: &str) -> String {
    format!("{DATA}/characters/{name}")
}

/// This test's folder of hostile inputs: one per test (its thread, named after the test), made at first use and
/// removed when the test's thread ends (a [`crate::support::temp_dir`] guard held by the thread), so a run
/// leaves nothing in the temp folder.
fn dir() -> PathBuf {
    thread_local! {
        static D: std::cell::RefCell<Option<crate::support::TempDir>> = const { std::cell::RefCell::new(None) };
    }
    D.with(|d| {
        d.borrow_mut()
            .get_or_insert_with(|| {
                let t = std::thread::current();
                let name: String = t
                    .name()
                    .unwrap_or("main")
                    .chars()
                    .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
                    .collect();
                crate::support::temp_dir("hostile", &name)
            })
            .to_path_buf()
    })
}

fn write(name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn out(name: &str) -> String {
    dir().join(name).to_str().unwrap().to_owned()
}

struct Run {
    code: Option<i32>,
    stderr: String,
    took: Duration,
}

fn mocapd(args: &[&str]) -> Run {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .env_remove("MOCAPD_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run mocapd");
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        s
    });
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > TIMEOUT {
            let _ = child.kill();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let stderr = String::from_utf8_lossy(&reader.join().unwrap()).into_owned();
    Run {
        code: status.code(),
        stderr,
        took: start.elapsed(),
    }
}

/// A small valid take (0.3 s of jumping jacks, two CyberGloves), made once per test (in its folder).
fn small_take() -> PathBuf {
    let p = dir().join("small.mcap");
    if p.exists() {
        return p;
    }
    let hand = motion("hand/leap_grab.json");
    let r = mocapd(&[
        "synth",
        &motion("cmu_max_jumping_jacks.bvh"),
        "--seconds",
        "0.3",
        "--left-hand",
        &hand,
        "--right-hand",
        &hand,
        "--glove",
        "cyberglove22",
        "--out",
        p.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "synth failed: {}", r.stderr);
    p
}

/// Runs every command with `file` in it; returns the problems found (empty: all good) and prints
/// the message.
fn expect_error(label: &str, file: &Path, commands: &[Vec<String>]) -> Vec<String> {
    let name = file.file_name().unwrap().to_string_lossy().into_owned();
    let mut problems = Vec::new();
    for args in commands {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = mocapd(&args);
        let lines: Vec<&str> = r.stderr.trim().lines().collect();
        let what = format!("{label} [{}]", args[0]);
        eprintln!(
            "| {what} | `{}` |",
            r.stderr.trim().replace(dir().to_str().unwrap(), "…")
        );
        if r.took >= TIMEOUT {
            problems.push(format!("{what}: still running after {TIMEOUT:?}"));
            continue;
        }
        match r.code {
            None => problems.push(format!("{what}: killed by a signal: {}", r.stderr)),
            Some(0) => problems.push(format!("{what}: succeeded: {}", r.stderr)),
            Some(101) => problems.push(format!("{what}: panicked: {}", r.stderr)),
            Some(_) => {}
        }
        if lines.len() != 1 {
            problems.push(format!(
                "{what}: {} lines on stderr: {}",
                lines.len(),
                r.stderr
            ));
        } else if !lines[0].starts_with("error: ") || !lines[0].contains(&name) {
            problems.push(format!("{what}: not `error: {name}: ...`: {}", lines[0]));
        }
    }
    problems
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn report(problems: Vec<String>) {
    assert!(
        problems.is_empty(),
        "{} problems:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

/// `bytes` cut at several points (never at 0 or the whole).
fn cuts(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let n = bytes.len();
    [1, n / 10, n / 3, n / 2, 2 * n / 3, n - n / 100 - 1, n - 1]
        .into_iter()
        .filter(|&c| c > 0 && c < n)
        .map(|c| (format!("cut at {c} of {n}"), bytes[..c].to_vec()))
        .collect()
}

fn bvh_commands(f: &Path) -> Vec<Vec<String>> {
    let f = f.to_str().unwrap();
    vec![
        args(&[
            "retarget",
            f,
            "--character",
            &character("RiggedFigure.glb"),
            "--out",
            &out("r.glb"),
        ]),
        args(&["synth", f, "--out", &out("s.mcap")]),
        args(&[
            "retarget",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--character",
            f,
            "--out",
            &out("r.bvh"),
        ]),
    ]
}

fn take_commands(f: &Path) -> Vec<Vec<String>> {
    let f = f.to_str().unwrap();
    vec![
        args(&["replay", f]),
        args(&["export", f, "--out", &out("e.bvh")]),
        args(&["eval", f]),
    ]
}
