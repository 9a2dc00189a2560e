//! Seed corpus helper for `fuzz/seeds.sh`: each device's recorded reads from takes, and small
//! versions of big BVH and Leap inputs, so the fuzzers start from valid structure.
//!
//! `cargo run --release --example fuzz_seeds -- raw OUT_DIR TAKE.mcap...` writes
//! `OUT_DIR/<driver>/<take>-<device>.bin` (every read of one device concatenated, capped at 64 KiB);
//! `... bvh OUT.bvh IN.bvh FRAMES` keeps the hierarchy and the first FRAMES frames as written;
//! `... leap OUT.json IN.json FRAMES` keeps the first FRAMES frames of a leapjs-playback file;
//! `... calibration OUT_DIR TAKE.mcap` writes the calibration a replay of the take finds, whole
//! (`body.json`) and its gloves alone (`gloves.json`), as `--calibration` reads them.

#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

const MAX_RAW: usize = 64 << 10;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("raw") if args.len() >= 3 => {
            let out = PathBuf::from(&args[1]);
            for take in &args[2..] {
                raw(&out, Path::new(take))?;
            }
        }
        Some("bvh") if args.len() == 4 => bvh(&args[1], &args[2], args[3].parse()?)?,
        Some("leap") if args.len() == 4 => leap(&args[1], &args[2], args[3].parse()?)?,
        Some("calibration") if args.len() == 3 => calibration(&args[1], &args[2])?,
        _ => bail!("usage: fuzz_seeds raw OUT_DIR TAKE... | bvh OUT IN FRAMES | leap OUT IN FRAMES | calibration OUT_DIR TAKE"),
    }
    Ok(())
}

fn raw(out: &Path, take: &Path) -> anyhow::Result<()> {
    let t = mocapd::recording::Take::open(take)?;
    let stem = take.file_stem().unwrap_or_default().to_string_lossy();
    for d in &t.devices {
        let mut bytes = Vec::new();
        for (_, b) in &d.raw {
            if bytes.len() + b.len() > MAX_RAW {
                break;
            }
            bytes.extend_from_slice(b);
        }
        let driver = if d.driver.is_empty() {
            "unknown"
        } else {
            &d.driver
        };
        let dir = out.join(driver);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join(format!("{stem}-{}.bin", d.name)), &bytes)?;
    }
    Ok(())
}

fn bvh(out: &str, input: &str, frames: usize) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(input).with_context(|| input.to_owned())?;
    let mut s = String::new();
    let mut lines = text.split_inclusive('\n');
    for l in lines.by_ref() {
        s.push_str(l);
        if l.trim().eq_ignore_ascii_case("MOTION") {
            break;
        }
    }
    let mut kept = 0;
    for l in lines {
        let t = l.trim_start();
        if t.len() >= 7 && t[..7].eq_ignore_ascii_case("Frames:") {
            s.push_str(&format!("Frames: {frames}\n"));
        } else if t.len() >= 5 && t[..5].eq_ignore_ascii_case("Frame") {
            s.push_str(l);
        } else if !t.trim().is_empty() && kept < frames {
            s.push_str(l);
            kept += 1;
        }
    }
    std::fs::write(out, s)?;
    Ok(())
}

fn leap(out: &str, input: &str, frames: usize) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(input).with_context(|| input.to_owned())?;
    let mut doc: serde_json::Value = serde_json::from_str(&text)?;
    if let Some(f) = doc.get_mut("frames").and_then(|f| f.as_array_mut()) {
        // Keep a header row (format 1/2 put the key list first) and the first frames.
        f.truncate(frames + 1);
    }
    std::fs::write(out, serde_json::to_string(&doc)?)?;
    Ok(())
}

fn calibration(out: &str, take: &str) -> anyhow::Result<()> {
    let t = mocapd::recording::Take::open(Path::new(take))?;
    let r = mocapd::offline::resolve(&t, None)?;
    let c = r.calibration.context("the replay found no calibration")?;
    let out = Path::new(out);
    std::fs::write(
        out.join("body.json"),
        serde_json::to_string_pretty(&c.to_json())?,
    )?;
    let gloves = serde_json::json!({ "gloves": c.gloves });
    std::fs::write(
        out.join("gloves.json"),
        serde_json::to_string_pretty(&gloves)?,
    )?;
    Ok(())
}
