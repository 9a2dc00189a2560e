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
use anyhow::{bail, Context};
use glam::{Mat4, Quat};
use serde_json::{json, Value};
use std::path::Path;

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GltfExport {
    pub frames: usize,
    pub channels: usize,
    pub bytes: usize,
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
    let glb = match out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .as_deref()
    {
        // A VRM file is a GLB whose extensions (kept as read) say it is VRM.
        Some("glb" | "vrm") => true,
        Some("gltf") => false,
        _ => bail!(
            "{}: the glTF exporter writes .glb, .gltf or .vrm",
            out.display()
        ),
    };
    let (bytes, info) = to_bytes(c, poses, frame_time, name, glb)?;
    std::fs::write(out, &bytes).with_context(|| format!("writing {}", out.display()))?;
    Ok(info)
}

/// The file's bytes (GLB when `glb`, else glTF JSON with the buffer as a data URI).
pub fn to_bytes(
    c: &Character,
    poses: &[CharacterPose],
    frame_time: f64,
    name: &str,
    glb: bool,
) -> anyhow::Result<(Vec<u8>, GltfExport)> {
    anyhow::ensure!(!poses.is_empty(), "no frames to export");
    anyhow::ensure!(
        frame_time > 0.0 && frame_time.is_finite(),
        "bad frame time {frame_time}"
    );
    for p in poses {
        anyhow::ensure!(
            p.local.len() == c.len(),
            "pose has {} joints, the character {}",
            p.local.len(),
            c.len()
        );
    }
    let (mut doc, mut bin, nodes) = match &c.source {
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
    let mut views: Vec<Value> = Vec::new();
    let mut accessors: Vec<Value> = Vec::new();
    let n_views = doc["bufferViews"].as_array().map_or(0, |a| a.len());
    let n_acc = doc["accessors"].as_array().map_or(0, |a| a.len());
    let mut push = |bin: &mut Vec<u8>, data: &[f32], ty: &str, minmax: Option<(f32, f32)>| {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let offset = bin.len();
        for v in data {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": data.len() * 4}));
        let comps = match ty {
            "SCALAR" => 1,
            "VEC3" => 3,
            _ => 4,
        };
        let mut a = json!({
            "bufferView": n_views + views.len() - 1,
            "componentType": 5126,
            "count": data.len() / comps,
            "type": ty,
        });
        if let Some((lo, hi)) = minmax {
            a["min"] = json!([lo]);
            a["max"] = json!([hi]);
        }
        accessors.push(a);
        n_acc + accessors.len() - 1
    };
    // Times: strictly increasing f32 seconds from 0.
    let times: Vec<f32> = (0..poses.len())
        .map(|k| (k as f64 * frame_time) as f32)
        .collect();
    let t_acc = push(
        &mut bin,
        &times,
        "SCALAR",
        Some((times[0], times[times.len() - 1])),
    );
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for (j, &node) in nodes.iter().enumerate() {
        let mut data = Vec::with_capacity(poses.len() * 4);
        let mut prev = Quat::IDENTITY;
        for (k, p) in poses.iter().enumerate() {
            let mut q = p.local[j].normalize();
            if k > 0 && q.dot(prev) < 0.0 {
                q = -q;
            }
            prev = q;
            let a = q.to_array();
            let len = a.iter().map(|v| v * v).sum::<f32>().sqrt();
            data.extend(a.iter().map(|v| v / len));
        }
        let acc = push(&mut bin, &data, "VEC4", None);
        samplers.push(json!({"input": t_acc, "output": acc, "interpolation": "LINEAR"}));
        channels.push(
            json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": "rotation"}}),
        );
    }
    let tj = poses[0].translated_joint;
    let mut data = Vec::with_capacity(poses.len() * 3);
    for p in poses {
        anyhow::ensure!(p.translated_joint == tj, "the translated joint changes");
        data.extend(p.translation.to_array());
    }
    let acc = push(&mut bin, &data, "VEC3", None);
    samplers.push(json!({"input": t_acc, "output": acc, "interpolation": "LINEAR"}));
    channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": nodes[tj], "path": "translation"}}));
    // Animated nodes must be TRS.
    for &node in &nodes {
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
    let n_channels = channels.len();
    append(&mut doc, "bufferViews", views)?;
    append(&mut doc, "accessors", accessors)?;
    append(
        &mut doc,
        "animations",
        vec![json!({"name": name, "samplers": samplers, "channels": channels})],
    )?;
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    if glb {
        doc["buffers"] = json!([{"byteLength": bin.len()}]);
    } else {
        doc["buffers"] = json!([{
            "byteLength": bin.len(),
            "uri": format!("data:application/octet-stream;base64,{}", base64_encode(&bin)),
        }]);
    }
    let mut text = serde_json::to_vec(&doc).context("serialising the glTF document")?;
    let bytes = if glb {
        while text.len() % 4 != 0 {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + bin.len();
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out.extend_from_slice(&0x4E4F_534Au32.to_le_bytes());
        out.extend_from_slice(&text);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(&0x004E_4942u32.to_le_bytes());
        out.extend_from_slice(&bin);
        out
    } else {
        text
    };
    let info = GltfExport {
        frames: poses.len(),
        channels: n_channels,
        bytes: bytes.len(),
    };
    Ok((bytes, info))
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
