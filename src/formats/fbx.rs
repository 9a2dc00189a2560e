//! FBX export: a BVH-shaped take (a joint hierarchy, its rest offsets, rotation and root position channels per
//! frame) as binary FBX 7.4, the interchange format of MotionBuilder, Maya, Unreal, Unity and Blender.
//!
//! The node format (binary records, arrays, zlib, footer) is `fbxcel`'s writer; what no crate offers is the FBX
//! scene on top of it, written here: `GlobalSettings` (Y up, +Z front, +X coord, right-handed; `UnitScaleFactor`
//! in centimetres per file unit; `TimeMode` custom at the take's rate, `TimeSpanStart/Stop`), one `LimbNode`
//! `Model` + `NodeAttribute` per joint in its rest pose (its OFFSET, zero rotation, as the BVH), connected
//! child → parent, one `AnimationStack` with one `AnimationLayer`, and per animated channel group an
//! `AnimationCurveNode` (`Lcl Rotation` in Euler degrees in the model's `RotationOrder`, `Lcl Translation` for
//! joints with position channels) with one linear `AnimationCurve` per axis, a key per frame at FBX time
//! (46 186 158 000 ticks per second). A glTF character's skinned meshes come along: a `Mesh` `Model` with its
//! `Geometry` (vertices at the bind pose in the world frame, triangles), a `Skin` deformer and a `Cluster` per
//! weighted joint (vertex indexes, weights, `TransformLink` = the joint's bind-pose world rotation and
//! translation, the skeleton's joints carrying no scale; `Transform` its inverse).

use crate::formats::bvh::{Bvh, Channel};
use anyhow::Context;
use fbxcel::low::v7400::ArrayAttributeEncoding;
use fbxcel::low::FbxVersion;
use fbxcel::writer::v7400::binary::{FbxFooter, Writer};
use std::io::Cursor;
use std::path::Path;

/// FBX time units per second.
pub const TICKS_PER_SECOND: i64 = 46_186_158_000;

/// What the file declares about its numbers, and the meshes it carries.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FbxOptions {
    /// Centimetres per file unit (`UnitScaleFactor`): 100 for metres.
    pub unit_scale_factor: f64,
    /// Skinned meshes bound to the skeleton's joints.
    pub meshes: Vec<FbxMesh>,
}

/// A skinned triangle mesh in the file's world frame at the bind pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FbxMesh {
    pub name: String,
    /// Vertex positions at the bind pose (world frame, file units).
    pub positions: Vec<glam::Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// One cluster per joint that moves vertices.
    pub clusters: Vec<FbxCluster>,
}

/// The vertices one joint moves, and that joint's world transform at the bind pose (`TransformLink`: rotation
/// and translation, in the frame of the exported skeleton, whose joints carry no scale).
#[derive(Debug, Clone, PartialEq)]
pub struct FbxCluster {
    /// The joint: index into the exported BVH's joints.
    pub joint: usize,
    pub vertices: Vec<i32>,
    pub weights: Vec<f64>,
    pub link: glam::DMat4,
}

impl FbxOptions {
    /// Values in metres (the performer's takes, glTF characters).
    pub fn metres() -> Self {
        FbxOptions {
            unit_scale_factor: 100.0,
            meshes: Vec::new(),
        }
    }

    /// A character's units: metres for glTF (the format's unit); for a BVH character (BVH declares none),
    /// centimetres when its rest pose is taller than 10 units, else metres.
    pub fn character(c: &crate::retarget::character::Character) -> Self {
        if matches!(
            c.source,
            crate::retarget::character::CharacterSource::Bvh { .. }
        ) {
            let rest: Vec<glam::Quat> = c.joints.iter().map(|j| j.rest.rotation).collect();
            let mut fk = Vec::new();
            c.forward(&rest, None, &mut fk);
            let ys = fk.iter().map(|m| m.w_axis.y);
            let (lo, hi) = ys.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), y| {
                (a.min(y), b.max(y))
            });
            if hi - lo > 10.0 {
                return FbxOptions {
                    unit_scale_factor: 1.0,
                    meshes: Vec::new(),
                };
            }
        }
        FbxOptions::metres()
    }

    /// A glTF character's units with its skinned meshes bound to `bvh`'s joints (the character's skeleton as
    /// [`crate::export::character_bvh`] writes it); weights on joints the BVH left out are dropped (and named).
    pub fn character_with_meshes(
        c: &crate::retarget::character::Character,
        bvh: &Bvh,
    ) -> anyhow::Result<(Self, Vec<String>)> {
        let mut o = FbxOptions::character(c);
        let (meshes, unbound) = gltf_meshes(c, bvh)?;
        o.meshes = meshes;
        Ok((o, unbound))
    }
}

/// The skinned meshes of a glTF character (every node with a mesh and one of the character's skins), their
/// vertices at the bind pose in the character's world frame; weights by joint name onto `bvh`'s joints.
fn gltf_meshes(
    c: &crate::retarget::character::Character,
    bvh: &Bvh,
) -> anyhow::Result<(Vec<FbxMesh>, Vec<String>)> {
    use glam::{DMat4, Mat4};
    let crate::retarget::character::CharacterSource::Gltf {
        document,
        buffers,
        skins,
        ..
    } = &c.source
    else {
        return Ok((Vec::new(), Vec::new()));
    };
    let root: gltf::json::Root =
        serde_json::from_value(document.clone()).context("the character's glTF document")?;
    let doc = gltf::Document::from_json_without_validation(root);
    let get = |b: gltf::Buffer<'_>| buffers.get(b.index()).map(|v| v.as_slice());
    let bvh_joint = |name: &str| bvh.joints.iter().position(|j| j.name == name);
    let mut meshes = Vec::new();
    let mut unbound = Vec::new();
    for node in doc.nodes() {
        let (Some(mesh), Some(skin)) = (node.mesh(), node.skin()) else {
            continue;
        };
        if !skins.contains(&skin.index()) {
            continue;
        }
        let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let ibms: Vec<Mat4> = match skin.reader(get).read_inverse_bind_matrices() {
            Some(r) => r.map(|m| Mat4::from_cols_array_2d(&m)).collect(),
            None => vec![Mat4::IDENTITY; joints.len()],
        };
        // Per skin joint: the character joint (by node) and its bind-pose world matrix.
        let chars: Vec<Option<usize>> = joints
            .iter()
            .map(|n| c.joints.iter().position(|j| j.node == Some(*n)))
            .collect();
        let mut m = FbxMesh {
            name: mesh
                .name()
                .map(str::to_owned)
                .unwrap_or_else(|| format!("mesh{}", mesh.index())),
            ..FbxMesh::default()
        };
        // Per BVH joint: (vertices, weights).
        let mut per_joint: Vec<(Vec<i32>, Vec<f64>)> =
            vec![(Vec::new(), Vec::new()); bvh.joints.len()];
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let r = prim.reader(get);
            let (Some(pos), Some(js), Some(ws)) =
                (r.read_positions(), r.read_joints(0), r.read_weights(0))
            else {
                continue;
            };
            let base = m.positions.len() as u32;
            let pos: Vec<glam::Vec3> = pos.map(glam::Vec3::from).collect();
            let js: Vec<[u16; 4]> = js.into_u16().collect();
            let ws: Vec<[f32; 4]> = ws.into_f32().collect();
            anyhow::ensure!(
                js.len() == pos.len() && ws.len() == pos.len(),
                "{}: joints/weights per vertex",
                m.name
            );
            for (v, p) in pos.iter().enumerate() {
                // The vertex at the bind pose: sum of w * (joint's bind world * its inverse bind matrix) * p.
                let mut at = glam::Vec3::ZERO;
                let mut total = 0.0;
                for k in 0..4 {
                    let (j, w) = (js[v][k] as usize, ws[v][k]);
                    if w <= 0.0 {
                        continue;
                    }
                    let Some(Some(cj)) = chars.get(j) else {
                        continue;
                    };
                    let ibm = ibms.get(j).copied().unwrap_or(Mat4::IDENTITY);
                    at += (c.joints[*cj].bind_world * ibm).transform_point3(*p) * w;
                    total += w;
                    match bvh_joint(&c.joints[*cj].name) {
                        Some(b) => {
                            per_joint[b].0.push((base as usize + v) as i32);
                            per_joint[b].1.push(w as f64);
                        }
                        None => {
                            if !unbound.contains(&c.joints[*cj].name) {
                                unbound.push(c.joints[*cj].name.clone());
                            }
                        }
                    }
                }
                m.positions.push(if total > 0.0 { at / total } else { *p });
            }
            let n = pos.len() as u32;
            let idx: Vec<u32> = match r.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n).collect(),
            };
            for t in idx.chunks_exact(3) {
                if t.iter().all(|&i| i < n) {
                    m.triangles.push([base + t[0], base + t[1], base + t[2]]);
                }
            }
        }
        for (b, (vertices, weights)) in per_joint.into_iter().enumerate() {
            if vertices.is_empty() {
                continue;
            }
            let name = &bvh.joints[b].name;
            let cj = c
                .joints
                .iter()
                .position(|j| &j.name == name)
                .expect("a character joint");
            let (_, r, t) = c.joints[cj].bind_world.to_scale_rotation_translation();
            m.clusters.push(FbxCluster {
                joint: b,
                vertices,
                weights,
                link: DMat4::from_rotation_translation(r.as_dquat(), t.as_dvec3()),
            });
        }
        if !m.triangles.is_empty() {
            meshes.push(m);
        }
    }
    Ok((meshes, unbound))
}

/// Writes `bvh` as binary FBX to `out` (take name `name`).
pub fn write(bvh: &Bvh, opts: &FbxOptions, name: &str, out: &Path) -> anyhow::Result<()> {
    let bytes = encode(bvh, opts, name).with_context(|| format!("encoding {}", out.display()))?;
    std::fs::write(out, bytes).with_context(|| format!("writing {}", out.display()))
}

/// FBX `RotationOrder` of rotation channels applied as `R = R[0]·R[1]·R[2]` (the last is applied first; FBX
/// names the order by application: eEulerXYZ = 0 is X first, i.e. `Rz·Ry·Rx`).
fn rotation_order(order: [Channel; 3]) -> Option<i32> {
    let applied = [order[2].axis(), order[1].axis(), order[0].axis()];
    Some(match applied {
        [0, 1, 2] => 0,
        [0, 2, 1] => 1,
        [1, 2, 0] => 2,
        [1, 0, 2] => 3,
        [2, 0, 1] => 4,
        [2, 1, 0] => 5,
        _ => return None,
    })
}

/// The rotation order used when a joint's channels do not give one (BVH's usual Zrotation Xrotation Yrotation).
const DEFAULT_ORDER: [Channel; 3] = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];

/// One joint's animated values per frame.
struct JointCurves {
    order: [Channel; 3],
    /// Euler degrees (x, y, z) per frame.
    rotation: Vec<[f32; 3]>,
    /// Position per frame, for joints with position channels.
    translation: Option<Vec<[f32; 3]>>,
}

fn joint_curves(bvh: &Bvh, j: usize) -> JointCurves {
    let joint = &bvh.joints[j];
    let rot: Vec<Channel> = joint
        .channels
        .iter()
        .copied()
        .filter(|c| c.is_rotation())
        .collect();
    let declared = (rot.len() == 3)
        .then(|| [rot[0], rot[1], rot[2]])
        .filter(|o| rotation_order(*o).is_some());
    let order = declared.unwrap_or(DEFAULT_ORDER);
    let n = bvh.num_frames();
    let mut rotation = Vec::with_capacity(n);
    let mut prev: Option<[f32; 3]> = None;
    for f in 0..n {
        // Values in the order's channel sequence, then placed on x, y, z.
        let vals: [f32; 3] = if declared.is_some() {
            let row = bvh.frame(f);
            let vs: Vec<f32> = joint
                .channels
                .iter()
                .zip(&row[joint.channel_offset..])
                .filter(|(c, _)| c.is_rotation())
                .map(|(_, v)| *v)
                .collect();
            [vs[0], vs[1], vs[2]]
        } else {
            crate::formats::bvh::quat_to_euler(bvh.local_rotation(f, j), order, prev)
        };
        prev = Some(vals);
        let mut xyz = [0.0f32; 3];
        for (c, v) in order.iter().zip(vals) {
            xyz[c.axis()] = v;
        }
        rotation.push(xyz);
    }
    let translation = joint.channels.iter().any(|c| c.is_position()).then(|| {
        (0..n)
            .map(|f| bvh.local_translation(f, j).to_array())
            .collect()
    });
    JointCurves {
        order,
        rotation,
        translation,
    }
}

/// A property of a `Properties70` block.
enum Pv<'a> {
    I(i32),
    L(i64),
    D(f64),
    D3([f64; 3]),
    S(&'a str),
}

type W = Writer<Cursor<Vec<u8>>>;
type R = Result<(), fbxcel::writer::v7400::binary::Error>;

fn leaf(
    w: &mut W,
    name: &str,
    f: impl FnOnce(&mut fbxcel::writer::v7400::binary::AttributesWriter<'_, Cursor<Vec<u8>>>) -> R,
) -> R {
    {
        let mut a = w.new_node(name)?;
        f(&mut a)?;
    }
    w.close_node()
}

fn p(w: &mut W, name: &str, ty: &str, label: &str, flags: &str, v: Pv<'_>) -> R {
    leaf(w, "P", |a| {
        a.append_string_direct(name)?;
        a.append_string_direct(ty)?;
        a.append_string_direct(label)?;
        a.append_string_direct(flags)?;
        match v {
            Pv::I(x) => a.append_i32(x),
            Pv::L(x) => a.append_i64(x),
            Pv::D(x) => a.append_f64(x),
            Pv::D3(x) => x.iter().try_for_each(|c| a.append_f64(*c)),
            Pv::S(s) => a.append_string_direct(s),
        }
    })
}

fn open(w: &mut W, name: &str) -> R {
    w.new_node(name).map(drop)
}

fn ktime(seconds: f64) -> i64 {
    (seconds * TICKS_PER_SECOND as f64).round() as i64
}

/// A node's name attribute in the binary format: `name\0\x01Class`.
fn fbx_name(name: &str, class: &str) -> String {
    format!("{name}\u{0}\u{1}{class}")
}

/// `bvh` as binary FBX 7.4 bytes.
pub fn encode(bvh: &Bvh, opts: &FbxOptions, name: &str) -> anyhow::Result<Vec<u8>> {
    anyhow::ensure!(!bvh.joints.is_empty(), "no joints to export");
    let n = bvh.num_frames();
    anyhow::ensure!(n > 0, "no frames to export");
    anyhow::ensure!(
        bvh.frame_time > 0.0 && bvh.frame_time.is_finite(),
        "bad frame time {}",
        bvh.frame_time
    );
    let rate = 1.0 / bvh.frame_time;
    let stop = ktime((n - 1) as f64 * bvh.frame_time);
    let times: Vec<i64> = (0..n).map(|f| ktime(f as f64 * bvh.frame_time)).collect();
    let curves: Vec<JointCurves> = (0..bvh.joints.len())
        .map(|j| joint_curves(bvh, j))
        .collect();
    let take = if name.is_empty() { "Take 001" } else { name };
    write_scene(bvh, opts, take, rate, stop, &times, &curves)
        .map_err(|e| anyhow::anyhow!("FBX writer: {e}"))
}

// Object ids: fixed bases so every id is unique and non-zero (0 is the scene's root node).
const ID_DOCUMENT: i64 = 1_000;
const ID_STACK: i64 = 2_000;
const ID_LAYER: i64 = 2_001;
const ID_MODEL: i64 = 1_000_000;
const ID_ATTR: i64 = 2_000_000;
const ID_CURVE_NODE: i64 = 3_000_000;
const ID_CURVE: i64 = 4_000_000;
const ID_MESH_MODEL: i64 = 5_000_000;
const ID_GEOMETRY: i64 = 5_100_000;
const ID_SKIN: i64 = 5_200_000;
const ID_CLUSTER: i64 = 6_000_000;

#[allow(clippy::too_many_arguments)]
fn write_scene(
    bvh: &Bvh,
    opts: &FbxOptions,
    take: &str,
    rate: f64,
    stop: i64,
    times: &[i64],
    curves: &[JointCurves],
) -> Result<Vec<u8>, fbxcel::writer::v7400::binary::Error> {
    let mut w = Writer::new(Cursor::new(Vec::new()), FbxVersion::V7_4)?;
    let nj = bvh.joints.len();
    let zlib = Some(ArrayAttributeEncoding::Zlib);

    open(&mut w, "FBXHeaderExtension")?;
    leaf(&mut w, "FBXHeaderVersion", |a| a.append_i32(1003))?;
    leaf(&mut w, "FBXVersion", |a| a.append_i32(7400))?;
    leaf(&mut w, "Creator", |a| {
        a.append_string_direct(concat!("mocapd ", env!("CARGO_PKG_VERSION")))
    })?;
    w.close_node()?;
    leaf(&mut w, "Creator", |a| {
        a.append_string_direct(concat!("mocapd ", env!("CARGO_PKG_VERSION")))
    })?;

    open(&mut w, "GlobalSettings")?;
    leaf(&mut w, "Version", |a| a.append_i32(1000))?;
    open(&mut w, "Properties70")?;
    for (k, v) in [
        ("UpAxis", 1),
        ("UpAxisSign", 1),
        ("FrontAxis", 2),
        ("FrontAxisSign", 1),
        ("CoordAxis", 0),
        ("CoordAxisSign", 1),
        ("OriginalUpAxis", 1),
        ("OriginalUpAxisSign", 1),
    ] {
        p(&mut w, k, "int", "Integer", "", Pv::I(v))?;
    }
    let scale = opts.unit_scale_factor;
    p(
        &mut w,
        "UnitScaleFactor",
        "double",
        "Number",
        "",
        Pv::D(scale),
    )?;
    p(
        &mut w,
        "OriginalUnitScaleFactor",
        "double",
        "Number",
        "",
        Pv::D(scale),
    )?;
    // 14: eCustom, the rate in CustomFrameRate.
    p(&mut w, "TimeMode", "enum", "", "", Pv::I(14))?;
    p(&mut w, "TimeProtocol", "enum", "", "", Pv::I(2))?;
    p(&mut w, "SnapOnFrameMode", "enum", "", "", Pv::I(0))?;
    p(&mut w, "TimeSpanStart", "KTime", "Time", "", Pv::L(0))?;
    p(&mut w, "TimeSpanStop", "KTime", "Time", "", Pv::L(stop))?;
    p(
        &mut w,
        "CustomFrameRate",
        "double",
        "Number",
        "",
        Pv::D(rate),
    )?;
    w.close_node()?;
    w.close_node()?;

    open(&mut w, "Documents")?;
    leaf(&mut w, "Count", |a| a.append_i32(1))?;
    {
        let mut a = w.new_node("Document")?;
        a.append_i64(ID_DOCUMENT)?;
        a.append_string_direct("Scene")?;
        a.append_string_direct("Scene")?;
    }
    open(&mut w, "Properties70")?;
    p(
        &mut w,
        "ActiveAnimStackName",
        "KString",
        "",
        "",
        Pv::S(take),
    )?;
    w.close_node()?;
    leaf(&mut w, "RootNode", |a| a.append_i64(0))?;
    w.close_node()?;
    w.close_node()?;
    open(&mut w, "References")?;
    w.close_node()?;

    // Animated channel groups: (joint, is_translation).
    let groups: Vec<(usize, bool)> = (0..nj)
        .flat_map(|j| {
            let t = curves[j].translation.is_some();
            std::iter::once((j, false)).chain(t.then_some((j, true)))
        })
        .collect();

    open(&mut w, "Definitions")?;
    leaf(&mut w, "Version", |a| a.append_i32(100))?;
    let nm = opts.meshes.len();
    let nclusters: usize = opts.meshes.iter().map(|m| m.clusters.len()).sum();
    let defs: [(&str, usize); 9] = [
        ("GlobalSettings", 1),
        ("Model", nj + nm),
        ("Geometry", nm),
        ("Deformer", nm + nclusters),
        ("NodeAttribute", nj),
        ("AnimationStack", 1),
        ("AnimationLayer", 1),
        ("AnimationCurveNode", groups.len()),
        ("AnimationCurve", groups.len() * 3),
    ];
    let total: usize = defs.iter().map(|d| d.1).sum();
    leaf(&mut w, "Count", |a| a.append_i32(total as i32))?;
    for (ty, count) in defs {
        {
            let mut a = w.new_node("ObjectType")?;
            a.append_string_direct(ty)?;
        }
        leaf(&mut w, "Count", |a| a.append_i32(count as i32))?;
        w.close_node()?;
    }
    w.close_node()?;

    open(&mut w, "Objects")?;
    for (j, joint) in bvh.joints.iter().enumerate() {
        {
            let mut a = w.new_node("NodeAttribute")?;
            a.append_i64(ID_ATTR + j as i64)?;
            a.append_string_direct(&fbx_name(&joint.name, "NodeAttribute"))?;
            a.append_string_direct("LimbNode")?;
        }
        open(&mut w, "Properties70")?;
        p(&mut w, "Size", "double", "Number", "", Pv::D(1.0))?;
        w.close_node()?;
        leaf(&mut w, "TypeFlags", |a| a.append_string_direct("Skeleton"))?;
        w.close_node()?;
    }
    for (j, joint) in bvh.joints.iter().enumerate() {
        {
            let mut a = w.new_node("Model")?;
            a.append_i64(ID_MODEL + j as i64)?;
            a.append_string_direct(&fbx_name(&joint.name, "Model"))?;
            a.append_string_direct("LimbNode")?;
        }
        leaf(&mut w, "Version", |a| a.append_i32(232))?;
        open(&mut w, "Properties70")?;
        let order = rotation_order(curves[j].order).unwrap_or(3);
        p(&mut w, "RotationOrder", "enum", "", "", Pv::I(order))?;
        p(&mut w, "RotationActive", "bool", "", "", Pv::I(1))?;
        p(&mut w, "InheritType", "enum", "", "", Pv::I(1))?;
        p(
            &mut w,
            "DefaultAttributeIndex",
            "int",
            "Integer",
            "",
            Pv::I(0),
        )?;
        let o = joint.offset.as_dvec3().to_array();
        p(
            &mut w,
            "Lcl Translation",
            "Lcl Translation",
            "",
            "A",
            Pv::D3(o),
        )?;
        p(
            &mut w,
            "Lcl Rotation",
            "Lcl Rotation",
            "",
            "A",
            Pv::D3([0.0; 3]),
        )?;
        p(
            &mut w,
            "Lcl Scaling",
            "Lcl Scaling",
            "",
            "A",
            Pv::D3([1.0; 3]),
        )?;
        w.close_node()?;
        leaf(&mut w, "Shading", |a| a.append_bool(true))?;
        leaf(&mut w, "Culling", |a| a.append_string_direct("CullingOff"))?;
        w.close_node()?;
    }
    for (k, mesh) in opts.meshes.iter().enumerate() {
        write_mesh(&mut w, k, mesh)?;
    }
    {
        let mut a = w.new_node("AnimationStack")?;
        a.append_i64(ID_STACK)?;
        a.append_string_direct(&fbx_name(take, "AnimStack"))?;
        a.append_string_direct("")?;
    }
    open(&mut w, "Properties70")?;
    for k in ["LocalStart", "ReferenceStart"] {
        p(&mut w, k, "KTime", "Time", "", Pv::L(0))?;
    }
    for k in ["LocalStop", "ReferenceStop"] {
        p(&mut w, k, "KTime", "Time", "", Pv::L(stop))?;
    }
    w.close_node()?;
    w.close_node()?;
    {
        let mut a = w.new_node("AnimationLayer")?;
        a.append_i64(ID_LAYER)?;
        a.append_string_direct(&fbx_name("BaseLayer", "AnimLayer"))?;
        a.append_string_direct("")?;
    }
    w.close_node()?;
    for (g, &(j, is_t)) in groups.iter().enumerate() {
        let values: &[[f32; 3]] = if is_t {
            curves[j].translation.as_deref().unwrap_or(&[])
        } else {
            &curves[j].rotation
        };
        {
            let mut a = w.new_node("AnimationCurveNode")?;
            a.append_i64(ID_CURVE_NODE + g as i64)?;
            a.append_string_direct(&fbx_name(if is_t { "T" } else { "R" }, "AnimCurveNode"))?;
            a.append_string_direct("")?;
        }
        open(&mut w, "Properties70")?;
        for (k, axis) in ["d|X", "d|Y", "d|Z"].iter().zip(0..3) {
            p(&mut w, k, "Number", "", "A", Pv::D(values[0][axis] as f64))?;
        }
        w.close_node()?;
        w.close_node()?;
        for axis in 0..3 {
            {
                let mut a = w.new_node("AnimationCurve")?;
                a.append_i64(ID_CURVE + (g * 3 + axis) as i64)?;
                a.append_string_direct(&fbx_name("", "AnimCurve"))?;
                a.append_string_direct("")?;
            }
            leaf(&mut w, "Default", |a| a.append_f64(values[0][axis] as f64))?;
            leaf(&mut w, "KeyVer", |a| a.append_i32(4008))?;
            leaf(&mut w, "KeyTime", |a| {
                a.append_arr_i64_from_iter(zlib, times.iter().copied())
            })?;
            leaf(&mut w, "KeyValueFloat", |a| {
                a.append_arr_f32_from_iter(zlib, values.iter().map(|v| v[axis]))
            })?;
            // One attribute set for every key: linear interpolation (eInterpolationLinear = 0x4); its data:
            // right slope, next left slope, weights (two 1/3 in 16 bits each), velocity.
            leaf(&mut w, "KeyAttrFlags", |a| {
                a.append_arr_i32_from_iter(None, [4])
            })?;
            leaf(&mut w, "KeyAttrDataFloat", |a| {
                a.append_arr_f32_from_iter(None, [0.0, 0.0, f32::from_bits(0x0D05_0D05), 0.0])
            })?;
            leaf(&mut w, "KeyAttrRefCount", |a| {
                a.append_arr_i32_from_iter(None, [times.len() as i32])
            })?;
            w.close_node()?;
        }
    }
    w.close_node()?;

    open(&mut w, "Connections")?;
    let c = |w: &mut W, kind: &str, child: i64, parent: i64, prop: Option<&str>| -> R {
        leaf(w, "C", |a| {
            a.append_string_direct(kind)?;
            a.append_i64(child)?;
            a.append_i64(parent)?;
            prop.map_or(Ok(()), |p| a.append_string_direct(p))
        })
    };
    for (j, joint) in bvh.joints.iter().enumerate() {
        let parent = joint.parent.map_or(0, |p| ID_MODEL + p as i64);
        c(&mut w, "OO", ID_MODEL + j as i64, parent, None)?;
        c(&mut w, "OO", ID_ATTR + j as i64, ID_MODEL + j as i64, None)?;
    }
    for (k, mesh) in opts.meshes.iter().enumerate() {
        let k = k as i64;
        c(&mut w, "OO", ID_MESH_MODEL + k, 0, None)?;
        c(&mut w, "OO", ID_GEOMETRY + k, ID_MESH_MODEL + k, None)?;
        c(&mut w, "OO", ID_SKIN + k, ID_GEOMETRY + k, None)?;
        for (i, cl) in mesh.clusters.iter().enumerate() {
            let id = cluster_id(k as usize, i);
            c(&mut w, "OO", id, ID_SKIN + k, None)?;
            c(&mut w, "OO", ID_MODEL + cl.joint as i64, id, None)?;
        }
    }
    c(&mut w, "OO", ID_LAYER, ID_STACK, None)?;
    for (g, &(j, is_t)) in groups.iter().enumerate() {
        let node = ID_CURVE_NODE + g as i64;
        c(&mut w, "OO", node, ID_LAYER, None)?;
        let prop = if is_t {
            "Lcl Translation"
        } else {
            "Lcl Rotation"
        };
        c(&mut w, "OP", node, ID_MODEL + j as i64, Some(prop))?;
        for (axis, d) in ["d|X", "d|Y", "d|Z"].iter().enumerate() {
            c(
                &mut w,
                "OP",
                ID_CURVE + (g * 3 + axis) as i64,
                node,
                Some(d),
            )?;
        }
    }
    w.close_node()?;

    open(&mut w, "Takes")?;
    leaf(&mut w, "Current", |a| a.append_string_direct(take))?;
    {
        let mut a = w.new_node("Take")?;
        a.append_string_direct(take)?;
    }
    leaf(&mut w, "FileName", |a| {
        a.append_string_direct(&format!("{take}.tak"))
    })?;
    for k in ["LocalTime", "ReferenceTime"] {
        leaf(&mut w, k, |a| {
            a.append_i64(0)?;
            a.append_i64(stop)
        })?;
    }
    w.close_node()?;
    w.close_node()?;

    let cursor = w.finalize(&FbxFooter::default())?;
    Ok(cursor.into_inner())
}

fn cluster_id(mesh: usize, cluster: usize) -> i64 {
    ID_CLUSTER + (mesh * 10_000 + cluster) as i64
}

fn matrix(m: &glam::DMat4) -> [f64; 16] {
    m.to_cols_array()
}

/// A mesh's Model, Geometry, Skin deformer and Clusters.
fn write_mesh(w: &mut W, k: usize, mesh: &FbxMesh) -> R {
    let zlib = Some(ArrayAttributeEncoding::Zlib);
    let kid = k as i64;
    {
        let mut a = w.new_node("Geometry")?;
        a.append_i64(ID_GEOMETRY + kid)?;
        a.append_string_direct(&fbx_name(&mesh.name, "Geometry"))?;
        a.append_string_direct("Mesh")?;
    }
    leaf(w, "GeometryVersion", |a| a.append_i32(124))?;
    leaf(w, "Vertices", |a| {
        a.append_arr_f64_from_iter(
            zlib,
            mesh.positions.iter().flat_map(|p| p.as_dvec3().to_array()),
        )
    })?;
    // The last index of each polygon is stored as its bitwise complement.
    leaf(w, "PolygonVertexIndex", |a| {
        a.append_arr_i32_from_iter(
            zlib,
            mesh.triangles
                .iter()
                .flat_map(|t| [t[0] as i32, t[1] as i32, !(t[2] as i32)]),
        )
    })?;
    w.close_node()?;
    {
        let mut a = w.new_node("Model")?;
        a.append_i64(ID_MESH_MODEL + kid)?;
        a.append_string_direct(&fbx_name(&mesh.name, "Model"))?;
        a.append_string_direct("Mesh")?;
    }
    leaf(w, "Version", |a| a.append_i32(232))?;
    open(w, "Properties70")?;
    p(w, "DefaultAttributeIndex", "int", "Integer", "", Pv::I(0))?;
    w.close_node()?;
    leaf(w, "Shading", |a| a.append_bool(true))?;
    leaf(w, "Culling", |a| a.append_string_direct("CullingOff"))?;
    w.close_node()?;
    {
        let mut a = w.new_node("Deformer")?;
        a.append_i64(ID_SKIN + kid)?;
        a.append_string_direct(&fbx_name(&mesh.name, "Deformer"))?;
        a.append_string_direct("Skin")?;
    }
    leaf(w, "Version", |a| a.append_i32(101))?;
    leaf(w, "Link_DeformAcuracy", |a| a.append_f64(50.0))?;
    w.close_node()?;
    for (i, cl) in mesh.clusters.iter().enumerate() {
        {
            let mut a = w.new_node("Deformer")?;
            a.append_i64(cluster_id(k, i))?;
            a.append_string_direct(&fbx_name("", "SubDeformer"))?;
            a.append_string_direct("Cluster")?;
        }
        leaf(w, "Version", |a| a.append_i32(100))?;
        leaf(w, "Indexes", |a| {
            a.append_arr_i32_from_iter(zlib, cl.vertices.iter().copied())
        })?;
        leaf(w, "Weights", |a| {
            a.append_arr_f64_from_iter(zlib, cl.weights.iter().copied())
        })?;
        // Transform: the mesh's bind-pose world (the identity: vertices are in the world) in the joint's frame.
        let t = cl.link.inverse();
        leaf(w, "Transform", |a| {
            a.append_arr_f64_from_iter(None, matrix(&t))
        })?;
        leaf(w, "TransformLink", |a| {
            a.append_arr_f64_from_iter(None, matrix(&cl.link))
        })?;
        w.close_node()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::bvh::BvhJoint;

    #[test]
    fn rotation_orders_name_the_axis_applied_first() {
        use Channel::*;
        // BVH "Zrotation Xrotation Yrotation" is Rz·Rx·Ry: Y applied first, then X, then Z = eEulerYXZ (3).
        let cases = [
            ([Zrotation, Xrotation, Yrotation], Some(3)),
            ([Zrotation, Yrotation, Xrotation], Some(0)),
            ([Xrotation, Yrotation, Zrotation], Some(5)),
            ([Yrotation, Xrotation, Zrotation], Some(4)),
            ([Xrotation, Zrotation, Yrotation], Some(2)),
            ([Yrotation, Zrotation, Xrotation], Some(1)),
            ([Xrotation, Xrotation, Yrotation], None),
        ];
        for (order, want) in cases {
            assert_eq!(rotation_order(order), want, "{order:?}");
        }
    }

    #[test]
    fn encodes_a_readable_node_tree() {
        use Channel::*;
        let bvh = Bvh {
            joints: vec![
                BvhJoint {
                    name: "Hips".into(),
                    parent: None,
                    offset: glam::Vec3::ZERO,
                    channels: vec![
                        Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation,
                    ],
                    end_site: None,
                    channel_offset: 0,
                },
                BvhJoint {
                    name: "Spine".into(),
                    parent: Some(0),
                    offset: glam::Vec3::new(0.0, 0.1, 0.0),
                    channels: vec![Zrotation, Xrotation, Yrotation],
                    end_site: Some(glam::Vec3::Y),
                    channel_offset: 6,
                },
            ],
            frame_time: 1.0 / 60.0,
            frames: vec![
                0.0, 1.0, 0.0, 10.0, 20.0, 30.0, 1.0, 2.0, 3.0, 0.1, 1.0, 0.0, 11.0, 21.0, 31.0,
                4.0, 5.0, 6.0,
            ],
            num_channels: 9,
        };
        let bytes = encode(&bvh, &FbxOptions::metres(), "t").unwrap();
        assert!(bytes.starts_with(b"Kaydara FBX Binary  \x00\x1a\x00"));
        assert_eq!(u32::from_le_bytes(bytes[23..27].try_into().unwrap()), 7400);
        // Read back with fbxcel's own pull parser: the top-level nodes and the curves' key counts.
        use fbxcel::pull_parser::v7400::Event;
        let mut parser = match fbxcel::pull_parser::any::AnyParser::from_seekable_reader(
            Cursor::new(bytes.as_slice()),
        ) {
            Ok(fbxcel::pull_parser::any::AnyParser::V7400(p)) => p,
            Ok(_) | Err(_) => panic!("not a 7.4 FBX"),
        };
        let mut top = Vec::new();
        let mut depth = 0;
        let mut curves = 0;
        loop {
            match parser.next_event().unwrap() {
                Event::StartNode(node) => {
                    if depth == 0 {
                        top.push(node.name().to_owned());
                    }
                    if node.name() == "AnimationCurve" {
                        curves += 1;
                    }
                    depth += 1;
                }
                Event::EndNode => depth -= 1,
                Event::EndFbx(f) => {
                    f.unwrap();
                    break;
                }
            }
        }
        assert_eq!(
            top,
            [
                "FBXHeaderExtension",
                "Creator",
                "GlobalSettings",
                "Documents",
                "References",
                "Definitions",
                "Objects",
                "Connections",
                "Takes"
            ]
        );
        // Hips: rotation + translation; Spine: rotation; 3 curves each.
        assert_eq!(curves, 9);
    }
}
