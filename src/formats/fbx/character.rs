//! Retargeted poses as FBX on the character's own skeleton, written as they come ([`CharacterFbxStream`]):
//! the skeleton [`crate::formats::character_bvh`] writes (rows made the same way), a glTF character's skinned
//! meshes bound to it, each row handed to an [`FbxStream`].

use super::{FbxOptions, FbxStream};
use crate::formats::bvh::Bvh;
use crate::formats::character::{Character, CharacterPose};
use crate::formats::character_bvh::CharacterRows;
use anyhow::Context;
use std::path::Path;

/// What a character FBX export left out.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CharacterFbxInfo {
    /// Joints outside the translated joint's subtree (the exported skeleton's root is that joint).
    pub dropped: Vec<String>,
    /// Joints outside the exported skeleton whose skin weights were left out.
    pub unbound: Vec<String>,
}

/// The skeleton and the FBX stream, made at the first pose (which names the root).
struct Open {
    rows: CharacterRows,
    /// One frame on the skeleton: the row being written.
    one: Bvh,
    fbx: FbxStream,
    unbound: Vec<String>,
}

/// Retargeted poses written as FBX on the character's skeleton as they come: the same bytes as
/// [`crate::retarget::write_character_take`] writes from the whole take, in memory that does not grow with
/// it (the curves wait in a temporary file, see [`FbxStream`]). One frame per pose, `frames` announced.
pub struct CharacterFbxStream {
    file: Option<std::fs::File>,
    output: crate::formats::outfile::Output,
    open: Option<Box<Open>>,
    frames: usize,
    pushed: usize,
    frame_time: f64,
    name: String,
}

impl CharacterFbxStream {
    /// Creates `path` for `frames` poses `frame_time` apart, take name `name` (the scene is laid out at the
    /// first pose, which names the root).
    pub fn create(
        path: &Path,
        frames: usize,
        frame_time: f64,
        name: &str,
    ) -> anyhow::Result<CharacterFbxStream> {
        let (f, output) = crate::formats::character_bvh::create_output(path, frames, frame_time)?;
        Ok(CharacterFbxStream {
            file: Some(f),
            output,
            open: None,
            frames,
            pushed: 0,
            frame_time,
            name: name.to_owned(),
        })
    }

    /// The next pose.
    pub fn push(&mut self, c: &Character, p: &CharacterPose) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pushed < self.frames,
            "more frames than announced ({})",
            self.frames
        );
        if self.open.is_none() {
            let rows = CharacterRows::new(c, p.translated_joint, self.frame_time)?;
            let (opts, unbound) = FbxOptions::character_with_meshes(c, &rows.header)?;
            let file = self.file.take().context("the FBX file is gone")?;
            let fbx = FbxStream::into_file(&rows.header, self.frames, opts, &self.name, file)?;
            let mut one = rows.header.clone();
            one.frames = vec![0.0; one.num_channels];
            self.open = Some(Box::new(Open {
                rows,
                one,
                fbx,
                unbound,
            }));
        }
        let o = self.open.as_mut().expect("opened above");
        o.rows.row(c, p, &mut o.one, 0)?;
        o.fbx.push(&o.one.frames)?;
        self.pushed += 1;
        Ok(())
    }

    /// Writes the file; the poses must be as many as announced. Returns what was left out.
    pub fn finish(self) -> anyhow::Result<CharacterFbxInfo> {
        anyhow::ensure!(
            self.pushed == self.frames,
            "{} frames written, {} announced",
            self.pushed,
            self.frames
        );
        let o = self.open.context("no poses written")?;
        o.fbx.finish()?;
        self.output.commit()?;
        Ok(CharacterFbxInfo {
            dropped: o.rows.dropped,
            unbound: o.unbound,
        })
    }
}
