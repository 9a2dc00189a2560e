//! Integration tests of `mocapd::recording`: takes round-trip, a killed writer (in process and a
//! real SIGKILLed child process) is recovered up to its last flush, hostile bytes never panic,
//! and third-party readers (Python `mcap`, `@mcap/core`) read what `TakeWriter` wrote.

use crate::support::Rng;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use glam::{Quat, Vec3};
use mocapd::recording::{
    decode_pose, encode_pose, DeviceTake, PoseRecord, Take, TakeWriter, POSE_HEADER_LEN,
};
use serde_json::{json, Value};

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

// ---------------------------------------------------------------------------------------------
// Pose payload

#[test]
fn pose_payload_round_trips_and_rejects_bad_lengths() {
    let mut rng = Rng::new(7);
    let pose = random_pose(&mut rng, 42);
    let mut buf = Vec::new();
    encode_pose(
        pose.seq,
        pose.t_us,
        pose.flags,
        pose.root,
        &pose.rotations,
        &mut buf,
    );
    assert_eq!(buf.len(), POSE_HEADER_LEN + 16 * JOINTS);
    // w comes first on the wire.
    assert_eq!(
        &buf[POSE_HEADER_LEN..POSE_HEADER_LEN + 4],
        pose.rotations[0].w.to_le_bytes()
    );
    assert_eq!(decode_pose(&buf).unwrap(), pose);

    // Reuse: the buffer is cleared, not appended to, and not reallocated when big enough.
    let capacity = buf.capacity();
    encode_pose(1, 2, 1, Vec3::ZERO, &pose.rotations[..3], &mut buf);
    assert_eq!(buf.len(), POSE_HEADER_LEN + 16 * 3);
    assert_eq!(buf.capacity(), capacity);
    let small = decode_pose(&buf).unwrap();
    assert_eq!((small.seq, small.t_us, small.flags), (1, 2, 1));
    assert_eq!(small.rotations, &pose.rotations[..3]);

    for cut in 0..buf.len() {
        assert!(decode_pose(&buf[..cut]).is_err(), "cut at {cut}");
    }
    let mut longer = buf.clone();
    longer.push(0);
    assert!(decode_pose(&longer).is_err());
    let mut huge_n = buf.clone();
    huge_n[32..34].copy_from_slice(&u16::MAX.to_le_bytes());
    assert!(decode_pose(&huge_n).is_err());
    encode_pose(0, 0, 0, Vec3::ZERO, &[], &mut buf);
    assert_eq!(decode_pose(&buf).unwrap().rotations, Vec::<Quat>::new());
}

// ---------------------------------------------------------------------------------------------
// Round trip

#[test]
fn take_round_trips_raw_bytes_poses_and_json() {
    let ops = fixture(1, 2000);
    let path = temp_path("round-trip");
    let summary = write_ops(&path, &ops, |_, _| {}).finish().unwrap();
    assert_eq!(summary.messages, ops.len() as u64);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
    assert!(summary.chunks >= 2, "{} chunks", summary.chunks);
    assert_eq!(summary.start_ns, T0);

    let take = Take::open(&path).unwrap();
    let want = expected(&ops, false);
    assert_eq!(want.solved.len(), 2000);
    assert!(want.devices.iter().all(|d| d.raw.len() >= 2000));
    assert_take(&take, &want);
    remove(&[&path]);
}

// ---------------------------------------------------------------------------------------------
// Killed writer

#[test]
fn killed_writer_is_recovered_up_to_its_last_flush() {
    let ops = fixture(2, 1500);
    let path = temp_path("killed-in-process");
    let copy = temp_path("killed-in-process-copy");
    let flushes = [900, 2500, 4000];
    let stop = 4000 + 300; // < 1 MiB past the last flush: still in the open chunk
    let mut snapshot = None;
    let w = write_ops(&path, &ops, |w, done| {
        if flushes.contains(&done) {
            w.flush().unwrap();
        }
        if done == stop {
            // What a SIGKILL here would leave on disk.
            snapshot = Some(std::fs::read(&path).unwrap());
        }
    });
    w.finish().unwrap();
    std::fs::write(&copy, snapshot.unwrap()).unwrap();

    let recovered = Take::open(&copy).unwrap();
    assert_take(&recovered, &expected(&ops[..4000], true));
    // The writer went on to finish the real file normally.
    assert_take(&Take::open(&path).unwrap(), &expected(&ops, false));

    // A writer that is never finished nor dropped (mem::forget) leaves only flushed chunks too.
    let forgotten = temp_path("forgotten");
    let mut w = write_ops(&forgotten, &ops[..600], |_, _| {});
    w.flush().unwrap();
    std::mem::forget(w);
    assert_take(
        &Take::open(&forgotten).unwrap(),
        &expected(&ops[..600], true),
    );
    remove(&[&path, &copy, &forgotten]);
}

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

#[test]
fn killed_child_writer_is_recovered() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let path = temp_path("killed-child");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "recording::child_writer_entry",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let flushed_writes: usize = loop {
        let Some(line) = lines.next() else {
            let status = child.wait().unwrap();
            panic!("child writer exited ({status}) before its third flush");
        };
        let line = line.unwrap();
        if let Some(rest) = line.strip_prefix("FLUSHED ") {
            let (n, writes) = rest.split_once(' ').unwrap();
            if n == "3" {
                break writes.parse().unwrap();
            }
        }
    };
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "child was killed: {status}");

    let ops = fixture(3, 3000);
    let take = Take::open(&path).unwrap();
    assert!(take.recovered);
    let n = message_count(&take);
    assert!(
        n >= flushed_writes,
        "recovered {n} messages, {flushed_writes} were flushed"
    );
    assert_take(&take, &expected(&ops[..n], true));
    remove(&[&path]);
}

// ---------------------------------------------------------------------------------------------
// Hostile and damaged files

#[test]
fn truncated_and_corrupted_takes_never_panic() {
    let ops = fixture(4, 60);
    let path = temp_path("damaged");
    write_ops(&path, &ops, |w, done| {
        if done % 25 == 0 {
            w.flush().unwrap();
        }
    })
    .finish()
    .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let full = expected(&ops, false);
    assert_take(&Take::from_bytes(&bytes).unwrap(), &full);

    // Cuts (every byte of the head and tail, a spread in between): an error or a recovered
    // prefix of the take.
    let mut recovered = 0;
    let len = bytes.len();
    let cuts = (0..400)
        .chain((400..len - 200).step_by(len / 1500))
        .chain(len - 200..len);
    let mut tried = 0;
    for cut in cuts {
        tried += 1;
        if let Ok(take) = Take::from_bytes(&bytes[..cut]) {
            assert!(take.recovered, "cut at {cut} of {}", bytes.len());
            let n = message_count(&take);
            if n == 0 {
                // Cut before the first chunk: not even the channels are there.
                assert_eq!(message_count(&take), 0, "cut at {cut}");
                assert!(take.devices.is_empty(), "cut at {cut}");
            } else {
                assert_eq!(take, expected(&ops[..n], true), "cut at {cut}");
            }
            recovered += 1;
        }
    }
    assert!(
        recovered > tried / 2,
        "{recovered} of {tried} cuts recovered"
    );

    // Random byte flips: anything but a panic.
    let mut rng = Rng::new(99);
    for _ in 0..500 {
        let mut damaged = bytes.clone();
        for _ in 0..=rng.below(4) {
            let i = rng.below(damaged.len() as u64) as usize;
            damaged[i] ^= 1 << rng.below(8);
        }
        let _ = Take::from_bytes(&damaged);
    }

    // Absurd lengths are refused before anything is allocated.
    let mut file = b"\x89MCAP0\r\n".to_vec();
    let header = [0u32.to_le_bytes(), 0u32.to_le_bytes()].concat();
    file.push(0x01);
    file.extend_from_slice(&(header.len() as u64).to_le_bytes());
    file.extend_from_slice(&header);
    let mut channel = file.clone();
    channel.push(0x04);
    channel.extend_from_slice(&12u64.to_le_bytes());
    channel.extend_from_slice(&[1, 0, 0, 0]);
    channel.extend_from_slice(&u32::MAX.to_le_bytes()); // topic "length"
    channel.extend_from_slice(&[0; 4]);
    let take = Take::from_bytes(&channel).unwrap();
    assert!(take.recovered && take.devices.is_empty());
    let mut huge = file.clone();
    huge.push(0x06);
    huge.extend_from_slice(&u64::MAX.to_le_bytes());
    assert_eq!(message_count(&Take::from_bytes(&huge).unwrap()), 0);

    assert!(Take::from_bytes(b"").is_err());
    assert!(Take::from_bytes(b"not an mcap file").is_err());
    remove(&[&path]);
}

#[test]
fn errors_are_one_line_and_name_the_file() {
    let missing = temp_path("missing");
    let e = format!("{}", Take::open(&missing).unwrap_err());
    assert!(
        e.contains(&*missing.to_string_lossy()) && !e.contains('\n'),
        "{e}"
    );

    let path = temp_path("misuse");
    let mut w = TakeWriter::create(&path).unwrap();
    let e = TakeWriter::create(&path).err().unwrap().to_string();
    assert!(e.contains(&*path.to_string_lossy()), "{e}");

    let dev = w.add_device("exo", "exo1", "/dev/ttyUSB0").unwrap();
    assert!(w.add_device("exo", "exo1", "/dev/ttyUSB1").is_err());
    assert!(w.add_device("bad/name", "x", "y").is_err());
    assert!(w.write_json("/nope", 1, &json!({})).is_err());
    assert!(w
        .write_pose("/pose/other", 1, 0, 0, 0, Vec3::ZERO, &[])
        .is_err());
    let too_many = vec![Quat::IDENTITY; usize::from(u16::MAX) + 1];
    assert!(w
        .write_pose("/pose/solved", 1, 0, 0, 0, Vec3::ZERO, &too_many)
        .is_err());
    w.write_json("/skeleton", 1, &json!({"joints": []}))
        .unwrap();
    let e = w
        .write_json("/skeleton", 2, &json!({}))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&*path.to_string_lossy()) && e.contains("/skeleton"),
        "{e}"
    );
    w.write_pose("/pose/solved", 3, 0, 0, 0, Vec3::ZERO, &[])
        .unwrap();

    let other = temp_path("other");
    let mut w2 = TakeWriter::create(&other).unwrap();
    assert!(w2.write_raw(&dev, 1, b"x").is_err());
    w.write_raw(&dev, 4, b"x").unwrap();
    w2.finish().unwrap();
    w.finish().unwrap();

    let take = Take::open(&path).unwrap();
    assert_eq!(take.devices[0].raw, vec![(4, b"x".to_vec())]);
    assert_eq!(take.solved.len(), 1);
    assert!(!take.recovered);
    remove(&[&path, &other]);
}

// ---------------------------------------------------------------------------------------------
// Third-party readers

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
