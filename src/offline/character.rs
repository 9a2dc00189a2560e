//! The offline path onto a character: a take's frames or a motion clip retargeted (through the IK stage) and
//! written on the character (`replay --character`, `retarget`), and the retarget's quality (`eval
//! --character`). One loop retargets a clip: [`crate::retarget::retarget_clip`].

use super::export::TimedPose;
use super::replay::{progress_bar, PROGRESS_EVERY};
use crate::formats::bvh::Bvh;
use crate::formats::character::Character;
use crate::retarget::bonemap::{BoneMap, MappingFile};
use crate::retarget::{CharacterIk, CharacterPose, QualityMeter, QualityReport, Retargeter};
use anyhow::Context;
use mocap_solve::skeleton::Skeleton;
use std::path::Path;

/// A character and the humanoid mapped onto it.
pub type LoadedCharacter = (Character, BoneMap);

/// Loads a character and maps the humanoid onto it (with the mapping file, if any); core bones that did not
/// map are an error unless `partial`.
pub fn load_character(
    character: &Path,
    map: Option<&Path>,
    partial: bool,
) -> anyhow::Result<LoadedCharacter> {
    let c = Character::load(character)?;
    let file = map.map(MappingFile::load).transpose()?;
    let bm = BoneMap::new(&c, file.as_ref()).with_context(|| match map {
        Some(m) => format!(
            "{}: cannot map the humanoid onto {}",
            m.display(),
            character.display()
        ),
        None => format!("mapping the humanoid onto {}", character.display()),
    })?;
    bm.require_core(&c, partial)
        .with_context(|| format!("{}", character.display()))?;
    Ok((c, bm))
}

/// Retargets `frames` (with their foot switches, if the suit reported any) onto a mapped character through
/// the IK stage, measuring the quality. Returns the poses, the figures and the root scale.
pub fn retarget_frames(
    source: &Skeleton,
    frames: &[TimedPose],
    frame_time: f64,
    c: &Character,
    bm: &BoneMap,
) -> anyhow::Result<(Vec<CharacterPose>, QualityReport, f32)> {
    let mut r = Retargeter::new(source, c, bm)
        .with_context(|| format!("preparing the retarget onto {}", c.name))?;
    let mut ik = CharacterIk::new(&r);
    let mut meter = QualityMeter::new(&r, frames.len());
    let mut poses = Vec::with_capacity(frames.len());
    let feet = frames.iter().any(|f| f.feet != 0);
    let bar = progress_bar(frames.len() as u64, "retargeting");
    crate::retarget::retarget_clip(
        &mut r,
        frames
            .iter()
            .map(|f| (f.root, f.local, feet.then_some(f.feet))),
        frame_time as f32,
        Some(&mut ik),
        Some(&mut meter),
        |p| {
            if poses.len() % PROGRESS_EVERY == 0 {
                bar.set_position(poses.len() as u64);
            }
            poses.push(p);
        },
    );
    bar.finish_and_clear();
    Ok((poses, meter.report(Some(ik.stats())), r.scale()))
}

/// Prints the mapping report, retargets `frames` and writes them on the character (.glb, .gltf, .bvh or .fbx
/// by the extension of `out`).
pub fn retarget_and_write(
    source: &Skeleton,
    frames: &[TimedPose],
    frame_time: f64,
    (c, bm): &LoadedCharacter,
    out: &Path,
    name: &str,
) -> anyhow::Result<()> {
    print!("{}", bm.report(c).to_text());
    let (poses, quality, scale) = retarget_frames(source, frames, frame_time, c, bm)?;
    print!("{}", quality.to_text());
    crate::retarget::write_character_take(c, &poses, frame_time, name, out)?;
    eprintln!(
        "{}: {} frames at {:.1} Hz on {} ({} joints, {:.3} character units per metre)",
        out.display(),
        poses.len(),
        1.0 / frame_time,
        c.name,
        c.len(),
        scale
    );
    Ok(())
}

/// Where streamed character frames go: a glTF/GLB, BVH or FBX written as they come; none for `eval
/// --character`.
enum CharacterOut {
    Gltf(crate::formats::gltf_export::GltfStream),
    Bvh(crate::formats::character_bvh::CharacterBvhStream),
    Fbx(crate::formats::fbx::CharacterFbxStream),
    None,
}

/// Hands each frame, in order, to the function it is given.
pub type EachFrame<'a> =
    dyn FnMut(&mut dyn FnMut(&TimedPose) -> anyhow::Result<()>) -> anyhow::Result<()> + 'a;

/// What [`retarget_streamed`] is handed: `frames` frames on the take's uniform timeline, `frame_time` apart,
/// each passed in order to the function `each` is given; `feet`: whether any frame holds a foot switch.
pub struct StreamedFrames<'a> {
    pub frames: usize,
    pub frame_time: f64,
    pub feet: bool,
    pub each: &'a mut EachFrame<'a>,
}

/// As [`retarget_and_write`], the frames streamed: each is retargeted and written (glTF/GLB, BVH, FBX) as it
/// comes, so memory does not grow with the take; without
/// `out`, as `eval --character` does, only measured. Prints the mapping report (unless `json`, then to
/// stderr) and returns the quality.
pub fn retarget_streamed(
    source: &Skeleton,
    input: StreamedFrames<'_>,
    (c, bm): &LoadedCharacter,
    out: Option<(&Path, &str)>,
    json: bool,
) -> anyhow::Result<QualityReport> {
    let report = bm.report(c).to_text();
    if json {
        eprint!("{report}");
    } else {
        print!("{report}");
    }
    let StreamedFrames {
        frames,
        frame_time,
        feet,
        each,
    } = input;
    anyhow::ensure!(frames > 0, "no poses to export");
    let mut r = Retargeter::new(source, c, bm)
        .with_context(|| format!("preparing the retarget onto {}", c.name))?;
    let mut ik = CharacterIk::new(&r);
    // The per-frame figures on disk, so the meter's memory does not grow with the take.
    let mut failed = None;
    let mut meter =
        QualityMeter::with_samples(
            &r,
            &mut || match super::sorted_spill::SpilledSamples::new() {
                Ok(s) => Box::new(s),
                Err(e) => {
                    failed.get_or_insert(e);
                    Box::new(Vec::<f32>::new())
                }
            },
        );
    if let Some(e) = failed {
        return Err(e.context("the retarget quality's temporary files"));
    }
    let mut sink = match out {
        None => CharacterOut::None,
        Some((o, name)) => match crate::retarget::check_output(o)?.as_str() {
            "fbx" => CharacterOut::Fbx(crate::formats::fbx::CharacterFbxStream::create(
                o, frames, frame_time, name,
            )?),
            "bvh" => CharacterOut::Bvh(crate::formats::character_bvh::CharacterBvhStream::create(
                o, frames, frame_time,
            )?),
            _ => CharacterOut::Gltf(crate::formats::gltf_export::GltfStream::create(
                c, frames, frame_time, name, o,
            )?),
        },
    };
    let bar = progress_bar(frames as u64, "retargeting");
    let mut done = 0usize;
    each(&mut |f| {
        if done % PROGRESS_EVERY == 0 {
            bar.set_position(done as u64);
        }
        done += 1;
        let p = crate::retarget::retarget_frame(
            &mut r,
            f.root,
            &f.local,
            feet.then_some(f.feet),
            frame_time as f32,
            Some(&mut ik as &mut dyn crate::retarget::IkStage),
            Some(&mut meter),
        );
        match &mut sink {
            CharacterOut::Gltf(g) => g.push(&p),
            CharacterOut::Bvh(b) => b.push(c, &p),
            CharacterOut::Fbx(x) => x.push(c, &p),
            CharacterOut::None => Ok(()),
        }
    })?;
    bar.finish_and_clear();
    let quality = meter.report(Some(ik.stats()));
    match sink {
        CharacterOut::Gltf(g) => {
            g.finish()?;
        }
        CharacterOut::Bvh(b) => {
            let info = b.finish()?;
            if let Some((o, _)) = out {
                if !info.dropped.is_empty() {
                    eprintln!(
                        "{}: joints above the hips left out of the BVH: {}",
                        o.display(),
                        info.dropped.join(", ")
                    );
                }
            }
        }
        CharacterOut::Fbx(x) => {
            let info = x.finish()?;
            if let Some((o, _)) = out {
                if !info.unbound.is_empty() {
                    eprintln!(
                        "{}: skin weights on joints outside the exported skeleton left out: {}",
                        o.display(),
                        info.unbound.join(", ")
                    );
                }
            }
        }
        CharacterOut::None => {}
    }
    if let Some((o, _)) = out {
        print!("{}", quality.to_text());
        eprintln!(
            "{}: {done} frames at {:.1} Hz on {} ({} joints, {:.3} character units per metre)",
            o.display(),
            1.0 / frame_time,
            c.name,
            c.len(),
            r.scale()
        );
    }
    Ok(quality)
}

/// `mocapd retarget MOTION --character C --out OUT`: a BVH clip onto a character.
pub fn retarget_motion(
    motion: &Path,
    character: &Path,
    out: &Path,
    map: Option<&Path>,
    partial: bool,
) -> anyhow::Result<()> {
    let bvh = Bvh::from_path(motion)?;
    let name = motion
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let m =
        crate::retarget::motion::from_bvh(&bvh, &name, crate::retarget::motion::Hinges::default())
            .with_context(|| format!("{}: not usable as humanoid motion", motion.display()))?;
    let mut frames = Vec::with_capacity(m.frames());
    for f in 0..m.frames() {
        let mut p = TimedPose {
            seq: f as u64,
            t_us: (f as f64 * m.frame_time * 1e6).round() as u64,
            host_ns: None,
            flags: 0,
            root: m.root[f],
            local: [glam::Quat::IDENTITY; mocap_solve::solver::BONES],
            feet: 0,
        };
        m.local(f, &mut p.local);
        frames.push(p);
    }
    crate::retarget::check_output(out)?;
    let loaded = load_character(character, map, partial)?;
    retarget_and_write(&m.skeleton, &frames, m.frame_time, &loaded, out, &name)
}

/// `eval --character`: the take re-solved from its raw bytes (streamed: see
/// [`super::commands::eval_character_streamed`]), retargeted through IK, and the quality of the character's
/// motion beside the performer's.
pub fn eval_character(
    path: &Path,
    character: &Path,
    map: Option<&Path>,
    partial: bool,
    json: bool,
) -> anyhow::Result<()> {
    let loaded = load_character(character, map, partial)?;
    super::commands::eval_character_streamed(path, &loaded, json)
}
