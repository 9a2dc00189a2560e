//! Target characters: the skeleton a retargeted motion plays on, loaded from glTF/GLB (skins) or BVH.
//!
//! A [`Character`] holds its joints in topological (depth-first) order with their names, parents, rest local
//! transforms (what the file's nodes say), bind-pose transforms (what the skin was bound in: the inverse bind
//! matrices, which may be an A-pose, a T-pose or anything else), and the scene transform above the skeleton
//! (Z-up matrix roots, armature nodes, ...). For glTF it keeps the source document and buffers, so an exporter
//! can add an animation to the character's own nodes.
//!
//! Frames: the character's world is the file's scene frame (glTF: right-handed, Y up, metres, facing +Z by
//! convention; BVH: Y up, the file's units). Nothing here converts units: retargeting scales by ratios.

use crate::formats::bvh::Bvh;
use anyhow::{bail, Context};
use glam::{Mat4, Quat, Vec3};
use mocap_solve::skeleton::Skeleton;
use std::path::{Path, PathBuf};

/// A local transform: translation, rotation, scale (applied scale first, then rotation, then translation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    pub translation: Vec3,
    pub rotation: Quat,
    pub scale: Vec3,
}

impl Default for Trs {
    fn default() -> Self {
        Trs {
            translation: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        }
    }
}

impl Trs {
    pub fn matrix(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }

    pub fn from_matrix(m: &Mat4) -> Self {
        let (scale, rotation, translation) = m.to_scale_rotation_translation();
        Trs {
            translation,
            rotation: rotation.normalize(),
            scale,
        }
    }
}

/// One joint of a character.
#[derive(Debug, Clone, PartialEq)]
pub struct CharacterJoint {
    /// Unique within the character (unnamed glTF nodes become `node<N>`).
    pub name: String,
    /// Parent joint (index into [`Character::joints`]); `None` for the root.
    pub parent: Option<usize>,
    /// The glTF node this joint is (`None` for BVH and skeleton characters).
    pub node: Option<usize>,
    /// In some skin's joint list (false: a node between joints, or the common root the skin hangs from).
    pub skinned: bool,
    /// Rest local transform: the node's TRS (BVH: OFFSET, no rotation). The root's is relative to
    /// [`Character::root_transform`].
    pub rest: Trs,
    /// Bind-pose local transform (from the inverse bind matrices), relative to the parent's bind pose.
    pub bind_local: Trs,
    /// Bind-pose world transform in the character's world (scene) frame.
    pub bind_world: Mat4,
    /// Where a leaf bone ends, in its own frame (BVH End Site, skeleton tail), when the file says.
    pub tail: Option<Vec3>,
}

impl CharacterJoint {
    /// Bind-pose world position.
    pub fn bind_position(&self) -> Vec3 {
        self.bind_world.w_axis.truncate()
    }

    /// Bind-pose world rotation (scale removed).
    pub fn bind_rotation(&self) -> Quat {
        Trs::from_matrix(&self.bind_world).rotation
    }
}

/// Where a character came from, with what an exporter needs to write it back.
#[derive(Debug, Clone)]
pub enum CharacterSource {
    /// A glTF or GLB file: its JSON document as read and every buffer's bytes (GLB BIN, data URIs and
    /// external files resolved).
    Gltf {
        path: PathBuf,
        document: serde_json::Value,
        buffers: Vec<Vec<u8>>,
        /// The skins whose joints make up the character.
        skins: Vec<usize>,
    },
    /// A BVH file's hierarchy (its motion is not used).
    Bvh { path: PathBuf },
    /// Built from a [`Skeleton`] (the performer's own, for instance).
    Skeleton,
}

/// A target character.
#[derive(Debug, Clone)]
pub struct Character {
    pub name: String,
    /// Parents before children, depth-first (as BVH needs).
    pub joints: Vec<CharacterJoint>,
    /// World transform of the root joint's parent: the scene nodes above the skeleton (identity if none).
    pub root_transform: Mat4,
    pub source: CharacterSource,
}

impl Character {
    /// Loads a character from a `.gltf`, `.glb` or `.bvh` file (by extension; GLB also by its magic).
    pub fn load(path: &Path) -> anyhow::Result<Character> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        if ext == "bvh" {
            let bvh = Bvh::from_path(path)?;
            let mut c = Character::from_bvh(&bvh);
            c.name = file_stem(path);
            c.source = CharacterSource::Bvh {
                path: path.to_path_buf(),
            };
            return Ok(c);
        }
        let bytes =
            crate::formats::files::read_bounded(path, crate::formats::files::MAX_CHARACTER_BYTES)?;
        Character::from_gltf_bytes(&bytes, path)
            .with_context(|| format!("{}: cannot load the character", path.display()))
    }

    /// A character from a BVH hierarchy: rest = bind = the OFFSETs with zero rotations.
    pub fn from_bvh(bvh: &Bvh) -> Character {
        let mut joints: Vec<CharacterJoint> = Vec::with_capacity(bvh.joints.len());
        for j in &bvh.joints {
            let rest = Trs {
                translation: j.offset,
                ..Trs::default()
            };
            let parent_world = j.parent.map(|p| joints[p].bind_world).unwrap_or_default();
            joints.push(CharacterJoint {
                name: j.name.clone(),
                parent: j.parent,
                node: None,
                skinned: true,
                rest,
                bind_local: rest,
                bind_world: parent_world * rest.matrix(),
                tail: j.end_site,
            });
        }
        Character {
            name: "bvh".into(),
            joints,
            root_transform: Mat4::IDENTITY,
            source: CharacterSource::Skeleton,
        }
    }

    /// A character from a skeleton (rest = bind = its offsets and rest rotations), e.g. the performer's.
    pub fn from_skeleton(s: &Skeleton) -> Character {
        let mut joints: Vec<CharacterJoint> = Vec::with_capacity(s.len());
        for j in s.joints() {
            let rest = Trs {
                translation: j.offset,
                rotation: j.rest_rotation,
                scale: Vec3::ONE,
            };
            let parent_world = j.parent.map(|p| joints[p].bind_world).unwrap_or_default();
            joints.push(CharacterJoint {
                name: j.name.clone(),
                parent: j.parent,
                node: None,
                skinned: true,
                rest,
                bind_local: rest,
                bind_world: parent_world * rest.matrix(),
                tail: Some(j.tail),
            });
        }
        Character {
            name: "skeleton".into(),
            joints,
            root_transform: Mat4::IDENTITY,
            source: CharacterSource::Skeleton,
        }
    }

    /// A character from glTF or GLB bytes; `path` locates external buffers and names the character.
    pub fn from_gltf_bytes(bytes: &[u8], path: &Path) -> anyhow::Result<Character> {
        let (document, bin) = split_glb(bytes)?;
        check_mesh_accessors(&document)?;
        let gltf = gltf::Gltf::from_slice(bytes).context("not valid glTF 2.0")?;
        let doc = &gltf.document;
        let mut buffers: Vec<Vec<u8>> = Vec::new();
        for b in doc.buffers() {
            let data = match b.source() {
                gltf::buffer::Source::Bin => bin.clone().with_context(|| {
                    format!("buffer {} refers to a missing BIN chunk", b.index())
                })?,
                gltf::buffer::Source::Uri(uri) => load_uri(uri, path)
                    .with_context(|| format!("buffer {} ({})", b.index(), short(uri)))?,
            };
            if data.len() < b.length() {
                bail!(
                    "buffer {} has {} bytes, the document says {}",
                    b.index(),
                    data.len(),
                    b.length()
                );
            }
            buffers.push(data);
        }
        let skins: Vec<gltf::Skin> = doc.skins().collect();
        let n_nodes = doc.nodes().len();
        let node_parent = node_tree(doc)?;
        let ancestors = |mut i: usize| {
            let mut v = vec![i];
            while let Some(p) = node_parent[i] {
                v.push(p);
                i = p;
            }
            v
        };
        // Joints of every skin, and each joint's inverse bind matrix (the first skin that lists it wins).
        let mut ibm: Vec<Option<Mat4>> = vec![None; n_nodes];
        let mut is_joint = vec![false; n_nodes];
        for skin in &skins {
            if let Some(a) = skin.inverse_bind_matrices() {
                check_matrices(&a, &buffers).with_context(|| {
                    format!(
                        "skin {}: inverse bind matrices (accessor {})",
                        skin.index(),
                        a.index()
                    )
                })?;
            }
            let reader = skin.reader(|b| buffers.get(b.index()).map(|v| v.as_slice()));
            let mats: Option<Vec<Mat4>> = reader
                .read_inverse_bind_matrices()
                .map(|it| it.map(|m| Mat4::from_cols_array_2d(&m)).collect());
            for (k, j) in skin.joints().enumerate() {
                is_joint[j.index()] = true;
                if ibm[j.index()].is_none() {
                    ibm[j.index()] = mats.as_ref().and_then(|m| m.get(k).copied());
                }
            }
        }
        if skins.is_empty() {
            // A bare node hierarchy (an animation-only export, ours included): the nodes below the scene's
            // single root node, meshes and cameras excepted.
            let scene = doc
                .default_scene()
                .or_else(|| doc.scenes().next())
                .context("the file has no skin and no scene")?;
            let roots: Vec<gltf::Node> = scene.nodes().collect();
            let [root] = roots.as_slice() else {
                bail!(
                    "the file has no skin and its scene has {} root nodes",
                    roots.len()
                );
            };
            let mut stack = vec![root.clone()];
            while let Some(n) = stack.pop() {
                if n.mesh().is_none() && n.camera().is_none() {
                    is_joint[n.index()] = true;
                }
                stack.extend(n.children());
            }
        }
        // The closest common root of all joints; every node on a path from it to a joint is a joint too.
        let joint_nodes: Vec<usize> = (0..n_nodes).filter(|&i| is_joint[i]).collect();
        if joint_nodes.is_empty() {
            bail!("the file has no joints (no skeleton to retarget onto)");
        }
        if joint_nodes.len() > MAX_JOINTS {
            bail!(
                "the file has {} joints, more than {MAX_JOINTS}",
                joint_nodes.len()
            );
        }
        // How many joints each node is an ancestor of (or is): the common root is the lowest
        // ancestor of the first joint that all of them have.
        let mut below = vec![0usize; n_nodes];
        for &j in &joint_nodes {
            for a in ancestors(j) {
                below[a] += 1;
            }
        }
        let root = ancestors(joint_nodes[0])
            .into_iter()
            .find(|&a| below[a] == joint_nodes.len())
            .context("the skin's joints share no common root node")?;
        let mut included = vec![false; n_nodes];
        for &j in &joint_nodes {
            for a in ancestors(j) {
                included[a] = true;
                if a == root {
                    break;
                }
            }
        }
        let local_of = |i: usize| {
            let (t, r, s) = doc.nodes().nth(i).expect("node").transform().decomposed();
            Trs {
                translation: Vec3::from(t),
                rotation: Quat::from_array(r).normalize(),
                scale: Vec3::from(s),
            }
        };
        let mut root_transform = Mat4::IDENTITY;
        for a in ancestors(root).into_iter().skip(1).rev() {
            root_transform *= local_of(a).matrix();
        }
        if !root_transform.is_finite() {
            bail!("the nodes above the skeleton have a transform that is not finite");
        }
        // Depth-first order from the root.
        let mut order: Vec<(usize, Option<usize>)> = Vec::new();
        let mut stack = vec![(root, None)];
        while let Some((n, parent)) = stack.pop() {
            let me = order.len();
            order.push((n, parent));
            let node = doc.nodes().nth(n).expect("node");
            let kids: Vec<usize> = node
                .children()
                .map(|c| c.index())
                .filter(|&c| included[c])
                .collect();
            for c in kids.into_iter().rev() {
                stack.push((c, Some(me)));
            }
        }
        let mut joints: Vec<CharacterJoint> = Vec::with_capacity(order.len());
        let mut names = std::collections::HashSet::new();
        for &(n, parent) in &order {
            let node = doc.nodes().nth(n).expect("node");
            let mut name = node
                .name()
                .filter(|s| !s.trim().is_empty())
                .map(str::to_string)
                .unwrap_or_else(|| format!("node{n}"));
            if !names.insert(name.clone()) {
                name = format!("{name}_{n}");
                names.insert(name.clone());
            }
            let rest = local_of(n);
            let parent_world = parent
                .map(|p| joints[p].bind_world)
                .unwrap_or(root_transform);
            // Bind pose: relative to the nearest skinned ancestor through the inverse bind matrices (their
            // common space cancels out); the root of the skinned tree and unskinned nodes keep their rest TRS.
            let mut anc = parent;
            while let Some(a) = anc {
                if joints[a].skinned && ibm[joints[a].node.expect("gltf joint")].is_some() {
                    break;
                }
                anc = joints[a].parent;
            }
            let bind_world = match (ibm[n], anc) {
                (Some(m), Some(a)) if is_joint[n] => {
                    let ma = ibm[joints[a].node.expect("gltf joint")].expect("checked");
                    joints[a].bind_world * ma * m.inverse()
                }
                _ => parent_world * rest.matrix(),
            };
            if !(rest.matrix().is_finite() && bind_world.is_finite()) {
                bail!("node {n} ({name}): its transform or inverse bind matrix is not finite");
            }
            let bind_local = Trs::from_matrix(&(parent_world.inverse() * bind_world));
            joints.push(CharacterJoint {
                name,
                parent,
                node: Some(n),
                skinned: is_joint[n],
                rest,
                bind_local,
                bind_world,
                tail: None,
            });
        }
        Ok(Character {
            name: file_stem(path),
            joints,
            root_transform,
            source: CharacterSource::Gltf {
                path: path.to_path_buf(),
                document,
                buffers,
                skins: skins.iter().map(|s| s.index()).collect(),
            },
        })
    }

    pub fn len(&self) -> usize {
        self.joints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    pub fn children(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(move |(_, j)| j.parent == Some(i))
            .map(|(k, _)| k)
    }

    /// Forward kinematics with the rest translations and scales and the given local rotations; `translation`
    /// overrides one joint's local translation (the retargeted hips). World matrices, character world frame.
    pub fn forward(
        &self,
        local_rotation: &[Quat],
        translation: Option<(usize, Vec3)>,
        out: &mut Vec<Mat4>,
    ) {
        out.clear();
        for (i, j) in self.joints.iter().enumerate() {
            let mut t = j.rest;
            t.rotation = local_rotation[i];
            if let Some((k, v)) = translation {
                if k == i {
                    t.translation = v;
                }
            }
            let parent = j.parent.map(|p| out[p]).unwrap_or(self.root_transform);
            out.push(parent * t.matrix());
        }
    }

    /// The bind pose's local rotations.
    pub fn bind_rotations(&self) -> Vec<Quat> {
        self.joints.iter().map(|j| j.bind_local.rotation).collect()
    }
}

fn file_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "character".into())
}

fn short(uri: &str) -> String {
    uri.chars().take(40).collect()
}

/// The JSON document and the BIN chunk of a GLB, or the JSON of a `.gltf`.
fn split_glb(bytes: &[u8]) -> anyhow::Result<(serde_json::Value, Option<Vec<u8>>)> {
    if bytes.len() >= 12 && &bytes[0..4] == b"glTF" {
        let u32_at = |o: usize| -> anyhow::Result<u32> {
            let b = bytes.get(o..o + 4).context("truncated GLB")?;
            Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        let total = (u32_at(8)? as usize).min(bytes.len());
        let mut off = 12;
        let mut json = None;
        let mut bin = None;
        while off + 8 <= total {
            let len = u32_at(off)? as usize;
            let kind = u32_at(off + 4)?;
            let data = bytes
                .get(off + 8..off + 8 + len)
                .context("GLB chunk runs past the end of the file")?;
            match kind {
                0x4E4F_534A => json = Some(data),
                0x004E_4942 => bin = Some(data.to_vec()),
                _ => {}
            }
            off += 8 + len;
        }
        let json = json.context("GLB without a JSON chunk")?;
        let v = serde_json::from_slice(json).context("GLB JSON chunk")?;
        Ok((v, bin))
    } else {
        Ok((serde_json::from_slice(bytes).context("not JSON")?, None))
    }
}

/// A buffer's bytes from a `data:` URI or a file next to the document.
fn load_uri(uri: &str, doc_path: &Path) -> anyhow::Result<Vec<u8>> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, data) = rest
            .split_once(";base64,")
            .context("data URI is not base64")?;
        return base64_decode(data);
    }
    let rel = percent_decode(uri);
    let p = doc_path.parent().unwrap_or(Path::new(".")).join(rel);
    crate::formats::files::read_bounded(&p, crate::formats::files::MAX_CHARACTER_BYTES)
}

/// Every mesh primitive's attributes name an accessor that exists. The `gltf` crate's validation
/// (gltf-json 1.4.1, `primitive_validate_hook`) indexes the accessors with the POSITION attribute
/// before checking it and panics on a bad index, so this runs first.
fn check_mesh_accessors(document: &serde_json::Value) -> anyhow::Result<()> {
    let accessors = document
        .get("accessors")
        .and_then(|a| a.as_array())
        .map_or(0, Vec::len) as u64;
    let meshes = document.get("meshes").and_then(|m| m.as_array());
    for (m, mesh) in meshes.into_iter().flatten().enumerate() {
        let primitives = mesh.get("primitives").and_then(|p| p.as_array());
        for (p, primitive) in primitives.into_iter().flatten().enumerate() {
            let attributes = primitive.get("attributes").and_then(|a| a.as_object());
            for (name, index) in attributes.into_iter().flatten() {
                if let Some(i) = index.as_u64().filter(|&i| i >= accessors) {
                    bail!(
                        "meshes[{m}].primitives[{p}].attributes.{}: accessor {i} does not exist ({accessors} accessors)",
                        short(name)
                    );
                }
            }
        }
    }
    Ok(())
}

/// Most nodes between a character's scene root and its deepest joint.
pub const MAX_NODE_DEPTH: usize = 1024;
/// Most joints (skinned or between skinned ones) a character may have.
pub const MAX_JOINTS: usize = 4096;

/// Every node's parent, after checking that the nodes form a forest: no node has two parents, no
/// node is its own ancestor (a cycle would make every walk up the tree endless) and no path is
/// deeper than [`MAX_NODE_DEPTH`].
fn node_tree(doc: &gltf::Document) -> anyhow::Result<Vec<Option<usize>>> {
    let n_nodes = doc.nodes().len();
    let mut parent: Vec<Option<usize>> = vec![None; n_nodes];
    for n in doc.nodes() {
        for c in n.children() {
            if let Some(p) = parent[c.index()] {
                bail!(
                    "node {} is a child of nodes {p} and {} (not a tree)",
                    c.index(),
                    n.index()
                );
            }
            parent[c.index()] = Some(n.index());
        }
    }
    // Depth of every node from the roots down; a node never reached sits on a cycle.
    let mut depth: Vec<Option<usize>> = vec![None; n_nodes];
    let mut stack: Vec<(usize, usize)> = (0..n_nodes)
        .filter(|&i| parent[i].is_none())
        .map(|i| (i, 0))
        .collect();
    while let Some((i, d)) = stack.pop() {
        if d > MAX_NODE_DEPTH {
            bail!("the node tree is more than {MAX_NODE_DEPTH} levels deep");
        }
        depth[i] = Some(d);
        let node = doc.nodes().nth(i).expect("node index");
        stack.extend(node.children().map(|c| (c.index(), d + 1)));
    }
    if let Some(i) = depth.iter().position(Option::is_none) {
        bail!("node {i} is its own ancestor (the node hierarchy has a cycle)");
    }
    Ok(parent)
}

/// An inverse bind matrix accessor that the reader can iterate: float MAT4, dense, and every
/// matrix inside its buffer view and buffer (checked before anything is read or allocated).
fn check_matrices(a: &gltf::Accessor<'_>, buffers: &[Vec<u8>]) -> anyhow::Result<()> {
    use gltf::accessor::{DataType, Dimensions};
    const MAT4: usize = 64;
    if a.dimensions() != Dimensions::Mat4 || a.data_type() != DataType::F32 {
        bail!(
            "{:?} {:?}, expected MAT4 of FLOAT",
            a.dimensions(),
            a.data_type()
        );
    }
    if a.sparse().is_some() {
        bail!("sparse accessors are not supported");
    }
    let Some(view) = a.view() else {
        bail!("no buffer view");
    };
    let count = a.count();
    if count == 0 {
        bail!("count is 0");
    }
    let stride = view.stride().unwrap_or(MAT4);
    if stride < MAT4 {
        bail!("byte stride {stride} is less than a matrix ({MAT4} bytes)");
    }
    let end = (count - 1)
        .checked_mul(stride)
        .and_then(|v| v.checked_add(MAT4))
        .and_then(|v| v.checked_add(a.offset()));
    match end {
        Some(end) if end <= view.length() => {}
        _ => bail!(
            "{count} matrices (stride {stride}, offset {}) do not fit in buffer view {} of {} bytes",
            a.offset(),
            view.index(),
            view.length()
        ),
    }
    let buffer = buffers.get(view.buffer().index()).map_or(0, Vec::len);
    match view.offset().checked_add(view.length()) {
        Some(end) if end <= buffer => Ok(()),
        _ => bail!(
            "buffer view {} (offset {}, {} bytes) runs past its buffer of {buffer} bytes",
            view.index(),
            view.offset(),
            view.length()
        ),
    }
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() + 1 {
            if let Some(v) = s
                .get(i + 1..i + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
            {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 (padding optional, whitespace ignored).
pub(crate) fn base64_decode(s: &str) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let mut acc = 0u32;
    let mut bits = 0;
    for c in s.bytes() {
        if c == b'=' || c.is_ascii_whitespace() {
            continue;
        }
        let v = B64
            .iter()
            .position(|&x| x == c)
            .with_context(|| format!("bad base64 character {:?}", c as char))?
            as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

/// Standard base64 with padding.
pub(crate) fn base64_encode(data: &[u8]) -> String {
    let mut s = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(B64[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// One frame of the character.
#[derive(Debug, Clone, PartialEq)]
pub struct CharacterPose {
    /// Local rotation of every character joint (the node's `rotation`, relative to its parent).
    pub local: Vec<Quat>,
    /// The joint that carries the root motion (the character's hips).
    pub translated_joint: usize,
    /// That joint's local translation (the node's `translation`), character units, parent frame.
    pub translation: Vec3,
}

#[cfg(test)]
mod tests;
