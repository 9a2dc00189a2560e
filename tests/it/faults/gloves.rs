//! Gloves: each model unplugged and replugged in turn while the suit and the other glove go on.

use super::*;
use crate::support::glove::{self, GloveRig};
use crate::support::suit::pty_pair;

// ---------------------------------------------------------------------------------------------
// Gloves: each model unplugged and replugged in turn while the suit and the other glove go on. Serial gloves
// (CyberGlove, OpenGloves) run their emulators on ptys opened by path through the hardware opener; the 5DT (USB HID,
// no pty) replays its recorded reports through a transport that can be pulled.

/// A glove the studio can unplug and plug in again.
struct VirtualGlove {
    spec: capture::GloveSpec,
    opener: capture::Opener,
    /// `false` pulls the plug, `true` plugs it in again.
    plug: Box<dyn FnMut(bool) + Send>,
}

/// A serial glove emulator on the master end of a pty whose device end is linked at `link`.
struct SerialGlove {
    link: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    _keep: serialport::TTYPort,
}

impl Drop for SerialGlove {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.link);
    }
}

fn plug_serial_glove(
    link: &Path,
    model: mocap_drivers::GloveModel,
    full_scale: u16,
    values: Arc<Vec<Vec<u16>>>,
    start: usize,
) -> SerialGlove {
    use serialport::SerialPort;
    let (master, slave) = pty_pair();
    let stop = Arc::new(AtomicBool::new(false));
    let rig = GloveRig {
        model,
        full_scale,
        rate_hz: model.nominal_rate_hz(),
    };
    let thread = rig.spawn(
        SerialTransport::from_tty(master),
        glove::looping(values, start),
        stop.clone(),
    );
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(slave.name().unwrap(), link).unwrap();
    SerialGlove {
        link: link.to_owned(),
        stop,
        thread: Some(thread),
        _keep: slave,
    }
}

/// A transport that reports `Disconnected` once its plug is pulled (the 5DT's HID device going away).
struct Pullable<T> {
    inner: T,
    plugged: Arc<AtomicBool>,
}

impl<T: Transport> Transport for Pullable<T> {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        if !self.plugged.load(Ordering::Relaxed) {
            return Err(TransportError::Disconnected);
        }
        self.inner.read(buf, timeout)
    }
    fn write(&mut self, data: &[u8]) -> Result<(), TransportError> {
        self.inner.write(data)
    }
    fn rx_time_ns(&self) -> Option<u64> {
        None
    }
}

/// The gloves of a take, as virtual gloves of their models, with their stored calibrations.
fn virtual_gloves(
    dir: &Path,
    take: &Take,
) -> (
    Vec<VirtualGlove>,
    Vec<mocap_solve::gloves::GloveCalibration>,
) {
    let replayed = mocapd::offline::resolve(take, None).unwrap();
    let mut out = Vec::new();
    let mut cals = Vec::new();
    for (g, r) in mocap_solve::pipeline::glove_devices(take)
        .iter()
        .zip(&replayed.gloves)
    {
        cals.push(
            r.calibration
                .clone()
                .expect("the take calibrates its gloves"),
        );
        if g.model.is_hid() {
            let chunks = take
                .devices
                .iter()
                .find(|d| d.name == g.device)
                .unwrap()
                .replay_chunks();
            let plugged = Arc::new(AtomicBool::new(true));
            let p = plugged.clone();
            let opener: capture::Opener = Box::new(move || {
                if !p.load(Ordering::Relaxed) {
                    anyhow::bail!("no 5DT glove found");
                }
                let t = mocap_drivers::ReplayTransport::new(chunks.clone()).realtime();
                Ok(Box::new(Pullable {
                    inner: t,
                    plugged: p.clone(),
                }) as Box<dyn Transport>)
            });
            out.push(VirtualGlove {
                spec: capture::GloveSpec {
                    model: g.model,
                    path: "hid-replay".into(),
                    hand: Some(g.hand),
                    full_scale: g.full_scale,
                },
                opener,
                plug: Box::new(move |on| plugged.store(on, Ordering::Relaxed)),
            });
            continue;
        }
        let link = dir.join(format!("glove-{}", g.hand));
        let spec = capture::GloveSpec {
            model: g.model,
            path: link.to_string_lossy().into_owned(),
            hand: Some(g.hand),
            full_scale: g.full_scale,
        };
        let values = Arc::new(capture::glove_session(take, g).unwrap());
        let (model, fs) = (g.model, g.full_scale);
        let mut current = Some(plug_serial_glove(&link, model, fs, values.clone(), 0));
        out.push(VirtualGlove {
            opener: capture::hardware_opener(&spec, g.hand),
            spec,
            plug: Box::new(move |on| {
                // Unplugged: the pty closes and the path goes away. Back: a new pty under the same path.
                drop(current.take());
                if on {
                    let _ =
                        current.insert(plug_serial_glove(&link, model, fs, values.clone(), 300));
                }
            }),
        });
    }
    (out, cals)
}

/// The bundled take's two CyberGloves, or a synthesized take with two gloves of `model`.
fn glove_take(dir: &Path, model: &str) -> Take {
    if model == "cyberglove22" {
        return Take::open(&Path::new(env!("CARGO_MANIFEST_DIR")).join(capture::DEMO_TAKE))
            .unwrap();
    }
    let motion = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/motion");
    let out = dir.join(format!("{model}.mcap"));
    let st = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .arg("synth")
        .arg(motion.join("cmu_max_131_01_mj_walk.bvh"))
        .args(["--seconds", "2", "--glove", model, "--left-hand"])
        .arg(motion.join("hand/leap_grab.json"))
        .arg("--right-hand")
        .arg(motion.join("hand/leap_HandSplay-110fps.json"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    Take::open(&out).unwrap()
}

fn gloves_unplugged_and_replugged(test: &str, model: &str, done: &'static AtomicBool) {
    let s = session();
    let dir = temp_dir("faults", test);
    let take = {
        let _forks = forks();
        glove_take(&dir, model)
    };
    let _ptys = ptys();
    let (gloves, stored_gloves) = virtual_gloves(&dir, &take);
    assert_eq!(gloves.len(), 2);
    let specs: Vec<capture::GloveSpec> = gloves.iter().map(|g| g.spec.clone()).collect();
    let mut plugs = Vec::new();
    let mut openers = Vec::new();
    for g in gloves {
        openers.push(g.opener);
        plugs.push(g.plug);
    }
    // The suit on a plain pty pair, 6 s at 500 Hz (the session's samples, then again).
    let (host, dev) = serialport::TTYPort::pair().unwrap();
    let mut all = s.samples.clone();
    all.extend_from_slice(&s.samples[..500]);
    let total = all.len();
    let mut suit = Suit::spawn(
        SerialTransport::from_tty(dev),
        all,
        emulator_cfg(1_000, true),
        clean(),
        false,
    );
    let take_path = dir.join("take.mcap");
    let opts = CaptureOptions {
        record: Some(take_path.clone()),
        seconds: Some(60.0),
        quiet: true,
        port: "pty".into(),
        gloves: specs.clone(),
        solver: SolverConfig {
            calibration: Some(s.calibration.clone()),
            gloves: stored_gloves.clone(),
            ..SolverConfig::default()
        },
        ..CaptureOptions::default()
    };
    // The studio: 1.5 s in, the left glove goes for 1 s; 3.5 s in, the right one.
    let count = Arc::new(AtomicUsize::new(0));
    let c2 = count.clone();
    let studio = std::thread::spawn(move || {
        let wait = |n: usize| {
            let deadline = Instant::now() + Duration::from_secs(40);
            while c2.load(Ordering::Relaxed) < n && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        let mut windows = Vec::new();
        for (i, at) in [(0usize, 750usize), (1, 1750)] {
            wait(at);
            let gone = wall_ns();
            (plugs[i])(false);
            wait(at + 500);
            let back = wall_ns();
            (plugs[i])(true);
            windows.push((gone, back));
        }
        wait(total);
        done.store(true, Ordering::Relaxed);
        (windows, plugs)
    });
    let report = capture::capture_with_gloves(
        SerialTransport::from_tty(host),
        None,
        openers,
        &opts,
        done,
        &mut |_| {
            count.fetch_add(1, Ordering::Relaxed);
        },
    )
    .unwrap();
    let (windows, plugs) = studio.join().unwrap();
    drop(plugs);
    let wire = suit.wire();
    suit.unplug();
    let rec = Take::open(&take_path).unwrap();
    // The suit went on at full rate through both outages: every sample solved, nothing lost.
    check_take(
        model,
        &rec,
        &report,
        &[Conn {
            wire: &wire,
            skip: 0,
            offset: None,
        }],
    );
    assert_eq!(report.samples, total as u64, "{model}: {report:?}");
    let kinds = event_kinds(&rec);
    for name in ["glove-left", "glove-right"] {
        let seq: Vec<&String> = kinds.iter().filter(|k| k.starts_with(name)).collect();
        assert_eq!(
            seq,
            vec![
                &format!("{name} connected"),
                &format!("{name} disconnected"),
                &format!("{name} connected")
            ],
            "{model}: {kinds:?}"
        );
    }
    // While one glove was gone the other kept sending (its reads go on inside the window, at least half its
    // nominal rate), and the gone one came back with reads after its window.
    let device = |i: usize| {
        let name = format!("glove-{}", specs[i].hand.unwrap());
        rec.devices.iter().find(|d| d.name == name).unwrap()
    };
    let rate = f64::from(specs[0].model.nominal_rate_hz());
    for (i, (gone, back)) in windows.iter().enumerate() {
        let (this, other) = (device(i), device(1 - i));
        let inside = other
            .raw
            .iter()
            .filter(|(t, _)| *t > *gone && *t < *back)
            .count();
        let want = (rate * (back - gone) as f64 * 1e-9 * 0.5) as usize;
        assert!(
            inside >= want,
            "{model}: {}: {inside} reads while {} was gone (want {want})",
            other.name,
            this.name
        );
        let after = this.raw.iter().filter(|(t, _)| *t > *back).count();
        assert!(
            after > 20,
            "{model}: {}: {after} reads after it came back",
            this.name
        );
    }
    // The gloves kept their calibrations (the stored ones, never replaced) and solved samples after coming back.
    let cal = rec.calibration.as_ref().unwrap();
    let recorded: Vec<mocap_solve::gloves::GloveCalibration> =
        serde_json::from_value(cal["gloves"].clone()).unwrap();
    assert_eq!(recorded.len(), 2);
    for (r, st) in recorded.iter().zip(&stored_gloves) {
        assert_eq!(r.source, "stored");
        assert_eq!((&r.open, &r.gain), (&st.open, &st.gain), "{model}");
    }
    for (name, n) in &report.gloves {
        assert!(*n > 100, "{model}: {name}: {n} samples solved");
    }
    assert_eq!(report.glove_drops, 0);
    eprintln!(
        "{model}: gloves solved {:?} through two unplugs; suit {} of {total} samples",
        report.gloves, report.samples
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cyberglove_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("cyberglove", "cyberglove22", &DONE);
}

#[test]
fn opengloves_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("opengloves", "opengloves", &DONE);
}

#[test]
fn fivedt_unplugged_and_replugged_while_the_rest_goes_on() {
    static DONE: AtomicBool = AtomicBool::new(false);
    gloves_unplugged_and_replugged("fivedt", "5dt14", &DONE);
}
