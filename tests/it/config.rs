//! `mocapd run --config studio.toml` as a user runs it: a virtual suit and two virtual CyberGloves on
//! pseudo-terminals named in the file, a take recorded into the file's folder that replays, VMC to the file's
//! target; flags over the file; one-line errors for unknown keys and for hostile or truncated files.
//!
//! Real-time tests: they assert on content, with generous timeouts, never on timing.

use crate::support::glove::{self, GloveRig};
use crate::support::suit::{pty_pair, VirtualSuit};
use crate::support::temp_dir;
use mocap_drivers::exo1::EmulatorConfig;
use mocap_drivers::SerialTransport;
use mocapd::recording::Take;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Virtual devices on pseudo-terminals playing a bundled take in real time; the daemon opens the `paths`.
struct Rig {
    /// The suit's port, then each glove's (model, hand, port).
    suit: String,
    gloves: Vec<(String, String, String)>,
    emulator: VirtualSuit,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// The daemon's ends, kept open so the device ends never see a hang-up before the daemon opens them.
    _ports: Vec<serialport::TTYPort>,
}

impl Rig {
    fn start(take: &str, with_gloves: bool) -> Rig {
        let take = Take::open(&Path::new(env!("CARGO_MANIFEST_DIR")).join(take)).unwrap();
        let dev = take.devices.iter().find(|d| d.name == "exo").unwrap();
        let (descriptor, samples) =
            mocapd::capture::suit_session(dev.raw.iter().map(|(_, b)| b.as_slice())).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let mut ports = Vec::new();
        let (suit_end, port) = pty_pair();
        let suit = serialport::SerialPort::name(&port).unwrap();
        ports.push(port);
        let cfg = EmulatorConfig {
            descriptor,
            realtime: true,
            ..EmulatorConfig::default()
        };
        let emulator = VirtualSuit::spawn(SerialTransport::from_tty(suit_end), samples, true, cfg);
        let mut gloves = Vec::new();
        for g in mocap_solve::pipeline::glove_devices(&take)
            .into_iter()
            .filter(|_| with_gloves)
        {
            let values = Arc::new(mocapd::capture::glove_session(&take, &g).unwrap());
            let (dev_end, port) = pty_pair();
            let path = serialport::SerialPort::name(&port).unwrap();
            ports.push(port);
            gloves.push((g.model.as_str().to_string(), g.hand.to_string(), path));
            threads.push(GloveRig::new(g.model).spawn(
                SerialTransport::from_tty(dev_end),
                glove::looping(values, 0),
                stop.clone(),
            ));
        }
        Rig {
            suit,
            gloves,
            emulator,
            stop,
            threads,
            _ports: ports,
        }
    }

    fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
        let _ = self.emulator.finish_with_transport();
    }
}

/// A UDP socket standing in for a VMC receiver.
fn receiver() -> (UdpSocket, String) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let a = s.local_addr().unwrap().to_string();
    (s, a)
}

/// A local UDP port nobody listens on.
fn closed_port() -> String {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().to_string()
}

fn received_vmc(s: &UdpSocket) -> bool {
    let mut buf = [0u8; 65_536];
    match s.recv(&mut buf) {
        Ok(n) => buf[..n].starts_with(b"#bundle\0"),
        Err(_) => false,
    }
}

#[test]
fn run_with_a_studio_config_records_a_take_in_its_folder_that_replays() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("config", "studio");
    let rig = Rig::start("recordings/exo1-walk-gloves.mcap", true);
    assert_eq!(rig.gloves.len(), 2, "the bundled take has two gloves");
    let (vmc, target) = receiver();
    let mut toml = format!(
        "# a studio\n[devices]\nexo = \"{}\"\nglove_full_scale = 4095\n",
        rig.suit
    );
    for (model, hand, path) in &rig.gloves {
        toml += &format!(
            "[[devices.glove]]\nmodel = \"{model}\"\npath = \"{path}\"\nhand = \"{hand}\"\n"
        );
    }
    toml += &format!(
        "[performer]\nname = \"Ana\"\n[sinks.vmc]\ntarget = \"{target}\"\nrate = 30\n[recording]\nfolder = \"takes\"\nrecord = true\n"
    );
    let cfg = dir.join("studio.toml");
    std::fs::write(&cfg, toml).unwrap();
    // Run from another folder: "takes" is relative to the config file, not to the working directory.
    let elsewhere = temp_dir("config", "studio-cwd");
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--config"])
        .arg(&cfg)
        .args(["--seconds", "7"])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    rig.stop();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "run --config failed: {stderr}");
    assert!(
        stderr.contains(&format!("vmc: sending to {target} at 30 Hz")),
        "the file's sink and rate: {stderr}"
    );
    assert!(received_vmc(&vmc), "no VMC datagram at the file's target");
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);
    let takes: Vec<PathBuf> = std::fs::read_dir(dir.join("takes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(takes.len(), 1, "{takes:?}");
    let name = takes[0].file_name().unwrap().to_str().unwrap().to_string();
    // take-YYYYMMDD-HHMMSS.mcap
    let digits: String = name.chars().filter(char::is_ascii_digit).collect();
    assert!(
        name.starts_with("take-20")
            && name.ends_with(".mcap")
            && name.len() == 25
            && digits.len() == 14,
        "{name}"
    );
    let take = Take::open(&takes[0]).unwrap();
    assert_eq!(take.devices.len(), 3, "suit and two gloves");
    assert_eq!(take.meta.as_ref().unwrap()["performer_name"], "Ana");
    let r = mocapd::offline::resolve(&take, None).unwrap();
    assert!(r.poses.len() > 1000, "{} poses replayed", r.poses.len());
    assert_eq!(r.gloves.len(), 2, "both gloves replay");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&elsewhere);
}

#[test]
fn flags_beat_the_studio_config() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("config", "flags");
    let rig = Rig::start("recordings/exo1-walk.mcap", false);
    let (vmc, target) = receiver();
    let cfg = dir.join("studio.toml");
    std::fs::write(
        &cfg,
        format!(
            "[devices]\nexo = \"/dev/mocapd-no-such-port\"\n[sinks.vmc]\ntarget = \"{}\"\nrate = 90\n[recording]\nfolder = \"takes\"\nrecord = true\n",
            closed_port()
        ),
    )
    .unwrap();
    let record = dir.join("given.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--config"])
        .arg(&cfg)
        .args(["--exo", &rig.suit, "--vmc", &target, "--vmc-rate", "60"])
        .args(["--seconds", "2.5", "--quiet", "--record"])
        .arg(&record)
        .output()
        .unwrap();
    rig.stop();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // --vmc-rate 60 is the default value, given: it still beats the file's 90.
    assert!(
        stderr.contains(&format!("vmc: sending to {target} at 60 Hz")),
        "{stderr}"
    );
    assert!(received_vmc(&vmc), "no VMC datagram at the flag's target");
    assert!(Take::open(&record).unwrap().devices.len() == 1);
    assert!(!dir.join("takes").exists(), "--record beats [recording]");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_key_is_one_line_naming_the_file_and_the_key() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("config", "unknown");
    let cfg = dir.join("studio.toml");
    std::fs::write(
        &cfg,
        "[devices]\nexo = \"/dev/ttyACM0\"\n\n[sinks.vmc]\ntargett = \"127.0.0.1:39539\"\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].contains(&format!(
            "{}:5: [sinks.vmc] targett: unknown key `targett`",
            cfg.display()
        )),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_without_a_suit_port_names_both_ways_to_give_one() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["run", "--seconds", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--exo") && stderr.contains("--config"),
        "{stderr}"
    );
}

/// Hostile and truncated studio configs (issue 6): each is one line on stderr naming the file, exit code 1 (not
/// a signal), quickly; sizes are bounded before reading.
#[test]
fn hostile_studio_configs_are_one_line_errors_naming_the_file() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let dir = temp_dir("config", "hostile");
    let deep = format!(
        "[devices]\nexo = {}1{}\n",
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    let big = format!("# {}\n", "x".repeat(17 << 20));
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "truncated.toml",
            b"[devices]\nexo = \"/dev/tty".to_vec(),
            ":2:",
        ),
        ("header.toml", b"[devices".to_vec(), ":1:"),
        (
            "binary.toml",
            vec![0xff, 0xfe, 0x00, 0x9c, b'\n'],
            "not UTF-8",
        ),
        (
            "type.toml",
            b"[sinks.vmc]\nrate = \"fast\"\n".to_vec(),
            "rate",
        ),
        ("nan.toml", b"[sinks.vmc]\nrate = nan\n".to_vec(), "rate"),
        (
            "negative.toml",
            b"[sinks.vmc]\nrate = -5\n".to_vec(),
            "rate",
        ),
        (
            "glove.toml",
            b"[[devices.glove]]\nmodel = \"powerglove\"\npath = \"x\"\n".to_vec(),
            "model",
        ),
        ("deep.toml", deep.into_bytes(), "deep.toml"),
        ("big.toml", big.into_bytes(), "allowed"),
    ];
    let mut failures = Vec::new();
    for (name, bytes, needle) in &cases {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let start = std::time::Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["run", "--seconds", "1", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = stderr.trim().lines().collect();
        eprintln!("{name}: {}", stderr.trim());
        let ok = out.status.code() == Some(1)
            && lines.len() == 1
            && lines[0].starts_with("error: ")
            && lines[0].contains(&*path.to_string_lossy())
            && lines[0].contains(needle)
            && start.elapsed() < Duration::from_secs(60);
        if !ok {
            failures.push(format!("{name}: code {:?}: {stderr}", out.status.code()));
        }
    }
    for (label, path) in [("a device", "/dev/zero"), ("a folder", "/tmp")] {
        let out = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["run", "--seconds", "1", "--config", path])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        eprintln!("{label}: {}", stderr.trim());
        if out.status.code() != Some(1)
            || stderr.trim().lines().count() != 1
            || !stderr.contains(path)
        {
            failures.push(format!("{label}: code {:?}: {stderr}", out.status.code()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}
