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
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
const TIMEOUT: Duration = Duration::from_secs(60);

fn motion(name: &str) -> String {
    format!("{DATA}/motion/{name}")
}

fn character(name: &str) -> String {
    format!("{DATA}/characters/{name}")
}

fn dir() -> &'static Path {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("mocapd-hostile-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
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

/// A small valid take (0.3 s of jumping jacks, two CyberGloves), made once.
fn small_take() -> &'static Path {
    static T: OnceLock<PathBuf> = OnceLock::new();
    T.get_or_init(|| {
        let p = dir().join("small.mcap");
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
    })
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

// ---------------------------------------------------------------------------------------------
// BVH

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

const TINY_HIERARCHY: &str = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\tJOINT Spine\n\t{\n\t\tOFFSET 0 1 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t}\n\t}\n}\n";

fn hostile_bvh() -> Vec<(String, Vec<u8>)> {
    let good = std::fs::read(motion("cmu_max_jumping_jacks.bvh")).unwrap();
    let mut v: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        ("wrong magic".into(), b"HIERARCHX\nROOT a\n{\n}\n".to_vec()),
        ("binary garbage".into(), (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect()),
        (
            "Frames: 4000000000".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 4000000000\nFrame Time: 0.033\n0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "Frames: 2^64".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 18446744073709551616\nFrame Time: 0.033\n").into_bytes(),
        ),
        (
            "CHANNELS 99999".into(),
            b"HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 99999 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: 1\n0\n".to_vec(),
        ),
        ("deep nesting 100000".into(), {
            let mut s = String::from("HIERARCHY\nROOT j\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n");
            for _ in 0..100_000 {
                s.push_str("JOINT j\n{\nOFFSET 0 1 0\n");
            }
            s.push_str(&"}\n".repeat(100_001));
            s.push_str("MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0\n");
            s.into_bytes()
        }),
        ("non-UTF-8".into(), {
            let mut b = TINY_HIERARCHY.as_bytes().to_vec();
            b.extend_from_slice(b"MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 \xff\xfe 0 0 0 0 0 0\n");
            b
        }),
        (
            "NaN value".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 NaN 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "inf offset".into(),
            TINY_HIERARCHY.replace("OFFSET 0 1 0\n\t\tCHANNELS", "OFFSET 0 inf 0\n\t\tCHANNELS").into_bytes(),
        ),
        (
            "1e39 value (f32 overflow)".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 1e39 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "Frame Time: NaN".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: NaN\n0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "too many values in a row".into(),
            format!("{TINY_HIERARCHY}MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 0 0 0 0 0 0 0\n").into_bytes(),
        ),
        (
            "unbalanced braces".into(),
            TINY_HIERARCHY.trim_end().trim_end_matches('}').as_bytes().to_vec(),
        ),
    ];
    // The real clip, played at an absurd or zero frame time.
    let text = String::from_utf8(good.clone()).unwrap();
    let (head, _) = text.split_once("Frames:").unwrap();
    let rows: Vec<&str> = text.lines().rev().take(2).collect();
    for ft in ["1e300", "0"] {
        let s = format!(
            "{head}Frames: 2\nFrame Time: {ft}\n{}\n{}\n",
            rows[1], rows[0]
        );
        v.push((format!("humanoid clip, Frame Time: {ft}"), s.into_bytes()));
    }
    // A cut that leaves a complete file (the last newline) is not hostile.
    v.extend(
        cuts(&good).into_iter().filter(|(_, b)| {
            mocapd::formats::bvh::Bvh::parse(&String::from_utf8_lossy(b)).is_err()
        }),
    );
    v
}

#[test]
fn hostile_bvh_files_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, bytes)) in hostile_bvh().into_iter().enumerate() {
        let f = write(&format!("bad{i}.bvh"), &bytes);
        let mut cmds = bvh_commands(&f);
        // The character loader reads the hierarchy only: a valid hierarchy with broken motion
        // still fails there (the whole file must parse), so every command applies.
        if label.starts_with("humanoid clip") {
            // Its hierarchy and motion parse; only the commands that play it must refuse.
            cmds.truncate(2);
        }
        problems.extend(expect_error(&format!("BVH {label}"), &f, &cmds));
    }
    report(problems);
}

// ---------------------------------------------------------------------------------------------
// glTF / GLB

fn character_commands(f: &Path) -> Vec<Vec<String>> {
    let f = f.to_str().unwrap();
    let take = small_take().to_str().unwrap().to_owned();
    vec![
        args(&[
            "retarget",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--character",
            f,
            "--out",
            &out("c.glb"),
        ]),
        args(&[
            "replay",
            &take,
            "--character",
            f,
            "--export",
            &out("c2.glb"),
        ]),
        args(&["eval", &take, "--character", f]),
    ]
}

fn b64(data: &[u8]) -> String {
    const B: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            s.push(if k <= c.len() {
                B[((n >> (18 - 6 * k)) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    s
}

/// A two-joint skinned glTF whose inverse bind matrix accessor and node tree are given.
fn skinned_gltf(accessor: &str, buffer_bytes: usize, nodes: &str) -> String {
    let buf = vec![0u8; buffer_bytes];
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
"nodes":{nodes},
"skins":[{{"joints":[0,1],"inverseBindMatrices":0}}],
"accessors":[{accessor}],
"bufferViews":[{{"buffer":0,"byteLength":{buffer_bytes}}}],
"buffers":[{{"byteLength":{buffer_bytes},"uri":"data:application/octet-stream;base64,{}"}}]}}"#,
        b64(&buf)
    )
}

/// The document with its buffer's data URI replaced by `uri`.
fn with_uri(doc: String, uri: &str) -> Vec<u8> {
    let start = doc.find("\"uri\":\"").unwrap() + 7;
    let end = start + doc[start..].find('"').unwrap();
    format!("{}{uri}{}", &doc[..start], &doc[end..]).into_bytes()
}

const TWO_NODES: &str =
    r#"[{"name":"hips","children":[1]},{"name":"spine","translation":[0,1,0]}]"#;
const MAT4_2: &str = r#"{"bufferView":0,"componentType":5126,"count":2,"type":"MAT4"}"#;

fn glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |n: usize| (4 - n % 4) % 4;
    let jl = json.len() + pad(json.len());
    let bl = bin.len() + pad(bin.len());
    let total = 12 + 8 + jl + if bin.is_empty() { 0 } else { 8 + bl };
    let mut v = Vec::new();
    v.extend_from_slice(b"glTF");
    v.extend_from_slice(&2u32.to_le_bytes());
    v.extend_from_slice(&(total as u32).to_le_bytes());
    v.extend_from_slice(&(jl as u32).to_le_bytes());
    v.extend_from_slice(b"JSON");
    v.extend_from_slice(json);
    v.extend(std::iter::repeat_n(b' ', pad(json.len())));
    if !bin.is_empty() {
        v.extend_from_slice(&(bl as u32).to_le_bytes());
        v.extend_from_slice(b"BIN\0");
        v.extend_from_slice(bin);
        v.extend(std::iter::repeat_n(0, pad(bin.len())));
    }
    v
}

fn hostile_gltf() -> Vec<(String, &'static str, Vec<u8>)> {
    let good = std::fs::read(character("RiggedSimple.glb")).unwrap();
    let mut v: Vec<(String, &'static str, Vec<u8>)> = vec![
        ("empty".into(), "glb", vec![]),
        ("empty .gltf".into(), "gltf", vec![]),
        ("wrong magic".into(), "glb", {
            let mut b = good.clone();
            b[..4].copy_from_slice(b"glTX");
            b
        }),
        ("GLB chunk length 2^32-1".into(), "glb", {
            let mut b = good.clone();
            b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
            b
        }),
        ("GLB total length 2^32-1".into(), "glb", {
            let mut b = good.clone();
            b[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
            b
        }),
        (
            "non-UTF-8 JSON".into(),
            "gltf",
            b"{\"asset\":{\"version\":\"2.0\xff\"}}".to_vec(),
        ),
        ("JSON nested 100000 deep".into(), "gltf", {
            let mut s = "{\"asset\":{\"version\":\"2.0\"},\"extras\":".to_string();
            s.push_str(&"[".repeat(100_000));
            s.push_str(&"]".repeat(100_000));
            s.push('}');
            s.into_bytes()
        }),
        (
            "not glTF 2.0".into(),
            "gltf",
            br#"{"asset":{"version":"1.0"}}"#.to_vec(),
        ),
        ("accessor count 2^31, 128-byte buffer".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2147483648,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor count 2^31 in a GLB".into(), "glb", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2147483648,"type":"MAT4"}"#;
            let json = format!(
                r#"{{"asset":{{"version":"2.0"}},"nodes":{TWO_NODES},"skins":[{{"joints":[0,1],"inverseBindMatrices":0}}],"accessors":[{acc}],"bufferViews":[{{"buffer":0,"byteLength":128}}],"buffers":[{{"byteLength":128}}]}}"#
            );
            glb(json.as_bytes(), &[0u8; 128])
        }),
        ("accessor count 0".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":0,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor SCALAR for matrices".into(), "gltf", {
            let acc = r#"{"bufferView":0,"componentType":5126,"count":2,"type":"SCALAR"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("accessor offset past the view".into(), "gltf", {
            let acc = r#"{"bufferView":0,"byteOffset":4000000000,"componentType":5126,"count":2,"type":"MAT4"}"#;
            skinned_gltf(acc, 128, TWO_NODES).into_bytes()
        }),
        ("buffer view longer than its buffer".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(
                    r#""bufferViews":[{"buffer":0,"byteLength":128"#,
                    r#""bufferViews":[{"buffer":0,"byteLength":1099511627776"#,
                    1,
                )
                .into_bytes()
        }),
        ("buffer byteLength 2^40, 128 bytes given".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(
                    r#""buffers":[{"byteLength":128"#,
                    r#""buffers":[{"byteLength":1099511627776"#,
                    1,
                )
                .into_bytes()
        }),
        ("node cycle".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[1]},{"name":"b","children":[0]}]"#,
            )
            .into_bytes()
        }),
        ("node its own child".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[0,1]},{"name":"b"}]"#,
            )
            .into_bytes()
        }),
        ("node with two parents".into(), "gltf", {
            skinned_gltf(
                MAT4_2,
                128,
                r#"[{"name":"a","children":[1,2]},{"name":"b","children":[2]},{"name":"c"}]"#,
            )
            .into_bytes()
        }),
        ("node chain 100000 deep".into(), "gltf", {
            let mut nodes = String::from("[");
            for i in 0..100_000 {
                if i > 0 {
                    nodes.push(',');
                }
                if i + 1 < 100_000 {
                    nodes.push_str(&format!(r#"{{"children":[{}]}}"#, i + 1));
                } else {
                    nodes.push_str("{}");
                }
            }
            nodes.push(']');
            format!(r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":{nodes}}}"#).into_bytes()
        }),
        ("child index out of range".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, r#"[{"name":"a","children":[7]},{"name":"b"}]"#).into_bytes()
        }),
        (
            "external buffer /dev/zero".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "/dev/zero"),
        ),
        (
            "external buffer missing".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "missing.bin"),
        ),
        (
            "external buffer a directory".into(),
            "gltf",
            with_uri(skinned_gltf(MAT4_2, 128, TWO_NODES), "/"),
        ),
        ("bad base64".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, TWO_NODES)
                .replacen(";base64,", ";base64,!!!!", 1)
                .into_bytes()
        }),
        ("translation 1e39".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, &TWO_NODES.replace("[0,1,0]", "[0,1e39,0]")).into_bytes()
        }),
        // Found by the gltf_character fuzzer: gltf-json's validation indexed the accessors with
        // the POSITION attribute before checking it (a panic inside `gltf::Gltf::from_slice`).
        (
            "mesh POSITION accessor out of range".into(),
            "gltf",
            MESH_BAD_POSITION.as_bytes().to_vec(),
        ),
        ("number 1e999".into(), "gltf", {
            skinned_gltf(MAT4_2, 128, &TWO_NODES.replace("[0,1,0]", "[0,1e999,0]")).into_bytes()
        }),
    ];
    for (label, bytes) in cuts(&good) {
        v.push((label, "glb", bytes));
    }
    v
}

#[test]
fn hostile_characters_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, ext, bytes)) in hostile_gltf().into_iter().enumerate() {
        let f = write(&format!("bad{i}.{ext}"), &bytes);
        problems.extend(expect_error(
            &format!("glTF {label}"),
            &f,
            &character_commands(&f),
        ));
    }
    report(problems);
}

// ---------------------------------------------------------------------------------------------
// MCAP takes

fn take_commands(f: &Path) -> Vec<Vec<String>> {
    let f = f.to_str().unwrap();
    vec![
        args(&["replay", f]),
        args(&["export", f, "--out", &out("e.bvh")]),
        args(&["eval", f]),
    ]
}

fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

fn mcap_str(s: &[u8]) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend_from_slice(s);
    v
}

fn header() -> Vec<u8> {
    let mut v = b"\x89MCAP0\r\n".to_vec();
    v.extend(record(
        0x01,
        &[mcap_str(b""), mcap_str(b"hostile")].concat(),
    ));
    v
}

fn hostile_mcap() -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        (
            "wrong magic".into(),
            b"\x89MCAX0\r\n\x01\0\0\0\0\0\0\0\0".to_vec(),
        ),
        ("magic only".into(), b"\x89MCAP0\r\n".to_vec()),
        ("record length 2^60".into(), {
            let mut b = header();
            b.push(0x05);
            b.extend_from_slice(&(1u64 << 60).to_le_bytes());
            b.extend_from_slice(&[0; 32]);
            b
        }),
        ("record length 2^64-1".into(), {
            let mut b = header();
            b.push(0x04);
            b.extend_from_slice(&u64::MAX.to_le_bytes());
            b
        }),
        ("chunk uncompressed size 2^62".into(), {
            let mut body = Vec::new();
            body.extend_from_slice(&0u64.to_le_bytes());
            body.extend_from_slice(&0u64.to_le_bytes());
            body.extend_from_slice(&(1u64 << 62).to_le_bytes());
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend(mcap_str(b"zstd"));
            body.extend_from_slice(&64u64.to_le_bytes());
            body.extend_from_slice(&[0x28, 0xb5, 0x2f, 0xfd]);
            body.extend_from_slice(&[0; 60]);
            let mut b = header();
            b.extend(record(0x06, &body));
            b
        }),
        ("chunk records length 2^63".into(), {
            let mut body = Vec::new();
            body.extend_from_slice(&[0; 16]);
            body.extend_from_slice(&100u64.to_le_bytes());
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend(mcap_str(b""));
            body.extend_from_slice(&(1u64 << 63).to_le_bytes());
            body.extend_from_slice(&[0; 100]);
            let mut b = header();
            b.extend(record(0x06, &body));
            b
        }),
        ("string length 2^32-1".into(), {
            let mut b = header();
            let mut body = vec![1, 0, 0, 0];
            body.extend_from_slice(&u32::MAX.to_le_bytes());
            body.extend_from_slice(b"/device/exo/raw");
            b.extend(record(0x04, &body));
            b
        }),
        ("non-UTF-8 topic".into(), {
            let mut b = header();
            let body = [
                vec![1, 0, 0, 0],
                mcap_str(b"/device/\xff\xfe/raw"),
                mcap_str(b"mocapd.raw"),
                0u32.to_le_bytes().to_vec(),
            ]
            .concat();
            b.extend(record(0x04, &body));
            b
        }),
        ("message on an unknown channel".into(), {
            let mut b = header();
            let body = [vec![9, 0], vec![0; 20], b"hi".to_vec()].concat();
            b.extend(record(0x05, &body));
            b
        }),
        ("NaN and huge pose".into(), {
            // A /pose/truth channel whose message claims 65535 rotations and holds NaN.
            let mut b = header();
            let ch = [
                vec![1, 0, 0, 0],
                mcap_str(b"/pose/truth"),
                mcap_str(b"mocapd.pose.v1"),
                0u32.to_le_bytes().to_vec(),
            ]
            .concat();
            b.extend(record(0x04, &ch));
            let mut pose = vec![0u8; 8 + 8 + 4];
            pose.extend(f32::NAN.to_le_bytes().repeat(3));
            pose.extend_from_slice(&u16::MAX.to_le_bytes());
            pose.extend(f32::NAN.to_le_bytes().repeat(8));
            let msg = [vec![1, 0], vec![0; 20], pose].concat();
            b.extend(record(0x05, &msg));
            b
        }),
        ("no device, only a header".into(), header()),
    ];
    let good = std::fs::read(small_take()).unwrap();
    let n = good.len();
    // Cut inside the header, in the middle and just before the end magic: a take without its
    // footer is a killed recording and is recovered (see `truncated_takes_are_recovered_or_fail`),
    // so only cuts that leave nothing usable belong here.
    for c in [3usize, 8, 12, 20] {
        v.push((format!("cut at {c} of {n}"), good[..c].to_vec()));
    }
    v.push(("NUL bytes the size of a take".into(), vec![0; n]));
    v
}

#[test]
fn hostile_takes_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, bytes)) in hostile_mcap().into_iter().enumerate() {
        let f = write(&format!("bad{i}.mcap"), &bytes);
        problems.extend(expect_error(
            &format!("MCAP {label}"),
            &f,
            &take_commands(&f),
        ));
    }
    report(problems);
}

/// A take cut anywhere is either recovered (a killed writer: exit 0, one warning naming the file)
/// or refused with one line; never a panic, a hang or a multi-line message.
#[test]
fn truncated_takes_are_recovered_or_fail() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let good = std::fs::read(small_take()).unwrap();
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cuts(&good).into_iter().enumerate() {
        let f = write(&format!("cut{i}.mcap"), &bytes);
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        for args in take_commands(&f) {
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            let r = mocapd(&a);
            let lines: Vec<&str> = r
                .stderr
                .trim()
                .lines()
                .filter(|l| l.contains("WARN") || l.starts_with("error"))
                .collect();
            eprintln!(
                "| MCAP {label} [{}] | exit {:?}: `{}` |",
                a[0],
                r.code,
                lines.join(" / ").replace(dir().to_str().unwrap(), "…")
            );
            if r.took >= TIMEOUT || r.code.is_none() || r.code == Some(101) {
                problems.push(format!(
                    "{label} {a:?}: {:?} after {:?}: {}",
                    r.code, r.took, r.stderr
                ));
                continue;
            }
            let errors: Vec<&&str> = lines.iter().filter(|l| l.starts_with("error")).collect();
            if r.code != Some(0) && (errors.len() != 1 || !errors[0].contains(&name)) {
                problems.push(format!(
                    "{label} {a:?}: failed without one `error: {name}` line: {}",
                    r.stderr
                ));
            }
            if r.code == Some(0) && !r.stderr.contains("recovered") {
                problems.push(format!(
                    "{label} {a:?}: succeeded without saying it recovered: {}",
                    r.stderr
                ));
            }
        }
    }
    report(problems);
}

// ---------------------------------------------------------------------------------------------
// Calibration JSON, bone map TOML, Leap JSON

fn hostile_json() -> Vec<(String, Vec<u8>)> {
    vec![
        ("empty".into(), vec![]),
        ("truncated".into(), br#"{"zeros":[1.0,2.0"#.to_vec()),
        ("wrong type".into(), b"[]".to_vec()),
        ("non-UTF-8".into(), b"{\"zeros\xff\":[]}".to_vec()),
        ("nested 100000 deep".into(), {
            let mut s = "[".repeat(100_000);
            s.push_str(&"]".repeat(100_000));
            s.into_bytes()
        }),
        (
            "number 1e999".into(),
            br#"{"zeros":[1e999],"gloves":[]}"#.to_vec(),
        ),
        ("NaN literal".into(), br#"{"zeros":[NaN]}"#.to_vec()),
    ]
}

#[test]
fn hostile_calibrations_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let take = small_take().to_str().unwrap().to_owned();
    let mut cases = hostile_json();
    let good = std::fs::read_to_string(write_calibration()).unwrap();
    cases.push((
        "cut in half".into(),
        good.as_bytes()[..good.len() / 2].to_vec(),
    ));
    // Parses, but holds values no suit or glove can have.
    for (what, from, to) in [
        ("spine -1e30 m", "\"spine\":", "\"spine\":-1e30,\"x\":"),
        (
            "zero leg lengths",
            "\"upper_leg\":[",
            "\"upper_leg\":[0,0],\"x\":[",
        ),
        ("a million zeros", "\"zeros\":[", "\"zeros\":[REPEAT"),
        (
            "glove with 100000 sensors",
            "\"open\":[",
            "\"open\":[REPEAT",
        ),
        ("glove gain 1e38", "\"gain\":[", "\"gain\":[1e38,"),
    ] {
        let repeat = "0.5,".repeat(if what.contains("million") {
            1_000_000
        } else {
            100_000
        });
        let s = good.replacen(from, &to.replace("REPEAT", &repeat), 1);
        assert_ne!(s, good, "{what}: {from} not in the calibration");
        cases.push((what.into(), s.into_bytes()));
    }
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("bad{i}.json"), &bytes);
        let cmds = vec![args(&[
            "replay",
            &take,
            "--calibration",
            f.to_str().unwrap(),
        ])];
        problems.extend(expect_error(&format!("calibration {label}"), &f, &cmds));
    }
    report(problems);
}

/// The calibration a replay of the small take finds, as `replay --out` stores it.
fn write_calibration() -> PathBuf {
    let t = mocapd::recording::Take::open(small_take()).unwrap();
    let r = mocapd::offline::resolve(&t, None).unwrap();
    let c = r.calibration.expect("calibration");
    write(
        "good-calibration.json",
        serde_json::to_string(&c.to_json()).unwrap(),
    )
}

#[test]
fn hostile_bone_maps_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("truncated", b"[bones".to_vec()),
        ("unknown bone", b"[bones]\nLeftArm = \"x\"\n".to_vec()),
        (
            "unknown joint",
            b"[bones]\nLeftUpperArm = \"no such joint\"\n".to_vec(),
        ),
        ("non-UTF-8", b"[bones]\nLeftUpperArm = \"\xff\"\n".to_vec()),
        ("nested arrays 100000 deep", {
            let mut s = "x = ".to_string() + &"[".repeat(100_000);
            s.push_str(&"]".repeat(100_000));
            s.into_bytes()
        }),
        ("nested tables 100000 deep", {
            let mut s = "x = ".to_string() + &"{a=".repeat(100_000);
            s.push('1');
            s.push_str(&"}".repeat(100_000));
            s.into_bytes()
        }),
        (
            "NaN rotation",
            b"[pose]\nrotations = { Hips = [nan, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        (
            "inf rotation",
            b"[pose]\nrotations = { Hips = [inf, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        (
            "zero rotation",
            b"[pose]\nrotations = { Hips = [0.0, 0.0, 0.0, 0.0] }\n".to_vec(),
        ),
        ("bad rest", b"[pose]\nrest = \"sideways\"\n".to_vec()),
        (
            "binary",
            (0..2048u32)
                .map(|i| (i.wrapping_mul(2_654_435_761) >> 11) as u8)
                .collect(),
        ),
    ];
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("bad{i}.toml"), &bytes);
        let cmds = vec![args(&[
            "retarget",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--character",
            &character("RiggedFigure.glb"),
            "--map",
            f.to_str().unwrap(),
            "--out",
            &out("m.glb"),
        ])];
        problems.extend(expect_error(&format!("bone map {label}"), &f, &cmds));
    }
    report(problems);
}

#[test]
fn hostile_leap_recordings_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut cases = hostile_json();
    let good = std::fs::read_to_string(motion("hand/leap_pinch-57fps.json")).unwrap();
    cases.push((
        "cut in half".into(),
        good.as_bytes()[..good.len() / 2].to_vec(),
    ));
    cases.push((
        "no frames".into(),
        br#"{"metadata":{},"frames":[]}"#.to_vec(),
    ));
    cases.push((
        "frames not an array".into(),
        br#"{"frames":{"a":1}}"#.to_vec(),
    ));
    cases.push((
        "one header row only".into(),
        br#"{"frames":[["timestamp",{"hands":["id"]},{"pointables":["id"]}]]}"#.to_vec(),
    ));
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cases.into_iter().enumerate() {
        let f = write(&format!("bad{i}.json"), &bytes);
        let cmds = vec![args(&[
            "synth",
            &motion("cmu_max_jumping_jacks.bvh"),
            "--seconds",
            "0.2",
            "--left-hand",
            f.to_str().unwrap(),
            "--glove",
            "cyberglove22",
            "--out",
            &out("l.mcap"),
        ])];
        problems.extend(expect_error(&format!("Leap {label}"), &f, &cmds));
    }
    report(problems);
}

/// A missing file and a directory are one-line errors too.
#[test]
fn missing_files_and_directories_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let missing = dir().join("missing.bvh");
    let mut problems = expect_error("missing BVH", &missing, &bvh_commands(&missing));
    let d = dir().join("adir.mcap");
    std::fs::create_dir_all(&d).unwrap();
    problems.extend(expect_error("directory as a take", &d, &take_commands(&d)));
    report(problems);
}

// ---------------------------------------------------------------------------------------------
// Regressions found by the fuzzers (`fuzz/`), through the library

/// gltf_character: a mesh primitive whose POSITION names a missing accessor panicked in
/// gltf-json 1.4.1's validation hook (`mesh.rs:151`, index out of bounds).
const MESH_BAD_POSITION: &str = r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":1}}]}]}"#;

#[test]
fn fuzz_gltf_mesh_position_out_of_range() {
    let e = mocapd::formats::character::Character::from_gltf_bytes(
        MESH_BAD_POSITION.as_bytes(),
        Path::new("x.gltf"),
    )
    .unwrap_err();
    assert!(
        format!("{e:#}").contains("accessor 1 does not exist"),
        "{e:#}"
    );
}

/// leap_json: `HandClip::at` underflowed an index (`i - 1` with `i == 0`) for a time that is not
/// after the start without being `<= 0` (NaN); frames out of time order are sorted.
#[test]
fn fuzz_leap_clip_at_nan_time() {
    let frame = |ts: f64| {
        let p = |x: f64| serde_json::json!([x, 0.0, 0.0]);
        let finger = |ty: usize| {
            serde_json::json!({"handId": 1, "type": ty, "carpPosition": p(0.0), "mcpPosition": p(10.0),
                "pipPosition": p(20.0), "dipPosition": p(30.0), "tipPosition": p(40.0)})
        };
        serde_json::json!({"timestamp": ts,
            "hands": [{"id": 1, "type": "right", "palmNormal": [0.0, -1.0, 0.0], "direction": [0.0, 0.0, -1.0],
                "palmPosition": [0.0, 200.0, 0.0]}],
            "pointables": (0..5).map(finger).collect::<Vec<_>>()})
    };
    let doc = serde_json::json!({"metadata": {"formatVersion": 1}, "frames": [frame(2e6), frame(0.0), frame(1e6)]});
    let clip = mocapd::formats::leap::parse(&doc, "nan").expect("a clip");
    assert_eq!(clip.duration(), 2.0);
    for t in [f64::NAN, -1.0, 0.0, 0.5, 1.5, 2.0, 9.0, f64::INFINITY] {
        let _ = clip.at(t);
        let _ = clip.at_ping_pong(t);
    }
}
