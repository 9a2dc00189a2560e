//! No partial outputs: every command that writes a file the user named (`export --out`, `replay --export`,
//! `replay --out`, `replay --character … --export`, `retarget --out`, `synth --out`) leaves, when it fails —
//! a corrupt take, or the disk refusing more bytes mid-way (a file size limit) — no file under that name and an
//! existing file of that name untouched, and no temporary beside it; when it succeeds, the complete file, the
//! same bytes whether or not a file was there before.

use std::path::{Path, PathBuf};
use std::process::Command;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
const TAKE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-wave.mcap");

/// What a command reads: a take (which can be corrupted) or a motion clip.
#[derive(Clone, Copy, PartialEq)]
enum Input {
    Take,
    Clip,
}

/// A command writing `OUT`: its arguments with `IN` and `OUT` standing for the input and the output.
struct Case {
    name: &'static str,
    input: Input,
    args: &'static [&'static str],
    out: &'static str,
    /// Whether an existing file of the output's name is replaced (else refused: takes are never overwritten).
    replaces: bool,
    /// Whether two runs write the same bytes (a take has its creation time in it).
    deterministic: bool,
}

const CASES: &[Case] = &[
    Case {
        name: "export-bvh",
        input: Input::Take,
        args: &["export", "IN", "--out", "OUT"],
        out: "e.bvh",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "export-fbx",
        input: Input::Take,
        args: &["export", "IN", "--out", "OUT"],
        out: "e.fbx",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "replay-export",
        input: Input::Take,
        args: &["replay", "IN", "--export", "OUT"],
        out: "r.bvh",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "replay-out",
        input: Input::Take,
        args: &["replay", "IN", "--out", "OUT"],
        out: "r.mcap",
        replaces: false,
        deterministic: false,
    },
    Case {
        name: "replay-character-glb",
        input: Input::Take,
        args: &["replay", "IN", "--character", "CHAR", "--export", "OUT"],
        out: "c.glb",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "replay-character-bvh",
        input: Input::Take,
        args: &["replay", "IN", "--character", "CHAR", "--export", "OUT"],
        out: "c.bvh",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "replay-character-fbx",
        input: Input::Take,
        args: &["replay", "IN", "--character", "CHAR", "--export", "OUT"],
        out: "c.fbx",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "retarget-gltf",
        input: Input::Clip,
        args: &["retarget", "IN", "--character", "CHAR", "--out", "OUT"],
        out: "t.gltf",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "retarget-bvh",
        input: Input::Clip,
        args: &["retarget", "IN", "--character", "CHAR", "--out", "OUT"],
        out: "t.bvh",
        replaces: true,
        deterministic: true,
    },
    Case {
        name: "synth",
        input: Input::Clip,
        args: &["synth", "IN", "--out", "OUT", "--seconds", "2"],
        out: "s.mcap",
        replaces: false,
        deterministic: false,
    },
];

/// How a run is made to fail.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Failure {
    None,
    /// The take is a copy with its middle overwritten.
    Corrupt,
    /// Writes past 100 kB fail (`ulimit -f`, SIGXFSZ ignored so the write returns EFBIG): a disk giving out
    /// mid-way through the output.
    DiskFull,
}

struct Run {
    ok: bool,
    stderr: String,
}

fn run(case: &Case, dir: &Path, input: &Path, failure: Failure) -> Run {
    let character = format!("{DATA}/characters/CesiumMan.glb");
    let args: Vec<String> = case
        .args
        .iter()
        .map(|a| match *a {
            "IN" => input.display().to_string(),
            "OUT" => case.out.to_string(),
            "CHAR" => character.clone(),
            a => a.to_string(),
        })
        .collect();
    let mut c = if failure == Failure::DiskFull {
        let mut c = Command::new("sh");
        c.arg("-c")
            .arg("trap '' XFSZ; ulimit -f 200; exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_mocapd"));
        c
    } else {
        Command::new(env!("CARGO_BIN_EXE_mocapd"))
    };
    let out = c.args(&args).current_dir(dir).output().unwrap();
    Run {
        ok: out.status.success(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The folder's files other than the inputs.
fn leftovers(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with("input"))
        .collect();
    v.sort();
    v
}

fn corrupt_copy(dir: &Path) -> PathBuf {
    let mut bytes = std::fs::read(TAKE).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x55;
    }
    let p = dir.join("input-corrupt.mcap");
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn a_failed_command_leaves_no_output_and_an_existing_file_untouched_and_success_writes_it_whole() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let clip = PathBuf::from(format!("{DATA}/motion/animdraw_fair1_wave_hello.bvh"));
    let mut checked = 0;
    for case in CASES {
        let dir = crate::support::temp_dir("outputs", case.name);
        let good = match case.input {
            Input::Take => PathBuf::from(TAKE),
            Input::Clip => clip.clone(),
        };
        let out = dir.join(case.out);

        // Success: the complete file, and nothing else.
        let r = run(case, &dir, &good, Failure::None);
        assert!(r.ok, "{}: {}", case.name, r.stderr);
        let fresh = std::fs::read(&out).unwrap();
        assert!(
            fresh.len() > 100 * 1024,
            "{}: {} bytes, more than the size limit below",
            case.name,
            fresh.len()
        );
        assert_eq!(leftovers(&dir), [case.out], "{}", case.name);
        if case.out.ends_with(".mcap") {
            let take = mocapd::recording::Take::open(&out).unwrap();
            assert!(!take.recovered, "{}: a whole take", case.name);
        }

        // Over an existing file: replaced by the same bytes, or (a take) refused with the file untouched.
        std::fs::write(&out, b"the user's file").unwrap();
        let r = run(case, &dir, &good, Failure::None);
        let now = std::fs::read(&out).unwrap();
        if case.replaces {
            assert!(r.ok, "{}: {}", case.name, r.stderr);
            if case.deterministic {
                assert!(
                    now == fresh,
                    "{}: not the same bytes over an existing file",
                    case.name
                );
            } else {
                assert_eq!(now.len(), fresh.len(), "{}", case.name);
            }
        } else {
            assert!(!r.ok, "{}: a take is never overwritten", case.name);
            assert_eq!(now, b"the user's file", "{}", case.name);
        }
        assert_eq!(leftovers(&dir), [case.out], "{}", case.name);

        // Failures, with and without a file of that name.
        let mut failures = vec![Failure::DiskFull];
        if case.input == Input::Take {
            failures.push(Failure::Corrupt);
        }
        for failure in failures {
            let input = match failure {
                Failure::Corrupt => corrupt_copy(&dir),
                _ => good.clone(),
            };
            for existing in [false, true] {
                let _ = std::fs::remove_file(&out);
                if existing {
                    std::fs::write(&out, b"the user's file").unwrap();
                }
                let r = run(case, &dir, &input, failure);
                assert!(!r.ok, "{} {failure:?}: succeeded: {}", case.name, r.stderr);
                assert!(
                    r.stderr.trim().lines().count() <= 3 && r.stderr.contains("error"),
                    "{} {failure:?}: {}",
                    case.name,
                    r.stderr
                );
                if existing {
                    assert_eq!(
                        std::fs::read(&out).unwrap(),
                        b"the user's file",
                        "{} {failure:?}: the existing file changed",
                        case.name
                    );
                    assert_eq!(leftovers(&dir), [case.out], "{} {failure:?}", case.name);
                } else {
                    assert!(
                        leftovers(&dir).is_empty(),
                        "{} {failure:?}: left {:?} ({})",
                        case.name,
                        leftovers(&dir),
                        r.stderr
                    );
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 2 * (CASES.len() + 7));
}

/// Outputs that are not regular files are written in place: `/dev/null` (and so `/dev/stdout`), and a symlink
/// replaces the file it names, the link kept.
#[test]
fn devices_and_symlinks_still_work_as_outputs() {
    let _forks = crate::support::forks();
    let dir = crate::support::temp_dir("outputs", "special");
    let r = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["export", TAKE, "--out", "/dev/null"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let real = dir.join("real.bvh");
    std::fs::write(&real, b"old").unwrap();
    std::os::unix::fs::symlink(&real, dir.join("link.bvh")).unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["export", TAKE, "--out"])
        .arg(dir.join("link.bvh"))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(std::fs::symlink_metadata(dir.join("link.bvh"))
        .unwrap()
        .file_type()
        .is_symlink());
    let text = std::fs::read_to_string(&real).unwrap();
    assert!(
        text.starts_with("HIERARCHY"),
        "{}",
        &text[..20.min(text.len())]
    );
    assert_eq!(leftovers(&dir), ["link.bvh", "real.bvh"]);
}
