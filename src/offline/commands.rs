//! `replay`, `export` and `eval`: what they read, which path they take, what they print.
//!
//! They stream where they can: the take is read record by record ([`crate::recording::visit_take`]) and the
//! output written frame by frame, in two passes (the timeline is planned from the poses' times, then the
//! frames are written), so memory does not grow with the take. `export` reads the recorded poses twice from
//! the take; a re-solve sets its poses aside in a temporary file ([`Spill`]) between the passes. Streamed:
//! `replay` with `--export OUT.bvh` ([`BvhStream`]) or `OUT.fbx` ([`FbxStream`]), with `--character C
//! --export` (GLB/glTF through [`GltfStream`], BVH through [`CharacterBvhStream`], FBX through
//! [`CharacterFbxStream`]; the retarget frame by frame), with `--out` (the copy written from a pass per device, the truth and the spill: [`super::copy`]);
//! `export` to BVH and FBX; `eval` ([`super::eval::take`]) and `eval --character`; `replay` and `replay
//! --export OUT.bvh` of a take with gloves (the suit, then the gloves, solved into temporary files, the hands
//! joined as the frames are written on the suit's final clock, as [`pipeline::join_hands`] joins them:
//! [`super::glove_stream`]). What still reads the whole take into memory: the other commands on takes with
//! gloves (each glove is solved whole, then joined to the body: [`pipeline::join_hands`] maps every pose
//! through the last segment's clock, so the join needs the whole suit first). The retarget's quality figures wait on disk
//! ([`super::sorted_spill`]) for their exact p95s.
//!
//! [`GltfStream`]: crate::formats::gltf_export::GltfStream
//! [`FbxStream`]: crate::formats::fbx::FbxStream
//! [`CharacterBvhStream`]: crate::formats::character_bvh::CharacterBvhStream
//! [`CharacterFbxStream`]: crate::formats::fbx::CharacterFbxStream

use super::bvh_out::BvhStream;
use super::character::{
    load_character, retarget_and_write, retarget_streamed, LoadedCharacter, StreamedFrames,
};
use super::export::{self, BvhLayout, PlanBuilder, Resampler, TimedPose};
use super::replay::{
    load_calibration, rate_of, recorded_rate, resolve, resolve_with, solver_config, stream_suit,
    take_frames, timed_poses, StoredCalibration, TakeHead,
};
use super::spill::Spill;
use crate::recording::{self, Take, TakeMessage, TakeVisitor, Topic};
use anyhow::{bail, Context};
use mocap_solve::pipeline;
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
    let mut format = None;
    if let (None, Some(e)) = (req.character, req.export) {
        format = Some(crate::formats::outfile::check(
            e,
            crate::formats::outfile::TAKE_EXPORT,
            "--export",
        )?);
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
    let streams = (loaded.is_some() || format.is_none_or(|f| f == "bvh" || f == "fbx"))
        && pipeline::glove_devices(&head.take).is_empty();
    if streams {
        head.warn(path);
        return replay_streamed(path, &head, calibration, &req, loaded.as_ref());
    }
    if loaded.is_none() && req.out.is_none() && format.is_none_or(|f| f == "bvh") {
        head.warn(path);
        return replay_gloves_streamed(path, &head, calibration, req.export);
    }
    let take = Take::open(path)?;
    let r = resolve_with(&take, calibration).with_context(|| format!("{}", path.display()))?;
    let d = &r.driver;
    print_replayed(
        path,
        r.poses.len() as u64,
        d,
        r.calibration.as_ref().map(|c| c.source.as_str()),
    )?;
    if let Some(e) = req.export {
        let skel = r.skeleton.as_ref().context("no skeleton")?;
        let rate = rate_of(r.descriptor.as_ref());
        if let Some(loaded) = &loaded {
            let frames = take_frames(&r, rate)?;
            let name = path
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            return retarget_and_write(skel, &frames, 1.0 / rate, loaded, e, &name);
        }
        write_poses(skel, &timed_poses(&r), rate, e)?;
    }
    if let Some(o) = req.out {
        super::copy::copy_with_poses(&take, &r, o)?;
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

/// `replay` of a suit-only take, streamed (see the module docs): with `character`, the export is written
/// on it.
fn replay_streamed(
    path: &Path,
    head: &TakeHead,
    calibration: StoredCalibration,
    req: &ReplayRequest<'_>,
    character: Option<&LoadedCharacter>,
) -> anyhow::Result<()> {
    let export = req.export;
    let keep = export.is_some() || req.out.is_some();
    let (summary, mut solved) = solve_streamed(path, head, calibration, keep)?;
    print_replayed(
        path,
        summary.poses,
        &summary.driver,
        summary.calibration.as_ref().map(|c| c.source.as_str()),
    )?;
    if let (Some(e), Some((plan, spill))) = (export, solved.as_mut()) {
        let skel = summary.skeleton.as_ref().context("no skeleton")?;
        let rate = rate_of(summary.descriptor.as_ref());
        if let Some(loaded) = character {
            let name = path
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            retarget_spilled(skel, plan, spill, rate, loaded, Some((e, &name)), false)?;
        } else {
            write_streamed(skel, plan, rate, e, &mut |each| spill.read(each))?;
        }
    }
    if let (Some(o), Some((_, spill))) = (req.out, solved.as_mut()) {
        super::copy::copy_streamed(path, head, &summary, spill, o)?;
        eprintln!("wrote {}", o.display());
    }
    Ok(())
}

/// `replay` (with `--export OUT.bvh` or none) of a take with gloves, streamed: the suit, then the gloves,
/// solved into temporary files; the hands are joined to the body on the suit's final clock as the frames are
/// written (see [`super::glove_stream`]).
fn replay_gloves_streamed(
    path: &Path,
    head: &TakeHead,
    calibration: StoredCalibration,
    export: Option<&Path>,
) -> anyhow::Result<()> {
    let cfg = solver_config(&head.take, calibration.clone());
    let (summary, mut solved) = solve_streamed(path, head, calibration, export.is_some())?;
    let mut hands =
        super::glove_stream::stream_gloves(path, pipeline::glove_devices(&head.take), &cfg)
            .with_context(|| format!("{}", path.display()))?;
    print_replayed(
        path,
        summary.poses,
        &summary.driver,
        summary.calibration.as_ref().map(|c| c.source.as_str()),
    )?;
    if let (Some(e), Some((plan, spill))) = (export, solved.as_mut()) {
        let skel = summary.skeleton.as_ref().context("no skeleton")?;
        let rate = rate_of(summary.descriptor.as_ref());
        let clock = summary.clock;
        write_streamed(skel, plan, rate, e, &mut |each| {
            spill.read(&mut |mut p| {
                hands.join(&clock, &mut p)?;
                each(p)
            })
        })?;
    }
    Ok(())
}

/// The frames of a planned re-solve set aside in `spill`, in order, to `each`.
fn spilled_frames(
    plan: &export::Plan,
    spill: &mut Spill,
    each: &mut dyn FnMut(&TimedPose) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut resampler = Resampler::new(plan);
    let mut out = |f: &TimedPose, _| each(f);
    spill.read(&mut |p| resampler.push(p, &mut out))?;
    resampler.finish(&mut out)?;
    Ok(())
}

/// A re-solve set aside in `spill` retargeted onto a character frame by frame ([`retarget_streamed`]):
/// a first pass over the frames says whether the suit reported foot switches, the second retargets them.
fn retarget_spilled(
    skel: &Skeleton,
    plan: &PlanBuilder,
    spill: &mut Spill,
    rate: f64,
    loaded: &LoadedCharacter,
    out: Option<(&Path, &str)>,
    json: bool,
) -> anyhow::Result<crate::retarget::QualityReport> {
    let plan = plan.finish(rate)?;
    let mut feet = false;
    spilled_frames(&plan, spill, &mut |f| {
        feet |= f.feet != 0;
        Ok(())
    })?;
    let input = StreamedFrames {
        frames: plan.frames(),
        frame_time: 1.0 / rate,
        feet,
        each: &mut |each| spilled_frames(&plan, spill, each),
    };
    retarget_streamed(skel, input, loaded, out, json)
}

/// `eval --character` of a suit-only take, streamed: the re-solve set aside, then retargeted frame by frame;
/// `None` for a take with gloves (joined to the body whole: see [`super::character::eval_character`]).
pub fn eval_character_streamed(
    path: &Path,
    loaded: &LoadedCharacter,
    json: bool,
) -> anyhow::Result<Option<()>> {
    let head = TakeHead::read(path)?;
    if !pipeline::glove_devices(&head.take).is_empty() {
        return Ok(None);
    }
    head.warn(path);
    let (summary, kept) = solve_streamed(path, &head, StoredCalibration::default(), true)?;
    let Some((plan, mut spill)) = kept.filter(|(_, s)| !s.is_empty()) else {
        bail!("{}: no poses to retarget", path.display());
    };
    let skel = summary.skeleton.as_ref().context("no skeleton")?;
    let rate = rate_of(summary.descriptor.as_ref());
    let quality = retarget_spilled(skel, &plan, &mut spill, rate, loaded, None, json)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&quality)?);
    } else {
        print!("{}", quality.to_text());
    }
    Ok(Some(()))
}

/// A streamed re-solve's poses, set aside, and their timeline being planned.
type Kept = (PlanBuilder, Spill);

/// Re-solves the suit of a take streamed; with `keep`, its poses go to a spill file and its timeline is
/// planned.
pub(super) fn solve_streamed(
    path: &Path,
    head: &TakeHead,
    calibration: StoredCalibration,
    keep: bool,
) -> anyhow::Result<(super::replay::SuitSummary, Option<Kept>)> {
    let cfg = solver_config(&head.take, calibration);
    let mut kept = keep
        .then(|| Spill::new().map(|s| (PlanBuilder::new(), s)))
        .transpose()?;
    let summary = stream_suit(path, head, cfg, &mut |p, host_ns| {
        if let Some((plan, spill)) = kept.as_mut() {
            let t = TimedPose::from_solved(p, host_ns);
            plan.push(t.t_us, t.host_ns, t.restart());
            spill.push(&t)?;
        }
        Ok(())
    })
    .with_context(|| format!("{}", path.display()))?;
    Ok((summary, kept))
}

/// What a streamed pass hands each pose to.
type EachPose<'a> = dyn FnMut(TimedPose) -> anyhow::Result<()> + 'a;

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
    if crate::formats::outfile::check(out, crate::formats::outfile::TAKE_EXPORT, "the export")?
        == "fbx"
    {
        let bvh = export::to_bvh(skel, poses, rate)?;
        let name = out
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        crate::formats::fbx::write(&bvh, &crate::formats::fbx::FbxOptions::metres(), &name, out)?;
        eprintln!(
            "{}: {} frames at {rate} Hz",
            out.display(),
            bvh.num_frames()
        );
        return Ok(());
    }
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
    let format =
        crate::formats::outfile::check(out, crate::formats::outfile::TAKE_EXPORT, "--out")?;
    let head = TakeHead::read(path)?;
    let skeleton = head.take.skeleton.as_ref();
    let streams = format == "bvh" || format == "fbx";
    if streams && head.solved > 0 && skeleton.is_some() {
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
    if streams && head.solved == 0 && pipeline::glove_devices(&head.take).is_empty() {
        head.warn(path);
        eprintln!(
            "{}: no recorded poses; re-solving from the raw bytes",
            path.display()
        );
        let (summary, kept) = solve_streamed(path, &head, StoredCalibration::default(), true)?;
        let skel = summary
            .skeleton
            .as_ref()
            .context("no skeleton: the take has no complete descriptor")?;
        let Some((plan, mut spill)) = kept.filter(|(_, s)| !s.is_empty()) else {
            bail!("{}: no poses to export", path.display());
        };
        let rate = rate_of(summary.descriptor.as_ref());
        return write_streamed(skel, &plan, rate, out, &mut |each| spill.read(each));
    }
    let take = Take::open(path)?;
    let (poses, skel, rate, _) = take_poses(&take, path)?;
    if poses.is_empty() {
        bail!("{}: no poses to export", path.display());
    }
    write_poses(&skel, &poses, rate, out)
}

/// `mocapd eval TAKE`: the solved poses (recorded, or re-solved) against the take's ground truth; streamed
/// for a suit-only take ([`super::eval::take`]).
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
