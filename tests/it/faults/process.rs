//! `mocapd run` as a subprocess on a suit plugged in at a path: a full disk, Ctrl-C, kill -9.

use super::*;

// ---------------------------------------------------------------------------------------------
// `mocapd run` as a subprocess on a suit plugged in at a path: a full disk, Ctrl-C, kill -9.

fn mocapd_run(dir: &Path, extra: &[&str], prefix: &[&str]) -> Child {
    let exe = env!("CARGO_BIN_EXE_mocapd");
    let mut args: Vec<String> = prefix.iter().map(|s| s.to_string()).collect();
    args.push(exe.into());
    args.extend(
        [
            "run",
            "--exo",
            &dir.join("suit0").to_string_lossy(),
            "--record",
            &dir.join("take.mcap").to_string_lossy(),
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    args.extend(extra.iter().map(|s| s.to_string()));
    Command::new(&args[0])
        .args(&args[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for(lines: &Arc<Mutex<Vec<String>>>, what: impl Fn(&[String]) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !what(&lines.lock().unwrap()) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn status_lines(lines: &[String]) -> usize {
    lines.iter().filter(|l| l.contains(" Hz | poses ")).count()
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// The raw bytes of a take are a prefix of the wire, and its poses come from samples on it.
fn check_prefix(what: &str, take: &Take, wire: &Wire) {
    let raw: Vec<u8> = take.devices[0]
        .raw
        .iter()
        .flat_map(|(_, b)| b.iter().copied())
        .collect();
    assert!(!raw.is_empty(), "{what}: no raw bytes");
    assert!(
        raw.len() <= wire.bytes.len() && raw[..] == wire.bytes[..raw.len()],
        "{what}: the take's raw bytes are not what the port delivered"
    );
    let sent: std::collections::HashSet<(u16, u32)> =
        wire.samples().map(|(_, s, t)| (s, t)).collect();
    assert!(!take.solved.is_empty(), "{what}: no poses");
    for w in take.solved.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "{what}: skipped frames");
    }
    for p in &take.solved {
        assert!(sent.contains(&(p.seq as u16, p.t_us as u32)), "{what}");
    }
}

/// The MCAP footer points at a summary section (an indexed file).
fn summary_start(path: &Path) -> u64 {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[b.len() - 8..], mcap::MAGIC, "end magic");
    let footer = &b[b.len() - 8 - 29..b.len() - 8];
    assert_eq!(footer[0], 0x02, "footer record");
    u64::from_le_bytes(footer[9..17].try_into().unwrap())
}

fn python_mcap_summary(path: &Path) -> Option<serde_json::Value> {
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    if !dir.join("py/mcap").is_dir() {
        eprintln!(
            "python mcap reader not installed; the footer and our indexed reader are checked"
        );
        return None;
    }
    let script = "import sys, json\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\ns = r.get_summary()\nprint(json.dumps({'summary': s is not None, 'messages': s.statistics.message_count if s and s.statistics else 0, 'chunks': len(s.chunk_indexes) if s else 0}))\n";
    let out = Command::new("python3")
        .env("PYTHONPATH", dir.join("py"))
        .args(["-c", script])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn ctrl_c_during_a_take_leaves_a_clean_indexed_file() {
    let s = session();
    let _alone = alone();
    let dir = temp_dir("faults", "ctrlc");
    let (p, _) = plug(&dir, "suit0", s.samples.clone(), emulator_cfg(1_000, true));
    let mut child = mocapd_run(&dir, &[], &[]);
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    wait_for(&lines, |l| status_lines(l) >= 3);
    signal(&child, "-INT");
    let status = child.wait().unwrap();
    let wire = p.unplug();
    let stderr = lines.lock().unwrap().join("\n");
    assert!(status.success(), "exit {status:?}:\n{stderr}");
    let path = dir.join("take.mcap");
    let take = Take::open(&path).unwrap();
    assert!(!take.recovered, "a finished take has its footer");
    assert!(summary_start(&path) > 0, "the footer points at a summary");
    check_prefix("ctrl-c", &take, &wire);
    if let Some(py) = python_mcap_summary(&path) {
        assert_eq!(py["summary"], true, "{py}");
        assert!(py["chunks"].as_u64().unwrap() > 0, "{py}");
        let messages: usize = take
            .devices
            .iter()
            .map(|d| d.raw.len() + d.descriptors.len())
            .sum::<usize>()
            + take.solved.len();
        assert!(
            py["messages"].as_u64().unwrap() as usize >= messages,
            "{py}"
        );
    }
    assert!(
        stderr.contains("wrote "),
        "the take's summary line:\n{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kill_9_during_a_take_recovers_up_to_the_last_chunk() {
    let s = session();
    let _alone = alone();
    let dir = temp_dir("faults", "kill9");
    let (p, _) = plug(&dir, "suit0", s.samples.clone(), emulator_cfg(1_000, true));
    let mut child = mocapd_run(&dir, &[], &[]);
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    // Calibrated and at least two flushes (500 ms each) into the motion.
    wait_for(&lines, |l| status_lines(l) >= 3);
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    let wire = p.unplug();
    let path = dir.join("take.mcap");
    let take = Take::open(&path).unwrap();
    assert!(take.recovered, "no footer after kill -9");
    check_prefix("kill -9", &take, &wire);
    // At 500 Hz, 3 status lines in: more than a second of poses reached the disk.
    assert!(
        take.solved.len() > 500,
        "{} poses recovered",
        take.solved.len()
    );
    assert!(take.calibration.is_some() && take.skeleton.is_some());
    eprintln!(
        "kill -9: recovered {} poses and {} raw reads",
        take.solved.len(),
        take.devices[0].raw.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn disk_full_during_a_take_capture_goes_on_and_says_so() {
    use std::net::UdpSocket;
    let s = session();
    let _alone = alone();
    let dir = temp_dir("faults", "diskfull");
    let mut twice = s.samples.clone();
    twice.extend_from_slice(&s.samples);
    let (p, _) = plug(&dir, "suit0", twice, emulator_cfg(1_000, true));
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    receiver
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let vmc = receiver.local_addr().unwrap().to_string();
    // The take may not grow past 160 KiB: writes past it fail with EFBIG (SIGXFSZ ignored, as a daemon under a
    // file size limit sees them), as they would with ENOSPC on a full disk.
    let limit = 160 * 1024u64;
    let fsize = format!("--fsize={limit}");
    let mut child = mocapd_run(
        &dir,
        &["--seconds", "6", "--vmc", &vmc, "--vmc-rate", "50"],
        &[
            "sh",
            "-c",
            "trap '' XFSZ; exec \"$@\"",
            "sh",
            "prlimit",
            &fsize,
            "--",
        ],
    );
    let lines = crate::support::lines_of(child.stderr.take().unwrap());
    let mut datagrams = Vec::new();
    let mut buf = [0u8; 9000];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        match receiver.recv(&mut buf) {
            Ok(_) => datagrams.push(Instant::now()),
            Err(_) => {
                if child.try_wait().unwrap().is_some() {
                    break;
                }
            }
        }
    }
    let status = child.wait().unwrap();
    let wire = p.unplug();
    let lines = lines.lock().unwrap().clone();
    let stderr = lines.join("\n");
    assert!(
        !status.success(),
        "a take that could not be written fails the run:\n{stderr}"
    );
    let errors: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains("error: recording stopped"))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(errors.len(), 1, "said once:\n{stderr}");
    let after = status_lines(&lines[errors[0]..]);
    assert!(after >= 2, "capture goes on after the failure:\n{stderr}");
    assert!(
        lines[errors[0]..]
            .iter()
            .any(|l| l.contains(" Hz | poses ") && l.contains("NOT RECORDING")),
        "{stderr}"
    );
    assert!(stderr.contains("is incomplete"), "{stderr}");
    // The sink went on the whole time: 50 Hz for 6 s.
    assert!(datagrams.len() > 200, "{} VMC datagrams", datagrams.len());
    // What reached the disk is recoverable and true to the wire.
    let path = dir.join("take.mcap");
    assert!(std::fs::metadata(&path).unwrap().len() <= limit);
    let take = Take::open(&path).unwrap();
    assert!(take.recovered);
    check_prefix("disk full", &take, &wire);
    let drops: u64 = lines
        .iter()
        .filter(|l| l.starts_with("captured "))
        .find_map(|l| {
            l.split("recorder drops ")
                .nth(1)
                .and_then(|r| r.split(',').next())
                .and_then(|n| n.trim().parse().ok())
        })
        .expect("the report counts what was not written");
    assert!(drops > 0, "{stderr}");
    eprintln!(
        "disk full: {} poses recovered from {} bytes, {drops} records not written, {} VMC datagrams",
        take.solved.len(),
        std::fs::metadata(&path).unwrap().len(),
        datagrams.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
