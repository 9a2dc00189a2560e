//! FBX written frame by frame in memory that does not grow with the frames: each animation curve's values
//! gather in a small buffer written at the curve's place in a channel-major store (a temporary file), and
//! the scene is written at the end, each curve's keys read back from the store in order.

use super::{rotation_order, write_scene, FbxOptions, Scene, Sink, Store, DEFAULT_ORDER};
use crate::formats::bvh::{Bvh, Channel};
use crate::formats::scratch::Scratch;
use anyhow::Context;
use std::io::SeekFrom;
use std::path::Path;

/// Values a curve collects before they are written at its place in the store.
const CURVE_FRAMES: usize = 1024;

/// One curve's values on their way to the store.
struct CurveBuf {
    at: u64,
    buf: Vec<u8>,
}

impl CurveBuf {
    fn flush(&mut self, store: &mut dyn Store) -> std::io::Result<()> {
        if !self.buf.is_empty() {
            store.seek(SeekFrom::Start(self.at))?;
            store.write_all(&self.buf)?;
            self.at += self.buf.len() as u64;
            self.buf.clear();
        }
        Ok(())
    }
}

/// A BVH-shaped take written as binary FBX frame by frame (the frame count known up front): the same bytes
/// as [`super::encode`] of the whole take.
pub struct FbxStream {
    /// The skeleton, holding one frame: the one being pushed.
    one: Bvh,
    frames: usize,
    pushed: usize,
    opts: FbxOptions,
    take: String,
    orders: Vec<[Channel; 3]>,
    /// Per joint: whether its channels give its rotation order (its values are then taken as they are).
    declared: Vec<bool>,
    groups: Vec<(usize, bool)>,
    first: Vec<[f32; 3]>,
    prev: Vec<Option<[f32; 3]>>,
    curves: Vec<CurveBuf>,
    out: Option<Box<dyn Sink>>,
    store: Box<dyn Store>,
    _temp: Option<Scratch>,
    /// The file under its name once finished (a stream [`FbxStream::create`] opened).
    output: Option<crate::formats::outfile::Output>,
    /// Key arrays under this many bytes go through fbxcel's encoder ([`super::array`]).
    pub(super) small_array_bytes: usize,
}

impl FbxStream {
    /// Creates `out` for `frames` frames of `header`'s skeleton (its frames are not read).
    pub fn create(
        header: &Bvh,
        frames: usize,
        opts: FbxOptions,
        name: &str,
        out: &Path,
    ) -> anyhow::Result<FbxStream> {
        let (f, output) = crate::formats::outfile::Output::create(out)?;
        let mut s = FbxStream::into_file(header, frames, opts, name, f)
            .with_context(|| format!("encoding {}", out.display()))?;
        s.output = Some(output);
        Ok(s)
    }

    /// As [`FbxStream::create`], into a file already open.
    pub(crate) fn into_file(
        header: &Bvh,
        frames: usize,
        opts: FbxOptions,
        name: &str,
        f: std::fs::File,
    ) -> anyhow::Result<FbxStream> {
        let (t, temp) = Scratch::create("fbx-curves")?;
        let mut s = FbxStream::new(
            header,
            frames,
            opts,
            name,
            Box::new(std::io::BufWriter::with_capacity(1 << 16, f)),
            Box::new(t),
        )?;
        s._temp = Some(temp);
        Ok(s)
    }

    /// A stream writing to `out`, its curves waiting in `store`.
    pub(super) fn new(
        header: &Bvh,
        frames: usize,
        opts: FbxOptions,
        name: &str,
        out: Box<dyn Sink>,
        store: Box<dyn Store>,
    ) -> anyhow::Result<FbxStream> {
        anyhow::ensure!(!header.joints.is_empty(), "no joints to export");
        anyhow::ensure!(frames > 0, "no frames to export");
        anyhow::ensure!(
            header.frame_time > 0.0 && header.frame_time.is_finite(),
            "bad frame time {}",
            header.frame_time
        );
        let mut orders = Vec::new();
        let mut declared = Vec::new();
        let mut groups = Vec::new();
        for (j, joint) in header.joints.iter().enumerate() {
            let rot: Vec<Channel> = joint
                .channels
                .iter()
                .copied()
                .filter(|c| c.is_rotation())
                .collect();
            let d = (rot.len() == 3)
                .then(|| [rot[0], rot[1], rot[2]])
                .filter(|o| rotation_order(*o).is_some());
            orders.push(d.unwrap_or(DEFAULT_ORDER));
            declared.push(d.is_some());
            groups.push((j, false));
            if joint.channels.iter().any(|c| c.is_position()) {
                groups.push((j, true));
            }
        }
        let bytes = frames as u64 * 4;
        let curves = (0..groups.len() as u64 * 3)
            .map(|c| CurveBuf {
                at: c * bytes,
                buf: Vec::with_capacity(CURVE_FRAMES * 4),
            })
            .collect();
        let take = if name.is_empty() { "Take 001" } else { name };
        Ok(FbxStream {
            one: Bvh {
                joints: header.joints.clone(),
                frame_time: header.frame_time,
                frames: vec![0.0; header.num_channels],
                num_channels: header.num_channels,
            },
            frames,
            pushed: 0,
            opts,
            take: take.to_string(),
            prev: vec![None; header.joints.len()],
            orders,
            declared,
            first: Vec::with_capacity(groups.len()),
            groups,
            curves,
            out: Some(out),
            store,
            _temp: None,
            output: None,
            small_array_bytes: super::array::SMALL_ARRAY_BYTES,
        })
    }

    /// Adds the next frame: one value per channel, in the skeleton's channel order.
    pub fn push(&mut self, row: &[f32]) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pushed < self.frames,
            "more frames than announced ({})",
            self.frames
        );
        anyhow::ensure!(row.len() == self.one.num_channels, "bad frame width");
        self.one.frames.copy_from_slice(row);
        for (g, &(j, is_t)) in self.groups.iter().enumerate() {
            let xyz = if is_t {
                self.one.local_translation(0, j).to_array()
            } else {
                let order = self.orders[j];
                let joint = &self.one.joints[j];
                // Values in the order's channel sequence, then placed on x, y, z.
                let vals: [f32; 3] = if self.declared[j] {
                    let mut vs = joint
                        .channels
                        .iter()
                        .zip(&row[joint.channel_offset..])
                        .filter(|(c, _)| c.is_rotation())
                        .map(|(_, v)| *v);
                    [(); 3].map(|()| vs.next().unwrap_or(0.0))
                } else {
                    crate::formats::bvh::quat_to_euler(
                        self.one.local_rotation(0, j),
                        order,
                        self.prev[j],
                    )
                };
                self.prev[j] = Some(vals);
                let mut xyz = [0.0f32; 3];
                for (c, v) in order.iter().zip(vals) {
                    xyz[c.axis()] = v;
                }
                xyz
            };
            if self.pushed == 0 {
                self.first.push(xyz);
            }
            for (axis, v) in xyz.iter().enumerate() {
                let c = &mut self.curves[g * 3 + axis];
                c.buf.extend_from_slice(&v.to_le_bytes());
                if c.buf.len() >= CURVE_FRAMES * 4 {
                    c.flush(&mut *self.store)?;
                }
            }
        }
        self.pushed += 1;
        Ok(())
    }

    /// Writes the file once every announced frame is in.
    pub fn finish(mut self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pushed == self.frames,
            "{} frames written, {} announced",
            self.pushed,
            self.frames
        );
        for c in &mut self.curves {
            c.flush(&mut *self.store)?;
        }
        let mut header = std::mem::replace(
            &mut self.one,
            Bvh {
                joints: Vec::new(),
                frame_time: 0.0,
                frames: Vec::new(),
                num_channels: 0,
            },
        );
        header.frames.clear();
        let scene = Scene {
            bvh: &header,
            opts: &self.opts,
            take: &self.take,
            frames: self.frames,
            orders: &self.orders,
            groups: &self.groups,
            first: &self.first,
            small_array_bytes: self.small_array_bytes,
        };
        let out = self.out.take().context("finished twice")?;
        write_scene(&scene, out, &mut *self.store)
            .map_err(|e| anyhow::anyhow!("FBX writer: {e}"))?;
        match self.output.take() {
            Some(o) => o.commit(),
            None => Ok(()),
        }
    }
}
