//! Integration tests of `mocapd::recording`: takes round-trip, a killed writer (in process and a
//! real SIGKILLed child process) is recovered up to its last flush, hostile bytes never panic,
//! and third-party readers (Python `mcap`, `@mcap/core`) read what `TakeWriter` wrote.

use crate::support::Rng;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use glam::{Quat, Vec3};
use mocapd::recording::{DeviceTake, PoseRecord, Take, TakeWriter};
use serde_json::{json, Value};

mod damaged;
mod killed;
mod readers;
mod round_trip;

// ---------------------------------------------------------------------------------------------
// Fixture: a deterministic sequence of writes, and the take it must read back as.

const T0: u64 = 1_765_000_000_000_000_000;
const JOINTS: usize = 24;

/// One `TakeWriter` call.
#[derive(Clone)]
enum Op {
    Raw(usize, u64, Vec<u8>),
    Descriptor(usize, u64, Value),
    Json(&'static str, u64, Value),
    Pose(&'static str, u64, PoseRecord),
}

struct Device {
    name: &'static str,
    driver: &'static str,
    port: &'static str,
}

const DEVICES: [Device; 2] = [
    Device {
        name: "exo",
        driver: "exo1",
        port: "/dev/ttyUSB0",
    },
    Device {
        name: "glove_l",
        driver: "glove-hid",
        port: "/dev/hidraw3",
    },
];

/// Test data draws on the support's seeded rng.
trait Draws {
    fn f32(&mut self) -> f32;
    fn bytes(&mut self, n: usize) -> Vec<u8>;
}

impl Draws for Rng {
    /// Uniform in [-1, 1).
    fn f32(&mut self) -> f32 {
        self.range(-1.0, 1.0) as f32
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next_u64() as u8).collect()
    }
}

fn random_pose(rng: &mut Rng, seq: u64) -> PoseRecord {
    PoseRecord {
        seq,
        t_us: seq * 10_000 + rng.below(50),
        flags: (rng.below(8) == 0) as u32,
        root: Vec3::new(rng.f32(), rng.f32() + 1.0, rng.f32()),
        rotations: (0..JOINTS)
            .map(|_| Quat::from_xyzw(rng.f32(), rng.f32(), rng.f32(), rng.f32() + 2.0).normalize())
            .collect(),
    }
}

/// Takes of `samples` pose samples at 100 Hz, each with 1..=3 raw reads (1..500 bytes) per device.
fn fixture(seed: u64, samples: u64) -> Vec<Op> {
    let mut rng = Rng::new(seed);
    let mut ops = vec![
        Op::Json(
            "/meta",
            T0,
            json!({"clip": "walk_01", "synth_seed": seed, "cmdline": ["mocapd", "synth"]}),
        ),
        Op::Json(
            "/calibration",
            T0,
            json!({"exo": {"offsets": [0.5, -1.25, 3.0]}, "glove_l": {"gain": 1.5}}),
        ),
        Op::Json(
            "/skeleton",
            T0,
            json!({"joints": (0..JOINTS).map(|i| format!("j{i}")).collect::<Vec<_>>()}),
        ),
    ];
    for (i, d) in DEVICES.iter().enumerate() {
        ops.push(Op::Descriptor(
            i,
            T0 + 1,
            json!({"name": d.name, "serial": format!("SN{i}"), "channels": 12 + i}),
        ));
    }
    for s in 0..samples {
        let t = T0 + 1_000_000 + s * 10_000_000;
        for dev in 0..DEVICES.len() {
            for r in 0..=rng.below(3) {
                let len = 1 + rng.below(499) as usize;
                let rx = t + dev as u64 * 1_000_000 + r * 100_000 + rng.below(1000);
                ops.push(Op::Raw(dev, rx, rng.bytes(len)));
            }
        }
        let solved = random_pose(&mut rng, s);
        let mut truth = random_pose(&mut rng, s);
        truth.flags = 0;
        ops.push(Op::Pose("/pose/solved", t + 5_000_000, solved));
        ops.push(Op::Pose("/pose/truth", t + 5_000_000, truth));
        if s % 700 == 350 {
            ops.push(Op::Json(
                "/events",
                t + 6_000_000,
                json!({"kind": "gap", "device": "exo", "missing_us": 20_000}),
            ));
            ops.push(Op::Json(
                "/events",
                t + 6_000_001,
                json!({"kind": "dropped", "count": s / 100}),
            ));
        }
    }
    ops
}

/// The take `ops` must read back as (latest calibration and meta, first skeleton).
fn expected(ops: &[Op], recovered: bool) -> Take {
    let mut take = Take {
        devices: DEVICES
            .iter()
            .map(|d| DeviceTake {
                name: d.name.into(),
                driver: d.driver.into(),
                port: d.port.into(),
                raw: Vec::new(),
                descriptors: Vec::new(),
            })
            .collect(),
        recovered,
        ..Take::default()
    };
    for op in ops {
        match op {
            Op::Raw(d, t, bytes) => take.devices[*d].raw.push((*t, bytes.clone())),
            Op::Descriptor(d, _, v) => take.devices[*d].descriptors.push(v.clone()),
            Op::Json("/calibration", _, v) => take.calibration = Some(v.clone()),
            Op::Json("/skeleton", _, v) => {
                take.skeleton.get_or_insert(v.clone());
            }
            Op::Json("/meta", _, v) => take.meta = Some(v.clone()),
            Op::Json("/events", _, v) => take.events.push(v.clone()),
            Op::Json(topic, ..) => panic!("fixture topic {topic}"),
            Op::Pose("/pose/solved", t, p) => {
                take.solved.push(p.clone());
                take.solved_log_ns.push(*t);
            }
            Op::Pose(_, _, p) => take.truth.push(p.clone()),
        }
    }
    take
}

/// Number of messages a take holds (each `Op` is one message).
fn message_count(take: &Take) -> usize {
    let devices: usize = take
        .devices
        .iter()
        .map(|d| d.raw.len() + d.descriptors.len())
        .sum();
    devices
        + [&take.calibration, &take.skeleton, &take.meta]
            .iter()
            .filter(|v| v.is_some())
            .count()
        + take.events.len()
        + take.solved.len()
        + take.truth.len()
}

/// Writes `ops` in order, calling `after(writer, index_of_next_op)` after each one.
fn write_ops(path: &Path, ops: &[Op], mut after: impl FnMut(&mut TakeWriter, usize)) -> TakeWriter {
    let mut w = TakeWriter::create(path).unwrap();
    let devs: Vec<_> = DEVICES
        .iter()
        .map(|d| w.add_device(d.name, d.driver, d.port).unwrap())
        .collect();
    for (i, op) in ops.iter().enumerate() {
        match op {
            Op::Raw(d, t, bytes) => w.write_raw(&devs[*d], *t, bytes),
            Op::Descriptor(d, t, v) => w.write_descriptor(&devs[*d], *t, v),
            Op::Json(topic, t, v) => w.write_json(topic, *t, v),
            Op::Pose(topic, t, p) => {
                w.write_pose(topic, *t, p.seq, p.t_us, p.flags, p.root, &p.rotations)
            }
        }
        .unwrap();
        after(&mut w, i + 1);
    }
    w
}

/// A fresh path under Cargo's per-test-target temporary directory.
fn temp_path(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("recording");
    std::fs::create_dir_all(&dir).unwrap();
    let n = N.fetch_add(1, Ordering::Relaxed);
    let path = dir.join(format!("{name}-{}-{n}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

/// Removes a passing test's files (a failing test leaves them for a look).
fn remove(paths: &[&Path]) {
    for p in paths {
        let _ = std::fs::remove_file(p);
    }
}

/// Asserts a take equals the expected one, reporting the first difference readably.
fn assert_take(actual: &Take, expected: &Take) {
    assert_eq!(actual.recovered, expected.recovered, "recovered");
    assert_eq!(actual.devices.len(), expected.devices.len(), "device count");
    for (a, e) in actual.devices.iter().zip(&expected.devices) {
        assert_eq!((&a.name, &a.driver, &a.port), (&e.name, &e.driver, &e.port));
        assert_eq!(a.raw.len(), e.raw.len(), "{} raw reads", e.name);
        for (i, (ra, re)) in a.raw.iter().zip(&e.raw).enumerate() {
            assert!(ra == re, "{} raw read {i} differs", e.name);
        }
        assert_eq!(a.descriptors, e.descriptors, "{} descriptors", e.name);
    }
    assert_eq!(actual.calibration, expected.calibration, "calibration");
    assert_eq!(actual.skeleton, expected.skeleton, "skeleton");
    assert_eq!(actual.meta, expected.meta, "meta");
    assert_eq!(actual.events, expected.events, "events");
    assert_eq!(actual.solved.len(), expected.solved.len(), "solved count");
    assert_eq!(actual.solved, expected.solved, "solved poses");
    assert_eq!(
        actual.solved_log_ns, expected.solved_log_ns,
        "solved log times"
    );
    assert_eq!(actual.truth, expected.truth, "truth poses");
    assert!(actual == expected);
}

// `child_writer_entry` stays at `recording::child_writer_entry`: `killed::killed_child_writer_is_recovered` runs it
// by that path.

/// Environment variable that turns `child_writer_entry` into the child writer.
const CHILD_ENV: &str = "MOCAPD_RECORDING_TEST_CHILD";

/// Not a test by itself: `killed_child_writer_is_recovered` runs this test binary again with
/// `CHILD_ENV` set, and this then writes a take (flushing every 200 writes, printing
/// `FLUSHED <n> <writes>`) until it is killed.
#[test]
fn child_writer_entry() {
    let Some(path) = std::env::var_os(CHILD_ENV) else {
        return;
    };
    let ops = fixture(3, 3000);
    let mut flushes = 0;
    let mut out = std::io::stdout();
    let _unfinished = write_ops(Path::new(&path), &ops, |w, done| {
        if done % 200 == 0 {
            w.flush().unwrap();
            flushes += 1;
            writeln!(out, "FLUSHED {flushes} {done}").unwrap();
            out.flush().unwrap();
        }
        if flushes >= 3 && done % 50 == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    writeln!(out, "DONE").unwrap();
    out.flush().unwrap();
    // Wait to be killed; never finish the take. Give up after a minute so nothing is orphaned.
    std::thread::sleep(Duration::from_secs(60));
    std::process::exit(3);
}
