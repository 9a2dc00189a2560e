//! The page in headless Chromium: the skeleton's pixels move, its record buttons record a take that replays.

use super::*;
use crate::support::temp_dir;
use mocapd::recording::Take;
use mocapd::sinks::web::WebConfig;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Counts the skeleton's orange pixels (#ff9f1a, anti-aliasing aside) in the canvas region of a screenshot.
fn skeleton_pixels(png_path: &Path, width: u32) -> (usize, Vec<bool>) {
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(png_path).unwrap(),
    ));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let mut mask = Vec::with_capacity((info.width * info.height) as usize);
    for y in 0..info.height {
        for x in 0..info.width {
            let i = ((y * info.width + x) as usize) * ch;
            let (r, g, b) = (buf[i], buf[i + 1], buf[i + 2]);
            let orange = x < width && r > 220 && (130..=185).contains(&g) && b < 70;
            mask.push(orange);
        }
    }
    (mask.iter().filter(|m| **m).count(), mask)
}

#[test]
fn the_page_in_headless_chromium_shows_a_moving_skeleton_and_its_buttons_record_a_take_that_replays(
) {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers(&[
        "page-node/node_modules/playwright-core",
        "/usr/bin/chromium",
    ]) else {
        return;
    };
    let tmp = temp_dir("web", "page");
    let takes = tmp.join("takes");
    std::fs::create_dir_all(&takes).unwrap();
    let (l, _) = live(
        "cmu_max_131_01_mj_walk.bvh",
        240,
        6.0,
        true,
        WebConfig::new("127.0.0.1:0", None),
        None,
        Some(takes.clone()),
    );
    let url = format!("http://{}/?token={}", l.addr, l.token);
    let out = node(&dir, "web_page.mjs")
        .arg(&url)
        .arg(&tmp)
        .output()
        .unwrap();
    let (report, ..) = l.finish(false);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(r["errors"], serde_json::json!([]), "{r}");
    assert!(r["frames"].as_u64().unwrap() > 5, "{r}");
    let width = r["canvas"]["width"].as_f64().unwrap() as u32;
    let (n1, m1) = skeleton_pixels(&tmp.join("shot1.png"), width);
    let (n2, m2) = skeleton_pixels(&tmp.join("shot2.png"), width);
    let (n3, m3) = skeleton_pixels(&tmp.join("shot3.png"), width);
    assert!(
        n1 > 400 && n2 > 400 && n3 > 400,
        "skeleton pixels: {n1} {n2} {n3}"
    );
    let moved = m1.iter().zip(&m2).filter(|(a, b)| a != b).count();
    assert!(
        moved > 50,
        "the skeleton did not move between screenshots ({moved} pixels changed)"
    );
    let orbited = m2.iter().zip(&m3).filter(|(a, b)| a != b).count();
    assert!(
        orbited > 50,
        "dragging did not orbit the view ({orbited} pixels changed)"
    );
    // The device table: the suit at its rate with its battery and latency; the web sink's
    // counters in the sink table.
    let devices = r["tables"]["devices"].as_array().expect("device rows");
    let row = |name: &str| {
        devices
            .iter()
            .find(|d| d[0].as_str() == Some(name))
            .unwrap_or_else(|| panic!("no {name} row: {r}"))
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let exo = row("exo");
    let rate: f64 = exo[1].split_whitespace().next().unwrap().parse().unwrap();
    assert!((200.0..=260.0).contains(&rate), "suit rate {exo:?}");
    assert!(
        exo[3].contains('V') && exo[4].contains("ms"),
        "battery and latency: {exo:?}"
    );
    let sinks = r["tables"]["sinks"].to_string();
    assert!(sinks.contains("web"), "{sinks}");
    let msgs = r["messages"].to_string();
    assert!(
        msgs.contains("not recording") && msgs.contains("recording: "),
        "{msgs}"
    );
    // The take the buttons made, started mid-stream: it replays with the live decoder and solver into the poses
    // it recorded (the calibration it carries, no T-pose hold).
    let files: Vec<PathBuf> = std::fs::read_dir(&takes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("take-")
        })
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        report.takes.iter().any(|t| t.path == files[0]),
        "{:?}",
        report.takes
    );
    let take = Take::open(&files[0]).unwrap();
    assert!(take.solved.len() > 100, "{}", take.solved.len());
    assert_eq!(take.meta.as_ref().unwrap()["mid_stream"], true);
    let replayed = mocapd::offline::resolve(&take, None).unwrap();
    assert!(
        replayed.poses.len() >= take.solved.len() - 2,
        "{} of {}",
        replayed.poses.len(),
        take.solved.len()
    );
    let mut compared = 0;
    for rec in &take.solved {
        if let Some(p) = replayed.poses.iter().find(|p| p.seq == rec.seq) {
            for (a, b) in rec.rotations.iter().zip(&p.local) {
                assert!(
                    (glam::Vec4::from(*a) - glam::Vec4::from(*b))
                        .abs()
                        .max_element()
                        < 1e-5,
                    "seq {}",
                    rec.seq
                );
            }
            compared += 1;
        }
    }
    assert!(
        compared > take.solved.len() / 2,
        "{compared} poses compared"
    );
    let cli = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("replay")
        .arg(&files[0])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&cli.stderr);
    assert!(
        cli.status.success() && text.contains(" poses from "),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
}
