//! A glTF character's skinned meshes in the FBX scene: their vertices at the bind pose in the character's world
//! frame, skin weights by joint name onto the exported skeleton, and each mesh's Model, Geometry, Skin deformer and
//! Clusters.

use super::*;

/// The skinned meshes of a glTF character (every node with a mesh and one of the character's skins), their
/// vertices at the bind pose in the character's world frame; weights by joint name onto `bvh`'s joints.
pub(super) fn gltf_meshes(
    c: &crate::formats::character::Character,
    bvh: &Bvh,
) -> anyhow::Result<(Vec<FbxMesh>, Vec<String>)> {
    use glam::{DMat4, Mat4};
    let crate::formats::character::CharacterSource::Gltf {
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

pub(super) fn cluster_id(mesh: usize, cluster: usize) -> i64 {
    ID_CLUSTER + (mesh * 10_000 + cluster) as i64
}

fn matrix(m: &glam::DMat4) -> [f64; 16] {
    m.to_cols_array()
}

/// A mesh's Model, Geometry, Skin deformer and Clusters.
pub(super) fn write_mesh(w: &mut W, k: usize, mesh: &FbxMesh) -> R {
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
