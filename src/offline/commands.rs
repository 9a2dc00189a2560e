//! `replay`, `export` and `eval`: what they read, which path they take, what they print.
//!
//! They stream: the take is read record by record ([`crate::recording::visit_take`]) and the output written
//! frame by frame, in two passes (the timeline is planned from the poses' times, then the frames are
//! written), so memory does not grow with the take. A re-solve ([`solve_streamed`]) sets the suit's poses
//! aside in a temporary file ([`Spill`]), then solves every glove into temporary files
//! ([`super::glove_stream`]); the hands are joined to the poses as they are read back ([`Poses`]), on the
//! suit's final clock, as [`pipeline::join_hands`] joins them. `export` reads recorded poses twice from the
//! take. Written as they come: BVH ([`BvhStream`]), FBX ([`FbxStream`]), on a character GLB/glTF
//! ([`GltfStream`]), BVH ([`CharacterBvhStream`]) and FBX ([`CharacterFbxStream`]), the retarget frame by
//! frame; `--out` (the copy written from a pass per device, the truth and the poses: [`super::copy`]); `eval`
//! ([`super::eval::take`], the hands measured as they are solved) and `eval --character`. What still holds
//! the take in memory: `export` of recorded poses without a `/skeleton`, and `eval` of a take whose sequence
//! numbers do not increase. The retarget's quality figures and eval's errors wait on disk
//! ([`super::sorted_spill`]) for their exact p95s.
//!
//! [`GltfStream`]: crate::formats::gltf_export::GltfStream
//! [`FbxStream`]: crate::formats::fbx::FbxStream
//! [`CharacterBvhStream`]: crate::formats::character_bvh::CharacterBvhStream
//! [`CharacterFbxStream`]: crate::formats::fbx::CharacterFbxStream

use super::bvh_out::BvhStream;
use super::character::{load_character, retarget_streamed, LoadedCharacter, StreamedFrames};
use super::export::{self, BvhLayout, PlanBuilder, Resampler, TimedPose};
use super::glove_stream::{stream_gloves, Hands};
use super::replay::{
    load_calibration, rate_of, recorded_rate, resolve, solver_config, stream_suit, timed_poses,
    StoredCalibration, TakeHead,
};
use super::spill::{Spill, SpillCursor};
use crate::recording::{self, Take, TakeMessage, TakeVisitor, Topic};
use anyhow::{bail, Context};
use mocap_solve::gloves::GloveCalibration;
use mocap_solve::pipeline::{self, HostClock};
use mocap_solve::skeleton::Skeleton;
use std::path::Path;

/// `mocapd replay`: what to do with the re-solved take.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplayRequest<'a> {
    /// Write the poses as BVH or FBX (or, with `character`, on the character).
    pub export: Option<&'a Path>,
    /// Retarget onto this character (with a mapping file, and whether a partial mapping will do).
    pub character: Option<(&'a Path, Option<&'a Path>, bool)>,
    /// Write a copy of the take with the re-solved poses and calibration.
    pub out: Option<&'a Path>,
    /// A stored calibration file.
    pub calibration: Option<&'a Path>,
}

/// `mocapd replay TAKE ...`.
pub fn replay(path: &Path, req: ReplayRequest<'_>) -> anyhow::Result<()> {
    // Every input is read before the replay starts, so a bad one fails with nothing else printed.
    if let (None, Some(e)) = (req.character, req.export) {
        crate::formats::outfile::check(e, crate::formats::outfile::TAKE_EXPORT, "--export")?;
    }
    if let Some(o) = req.out {
        crate::formats::outfile::check(o, crate::formats::outfile::TAKE, "--out")?;
    }
    let calibration = load_calibration(req.calibration)?;
    let loaded = match (req.character, req.export) {
        (Some((c, map, partial)), Some(e)) => {
            crate::retarget::check_output(e)?;
            Some(load_character(c, map, partial)?)
        }
        _ => None,
    };
    let head = TakeHead::read(path)?;
    head.warn(path);
    let export = req.export;
    let keep = export.is_some() || req.out.is_some();
    let Resolved {
        summary,
        mut kept,
        gloves,
    } = solve_streamed(path, &head, calibration, keep, &mut |_, _| Ok(()))?;
    print_replayed(
        path,
        summary.poses,
        &summary.driver,
        summary.calibration.as_ref().map(|c| c.source.as_str()),
    )?;
    if let (Some(e), Some((plan, poses))) = (export, kept.as_mut()) {
        let skel = summary.skeleton.as_ref().context("no skeleton")?;
        let rate = rate_of(summary.descriptor.as_ref());
        if let Some(loaded) = &loaded {
            let name = path
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            retarget_spilled(skel, plan, poses, rate, loaded, Some((e, &name)), false)?;
        } else {
            write_streamed(skel, plan, rate, e, &mut |each| poses.read(each))?;
        }
    }
    if let (Some(o), Some((_, poses))) = (req.out, kept.as_mut()) {
        // A take with gloves: its calibration holds theirs, as the whole-take re-solve's does.
        let mut summary = summary;
        if !gloves.is_empty() {
            if let Some(c) = summary.calibration.as_mut() {
                c.gloves = gloves.iter().filter_map(|g| g.1.clone()).collect();
            }
        }
        super::copy::copy_streamed(path, &head, &summary, &mut |each| poses.read(each), o)?;
        eprintln!("wrote {}", o.display());
    }
    Ok(())
}

/// The line `replay` prints once the take is solved; no poses is an error.
fn print_replayed(
    path: &Path,
    poses: u64,
    d: &mocap_drivers::DriverStats,
    calibration: Option<&str>,
) -> anyhow::Result<()> {
    eprintln!(
        "{}: {} poses from {} samples; decode errors {}, lost samples {}, calibration: {}",
        path.display(),
        poses,
        d.samples,
        d.decode.errors,
        d.lost_samples,
        calibration.unwrap_or("none")
    );
    if poses == 0 {
        bail!(
            "{}: no poses (no descriptor or no samples after the calibration hold)",
            path.display()
        );
    }
    Ok(())
}

/// The frames of a planned re-solve set aside in `poses`, in order, to `each`.
fn spilled_frames(
    plan: &export::Plan,
    poses: &mut Poses,
    each: &mut dyn FnMut(&TimedPose) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut resampler = Resampler::new(plan);
    let mut out = |f: &TimedPose, _| each(f);
    poses.read(&mut |p| resampler.push(p, &mut out))?;
    resampler.finish(&mut out)?;
    Ok(())
}

/// A re-solve set aside in `poses` retargeted onto a character frame by frame ([`retarget_streamed`]):
/// a first pass over the frames says whether the suit reported foot switches, the second retargets them.
fn retarget_spilled(
    skel: &Skeleton,
    plan: &PlanBuilder,
    poses: &mut Poses,
    rate: f64,
    loaded: &LoadedCharacter,
    out: Option<(&Path, &str)>,
    json: bool,
) -> anyhow::Result<crate::retarget::QualityReport> {
    let plan = plan.finish(rate)?;
    let mut feet = false;
    spilled_frames(&plan, poses, &mut |f| {
        feet |= f.feet != 0;
        Ok(())
    })?;
    let input = StreamedFrames {
        frames: plan.frames(),
        frame_time: 1.0 / rate,
        feet,
        each: &mut |each| spilled_frames(&plan, poses, each),
    };
    retarget_streamed(skel, input, loaded, out, json)
}

/// `eval --character`, streamed: the re-solve (the suit, then the gloves joined to it) set aside, then
/// retargeted frame by frame.
pub fn eval_character_streamed(
    path: &Path,
    loaded: &LoadedCharacter,
    json: bool,
) -> anyhow::Result<()> {
    let head = TakeHead::read(path)?;
    head.warn(path);
    let r = solve_streamed(
        path,
        &head,
        StoredCalibration::default(),
        true,
        &mut |_, _| Ok(()),
    )?;
    let Some((plan, mut poses)) = r.kept.filter(|(_, s)| !s.is_empty()) else {
        bail!("{}: no poses to retarget", path.display());
    };
    let skel = r.summary.skeleton.as_ref().context("no skeleton")?;
    let rate = rate_of(r.summary.descriptor.as_ref());
    let quality = retarget_spilled(skel, &plan, &mut poses, rate, loaded, None, json)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&quality)?);
    } else {
        print!("{}", quality.to_text());
    }
    Ok(())
}

/// A streamed re-solve's poses set aside, read back with the gloves' hands joined to them (on the suit's
/// clock at the end of the take, as [`pipeline::join_hands`] joins them); or recorded poses, as they are.
pub(super) struct Poses {
    spill: Spill,
    hands: Hands,
    clock: HostClock,
}

impl Poses {
    /// Poses set aside as they are (no hands to join).
    pub(super) fn recorded(spill: Spill) -> Poses {
        Poses {
            spill,
            hands: Hands::default(),
            clock: HostClock::default(),
        }
    }

    pub(super) fn is_empty(&self) -> bool {
        self.spill.is_empty()
    }

    /// Every pose, in order, to `each`.
    pub(super) fn read(&mut self, each: &mut EachPose<'_>) -> anyhow::Result<()> {
        let (hands, clock) = (&mut self.hands, self.clock);
        self.spill.read(&mut |mut p| {
            hands.join(&clock, &mut p)?;
            each(p)
        })
    }

    /// The poses, from the first, one at a time.
    pub(super) fn cursor(&mut self) -> anyhow::Result<PoseCursor<'_>> {
        Ok(PoseCursor {
            poses: self.spill.cursor()?,
            hands: &mut self.hands,
            clock: self.clock,
        })
    }
}

/// Reads [`Poses`] in order.
pub(super) struct PoseCursor<'a> {
    poses: SpillCursor<'a>,
    hands: &'a mut Hands,
    clock: HostClock,
}

impl PoseCursor<'_> {
    /// The next pose, or `None` after the last.
    pub(super) fn next(&mut self) -> anyhow::Result<Option<TimedPose>> {
        let Some(mut p) = self.poses.next()? else {
            return Ok(None);
        };
        self.hands.join(&self.clock, &mut p)?;
        Ok(Some(p))
    }
}

/// A streamed re-solve's poses, set aside, and their timeline being planned.
pub(super) type Kept = (PlanBuilder, Poses);

/// What [`solve_streamed`] ends with: the suit's summary, the poses (when kept) and each glove's device and
/// calibration (none for a suit-only take).
pub(super) struct Resolved {
    pub summary: super::replay::SuitSummary,
    pub kept: Option<Kept>,
    pub gloves: Vec<(pipeline::GloveDevice, Option<GloveCalibration>)>,
}

/// Re-solves a take streamed: the suit, then its gloves (see [`super::glove_stream`]), each hand solved
/// handed to `on_hand` with its glove's index; with `keep`, the suit's poses go to a spill file, its
/// timeline is planned and the hands are kept to be joined as the poses are read back.
pub(super) fn solve_streamed(
    path: &Path,
    head: &TakeHead,
    calibration: StoredCalibration,
    keep: bool,
    on_hand: &mut dyn FnMut(usize, &pipeline::HandSolved) -> anyhow::Result<()>,
) -> anyhow::Result<Resolved> {
    let cfg = solver_config(&head.take, calibration);
    let mut kept = keep
        .then(|| Spill::new().map(|s| (PlanBuilder::new(), s)))
        .transpose()?;
    let summary = stream_suit(path, head, cfg.clone(), &mut |p, host_ns| {
        if let Some((plan, spill)) = kept.as_mut() {
            let t = TimedPose::from_solved(p, host_ns);
            plan.push(t.t_us, t.host_ns, t.restart());
            spill.push(&t)?;
        }
        Ok(())
    })
    .with_context(|| format!("{}", path.display()))?;
    let devices = pipeline::glove_devices(&head.take);
    let hands = if devices.is_empty() {
        Hands::default()
    } else {
        stream_gloves(path, devices, &cfg, on_hand)
            .with_context(|| format!("{}", path.display()))?
    };
    let gloves = hands
        .gloves()
        .iter()
        .map(|g| (g.device.clone(), g.calibration.clone()))
        .collect();
    let clock = summary.clock;
    // The re-solve's reads are over: what comes next writes (a later read takes a new decompressor).
    recording::release_readers();
    Ok(Resolved {
        summary,
        kept: kept.map(|(plan, spill)| {
            (
                plan,
                Poses {
                    spill,
                    hands,
                    clock,
                },
            )
        }),
        gloves,
    })
}

/// What a streamed pass hands each pose to.
pub(super) type EachPose<'a> = dyn FnMut(TimedPose) -> anyhow::Result<()> + 'a;

/// Writes frames streamed to BVH or FBX (by the extension of `out`): `poses` hands the take's poses (the
/// same as the plan was built from) in order to the function it is given.
fn write_streamed(
    skel: &Skeleton,
    plan: &PlanBuilder,
    rate: f64,
    out: &Path,
    poses: &mut dyn FnMut(&mut EachPose<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let plan = plan.finish(rate)?;
    let layout = BvhLayout::new(skel, rate)?;
    let mut resampler = Resampler::new(&plan);
    let fbx = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("fbx"));
    let n = if fbx {
        let name = out
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let opts = crate::formats::fbx::FbxOptions::metres();
        let mut fbx = crate::formats::fbx::FbxStream::create(
            &layout.header,
            plan.frames(),
            opts,
            &name,
            out,
        )?;
        let ch = layout.channels();
        let (mut row, mut prev, mut first) = (vec![0f32; ch], vec![0f32; ch], true);
        let mut write = |f: &TimedPose, _| {
            layout.row(f, (!first).then_some(prev.as_slice()), &mut row);
            first = false;
            prev.copy_from_slice(&row);
            fbx.push(&row)
        };
        poses(&mut |p| resampler.push(p, &mut write))?;
        resampler.finish(&mut write)?;
        fbx.finish()
            .with_context(|| format!("writing {}", out.display()))?;
        plan.frames()
    } else {
        let mut bvh = BvhStream::create(out, &layout, plan.frames())?;
        let mut write = |f: &TimedPose, _| bvh.frame(f);
        poses(&mut |p| resampler.push(p, &mut write))?;
        resampler.finish(&mut write)?;
        bvh.finish()
            .with_context(|| format!("writing {}", out.display()))?
    };
    eprintln!("{}: {n} frames at {rate} Hz", out.display());
    Ok(())
}

/// Writes poses held in memory as BVH or FBX, by the extension of `out`.
pub fn write_poses(
    skel: &Skeleton,
    poses: &[TimedPose],
    rate: f64,
    out: &Path,
) -> anyhow::Result<()> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    crate::formats::outfile::check(out, crate::formats::outfile::TAKE_EXPORT, "the export")?;
    let mut plan = PlanBuilder::new();
    for p in poses {
        plan.push(p.t_us, p.host_ns, p.restart());
    }
    write_streamed(skel, &plan, rate, out, &mut |each| {
        poses.iter().try_for_each(|p| each(*p))
    })
}

/// The recorded poses of a take, streamed from the file to `each` in order.
pub(super) fn recorded_poses(
    path: &Path,
    each: &mut dyn FnMut(TimedPose) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    struct Solved<'a>(&'a mut dyn FnMut(TimedPose) -> anyhow::Result<()>);
    impl TakeVisitor for Solved<'_> {
        fn wants(&self, topic: Topic) -> bool {
            topic == Topic::Solved
        }
        fn message(&mut self, m: TakeMessage<'_>) -> anyhow::Result<()> {
            match m {
                TakeMessage::Solved { log_ns, pose } => {
                    (self.0)(TimedPose::from_record(&pose, log_ns))
                }
                _ => Ok(()),
            }
        }
    }
    recording::visit_take(path, &mut Solved(each)).map(|_| ())
}

/// The solved poses of a take in memory, its skeleton and rate: recorded ones when present (at the rate the
/// take recorded), else re-solved from the raw bytes (at the re-solve's rate); and the re-solve, if one was
/// needed.
pub fn take_poses(
    take: &Take,
    path: &Path,
) -> anyhow::Result<(Vec<TimedPose>, Skeleton, f64, Option<pipeline::Replayed>)> {
    let replay = || resolve(take, None).with_context(|| format!("{}", path.display()));
    if !take.solved.is_empty() {
        let poses = take
            .solved
            .iter()
            .enumerate()
            .map(|(i, p)| {
                TimedPose::from_record(p, take.solved_log_ns.get(i).copied().unwrap_or(0))
            })
            .collect();
        return match &take.skeleton {
            Some(v) => Ok((
                poses,
                serde_json::from_value(v.clone())
                    .with_context(|| format!("{}: bad /skeleton", path.display()))?,
                recorded_rate(take),
                None,
            )),
            None => {
                let r = replay()?;
                let skel = r.skeleton.clone().context("no skeleton")?;
                Ok((poses, skel, rate_of(r.descriptor.as_ref()), Some(r)))
            }
        };
    }
    eprintln!(
        "{}: no recorded poses; re-solving from the raw bytes",
        path.display()
    );
    let r = replay()?;
    let skel = r
        .skeleton
        .clone()
        .context("no skeleton: the take has no complete descriptor")?;
    Ok((
        timed_poses(&r),
        skel,
        rate_of(r.descriptor.as_ref()),
        Some(r),
    ))
}

/// `mocapd export TAKE --out OUT`: the recorded poses (or, without them, the re-solved ones) as BVH or FBX.
pub fn export_take(path: &Path, out: &Path) -> anyhow::Result<()> {
    crate::formats::outfile::check(out, crate::formats::outfile::TAKE_EXPORT, "--out")?;
    let head = TakeHead::read(path)?;
    let skeleton = head.take.skeleton.as_ref();
    if head.solved > 0 && skeleton.is_some() {
        head.warn(path);
        let skel: Skeleton = serde_json::from_value(skeleton.cloned().expect("a skeleton"))
            .with_context(|| format!("{}: bad /skeleton", path.display()))?;
        let mut plan = PlanBuilder::new();
        recorded_poses(path, &mut |p| {
            plan.push(p.t_us, p.host_ns, p.restart());
            Ok(())
        })?;
        let rate = recorded_rate(&head.take);
        return write_streamed(&skel, &plan, rate, out, &mut |each| {
            recorded_poses(path, each)
        });
    }
    if head.solved == 0 {
        head.warn(path);
        eprintln!(
            "{}: no recorded poses; re-solving from the raw bytes",
            path.display()
        );
        let r = solve_streamed(
            path,
            &head,
            StoredCalibration::default(),
            true,
            &mut |_, _| Ok(()),
        )?;
        let skel = r
            .summary
            .skeleton
            .as_ref()
            .context("no skeleton: the take has no complete descriptor")?;
        let Some((plan, mut poses)) = r.kept.filter(|(_, s)| !s.is_empty()) else {
            bail!("{}: no poses to export", path.display());
        };
        let rate = rate_of(r.summary.descriptor.as_ref());
        return write_streamed(skel, &plan, rate, out, &mut |each| poses.read(each));
    }
    let take = Take::open(path)?;
    let (poses, skel, rate, _) = take_poses(&take, path)?;
    if poses.is_empty() {
        bail!("{}: no poses to export", path.display());
    }
    write_poses(&skel, &poses, rate, out)
}

/// `mocapd eval TAKE`: the solved poses (recorded, or re-solved) against the take's ground truth; streamed
/// ([`super::eval::take`]) unless the sequence numbers do not increase.
pub fn eval_take(path: &Path, json: bool) -> anyhow::Result<()> {
    if let Some(report) = super::eval::take::eval_streamed(path)? {
        return print_eval(&report, json);
    }
    let take = Take::open(path)?;
    if take.truth.is_empty() {
        bail!(
            "{}: the take has no ground truth (/pose/truth); only synthesized takes do",
            path.display()
        );
    }
    let (poses, _, _, r) = take_poses(&take, path)?;
    let r = match r {
        Some(r) => r,
        None => resolve(&take, None).with_context(|| format!("{}", path.display()))?,
    };
    let desc = r.descriptor.context("no descriptor in the take")?;
    let layout = mocap_solve::layout::SuitLayout::from_descriptor(&desc);
    let from = take
        .meta
        .as_ref()
        .and_then(|m| m.get("clip_start_seq"))
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    let solved: Vec<(u64, glam::Vec3, [glam::Quat; mocap_solve::solver::BONES])> =
        poses.iter().map(|p| (p.seq, p.root, p.local)).collect();
    let mut report = super::eval::evaluate(&solved, &take.truth, &layout, from);
    report.hands = super::eval::evaluate_hands(&take.hand_truth, &r.gloves);
    print_eval(&report, json)
}

fn print_eval(report: &super::eval::EvalReport, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

/// `mocapd synth`'s gloves: a model and at least one hand clip, or neither.
pub fn glove_synth(
    left: Option<&Path>,
    right: Option<&Path>,
    model: Option<mocap_drivers::GloveModel>,
    full_scale: u16,
) -> anyhow::Result<Option<super::synth::GloveSynth>> {
    let Some(model) = model else {
        if left.is_some() || right.is_some() {
            bail!("--left-hand/--right-hand need --glove MODEL (5dt14, 5dt5, cyberglove22, cyberglove18, opengloves)");
        }
        return Ok(None);
    };
    if left.is_none() && right.is_none() {
        bail!("--glove {model} needs --left-hand L.json and/or --right-hand R.json");
    }
    if model == mocap_drivers::GloveModel::OpenGloves && !matches!(full_scale, 1023 | 4095) {
        bail!(
            "--glove-full-scale {full_scale}: OpenGloves boards report 1023 (AVR) or 4095 (ESP32)"
        );
    }
    let mut gs = super::synth::GloveSynth::new(model);
    gs.full_scale = full_scale;
    gs.left = left.map(crate::formats::leap::load).transpose()?;
    gs.right = right.map(crate::formats::leap::load).transpose()?;
    Ok(Some(gs))
}

/// `mocapd synth MOTION --out TAKE`: the take a suit (and gloves) would record if its wearer performed MOTION.
pub fn synth_take(
    motion: &Path,
    out: &Path,
    rate: u16,
    seed: u64,
    seconds: Option<f32>,
    gloves: Option<super::synth::GloveSynth>,
) -> anyhow::Result<()> {
    use super::synth::{self, SynthOptions};
    let bvh = crate::formats::bvh::Bvh::from_path(motion)?;
    if rate == 0 || rate > 1000 {
        bail!("--rate {rate}: the suit streams at 1..1000 Hz");
    }
    let mut desc = mocap_drivers::exo1::default_layout();
    desc.ident.rate_hz = rate;
    let opts = SynthOptions {
        rate_hz: rate,
        seed,
        seconds,
        descriptor: desc,
        gloves,
        ..SynthOptions::default()
    };
    let name = motion
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let s = synth::synthesize(&bvh, &name, &opts)
        .with_context(|| format!("synthesizing {}", motion.display()))?;
    let mut command = format!(
        "mocapd synth {} --out {} --rate {rate} --seed {seed}",
        motion.display(),
        out.display()
    );
    if let Some(g) = &opts.gloves {
        command += &format!(" --glove {}", g.model);
    }
    for g in &s.gloves {
        eprintln!(
            "{}: {} {} glove, {} samples at {} Hz from {}",
            g.device,
            g.hand,
            g.model,
            g.truth.len(),
            g.rate_hz,
            g.clip
        );
    }
    crate::formats::outfile::check(out, crate::formats::outfile::TAKE, "--out")?;
    synth::write_take(&s, out, &command)?;
    let bytes: usize = s.chunks.iter().map(|c| c.1.len()).sum();
    eprintln!(
        "{}: {} samples at {rate} Hz ({:.1} s, {} of T-pose hold), {} bytes, clip {} ({}, {} m/unit)",
        out.display(),
        s.truth.len(),
        s.truth.len() as f32 / rate as f32,
        opts.hold_s,
        bytes,
        name,
        s.motion.up_axis,
        s.motion.unit_scale
    );
    Ok(())
}
