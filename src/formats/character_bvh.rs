//! Retargeted poses as BVH on the character's own skeleton (`replay --character OUT.bvh`, `retarget`), in
//! memory ([`character_bvh`]) or streamed ([`CharacterBvhStream`]): one frame per pose.

use crate::formats::bvh::{Bvh, BvhJoint, Channel};
use anyhow::Context;
use glam::{Quat, Vec3};
use std::io::Write;

/// What a character BVH export left out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CharacterBvhInfo {
    /// Joints outside the translated joint's subtree (the BVH root is that joint).
    pub dropped: Vec<String>,
}

/// Retargeted poses as BVH on the character's skeleton: the root is the joint that carries the translation
/// (the hips; static ancestors are baked into it), with OFFSET 0 0 0 and its world position and rotation in
/// its channels; other joints have ZXY rotation channels and their rest offsets; the character's world
/// frame and units (scales above a joint are multiplied into its offset). One frame per pose.
pub fn character_bvh(
    c: &crate::formats::character::Character,
    poses: &[crate::formats::character::CharacterPose],
    frame_time: f64,
) -> anyhow::Result<(Bvh, CharacterBvhInfo)> {
    anyhow::ensure!(!poses.is_empty(), "no poses to export");
    let mut rows = CharacterRows::new(c, poses[0].translated_joint, frame_time)?;
    let ch = rows.header.num_channels;
    let mut bvh = rows.header.clone();
    bvh.frames = vec![0.0; poses.len() * ch];
    for (f, p) in poses.iter().enumerate() {
        rows.row(c, p, &mut bvh, f)?;
    }
    let info = CharacterBvhInfo {
        dropped: std::mem::take(&mut rows.dropped),
    };
    Ok((bvh, info))
}

/// The character's BVH skeleton (see [`character_bvh`]) and the rows of its frames, one pose at a time (also
/// what [`crate::formats::fbx::CharacterFbxStream`] writes).
pub(crate) struct CharacterRows {
    /// The joints as written (no frames).
    pub(crate) header: Bvh,
    root: usize,
    /// `order[k]`: the character joint written k-th.
    order: Vec<usize>,
    pub(crate) dropped: Vec<String>,
    fk: Vec<glam::Mat4>,
    /// The previous frame's row (Euler angles stay continuous).
    prev_row: Option<Vec<f32>>,
}

impl CharacterRows {
    /// The skeleton rooted at `root` (the joint that carries the translation).
    pub(crate) fn new(
        c: &crate::formats::character::Character,
        root: usize,
        frame_time: f64,
    ) -> anyhow::Result<CharacterRows> {
        anyhow::ensure!(
            frame_time > 0.0 && frame_time.is_finite(),
            "bad frame time {frame_time}"
        );
        let n = c.len();
        anyhow::ensure!(root < n, "the translated joint is not a joint");
        // The root's subtree in depth-first order.
        let mut order = Vec::with_capacity(n);
        let mut stack = vec![root];
        while let Some(j) = stack.pop() {
            order.push(j);
            let kids: Vec<usize> = c.children(j).collect();
            stack.extend(kids.into_iter().rev());
        }
        let mut pos_of = vec![usize::MAX; n];
        for (k, &j) in order.iter().enumerate() {
            pos_of[j] = k;
        }
        let dropped = (0..n)
            .filter(|&j| pos_of[j] == usize::MAX)
            .map(|j| c.joints[j].name.clone())
            .collect();
        // Scales of the rest pose's world matrices, multiplied into the offsets.
        let rest: Vec<Quat> = c.joints.iter().map(|j| j.rest.rotation).collect();
        let mut fk = Vec::new();
        c.forward(&rest, None, &mut fk);
        let scale_of = |m: &glam::Mat4| {
            let (s, _, _) = m.to_scale_rotation_translation();
            (s.x + s.y + s.z) / 3.0
        };
        let rot = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
        let mut joints = Vec::with_capacity(order.len());
        let mut ch = 0;
        for (k, &j) in order.iter().enumerate() {
            let cj = &c.joints[j];
            let channels = Channel::for_joint(k == 0, rot);
            let parent_scale = cj.parent.map(|p| scale_of(&fk[p])).unwrap_or(1.0);
            let offset = if k == 0 {
                Vec3::ZERO
            } else {
                cj.rest.translation * parent_scale
            };
            let own_scale = scale_of(&fk[j]);
            let leaf = c.children(j).next().is_none();
            let end_site = leaf.then(|| {
                cj.tail.map(|t| t * own_scale).unwrap_or_else(|| {
                    let d = offset * 0.25;
                    if d.length() > 1e-6 {
                        d
                    } else {
                        Vec3::Y * 0.01 * own_scale.max(1e-3)
                    }
                })
            });
            let n_ch = channels.len();
            joints.push(BvhJoint {
                name: cj.name.clone(),
                parent: (k > 0).then(|| pos_of[cj.parent.expect("non-root")]),
                offset,
                channels,
                end_site,
                channel_offset: ch,
            });
            ch += n_ch;
        }
        Ok(CharacterRows {
            header: Bvh {
                joints,
                frame_time,
                frames: Vec::new(),
                num_channels: ch,
            },
            root,
            order,
            dropped,
            fk,
            prev_row: None,
        })
    }

    /// Pose `p` as frame `f` of `bvh` (a frame buffer on the header's joints).
    pub(crate) fn row(
        &mut self,
        c: &crate::formats::character::Character,
        p: &crate::formats::character::CharacterPose,
        bvh: &mut Bvh,
        f: usize,
    ) -> anyhow::Result<()> {
        anyhow::ensure!(p.local.len() == c.len(), "pose has the wrong joint count");
        let root = self.root;
        let fk = &mut self.fk;
        c.forward(&p.local, Some((p.translated_joint, p.translation)), fk);
        let (_, r0, t0) = fk[root].to_scale_rotation_translation();
        let ch = bvh.num_channels;
        let base = f * ch;
        bvh.frames[base] = t0.x;
        bvh.frames[base + 1] = t0.y;
        bvh.frames[base + 2] = t0.z;
        for (k, &j) in self.order.iter().enumerate() {
            let q = if k == 0 { r0.normalize() } else { p.local[j] };
            bvh.set_local_rotation(f, k, q, self.prev_row.as_deref());
        }
        self.prev_row
            .get_or_insert_with(|| vec![0.0; ch])
            .copy_from_slice(&bvh.frames[base..base + ch]);
        Ok(())
    }
}

/// Frames a [`CharacterBvhStream`] holds before it writes them.
const CHUNK_FRAMES: usize = 1024;

/// Retargeted poses written as BVH on the character's skeleton as they come ([`character_bvh`]'s bytes): the
/// header with the frame count known up front, then the frames a chunk at a time, each chunk's text made by
/// [`Bvh::write`] (so every value is formatted as the whole-take writer formats it).
pub struct CharacterBvhStream {
    rows: Option<CharacterRows>,
    chunk: Bvh,
    in_chunk: usize,
    frames: usize,
    pushed: usize,
    frame_time: f64,
    /// A chunk's text, reused from chunk to chunk and written whole (no second copy in a buffered writer).
    text: String,
    out: std::fs::File,
    output: Option<crate::formats::outfile::Output>,
}

/// Creates a character export's file `path`, for `frames` (at least one) poses `frame_time` apart: the file
/// and what puts it under its name once written ([`crate::formats::outfile::Output`]).
pub(crate) fn create_output(
    path: &std::path::Path,
    frames: usize,
    frame_time: f64,
) -> anyhow::Result<(std::fs::File, crate::formats::outfile::Output)> {
    anyhow::ensure!(frames > 0, "no poses to export");
    anyhow::ensure!(
        frame_time > 0.0 && frame_time.is_finite(),
        "bad frame time {frame_time}"
    );
    crate::formats::outfile::Output::create(path)
}

impl CharacterBvhStream {
    /// Creates `path` for `frames` poses `frame_time` apart (the header is written at the first pose, which
    /// names the root).
    pub fn create(
        path: &std::path::Path,
        frames: usize,
        frame_time: f64,
    ) -> anyhow::Result<CharacterBvhStream> {
        let (f, output) = create_output(path, frames, frame_time)?;
        Ok(CharacterBvhStream {
            rows: None,
            chunk: Bvh {
                joints: Vec::new(),
                frame_time,
                frames: Vec::new(),
                num_channels: 0,
            },
            in_chunk: 0,
            frames,
            pushed: 0,
            frame_time,
            text: String::new(),
            out: f,
            output: Some(output),
        })
    }

    /// The next pose.
    pub fn push(
        &mut self,
        c: &crate::formats::character::Character,
        p: &crate::formats::character::CharacterPose,
    ) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pushed < self.frames,
            "more frames than the header says ({})",
            self.frames
        );
        if self.rows.is_none() {
            let rows = CharacterRows::new(c, p.translated_joint, self.frame_time)?;
            let head = rows.header.write();
            let (hierarchy, rest) = head
                .rsplit_once("MOTION\nFrames: 0\n")
                .context("BVH header without a MOTION section")?;
            let header = format!("{hierarchy}MOTION\nFrames: {}\n{rest}", self.frames);
            self.out.write_all(header.as_bytes())?;
            self.chunk = rows.header.clone();
            self.chunk.frames = vec![0.0; CHUNK_FRAMES * rows.header.num_channels];
            self.rows = Some(rows);
        }
        let rows = self.rows.as_mut().expect("rows");
        rows.row(c, p, &mut self.chunk, self.in_chunk)?;
        self.in_chunk += 1;
        self.pushed += 1;
        if self.in_chunk == CHUNK_FRAMES {
            self.flush()?;
        }
        Ok(())
    }

    /// The chunk's frames as text (what follows the `Frame Time` line of [`Bvh::write`]).
    fn flush(&mut self) -> anyhow::Result<()> {
        if self.in_chunk == 0 {
            return Ok(());
        }
        let ch = self.chunk.num_channels;
        self.chunk.frames.truncate(self.in_chunk * ch);
        self.text.clear();
        self.chunk.write_frames(&mut self.text);
        self.out.write_all(self.text.as_bytes())?;
        self.chunk.frames.resize(CHUNK_FRAMES * ch, 0.0);
        self.in_chunk = 0;
        Ok(())
    }

    /// Writes what is held and ends the file; the poses must be as many as the header says. Returns what
    /// was left out (as [`character_bvh`]).
    pub fn finish(mut self) -> anyhow::Result<CharacterBvhInfo> {
        anyhow::ensure!(
            self.pushed == self.frames,
            "{} frames written, the header says {}",
            self.pushed,
            self.frames
        );
        self.flush()?;
        self.out.flush()?;
        self.output.take().context("finished twice")?.commit()?;
        Ok(CharacterBvhInfo {
            dropped: self.rows.map(|r| r.dropped).unwrap_or_default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::character::{Character, CharacterPose};

    #[test]
    fn the_stream_writes_the_in_memory_text_across_chunks() {
        let s =
            mocap_solve::humanoid::skeleton(&mocap_solve::humanoid::Proportions::for_height(1.7));
        let c = Character::from_skeleton(&s);
        let hips = c.index_of("Hips").unwrap_or(0);
        // More frames than two chunks, each joint turning its own way.
        let poses: Vec<CharacterPose> = (0..2 * CHUNK_FRAMES + 7)
            .map(|f| CharacterPose {
                local: (0..c.len())
                    .map(|j| Quat::from_rotation_y(0.001 * (f * (j + 1)) as f32))
                    .collect(),
                translated_joint: hips,
                translation: Vec3::new(f as f32 * 0.01, 0.9, -0.5),
            })
            .collect();
        let (whole, info) = character_bvh(&c, &poses, 1.0 / 120.0).unwrap();
        let path =
            std::env::temp_dir().join(format!("mocapd-character-bvh-{}.bvh", std::process::id()));
        let mut stream = CharacterBvhStream::create(&path, poses.len(), 1.0 / 120.0).unwrap();
        for p in &poses {
            stream.push(&c, p).unwrap();
        }
        assert_eq!(stream.finish().unwrap(), info);
        let streamed = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(streamed, whole.write());
    }
}
