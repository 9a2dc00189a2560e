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
//!
//! Written frame by frame ([`FbxStream`], the frame count known up front): the curves' values wait
//! channel-major in a temporary file and are read back curve by curve as the scene is written, and a key
//! array of 32 KiB and more is compressed as it is written (see [`array`]), so memory does not grow with the
//! take; a whole [`Bvh`] goes through the same stream.

use crate::formats::bvh::{Bvh, Channel};
use anyhow::Context;
use fbxcel::low::v7400::ArrayAttributeEncoding;
use fbxcel::low::FbxVersion;
use fbxcel::writer::v7400::binary::{FbxFooter, Writer};
use std::io::{Read, Seek, Write};
use std::path::Path;

mod array;
mod character;
mod mesh;
mod stream;
pub use character::{CharacterFbxInfo, CharacterFbxStream};
use mesh::{cluster_id, gltf_meshes, write_mesh};
pub use stream::FbxStream;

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
    pub fn character(c: &crate::formats::character::Character) -> Self {
        if matches!(
            c.source,
            crate::formats::character::CharacterSource::Bvh { .. }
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
    /// [`crate::offline::export::character_bvh`] writes it); weights on joints the BVH left out are dropped (and named).
    pub fn character_with_meshes(
        c: &crate::formats::character::Character,
        bvh: &Bvh,
    ) -> anyhow::Result<(Self, Vec<String>)> {
        let mut o = FbxOptions::character(c);
        let (meshes, unbound) = gltf_meshes(c, bvh)?;
        o.meshes = meshes;
        Ok((o, unbound))
    }
}

/// Writes `bvh` as binary FBX to `out` (take name `name`).
pub fn write(bvh: &Bvh, opts: &FbxOptions, name: &str, out: &Path) -> anyhow::Result<()> {
    let mut s = FbxStream::create(&header_of(bvh), bvh.num_frames(), opts.clone(), name, out)?;
    for f in 0..bvh.num_frames() {
        s.push(bvh.frame(f))?;
    }
    s.finish()
}

/// `bvh` without its frames.
fn header_of(bvh: &Bvh) -> Bvh {
    Bvh {
        joints: bvh.joints.clone(),
        frame_time: bvh.frame_time,
        frames: Vec::new(),
        num_channels: bvh.num_channels,
    }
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

/// A property of a `Properties70` block.
enum Pv<'a> {
    I(i32),
    L(i64),
    D(f64),
    D3([f64; 3]),
    S(&'a str),
}

/// Where the file is written: a file, or memory.
pub(crate) trait Sink: Write + Seek {}
impl<T: Write + Seek> Sink for T {}

/// Where the curves' values wait, channel-major: a temporary file, or memory.
pub(crate) trait Store: Read + Write + Seek {}
impl<T: Read + Write + Seek> Store for T {}

type W = Writer<Box<dyn Sink>>;
type R = Result<(), fbxcel::writer::v7400::binary::Error>;

fn leaf(
    w: &mut W,
    name: &str,
    f: impl FnOnce(&mut fbxcel::writer::v7400::binary::AttributesWriter<'_, Box<dyn Sink>>) -> R,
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
    let out = array::Shared::new(std::io::Cursor::new(Vec::new()));
    let mut s = FbxStream::new(
        &header_of(bvh),
        bvh.num_frames(),
        opts.clone(),
        name,
        Box::new(out.clone()),
        Box::new(std::io::Cursor::new(Vec::new())),
    )?;
    for f in 0..bvh.num_frames() {
        s.push(bvh.frame(f))?;
    }
    s.finish()?;
    Ok(out
        .into_inner()
        .context("the FBX writer kept its output")?
        .into_inner())
}

/// What the scene is written from: the skeleton, and per animated channel group its curves' first values
/// (the curves themselves wait in the store, channel-major, `frames` values each).
pub(super) struct Scene<'a> {
    pub bvh: &'a Bvh,
    pub opts: &'a FbxOptions,
    pub take: &'a str,
    pub frames: usize,
    /// Per joint, its rotation order.
    pub orders: &'a [[Channel; 3]],
    /// Animated channel groups: (joint, is_translation).
    pub groups: &'a [(usize, bool)],
    /// Per group, the first frame's values (x, y, z).
    pub first: &'a [[f32; 3]],
    /// Key arrays under this many bytes go through fbxcel's encoder, larger ones are streamed ([`array`]).
    pub small_array_bytes: usize,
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

fn write_scene(
    sc: &Scene<'_>,
    out: Box<dyn Sink>,
    store: &mut dyn Store,
) -> Result<(), fbxcel::writer::v7400::binary::Error> {
    let (bvh, opts, take, n, groups) = (sc.bvh, sc.opts, sc.take, sc.frames, sc.groups);
    let rate = 1.0 / bvh.frame_time;
    let stop = ktime((n - 1) as f64 * bvh.frame_time);
    let times = || (0..n).map(|f| ktime(f as f64 * bvh.frame_time));
    let mut raw = array::Shared::new(out);
    let mut w: W = Writer::new(Box::new(raw.clone()) as Box<dyn Sink>, FbxVersion::V7_4)?;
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
        let order = rotation_order(sc.orders[j]).unwrap_or(3);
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
    for (g, &(_, is_t)) in groups.iter().enumerate() {
        let first = sc.first[g];
        {
            let mut a = w.new_node("AnimationCurveNode")?;
            a.append_i64(ID_CURVE_NODE + g as i64)?;
            a.append_string_direct(&fbx_name(if is_t { "T" } else { "R" }, "AnimCurveNode"))?;
            a.append_string_direct("")?;
        }
        open(&mut w, "Properties70")?;
        for (k, axis) in ["d|X", "d|Y", "d|Z"].iter().zip(0..3) {
            p(&mut w, k, "Number", "", "A", Pv::D(first[axis] as f64))?;
        }
        w.close_node()?;
        w.close_node()?;
        for (axis, &value) in first.iter().enumerate() {
            {
                let mut a = w.new_node("AnimationCurve")?;
                a.append_i64(ID_CURVE + (g * 3 + axis) as i64)?;
                a.append_string_direct(&fbx_name("", "AnimCurve"))?;
                a.append_string_direct("")?;
            }
            leaf(&mut w, "Default", |a| a.append_f64(value as f64))?;
            leaf(&mut w, "KeyVer", |a| a.append_i32(4008))?;
            if n * 8 < sc.small_array_bytes {
                leaf(&mut w, "KeyTime", |a| {
                    a.append_arr_i64_from_iter(zlib, times())
                })?;
            } else {
                w.new_node("KeyTime")?
                    .append_arr_i64_from_iter(None, std::iter::empty())?;
                array::stream_into_empty_array(&mut raw, n, |z| {
                    times().try_for_each(|t| z.write_all(&t.to_le_bytes()))
                })?;
                w.close_node()?;
            }
            let c = (g * 3 + axis) as u64;
            store.seek(std::io::SeekFrom::Start(c * n as u64 * 4))?;
            let mut values = std::io::BufReader::with_capacity(1 << 16, &mut *store);
            if n * 4 < sc.small_array_bytes {
                leaf(&mut w, "KeyValueFloat", |a| {
                    a.append_arr_f32_from_result_iter(
                        zlib,
                        (0..n).map(|_| {
                            let mut b = [0u8; 4];
                            values.read_exact(&mut b).map(|()| f32::from_le_bytes(b))
                        }),
                    )
                })?;
            } else {
                // The values are the store's bytes as they are (little-endian f32).
                w.new_node("KeyValueFloat")?
                    .append_arr_f32_from_iter(None, std::iter::empty())?;
                array::stream_into_empty_array(&mut raw, n, |z| {
                    std::io::copy(&mut (&mut values).take(n as u64 * 4), z).and_then(|k| {
                        (k == n as u64 * 4).then_some(()).ok_or_else(|| {
                            std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "short curve")
                        })
                    })
                })?;
                w.close_node()?;
            }
            // One attribute set for every key: linear interpolation (eInterpolationLinear = 0x4); its data:
            // right slope, next left slope, weights (two 1/3 in 16 bits each), velocity.
            leaf(&mut w, "KeyAttrFlags", |a| {
                a.append_arr_i32_from_iter(None, [4])
            })?;
            leaf(&mut w, "KeyAttrDataFloat", |a| {
                a.append_arr_f32_from_iter(None, [0.0, 0.0, f32::from_bits(0x0D05_0D05), 0.0])
            })?;
            leaf(&mut w, "KeyAttrRefCount", |a| {
                a.append_arr_i32_from_iter(None, [n as i32])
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

    w.finalize(&FbxFooter::default())?.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests;
