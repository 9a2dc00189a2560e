//! The recorder never blocks its caller: a full queue drops and counts, and the count reaches `/events`.

use super::*;
use crate::recording::Take;

/// A take's path in the temporary folder, unique to this process (each test removes its file when done).
fn temp_path(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("mocapd-recorder-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// A recorder of 4 queued records on `path` whose writer waits until the sender is sent to or dropped.
fn paused(path: &std::path::Path) -> (Recorder, crossbeam_channel::Sender<()>) {
    let (open, gate) = crossbeam_channel::bounded::<()>(1);
    let rec = Recorder::spawn_with(
        TakeWriter::create(path).unwrap(),
        "exo",
        "exo1",
        "test",
        4,
        Some(gate),
    )
    .unwrap();
    (rec, open)
}

#[test]
fn full_queue_drops_are_counted_and_reported() {
    let path = temp_path("drops.mcap");
    let (mut rec, open) = paused(&path);
    // The writer is paused: 4 fit, the other 6 are dropped, and none of the pushes waits.
    let t = Instant::now();
    for i in 0..10u8 {
        rec.raw(1_000 + u64::from(i), &[i; 3]);
    }
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "pushing into a full queue blocked"
    );
    assert_eq!(rec.dropped(), 6);
    assert_eq!(rec.unreported, 6);
    // A rare record is not dropped: it waits in the backlog.
    rec.event(2_000, "disconnected");
    assert_eq!(rec.dropped(), 6);
    assert_eq!(rec.backlog.len(), 1);
    // Let the writer run; once there is room the drop count is reported before the next record.
    open.send(()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !rec.tx.as_ref().unwrap().is_empty() {
        assert!(
            Instant::now() < deadline,
            "the writer never drained the queue"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    rec.raw(3_000, b"after");
    assert_eq!(
        rec.unreported, 0,
        "the drop count was not handed over once there was room"
    );
    assert!(rec.backlog.is_empty());
    assert_eq!(rec.dropped(), 6);
    rec.finish().unwrap();

    let take = Take::open(&path).unwrap();
    let raw: Vec<&[u8]> = take.devices[0]
        .raw
        .iter()
        .map(|(_, b)| b.as_slice())
        .collect();
    assert_eq!(
        raw,
        vec![&[0u8; 3][..], &[1; 3], &[2; 3], &[3; 3], b"after"]
    );
    assert!(
        take.events
            .contains(&serde_json::json!({ "kind": "disconnected" })),
        "{:?}",
        take.events
    );
    assert!(
        take.events
            .contains(&serde_json::json!({ "kind": "dropped", "count": 6 })),
        "{:?}",
        take.events
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn long_reads_are_split_and_poses_wait_for_the_skeleton() {
    let path = temp_path("split.mcap");
    let mut rec =
        Recorder::spawn(TakeWriter::create(&path).unwrap(), "exo", "exo1", "test").unwrap();
    let data: Vec<u8> = (0..(RAW_CHUNK * 2 + 7)).map(|i| i as u8).collect();
    rec.raw(5, &data);
    let pose = SolvedPose {
        seq: 9,
        t_us: 99,
        ..SolvedPose::default()
    };
    rec.pose(6, &pose);
    rec.json(
        recording::TOPIC_SKELETON,
        7,
        serde_json::json!({ "joints": [] }),
    );
    let summary = rec.finish().unwrap();
    assert_eq!(summary.path, path);
    let take = Take::open(&path).unwrap();
    let raw = &take.devices[0].raw;
    assert_eq!(raw.len(), 3);
    assert!(raw.iter().all(|(t, _)| *t == 5));
    assert_eq!(
        raw.iter()
            .flat_map(|(_, b)| b.iter().copied())
            .collect::<Vec<u8>>(),
        data
    );
    assert_eq!(take.solved.len(), 1);
    assert_eq!((take.solved[0].seq, take.solved[0].t_us), (9, 99));
    assert!(take.skeleton.is_some());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn the_zstd_level_is_in_the_takes_metadata() {
    let path = temp_path("level.mcap");
    let mut rec =
        Recorder::spawn(TakeWriter::create(&path).unwrap(), "exo", "exo1", "test").unwrap();
    rec.raw(5, &[7; 300]);
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (mut level, mut chunks) = (None, 0);
    for r in mcap::read::LinearReader::new(&bytes).unwrap() {
        match r.unwrap() {
            mcap::records::Record::Metadata(m) if m.name == recording::METADATA_NAME => {
                level = m.metadata.get("zstd_level").cloned();
            }
            mcap::records::Record::Chunk { header, .. } => {
                assert_eq!(header.compression, "zstd");
                chunks += 1;
            }
            _ => {}
        }
    }
    assert_eq!(level.as_deref(), Some("1"));
    assert_eq!(
        level,
        Some(crate::recording::writer::ZSTD_LEVEL.to_string())
    );
    assert!(chunks > 0);
    let _ = std::fs::remove_file(&path);
}

/// `policy` and `prio` of `/proc/self/task/<tid>/sched` for every thread of this process named `name`.
fn sched_of(name: &str) -> Vec<(u32, i32)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if comm.trim_end() != name {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(e.path().join("sched")) else {
            continue;
        };
        let field = |f: &str| {
            text.lines()
                .find(|l| l.split_whitespace().next() == Some(f))
                .and_then(|l| l.rsplit(':').next())
                .map(|v| v.trim().to_string())
                .unwrap_or_default()
        };
        if let (Ok(p), Ok(q)) = (field("policy").parse(), field("prio").parse()) {
            out.push((p, q));
        }
    }
    out
}

#[cfg(target_os = "linux")]
#[test]
fn the_writer_thread_runs_as_background_work() {
    let path = temp_path("sched.mcap");
    let (rec, open) = paused(&path);
    let me = mocap_drivers::sched::current().unwrap();
    let want_prio = 120 + (me.nice + mocap_drivers::sched::BACKGROUND_NICE).min(19);
    // Every recorder thread of this process sets its class first thing (other tests' recorders included), so
    // each one seen is SCHED_BATCH (3) at the lower priority within a moment of its start.
    let deadline = Instant::now() + Duration::from_secs(5);
    let seen = loop {
        let s = sched_of("mocapd-recorder");
        if !s.is_empty() && s.iter().all(|&(p, q)| p == 3 && q == want_prio) {
            break s;
        }
        assert!(Instant::now() < deadline, "recorder threads: {s:?}");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(!seen.is_empty());
    drop(open);
    rec.finish().unwrap();
    let _ = std::fs::remove_file(&path);
}
