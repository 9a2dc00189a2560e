//! Retargeted motion as glTF/GLB: the character's own document, meshes and skins, plus one animation on its
//! joint nodes (rotation channels, and a translation channel for the hips).
//!
//! The source document is edited as JSON (serde_json, not gltf-json: a round trip through gltf-json's types
//! would drop extensions, extras and unknown fields unless every one of its feature flags is on, and we only
//! append). All buffers are merged into one (the GLB BIN chunk, or a data URI for `.gltf`), with the
//! animation data after them. Samplers: one time accessor (seconds from 0, float, with min/max) shared by
//! all, LINEAR, rotations as unit quaternions `[x, y, z, w]` kept on one hemisphere frame to frame.
//! Animated nodes carrying a `matrix` are rewritten as TRS (glTF forbids animating a matrix node).
//! Characters without a glTF source (BVH, skeletons) get a bare node hierarchy: valid glTF, no mesh.

use crate::formats::character::CharacterPose;
use crate::formats::character::{base64_encode, Character, CharacterSource, Trs};
use crate::formats::scratch::Scratch;
use anyhow::{bail, Context};
use glam::{Mat4, Quat};
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GltfExport {
    pub frames: usize,
    pub channels: usize,
    pub bytes: usize,
}

/// Whether `out` is written as GLB (`.glb`, `.vrm`) or glTF JSON (`.gltf`).
fn is_glb(out: &Path) -> anyhow::Result<bool> {
    match out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .as_deref()
    {
        // A VRM file is a GLB whose extensions (kept as read) say it is VRM.
        Some("glb" | "vrm") => Ok(true),
        Some("gltf") => Ok(false),
        _ => bail!(
            "{}: the glTF exporter writes .glb, .gltf or .vrm",
            out.display()
        ),
    }
}

/// Writes `poses` (one per frame, `frame_time` seconds apart) on the character as `.glb` or `.gltf` (by
/// the extension of `out`).
pub fn write(
    c: &Character,
    poses: &[CharacterPose],
    frame_time: f64,
    name: &str,
    out: &Path,
) -> anyhow::Result<GltfExport> {
    let mut s = GltfStream::create(c, poses.len(), frame_time, name, out)?;
    for p in poses {
        s.push(p)?;
    }
    s.finish()
}

/// The file's bytes (GLB when `glb`, else glTF JSON with the buffer as a data URI).
pub fn to_bytes(
    c: &Character,
    poses: &[CharacterPose],
    frame_time: f64,
    name: &str,
    glb: bool,
) -> anyhow::Result<(Vec<u8>, GltfExport)> {
    let out = SharedBytes::default();
    let bin = (!glb).then(|| Box::new(std::io::Cursor::new(Vec::new())) as Box<dyn Store>);
    let mut s = GltfStream::new(c, poses.len(), frame_time, name, Box::new(out.clone()), bin)?;
    for p in poses {
        s.push(p)?;
    }
    let info = s.finish()?;
    let bytes = std::mem::take(&mut *out.0.lock().expect("not poisoned")).into_inner();
    Ok((bytes, info))
}

/// Where the file (or, for `.gltf`, its buffer before it is encoded) is written: written at known offsets.
trait Store: std::io::Read + std::io::Write + std::io::Seek {}
impl<T: std::io::Read + std::io::Write + std::io::Seek> Store for T {}

/// An in-memory file that can be read back once the stream is done with it.
#[derive(Clone, Default)]
struct SharedBytes(std::sync::Arc<std::sync::Mutex<std::io::Cursor<Vec<u8>>>>);

impl std::io::Read for SharedBytes {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.lock().expect("not poisoned").read(buf)
    }
}
impl std::io::Write for SharedBytes {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().expect("not poisoned").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
impl std::io::Seek for SharedBytes {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.0.lock().expect("not poisoned").seek(pos)
    }
}

/// Frames each channel collects before they are written at the channel's place in the buffer.
const CHANNEL_FRAMES: usize = 2048;

/// One animation channel's data on its way to the buffer: tightly packed, at `at` (from the start of the
/// store), `stride` bytes a frame.
struct ChannelBuf {
    at: u64,
    written: u64,
    buf: Vec<u8>,
    cap: usize,
}

impl ChannelBuf {
    fn push(&mut self, store: &mut dyn Store, values: &[f32]) -> std::io::Result<()> {
        for v in values {
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        if self.buf.len() >= self.cap {
            self.flush(store)?;
        }
        Ok(())
    }

    fn flush(&mut self, store: &mut dyn Store) -> std::io::Result<()> {
        if !self.buf.is_empty() {
            store.seek(std::io::SeekFrom::Start(self.at + self.written))?;
            store.write_all(&self.buf)?;
            self.written += self.buf.len() as u64;
            self.buf.clear();
        }
        Ok(())
    }
}

/// The document, once the first pose says which joint carries the translation.
enum Head {
    /// The source document and its merged buffers, and the joints' nodes.
    Pending(Box<(Value, Vec<u8>)>),
    /// Written; for `.gltf`, the text after the buffer's data.
    Written(Vec<u8>),
}

/// A glTF/GLB file written frame by frame, in memory that does not grow with the frames: the frame count is
/// known up front, so every accessor's place in the buffer is known, and the document (before the buffer in
/// a GLB) is written at the first pose (which names the translated joint). Each channel's values gather in
/// a small buffer written at that channel's place as it fills (the animation data is channel-major, tightly
/// packed, while the poses come frame by frame). A `.gltf` file's buffer goes to a temporary file first,
/// then into the data URI as base64: the same bytes as the whole-take writer wrote.
pub struct GltfStream {
    frames: usize,
    frame_time: f64,
    name: String,
    joints: usize,
    nodes: Vec<usize>,
    head: Head,
    out: Box<dyn Store>,
    /// `.gltf`: the buffer before it is encoded (a temporary file, removed when done).
    bin: Option<Box<dyn Store>>,
    temp: Option<Scratch>,
    /// The file under its name once finished (a stream [`GltfStream::create`] opened).
    output: Option<crate::formats::outfile::Output>,
    /// Time, one rotation per joint, the translation.
    channels: Vec<ChannelBuf>,
    prev: Vec<Quat>,
    translated: usize,
    pushed: usize,
    bytes: u64,
}

impl GltfStream {
    /// Creates `out` (`.glb`, `.vrm` or `.gltf`) for `frames` poses of `c`, `frame_time` apart.
    pub fn create(
        c: &Character,
        frames: usize,
        frame_time: f64,
        name: &str,
        out: &Path,
    ) -> anyhow::Result<GltfStream> {
        let glb = is_glb(out)?;
        check(frames, frame_time)?;
        let (f, output) = crate::formats::outfile::Output::create(out)?;
        let (bin, temp) = if glb {
            (None, None)
        } else {
            let (t, scratch) = Scratch::create("gltf-bin")?;
            (Some(Box::new(t) as Box<dyn Store>), Some(scratch))
        };
        let mut s = GltfStream::new(c, frames, frame_time, name, Box::new(f), bin)?;
        s.temp = temp;
        s.output = Some(output);
        Ok(s)
    }

    fn new(
        c: &Character,
        frames: usize,
        frame_time: f64,
        name: &str,
        out: Box<dyn Store>,
        bin: Option<Box<dyn Store>>,
    ) -> anyhow::Result<GltfStream> {
        check(frames, frame_time)?;
        let (doc, bin_data, nodes) = match &c.source {
            CharacterSource::Gltf {
                document, buffers, ..
            } => {
                let (doc, bin) = merge_buffers(document.clone(), buffers)?;
                let nodes: Vec<usize> = c
                    .joints
                    .iter()
                    .map(|j| j.node.context("glTF joint without a node"))
                    .collect::<anyhow::Result<_>>()?;
                (doc, bin, nodes)
            }
            _ => bare_document(c),
        };
        Ok(GltfStream {
            frames,
            frame_time,
            name: name.to_owned(),
            joints: c.len(),
            nodes,
            head: Head::Pending(Box::new((doc, bin_data))),
            out,
            bin,
            temp: None,
            output: None,
            channels: Vec::new(),
            prev: vec![Quat::IDENTITY; c.len()],
            translated: 0,
            pushed: 0,
            bytes: 0,
        })
    }

    /// The next frame's pose.
    pub fn push(&mut self, p: &CharacterPose) -> anyhow::Result<()> {
        anyhow::ensure!(
            p.local.len() == self.joints,
            "pose has {} joints, the character {}",
            p.local.len(),
            self.joints
        );
        anyhow::ensure!(
            self.pushed < self.frames,
            "more frames than planned ({})",
            self.frames
        );
        if let Head::Pending(pending) = &mut self.head {
            let (doc, bin) = std::mem::take(&mut **pending);
            self.translated = p.translated_joint;
            self.write_head(doc, bin)?;
        }
        anyhow::ensure!(
            p.translated_joint == self.translated,
            "the translated joint changes"
        );
        let k = self.pushed;
        let store: &mut dyn Store = match &mut self.bin {
            Some(b) => &mut **b,
            None => &mut *self.out,
        };
        let (time, rest) = self.channels.split_first_mut().expect("channels");
        time.push(store, &[(k as f64 * self.frame_time) as f32])?;
        for (j, ch) in rest[..self.joints].iter_mut().enumerate() {
            let mut q = p.local[j].normalize();
            if k > 0 && q.dot(self.prev[j]) < 0.0 {
                q = -q;
            }
            self.prev[j] = q;
            let a = q.to_array();
            let len = a.iter().map(|v| v * v).sum::<f32>().sqrt();
            ch.push(store, &a.map(|v| v / len))?;
        }
        rest[self.joints].push(store, &p.translation.to_array())?;
        self.pushed += 1;
        Ok(())
    }

    /// Places the animation in the document and writes it: a GLB's header, JSON chunk and the buffer's
    /// existing data; a `.gltf`'s text up to the buffer's data (the data goes to the temporary file).
    fn write_head(&mut self, mut doc: Value, mut bin: Vec<u8>) -> anyhow::Result<()> {
        let n = self.frames;
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let base = bin.len();
        let n_views = doc["bufferViews"].as_array().map_or(0, |a| a.len());
        let n_acc = doc["accessors"].as_array().map_or(0, |a| a.len());
        let mut views: Vec<Value> = Vec::new();
        let mut accessors: Vec<Value> = Vec::new();
        let mut at = base;
        let mut place = |comps: usize, ty: &str, minmax: Option<(f32, f32)>| {
            let offset = at;
            at += n * comps * 4;
            views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": n * comps * 4}));
            let mut a = json!({
                "bufferView": n_views + views.len() - 1,
                "componentType": 5126,
                "count": n,
                "type": ty,
            });
            if let Some((lo, hi)) = minmax {
                a["min"] = json!([lo]);
                a["max"] = json!([hi]);
            }
            accessors.push(a);
            (n_acc + accessors.len() - 1, offset)
        };
        // Times: strictly increasing f32 seconds from 0.
        let last = ((n - 1) as f64 * self.frame_time) as f32;
        let (t_acc, t_at) = place(1, "SCALAR", Some(((0.0f64 * self.frame_time) as f32, last)));
        let mut offsets = vec![(t_at, 4)];
        let mut samplers = Vec::new();
        let mut channels = Vec::new();
        for &node in &self.nodes {
            let (acc, o) = place(4, "VEC4", None);
            offsets.push((o, 16));
            samplers.push(json!({"input": t_acc, "output": acc, "interpolation": "LINEAR"}));
            channels.push(
                json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": "rotation"}}),
            );
        }
        let (acc, o) = place(3, "VEC3", None);
        offsets.push((o, 12));
        let tj = self.translated;
        let node = *self
            .nodes
            .get(tj)
            .context("the translated joint is not a joint")?;
        samplers.push(json!({"input": t_acc, "output": acc, "interpolation": "LINEAR"}));
        channels.push(
            json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": "translation"}}),
        );
        let total_bin = at;
        // Animated nodes must be TRS.
        for &node in &self.nodes {
            let n = &mut doc["nodes"][node];
            if let Some(m) = n.get("matrix").and_then(|m| m.as_array()).cloned() {
                let vals: Vec<f32> = m.iter().map(|v| v.as_f64().unwrap_or(0.0) as f32).collect();
                anyhow::ensure!(vals.len() == 16, "node {node}: matrix without 16 numbers");
                let t = Trs::from_matrix(&Mat4::from_cols_slice(&vals));
                let obj = n.as_object_mut().context("node is not an object")?;
                obj.remove("matrix");
                obj.insert("translation".into(), json!(t.translation.to_array()));
                obj.insert("rotation".into(), json!(t.rotation.to_array()));
                obj.insert("scale".into(), json!(t.scale.to_array()));
            }
        }
        append(&mut doc, "bufferViews", views)?;
        append(&mut doc, "accessors", accessors)?;
        append(
            &mut doc,
            "animations",
            vec![json!({"name": self.name, "samplers": samplers, "channels": channels})],
        )?;
        let data_at = match &mut self.bin {
            None => {
                doc["buffers"] = json!([{"byteLength": total_bin}]);
                let mut text = serde_json::to_vec(&doc).context("serialising the glTF document")?;
                while text.len() % 4 != 0 {
                    text.push(b' ');
                }
                let total = 12 + 8 + text.len() + 8 + total_bin;
                anyhow::ensure!(total <= u32::MAX as usize, "the GLB would exceed 4 GB");
                let mut h = Vec::with_capacity(28 + text.len());
                h.extend_from_slice(b"glTF");
                h.extend_from_slice(&2u32.to_le_bytes());
                h.extend_from_slice(&(total as u32).to_le_bytes());
                h.extend_from_slice(&(text.len() as u32).to_le_bytes());
                h.extend_from_slice(&0x4E4F_534Au32.to_le_bytes());
                h.extend_from_slice(&text);
                h.extend_from_slice(&(total_bin as u32).to_le_bytes());
                h.extend_from_slice(&0x004E_4942u32.to_le_bytes());
                self.out.write_all(&h)?;
                self.out.write_all(&bin)?;
                self.bytes = total as u64;
                self.head = Head::Written(Vec::new());
                h.len() as u64
            }
            Some(store) => {
                // The data URI's place, marked by a string the document does not hold.
                let mut k = 0u32;
                let (marker, text) = loop {
                    let marker = format!("@@mocapd-bin-{k}@@");
                    doc["buffers"] = json!([{
                        "byteLength": total_bin,
                        "uri": format!("data:application/octet-stream;base64,{marker}"),
                    }]);
                    let text = serde_json::to_vec(&doc).context("serialising the glTF document")?;
                    let s = String::from_utf8(text).context("glTF JSON is not UTF-8")?;
                    if s.matches(&marker).count() == 1 {
                        break (marker, s);
                    }
                    k += 1;
                };
                let (before, after) = text.split_once(&marker).expect("the marker");
                self.out.write_all(before.as_bytes())?;
                store.write_all(&bin)?;
                self.bytes = (before.len() + after.len() + total_bin.div_ceil(3) * 4) as u64;
                self.head = Head::Written(after.as_bytes().to_vec());
                0
            }
        };
        let cap = |stride: usize| CHANNEL_FRAMES * stride;
        self.channels = offsets
            .into_iter()
            .map(|(o, stride)| ChannelBuf {
                at: data_at + o as u64,
                written: 0,
                buf: Vec::with_capacity(cap(stride)),
                cap: cap(stride),
            })
            .collect();
        Ok(())
    }

    /// Writes what is gathered and ends the file; the poses must be as many as planned.
    pub fn finish(mut self) -> anyhow::Result<GltfExport> {
        anyhow::ensure!(
            self.pushed == self.frames,
            "{} frames written, {} planned",
            self.pushed,
            self.frames
        );
        let store: &mut dyn Store = match &mut self.bin {
            Some(b) => &mut **b,
            None => &mut *self.out,
        };
        for ch in &mut self.channels {
            ch.flush(store)?;
        }
        if let (Some(store), Head::Written(after)) = (&mut self.bin, &self.head) {
            // The buffer into the data URI, 3 bytes to 4 characters, so chunks of a multiple of 3 bytes
            // encode to what the whole buffer would.
            store.seek(std::io::SeekFrom::Start(0))?;
            let mut chunk = vec![0u8; 3 << 16];
            let mut w = std::io::BufWriter::with_capacity(1 << 20, &mut *self.out);
            loop {
                let mut got = 0;
                while got < chunk.len() {
                    let r = store.read(&mut chunk[got..])?;
                    if r == 0 {
                        break;
                    }
                    got += r;
                }
                if got == 0 {
                    break;
                }
                w.write_all(base64_encode(&chunk[..got]).as_bytes())?;
                if got < chunk.len() {
                    break;
                }
            }
            w.write_all(after)?;
            w.flush()?;
        }
        self.out.flush()?;
        if let Some(o) = self.output.take() {
            o.commit()?;
        }
        Ok(GltfExport {
            frames: self.frames,
            channels: self.joints + 1,
            bytes: self.bytes as usize,
        })
    }
}

/// A glTF animation needs a frame and a usable frame time.
fn check(frames: usize, frame_time: f64) -> anyhow::Result<()> {
    anyhow::ensure!(frames > 0, "no frames to export");
    anyhow::ensure!(
        frame_time > 0.0 && frame_time.is_finite(),
        "bad frame time {frame_time}"
    );
    Ok(())
}

fn append(doc: &mut Value, key: &str, items: Vec<Value>) -> anyhow::Result<()> {
    let obj = doc
        .as_object_mut()
        .context("glTF document is not an object")?;
    let arr = obj.entry(key).or_insert_with(|| json!([]));
    arr.as_array_mut()
        .with_context(|| format!("{key} is not an array"))?
        .extend(items);
    Ok(())
}

/// One buffer from all of them: buffer views move to buffer 0 at their new offsets.
fn merge_buffers(mut doc: Value, buffers: &[Vec<u8>]) -> anyhow::Result<(Value, Vec<u8>)> {
    let mut bin = Vec::new();
    let mut base = Vec::with_capacity(buffers.len());
    for (i, b) in buffers.iter().enumerate() {
        while bin.len() % 8 != 0 {
            bin.push(0);
        }
        base.push(bin.len());
        let declared = doc["buffers"][i]["byteLength"]
            .as_u64()
            .map_or(b.len(), |l| l as usize);
        bin.extend_from_slice(&b[..declared.min(b.len())]);
    }
    if let Some(views) = doc.get_mut("bufferViews").and_then(|v| v.as_array_mut()) {
        for v in views {
            let buf = v["buffer"].as_u64().context("bufferView without buffer")? as usize;
            let off = v.get("byteOffset").and_then(|o| o.as_u64()).unwrap_or(0) as usize;
            let b = *base
                .get(buf)
                .context("bufferView refers to a missing buffer")?;
            v["buffer"] = json!(0);
            v["byteOffset"] = json!(b + off);
        }
    }
    Ok((doc, bin))
}

/// A document with one node per joint (rest TRS) and nothing else.
fn bare_document(c: &Character) -> (Value, Vec<u8>, Vec<usize>) {
    let mut nodes = Vec::with_capacity(c.len());
    for (i, j) in c.joints.iter().enumerate() {
        let kids: Vec<usize> = c.children(i).collect();
        let mut n = json!({
            "name": j.name,
            "translation": j.rest.translation.to_array(),
            "rotation": j.rest.rotation.normalize().to_array(),
        });
        if j.rest.scale != glam::Vec3::ONE {
            n["scale"] = json!(j.rest.scale.to_array());
        }
        if !kids.is_empty() {
            n["children"] = json!(kids);
        }
        nodes.push(n);
    }
    let mut scene_nodes = vec![0usize];
    if c.root_transform != Mat4::IDENTITY {
        let t = Trs::from_matrix(&c.root_transform);
        nodes.push(json!({
            "name": "root_transform",
            "translation": t.translation.to_array(),
            "rotation": t.rotation.to_array(),
            "scale": t.scale.to_array(),
            "children": [0],
        }));
        scene_nodes = vec![nodes.len() - 1];
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": "mocapd"},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": nodes,
        "buffers": [],
    });
    (doc, Vec::new(), (0..c.len()).collect())
}
