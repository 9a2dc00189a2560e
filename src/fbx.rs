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
//! (46 186 158 000 ticks per second).

use crate::bvh::{Bvh, Channel};
use anyhow::Context;
use fbxcel::low::v7400::ArrayAttributeEncoding;
use fbxcel::low::FbxVersion;
use fbxcel::writer::v7400::binary::{FbxFooter, Writer};
use std::io::Cursor;
use std::path::Path;

/// FBX time units per second.
pub const TICKS_PER_SECOND: i64 = 46_186_158_000;

/// What the file declares about its numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct FbxOptions {
    /// Centimetres per file unit (`UnitScaleFactor`): 100 for metres.
    pub unit_scale_factor: f64,
}

impl FbxOptions {
    /// Values in metres (the performer's takes, glTF characters).
    pub fn metres() -> Self {
        FbxOptions {
            unit_scale_factor: 100.0,
        }
    }

    /// A character's units: metres for glTF (the format's unit); for a BVH character (BVH declares none),
    /// centimetres when its rest pose is taller than 10 units, else metres.
    pub fn character(c: &crate::character::Character) -> Self {
        if matches!(c.source, crate::character::CharacterSource::Bvh { .. }) {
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
                };
            }
        }
        FbxOptions::metres()
    }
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
            crate::bvh::quat_to_euler(bvh.local_rotation(f, j), order, prev)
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
    let mut a = w.new_node("P")?;
    a.append_string_direct(name)?;
    a.append_string_direct(ty)?;
    a.append_string_direct(label)?;
    a.append_string_direct(flags)?;
    match v {
        Pv::I(x) => a.append_i32(x)?,
        Pv::L(x) => a.append_i64(x)?,
        Pv::D(x) => a.append_f64(x)?,
        Pv::D3(x) => {
            for c in x {
                a.append_f64(c)?;
            }
        }
        Pv::S(s) => a.append_string_direct(s)?,
    }
    drop(a);
    w.close_node()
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
    let defs: [(&str, usize); 7] = [
        ("GlobalSettings", 1),
        ("Model", nj),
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
        let mut a = w.new_node("C")?;
        a.append_string_direct(kind)?;
        a.append_i64(child)?;
        a.append_i64(parent)?;
        if let Some(p) = prop {
            a.append_string_direct(p)?;
        }
        drop(a);
        w.close_node()
    };
    for (j, joint) in bvh.joints.iter().enumerate() {
        let parent = joint.parent.map_or(0, |p| ID_MODEL + p as i64);
        c(&mut w, "OO", ID_MODEL + j as i64, parent, None)?;
        c(&mut w, "OO", ID_ATTR + j as i64, ID_MODEL + j as i64, None)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::BvhJoint;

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
