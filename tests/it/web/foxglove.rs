//! A real Foxglove client on `demo --web`: its `/tf` (live and in the take) valid against @foxglove/schemas.

use super::*;
use crate::support::temp_dir;
use mocap_solve::humanoid::BONES;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};

/// Validates JSON documents against @foxglove/schemas' FrameTransforms with ajv: (valid, invalid).
fn ajv_frame_transforms(dir: &Path, docs: &[Value]) -> (u64, u64, Value) {
    let mut child = node(dir, "ajv_validate.mjs")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = String::new();
    for d in docs {
        input += &d.to_string();
        input.push('\n');
    }
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    (
        v["valid"].as_u64().unwrap(),
        v["invalid"].as_u64().unwrap(),
        v["errors"].clone(),
    )
}

fn bones_with_root() -> Vec<String> {
    std::iter::once("root".to_string())
        .chain(BONES.iter().map(|b| b.to_string()))
        .collect()
}

#[test]
fn a_foxglove_client_gets_schema_valid_frame_transforms_from_the_demo_and_the_take_has_them_too() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers(&[
        "foxglove-node/node_modules/@foxglove/ws-protocol",
        "foxglove-node/node_modules/@foxglove/schemas",
        "foxglove-node/node_modules/ajv",
        "py/mcap",
    ]) else {
        return;
    };
    let tmp = temp_dir("web", "demo");
    let take = tmp.join("d.mcap");
    // The client's modules load first (slow on a loaded machine); it connects as soon as it has the URL.
    let mut client = node(&dir, "foxglove_client.mjs")
        .args(["-", "20", "3"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut client_err = BufReader::new(client.stderr.take().unwrap());
    let mut loaded = String::new();
    client_err.read_line(&mut loaded).unwrap();
    assert_eq!(loaded.trim(), "loaded", "foxglove_client.mjs did not start");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["demo", "--seconds", "8", "--web", "127.0.0.1:0", "--record"])
        .arg(&take)
        .current_dir(&tmp)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut log = String::new();
    let ws = loop {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "no web URL:\n{log}");
        log += &line;
        if let Some(i) = line.find("ws://") {
            break line[i..].trim().to_string();
        }
    };
    let rest = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    std::io::Write::write_all(client.stdin.as_mut().unwrap(), format!("{ws}\n").as_bytes())
        .unwrap();
    let out = client.wait_with_output().unwrap();
    let mut client_stderr = String::new();
    let _ = client_err.read_to_string(&mut client_stderr);
    assert!(out.status.success(), "{client_stderr}");
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let status = child.wait().unwrap();
    let stderr = log + &rest.join().unwrap();
    assert!(status.success(), "{stderr}");

    assert_eq!(r["serverInfo"]["supportedEncodings"][0], "json", "{r}");
    let topics: Vec<&str> = r["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    for t in [
        "/tf",
        "/status",
        "/device/exo/sensors",
        "/device/glove-left/sensors",
    ] {
        assert!(topics.contains(&t), "{t} not advertised: {topics:?}");
    }
    for c in r["channels"].as_array().unwrap() {
        assert_eq!(
            (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
            (Some("json"), Some("jsonschema"))
        );
    }
    assert_eq!(r["tfSchemaName"], "foxglove.FrameTransforms");
    assert!(r["tf"].as_u64().unwrap() >= 20, "{r}");
    assert_eq!(r["tfInvalid"], 0, "{}", r["tfErrors"]);
    assert_eq!(r["badFrames"], 0);
    let kids: Vec<String> = r["tfChildren"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap().to_string())
        .collect();
    assert_eq!(kids, bones_with_root(), "every bone in every /tf message");
    assert_eq!(r["tfParents"]["root"], "world");
    assert_eq!(r["tfParents"]["LeftLowerArm"], "LeftUpperArm");
    let st = &r["lastStatus"];
    let exo = &st["devices"][0];
    assert_eq!(exo["name"], "exo");
    assert!(exo["rate_hz"].as_f64().unwrap() > 100.0, "{st}");
    assert_eq!(exo["battery_mv"], 3900, "{st}");
    assert!(st["sinks"][0]["name"] == "web", "{st}");
    let sensors = &r["lastSensors"];
    assert!(
        !sensors["values"].as_array().unwrap().is_empty(),
        "{sensors}"
    );
    assert!(
        stderr.contains("| web sent "),
        "no web counters on the status line:\n{stderr}"
    );

    // The take: /tf beside every pose, read by the official Python reader, valid FrameTransforms.
    let py = Command::new(std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into()))
        .env("PYTHONPATH", dir.join("py"))
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/mcap_tf.py"))
        .arg(&take)
        .arg("40")
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let m: Value = serde_json::from_slice(&py.stdout).unwrap();
    assert!(m["poses"].as_u64().unwrap() > 100, "{}", m["poses"]);
    assert_eq!(m["tf"], m["poses"], "one /tf per pose");
    assert_eq!(
        (
            m["schema"].as_str(),
            m["schema_encoding"].as_str(),
            m["encoding"].as_str()
        ),
        (
            Some("foxglove.FrameTransforms"),
            Some("jsonschema"),
            Some("json")
        )
    );
    let docs = m["samples"].as_array().unwrap();
    let (valid, invalid, errors) = ajv_frame_transforms(&dir, docs);
    assert_eq!((valid, invalid), (docs.len() as u64, 0), "{errors}");
    let _ = std::fs::remove_dir_all(&tmp);
}
