//! Live retargeting for `mocapd run` and `mocapd demo` with `--character`: every solved pose onto the
//! character as it arrives, through the IK stage, into one reused [`CharacterPose`].
//!
//! It is a sink like the others: [`spawn`] runs the [`LiveRetarget`] on its own thread (`mocapd-sink-retarget`)
//! behind a drop-oldest queue of [`RETARGET_QUEUE`] poses ([`super::Sinks`]' overflow policy, counted in its
//! `dropped`; `sent` counts the poses retargeted), so the IK never runs on the capture thread. At the end it
//! takes every pose still queued, then [`RetargetHandle::finish`] gets the retargeter back for the figures and
//! the export.
//!
//! The character is loaded and mapped before the capture starts (the mapping report is printed then). The
//! retargeter itself is built at the first pose, once the performer is known: from the proportions of a
//! stored calibration (or of the recording a demo plays) when given, otherwise estimated from that first pose
//! (the solver's poses start with the T-pose hold: the hips' height over the lowest heel or ball point,
//! against the template's in the same pose, sizes the template). Contact comes from the suit's foot switches
//! once any has closed, else from the motion. After setup a pose allocates nothing but the amortised growth of
//! the buffers kept for `--export` and the quality figures. At the end: the quality figures, and with
//! `--export` the character take written on the suit clock's uniform timeline (.glb, .gltf or .bvh).

use crate::formats::character::Character;
use crate::retarget::bonemap::{BoneMap, MappingFile};
use crate::retarget::{
    write_character_take, CharacterIk, CharacterPose, QualityMeter, RetargetInput, Retargeter,
};
use anyhow::Context;
use crossbeam_channel::{Receiver, Sender};
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{self, contact_points, idx, Proportions};
use mocap_solve::skeleton::{Skeleton, WorldTransform};
use mocap_solve::solver::SolvedPose;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// What to retarget onto, live.
#[derive(Debug, Clone, Default)]
pub struct LiveRetargetOptions {
    pub character: PathBuf,
    /// Bone mapping overrides (TOML).
    pub map: Option<PathBuf>,
    /// Write the retargeted take here at the end (.glb, .gltf or .bvh).
    pub export: Option<PathBuf>,
    /// Retarget even if core body bones did not map (else that is an error).
    pub partial: bool,
    /// The performer's proportions, when known before the capture (a stored calibration, the demo's take).
    pub performer: Option<Proportions>,
    /// Poses expected (sizes the buffers once).
    pub expected_poses: usize,
    /// Print nothing but errors.
    pub quiet: bool,
}

struct Running {
    retargeter: Retargeter,
    ik: CharacterIk,
    meter: QualityMeter,
}

/// A live retarget (see the module doc).
pub struct LiveRetarget {
    opts: LiveRetargetOptions,
    character: Character,
    map: BoneMap,
    running: Option<Running>,
    failed: Option<String>,
    pose: CharacterPose,
    switches: bool,
    last_t: Option<u64>,
    poses: u64,
    // Kept for --export: suit time, local rotations (character joints per pose), root translations.
    times: Vec<u64>,
    /// Added to suit times for the export, so that a restarted suit clock (a reboot, the demo's loop) goes on
    /// one step after the last exported time instead of back; and that step, µs.
    t_shift: u64,
    step_us: u64,
    rotations: Vec<Quat>,
    translations: Vec<Vec3>,
}

/// The performer's size from a standing pose: the hips' height over the lowest heel or ball point, against
/// the template's in the same pose. Returns the body height.
pub fn estimate_height(p: &SolvedPose) -> Option<f32> {
    let template = Proportions::for_height(1.75);
    let s = humanoid::skeleton(&template);
    let mut fk = [WorldTransform::default(); 55];
    crate::retarget::motion::frame_fk(&s, &p.world, Vec3::ZERO, &mut fk);
    let (heel, ball) = contact_points(&template);
    let lowest = [
        (idx::L_FOOT, heel),
        (idx::R_FOOT, heel),
        (idx::L_TOES, ball),
        (idx::R_TOES, ball),
    ]
    .iter()
    .map(|&(b, off)| (fk[b].position + fk[b].rotation * off).y)
    .fold(f32::INFINITY, f32::min);
    let depth = -lowest;
    (p.root.y > 0.3 && depth > 0.3 && p.root.y.is_finite()).then(|| 1.75 * p.root.y / depth)
}

impl LiveRetarget {
    /// Loads and maps the character (printing the mapping report), checks the export path.
    pub fn new(opts: LiveRetargetOptions) -> anyhow::Result<LiveRetarget> {
        if let Some(out) = &opts.export {
            crate::retarget::check_output(out)?;
        }
        let character = Character::load(&opts.character)?;
        let file = opts.map.as_deref().map(MappingFile::load).transpose()?;
        let map = BoneMap::new(&character, file.as_ref())
            .with_context(|| format!("mapping the humanoid onto {}", opts.character.display()))?;
        map.require_core(&character, opts.partial)
            .with_context(|| format!("{}", opts.character.display()))?;
        if !opts.quiet {
            eprint!("{}", map.report(&character).to_text());
        }
        let n = character.len();
        let keep = if opts.export.is_some() {
            opts.expected_poses
        } else {
            0
        };
        Ok(LiveRetarget {
            pose: CharacterPose {
                local: vec![Quat::IDENTITY; n],
                translated_joint: map.root_motion,
                translation: Vec3::ZERO,
            },
            times: Vec::with_capacity(keep),
            rotations: Vec::with_capacity(keep * n),
            translations: Vec::with_capacity(keep),
            character,
            map,
            running: None,
            failed: None,
            switches: false,
            last_t: None,
            t_shift: 0,
            step_us: 1_000_000 / 240,
            poses: 0,
            opts,
        })
    }

    fn start(&mut self, p: &SolvedPose) -> anyhow::Result<Running> {
        let (props, how) = match (self.opts.performer, estimate_height(p)) {
            (Some(pr), _) => (pr, "given".to_string()),
            (None, Some(h)) => (
                Proportions::for_height(h),
                format!("estimated from the first pose ({h:.2} m)"),
            ),
            (None, None) => (
                Proportions::for_height(1.75),
                "assumed (1.75 m: the first pose was not standing)".to_string(),
            ),
        };
        let source: Skeleton = humanoid::skeleton(&props);
        let retargeter = Retargeter::new(&source, &self.character, &self.map)
            .with_context(|| format!("preparing the retarget onto {}", self.character.name))?;
        if !self.opts.quiet {
            eprintln!(
                "retarget: live onto {} (performer {how}; {:.3} character units per metre)",
                self.character.name,
                retargeter.scale()
            );
        }
        let ik = CharacterIk::new(&retargeter);
        let meter = QualityMeter::new(&retargeter, self.opts.expected_poses);
        Ok(Running {
            retargeter,
            ik,
            meter,
        })
    }

    /// Retargets one pose (the capture's sink).
    pub fn push(&mut self, p: &SolvedPose) {
        if self.failed.is_some() {
            return;
        }
        if self.running.is_none() {
            match self.start(p) {
                Ok(r) => self.running = Some(r),
                Err(e) => {
                    eprintln!("retarget: {e:#}; live retargeting is off");
                    self.failed = Some(format!("{e:#}"));
                    return;
                }
            }
        }
        let run = self.running.as_mut().expect("started");
        self.switches |= p.feet != 0;
        let dt = self
            .last_t
            .map(|t| p.t_us.saturating_sub(t) as f32 * 1e-6)
            .unwrap_or(0.0);
        self.last_t = Some(p.t_us);
        let input = RetargetInput {
            root: p.root,
            local: &p.local,
            feet: self.switches.then_some(p.feet),
            dt,
        };
        run.retargeter
            .step(&input, &mut self.pose, Some(&mut run.ik));
        run.meter.push(&run.retargeter, &input, &self.pose);
        self.poses += 1;
        if self.opts.export.is_some() {
            let last = self.times.last().copied();
            if last.is_some_and(|l| p.t_us + self.t_shift <= l) {
                self.t_shift = last.unwrap_or(0) + self.step_us - p.t_us;
            }
            let t = p.t_us + self.t_shift;
            if let Some(l) = last {
                self.step_us = t - l;
            }
            self.times.push(t);
            self.rotations.extend_from_slice(&self.pose.local);
            self.translations.push(self.pose.translation);
        }
    }

    /// The character's latest pose (`None` before the first).
    pub fn pose(&self) -> Option<&CharacterPose> {
        (self.poses > 0).then_some(&self.pose)
    }

    /// Poses retargeted so far.
    pub fn poses(&self) -> u64 {
        self.poses
    }

    /// Prints the quality figures and writes the export, if asked for.
    pub fn finish(self) -> anyhow::Result<()> {
        if let Some(e) = &self.failed {
            anyhow::bail!("live retargeting onto {} failed: {e}", self.character.name);
        }
        let Some(run) = &self.running else {
            if !self.opts.quiet {
                eprintln!("retarget: no poses to retarget");
            }
            return Ok(());
        };
        if !self.opts.quiet {
            eprint!("{}", run.meter.report(Some(run.ik.stats())).to_text());
        }
        let Some(out) = &self.opts.export else {
            return Ok(());
        };
        let n = self.character.len();
        let count = self.times.len();
        anyhow::ensure!(count > 0, "no poses to export to {}", out.display());
        let (t0, t1) = (self.times[0], self.times[count - 1]);
        let rate = if count > 1 && t1 > t0 {
            ((count - 1) as f64 * 1e6 / (t1 - t0) as f64)
                .round()
                .max(1.0)
        } else {
            240.0
        };
        let step = 1e6 / rate;
        let frames = ((t1 - t0) as f64 / step).floor() as usize + 1;
        let mut poses = Vec::with_capacity(frames);
        let mut i = 0;
        for f in 0..frames {
            let t = t0 as f64 + f as f64 * step;
            while i + 1 < count && (self.times[i + 1] as f64) <= t {
                i += 1;
            }
            let j = (i + 1).min(count - 1);
            let (ta, tb) = (self.times[i] as f64, self.times[j] as f64);
            let w = if tb > ta {
                ((t - ta) / (tb - ta)).clamp(0.0, 1.0) as f32
            } else {
                0.0
            };
            let (a, b) = (
                &self.rotations[i * n..i * n + n],
                &self.rotations[j * n..j * n + n],
            );
            poses.push(CharacterPose {
                local: a
                    .iter()
                    .zip(b)
                    .map(|(x, y)| x.slerp(*y, w).normalize())
                    .collect(),
                translated_joint: self.pose.translated_joint,
                translation: self.translations[i].lerp(self.translations[j], w),
            });
        }
        let name = out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "live".into());
        write_character_take(&self.character, &poses, 1.0 / rate, &name, out)?;
        if !self.opts.quiet {
            eprintln!(
                "{}: {} frames at {rate} Hz on {} (retargeted live)",
                out.display(),
                poses.len(),
                self.character.name
            );
        }
        Ok(())
    }
}

/// Poses queued for the live retarget: about 4 s at 240 Hz, 1 s at 1 kHz.
pub const RETARGET_QUEUE: usize = 1024;

/// The live retarget running as a sink (see the module doc).
struct RetargetSink {
    live: Option<LiveRetarget>,
    back: Sender<LiveRetarget>,
}

impl super::Sink for RetargetSink {
    fn name(&self) -> String {
        "retarget".into()
    }

    /// Every pose until the capture ends (the queue's sender goes away, `stop` notwithstanding: what is queued
    /// belongs to the export), then hands the retargeter back.
    fn run(&mut self, rx: &Receiver<SolvedPose>, _stop: &AtomicBool, stats: &super::SinkStats) {
        let Some(mut live) = self.live.take() else {
            return;
        };
        for p in rx.iter() {
            live.push(&p);
            stats.sent.fetch_add(1, Ordering::Relaxed);
        }
        let _ = self.back.send(live);
    }
}

/// The running live retarget: its retargeter comes back when the sinks have finished.
pub struct RetargetHandle {
    back: Receiver<LiveRetarget>,
}

/// Starts `live` as one of `sinks`.
pub fn spawn(sinks: &mut super::Sinks, live: LiveRetarget) -> anyhow::Result<RetargetHandle> {
    let (back, rx) = crossbeam_channel::bounded(1);
    sinks.spawn(
        RetargetSink {
            live: Some(live),
            back,
        },
        RETARGET_QUEUE,
    )?;
    Ok(RetargetHandle { back: rx })
}

impl RetargetHandle {
    /// After [`super::Sinks::finish`]: prints the quality figures and writes the export, if asked for.
    pub fn finish(self) -> anyhow::Result<()> {
        self.back
            .recv()
            .context("the live retarget's thread ended without its retargeter")?
            .finish()
    }
}
