//! Third-party readers (Python `mcap`, `@mcap/core`) read finished and killed takes as `TakeWriter` wrote them.

use super::*;
use mocapd::recording::{encode_pose, Take};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Where `.ci/install-checkers` put the checkers, or `None` when `MOCAPD_SKIP_CHECKERS=1`.
fn checkers() -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("third-party MCAP checkers skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    let installed =
        dir.join("py/mcap").is_dir() && dir.join("node/node_modules/@mcap/core").is_dir();
    assert!(
        installed,
        "third-party MCAP checkers are not installed in {}: run .ci/install-checkers \
         (or set MOCAPD_SKIP_CHECKERS=1 to skip them)",
        dir.display()
    );
    Some(dir)
}

fn run_checker(dir: &Path, tool: &str, mode: &str, file: &Path) -> Value {
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers");
    let mut cmd = if tool == "python" {
        let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
        let mut cmd = Command::new(python);
        cmd.env("PYTHONPATH", dir.join("py"))
            .arg(scripts.join("mcap_check.py"));
        cmd
    } else {
        let mut cmd = Command::new("node");
        cmd.env("MOCAPD_CHECKERS", dir)
            .arg(scripts.join("mcap_check.mjs"));
        cmd
    };
    let out = cmd
        .arg(mode)
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the {tool} checker: {e}"));
    assert!(
        out.status.success(),
        "{tool} {mode} checker failed on {}: {}\n{}",
        file.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{tool} checker printed bad JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// zlib's CRC-32, to compare payload checksums with the checkers.
fn crc32(mut crc: u32, data: &[u8]) -> u32 {
    crc = !crc;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Per topic: count, payload bytes, CRC-32 of the payloads in write order.
fn expected_topics(ops: &[Op]) -> std::collections::BTreeMap<String, (u64, u64, u32)> {
    let mut topics = std::collections::BTreeMap::new();
    let mut buf = Vec::new();
    for op in ops {
        let (topic, payload) = match op {
            Op::Raw(d, _, bytes) => (format!("/device/{}/raw", DEVICES[*d].name), bytes.clone()),
            Op::Descriptor(d, _, v) => (
                format!("/device/{}/descriptor", DEVICES[*d].name),
                serde_json::to_vec(v).unwrap(),
            ),
            Op::Json(topic, _, v) => (topic.to_string(), serde_json::to_vec(v).unwrap()),
            Op::Pose(topic, _, p) => {
                encode_pose(p.seq, p.t_us, p.flags, p.root, &p.rotations, &mut buf);
                (topic.to_string(), buf.clone())
            }
        };
        let e = topics.entry(topic).or_insert((0, 0, 0));
        e.0 += 1;
        e.1 += payload.len() as u64;
        e.2 = crc32(e.2, &payload);
    }
    topics
}

fn check_report(report: &Value, ops: &[Op], complete: bool) {
    let who = format!("{} {}", report["reader"], report["mode"]);
    assert_eq!(report["profile"], "mocapd", "{who}");
    assert_eq!(report["complete"], complete, "{who}");
    let meta = &report["metadata"]["mocapd"];
    assert_eq!(meta["version"], env!("CARGO_PKG_VERSION"), "{who}: {meta}");
    assert!(meta["created"].as_str().unwrap().ends_with('Z'), "{who}");

    let want = expected_topics(ops);
    let topics = report["topics"].as_object().unwrap();
    assert_eq!(
        topics.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "{who}: topics"
    );
    for (topic, &(count, bytes, crc)) in &want {
        let t = &topics[topic];
        assert_eq!(t["count"], count, "{who}: {topic} count");
        assert_eq!(t["bytes"], bytes, "{who}: {topic} bytes");
        assert_eq!(t["crc32"], crc, "{who}: {topic} crc32");
        assert!(
            !t["metadata"]["layout"].as_str().unwrap().is_empty(),
            "{who}: {topic} layout"
        );
        let (encoding, schema_encoding) = if topic.ends_with("/raw") {
            ("mocapd.raw", Value::Null)
        } else if topic.starts_with("/pose/") {
            ("mocapd.pose.v1", Value::Null)
        } else {
            assert_eq!(t["json_ok"], count, "{who}: {topic} JSON payloads");
            ("json", json!("jsonschema"))
        };
        assert_eq!(t["message_encoding"], encoding, "{who}: {topic}");
        assert_eq!(t["schema_encoding"], schema_encoding, "{who}: {topic}");
    }
    for d in &DEVICES {
        let m = &topics[&format!("/device/{}/raw", d.name)]["metadata"];
        assert_eq!(
            (&m["driver"], &m["port"]),
            (&json!(d.driver), &json!(d.port))
        );
    }
    if report["mode"] == "indexed" {
        let stats = &report["statistics"];
        assert_eq!(stats["message_count"], ops.len() as u64, "{who}");
        assert_eq!(report["chunk_compressions"], json!(["zstd"]), "{who}");
    }
}

#[test]
fn third_party_readers_read_finished_and_killed_takes() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else {
        return;
    };
    let ops = fixture(5, 2000);
    let path = temp_path("checkers");
    let killed = temp_path("checkers-killed");
    let mut snapshot = None;
    write_ops(&path, &ops, |w, done| {
        if done % 1500 == 0 {
            w.flush().unwrap();
        }
        if done == 6000 + 100 {
            snapshot = Some(std::fs::read(&path).unwrap());
        }
    })
    .finish()
    .unwrap();
    std::fs::write(&killed, snapshot.unwrap()).unwrap();

    for tool in ["python", "node"] {
        for mode in ["indexed", "stream"] {
            check_report(&run_checker(&dir, tool, mode, &path), &ops, true);
        }
        // A killed take has no summary: stream readers recover it, up to the last flush.
        check_report(
            &run_checker(&dir, tool, "stream", &killed),
            &ops[..6000],
            false,
        );
    }
    assert_take(&Take::open(&killed).unwrap(), &expected(&ops[..6000], true));
    remove(&[&path, &killed]);
}
