//! Bone mapping: which joint of a skeleton plays each humanoid (HumanBodyBones) bone, overridable by a TOML
//! file, with a report of what mapped, how, and what did not.
//!
//! In order, for a character ([`BoneMap::new`]):
//! 1. **The file's own mapping**: a VRM 0.x (`VRM`) or VRM 1.0 (`VRMC_vrm`) humanoid extension is used
//!    exactly as it is (`vrm.rs`); nothing else is guessed.
//! 2. **Structure and rest pose** (`structure.rs`), whatever the joints are called: the pelvis is the joint
//!    whose subtree splits into two leg chains (or a pelvis joint holding both) and a spine chain that reaches
//!    a chest where two long branches leave on opposite sides (the arms) and one goes on up (neck, head).
//!    Up is from between the legs to the chest; forward is where the toes point, else where the knees bend,
//!    else glTF's +Z; left and right come from that frame, never from names. Legs: the foot is the first
//!    joint two below the leg's top that is near the leg's floor, then knee and hip above it, the toes below.
//!    Arms: the hand is the first joint two below the chest's branch where the chain forks (fingers), else
//!    its end; then elbow, upper arm and (if there is one) shoulder above it. Head: where its chain forks
//!    (eyes, jaw), else its end; the joints between chest and head are the neck. Fingers: five chains at the
//!    hand (or a palm joint), the thumb the one pointing least along the forearm, then index to little from
//!    front to back, metacarpals (a fourth joint near the wrist) skipped. A floor-level root the legs hang
//!    from is not the hips (the spine's first joint is). Names only settle which joint of a chain plays a
//!    bone (`names.rs` reads them as side, part and index tokens across conventions: `UpperArmL`,
//!    `L_UpperArm`, `upperarm_l`, `Arm.L`, `DEF-upper_arm.L`, `mixamorig:LeftArm`, `Bip01 L UpperArm`,
//!    `CC_Base_L_Upperarm`, `J_Bip_L_UpperArm`, Unity's `LeftUpperArm`, `arm_joint_L_2`) and which joints
//!    are helpers, skipped as if absent: twist and roll leaves, IK and pole targets, controls, props,
//!    sockets, secondary (hair, cloth) and adjustment bones, metacarpals, end markers, second segments of a
//!    limb (Rigify's `DEF-upper_arm.L.001`), and for glTF every node outside the skins' joints. A rig without
//!    arms still maps its legs, hips, spine and head. The report says `name` where the joint's name fits the
//!    bone the structure gave it, `structure` where it does not.
//! 3. A tree the structure does not take for a standing humanoid (a quadruped) maps by keywords as
//!    [`map_body`] does for clips (hands, feet, head by name, the limbs upwards from them).
//!
//! Then eyes and jaw by keyword, exact HumanBodyBones names for what is left, and the mapping file over all.
//! **Core bones** ([`CORE`]: hips, spine, neck, head, shoulders, upper and lower arms, hands, upper and lower
//! legs, feet) must map: [`BoneMap::require_core`] is the one-line error the commands give (unless
//! `--partial`). A shoulder or a neck counts as present when the rig has no joint for it (the upper arm or
//! the head hangs straight from the chest, helpers aside: COLLADA2GLTF's figures have no clavicles); a joint
//! that is there and did not map is an error. Spines and necks whose joint count differs from the humanoid's
//! are kept as chains (the retargeter spreads the motion along them). Nothing is guessed silently:
//! [`MappingReport`] lists every mapped bone and how (name, structure, file extension, map file), every
//! character joint that no bone drives, every bone the rig has no joint for and every bone left unfilled.
//!
//! Motion clips are mapped by [`map_body`] (names and structure, shared with [`crate::retarget::motion`]).
//!
//! Mapping file (TOML), all sections optional:
//! ```toml
//! [bones]                         # humanoid bone = character joint; "" unmaps the bone
//! LeftUpperArm = "arm_joint_L_1"
//! LeftToes = ""
//! [pose]
//! rest = "auto"                   # "auto": align bind-pose bones to the T-pose; "bind": the bind pose is the T-pose
//! [pose.rotations]                # the character's T-pose: local rotations [x, y, z, w] replacing the bind pose's
//! "arm_joint_L_1" = [0.0, 0.0, 0.0, 1.0]
//! ```
//! A file that names any spine (Spine, Chest, UpperChest) or neck bone maps that chain one to one, as written.

use crate::formats::character::Character;
use anyhow::{bail, Context};
use glam::{Quat, Vec3};
use mocap_solve::humanoid::{bone_index, idx, BONES};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

mod keywords;
mod names;
mod structure;
mod vrm;
use keywords::{has, spine_chain};
pub use keywords::{map_body, side_of, Side};
pub use names::{read as read_name, tokens as name_tokens, NameInfo, Part};

/// Humanoid bone → skeleton joint.
pub type JointMap = [Option<usize>; 55];

/// How a humanoid bone got its joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MappedBy {
    /// The tree's structure and rest pose (the joint's name says nothing that fits).
    Structure,
    /// A finger, eye or jaw keyword under the hand or head.
    Keyword,
    /// The joint's name (its side and part tokens, or its HumanBodyBones name) fits the bone the structure
    /// gave it.
    Name,
    /// The file's own humanoid mapping (VRM 0.x `VRM`, VRM 1.0 `VRMC_vrm`).
    Extension,
    /// The mapping file.
    File,
}

impl MappedBy {
    fn as_str(self) -> &'static str {
        match self {
            MappedBy::Structure => "structure",
            MappedBy::Keyword => "keyword",
            MappedBy::Name => "name",
            MappedBy::Extension => "file extension",
            MappedBy::File => "map file",
        }
    }
}

/// A run of character joints that plays a run of humanoid bones with another count (spines, necks).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chain {
    /// Humanoid bones, top of the body last (e.g. Spine, Chest, UpperChest).
    pub bones: Vec<usize>,
    /// Character joints, parents first.
    pub joints: Vec<usize>,
}

/// The mapping file's `[pose]` section: how to find the character's T-pose.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseSpec {
    /// The bind pose already is the T-pose (no per-bone alignment).
    pub bind_is_t_pose: bool,
    /// Local rotations replacing the bind pose's for these joints (by character joint index).
    pub rotations: Vec<(usize, Quat)>,
}

/// A bone mapping from the humanoid onto a character.
#[derive(Debug, Clone)]
pub struct BoneMap {
    /// Humanoid bone → character joint.
    pub bones: JointMap,
    pub how: [Option<MappedBy>; 55],
    /// Spine / neck chains whose counts differ from the humanoid's.
    pub chains: Vec<Chain>,
    pub pose: PoseSpec,
    /// The joint whose translation carries the root motion: the hips, or the lowest joint above the hips and
    /// both legs when the legs do not hang from the hips.
    pub root_motion: usize,
    /// Core bones the rig has no joint for (shoulders, neck: the limb hangs straight from the chest).
    pub absent: Vec<usize>,
    /// The character's facing frame (+X its left, +Y up, +Z forward) in its world, from the mapped sides.
    pub facing: Quat,
}

/// The core body bones: a mapping without one of them is an error (unless the rig has no joint there, see
/// [`BoneMap::absent`], or `--partial` asks for it).
pub const CORE: [usize; 18] = [
    idx::HIPS,
    idx::SPINE,
    idx::NECK,
    idx::HEAD,
    idx::L_SHOULDER,
    idx::L_UPPER_ARM,
    idx::L_LOWER_ARM,
    idx::L_HAND,
    idx::R_SHOULDER,
    idx::R_UPPER_ARM,
    idx::R_LOWER_ARM,
    idx::R_HAND,
    idx::L_UPPER_LEG,
    idx::L_LOWER_LEG,
    idx::L_FOOT,
    idx::R_UPPER_LEG,
    idx::R_LOWER_LEG,
    idx::R_FOOT,
];

/// The mapping file (see the module doc).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingFile {
    #[serde(default)]
    pub bones: BTreeMap<String, String>,
    #[serde(default)]
    pub pose: Option<PoseFile>,
}

/// `[pose]` of a mapping file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFile {
    #[serde(default)]
    pub rest: Option<String>,
    #[serde(default)]
    pub rotations: BTreeMap<String, [f32; 4]>,
}

impl MappingFile {
    pub fn load(path: &Path) -> anyhow::Result<MappingFile> {
        let text = crate::formats::files::read_text(path, crate::formats::files::MAX_TOML_BYTES)?;
        Self::parse(&text).with_context(|| format!("{}: not a bone mapping file", path.display()))
    }

    pub fn parse(text: &str) -> anyhow::Result<MappingFile> {
        let f: MappingFile = toml::from_str(text).map_err(|e| {
            // The message alone, at its line and column (toml's own Display quotes the line,
            // which may be megabytes long).
            let at = e.span().map(|s| {
                let before = &text.as_bytes()[..s.start.min(text.len())];
                let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
                let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
                format!("line {line}, column {col}: ")
            });
            anyhow::anyhow!("{}{}", at.unwrap_or_default(), e.message().trim())
        })?;
        for b in f.bones.keys() {
            if bone_index(b).is_none() {
                bail!("[bones]: {b:?} is not a HumanBodyBones name");
            }
        }
        if let Some(p) = &f.pose {
            if let Some(o) = p.rest.as_deref().filter(|r| !matches!(*r, "auto" | "bind")) {
                bail!("[pose] rest = {o:?}: expected \"auto\" or \"bind\"");
            }
            for (j, q) in &p.rotations {
                let l = Quat::from_array(*q).length();
                if !q.iter().all(|v| v.is_finite()) || !l.is_finite() || l <= 0.5 {
                    bail!("[pose.rotations] {j:?}: {q:?} is not a rotation [x, y, z, w]");
                }
            }
        }
        Ok(f)
    }
}

impl BoneMap {
    /// Maps the humanoid onto a character automatically, then applies the mapping file if given: a VRM
    /// humanoid extension exactly as it is, else the structure with names settling the chains, else (a tree
    /// the structure does not recognise) keywords and exact names.
    pub fn new(c: &Character, file: Option<&MappingFile>) -> anyhow::Result<BoneMap> {
        let names: Vec<&str> = c.joints.iter().map(|j| j.name.as_str()).collect();
        let parents: Vec<Option<usize>> = c.joints.iter().map(|j| j.parent).collect();
        let mut bones: JointMap = [None; 55];
        let mut how: [Option<MappedBy>; 55] = [None; 55];
        let mut chains = Vec::new();
        let extension = vrm::human_bones(c)?;
        let world: Vec<Vec3> = c.joints.iter().map(|j| j.bind_position()).collect();
        let deforming: Vec<bool> = c.joints.iter().map(|j| j.skinned).collect();
        let found = match extension {
            Some(_) => None,
            None => structure::map(&names, &parents, &world, &deforming),
        };
        if let Some(ext) = &extension {
            for &(b, j) in ext {
                bones[b] = Some(j);
                how[b] = Some(MappedBy::Extension);
            }
        } else if let Some(f) = &found {
            for b in 0..55 {
                if let Some(j) = f.bones[b] {
                    bones[b] = Some(j);
                    how[b] = Some(if f.by_name[b] {
                        MappedBy::Name
                    } else {
                        MappedBy::Structure
                    });
                }
            }
            if !f.spine.is_empty() && f.spine.len() != 3 {
                chains.push(Chain {
                    bones: vec![idx::SPINE, idx::CHEST, idx::UPPER_CHEST],
                    joints: f.spine.clone(),
                });
            }
            if f.neck.len() > 1 {
                chains.push(Chain {
                    bones: vec![idx::NECK],
                    joints: f.neck.clone(),
                });
            }
        } else {
            // Bind positions in the character's facing frame (+X its left), for side fallbacks.
            let facing = crate::retarget::facing_from_bind(c);
            let positions: Vec<Vec3> = world.iter().map(|p| facing.inverse() * *p).collect();
            if let Ok(m) = map_body(&names, &parents, Some(&positions)) {
                for b in 0..55 {
                    if m[b].is_some() {
                        bones[b] = m[b];
                        how[b] = Some(MappedBy::Name);
                    }
                }
                // Chains with another count than the humanoid's.
                if let (Some(h), Some(branch)) = (m[idx::HIPS], branch_of(&m)) {
                    let spine = spine_chain(&parents, h, branch);
                    if !spine.is_empty() && spine.len() != 3 {
                        chains.push(Chain {
                            bones: vec![idx::SPINE, idx::CHEST, idx::UPPER_CHEST],
                            joints: spine,
                        });
                    }
                    if let Some(head) = m[idx::HEAD] {
                        let mut neck = spine_chain(&parents, branch, head);
                        neck.pop();
                        if neck.len() > 1 {
                            chains.push(Chain {
                                bones: vec![idx::NECK],
                                joints: neck,
                            });
                        }
                    }
                }
            }
        }
        let used = |bones: &JointMap, j: usize| bones.contains(&Some(j));
        // Fingers, eyes, jaw by keyword.
        let descendants = |root: usize| -> Vec<usize> {
            (0..c.len())
                .filter(|&j| {
                    let mut a = c.joints[j].parent;
                    while let Some(p) = a {
                        if p == root {
                            return true;
                        }
                        a = c.joints[p].parent;
                    }
                    false
                })
                .collect()
        };
        let fingers: [(&str, &[&str]); 5] = [
            ("Thumb", &["thumb"]),
            ("Index", &["index", "point"]),
            ("Middle", &["middle"]),
            ("Ring", &["ring"]),
            ("Little", &["pinky", "little", "pinkie"]),
        ];
        let by_extension = extension.is_some();
        for (side, hand, first_finger) in [("Left", idx::L_HAND, 25), ("Right", idx::R_HAND, 40)] {
            let Some(h) = bones[hand].filter(|_| !by_extension) else {
                continue;
            };
            if bones[first_finger..first_finger + 15]
                .iter()
                .any(|b| b.is_some())
            {
                continue;
            }
            let below: Vec<usize> = descendants(h)
                .into_iter()
                .filter(|&j| {
                    let i = names::read(&c.joints[j].name);
                    !(i.metacarpal && i.part != Some(names::Part::Thumb))
                })
                .collect();
            for (finger, words) in fingers {
                let Some(first) = below
                    .iter()
                    .copied()
                    .find(|&j| has(&c.joints[j].name, words) && !used(&bones, j))
                else {
                    continue;
                };
                let mut j = first;
                for seg in ["Proximal", "Intermediate", "Distal"] {
                    let b = bone_index(&format!("{side}{finger}{seg}")).expect("finger bone");
                    bones[b] = Some(j);
                    how[b] = Some(MappedBy::Keyword);
                    match c.children(j).find(|&k| {
                        has(&c.joints[k].name, words) && !has(&c.joints[k].name, &["end", "tip"])
                    }) {
                        Some(k) => j = k,
                        None => break,
                    }
                }
            }
        }
        if let Some(head) = bones[idx::HEAD].filter(|_| !by_extension) {
            let below = descendants(head);
            for (b, words, side) in [
                ("LeftEye", &["eye"][..], Side::Left),
                ("RightEye", &["eye"], Side::Right),
                ("Jaw", &["jaw"], Side::None),
            ] {
                let b = bone_index(b).expect("bone");
                if bones[b].is_some() {
                    continue;
                }
                if let Some(j) = below.iter().copied().find(|&j| {
                    has(&c.joints[j].name, words)
                        && side_of(&c.joints[j].name) == side
                        && !used(&bones, j)
                }) {
                    bones[b] = Some(j);
                    how[b] = Some(MappedBy::Keyword);
                }
            }
        }
        // Exact HumanBodyBones names fill what is left.
        for (b, name) in BONES.iter().enumerate() {
            if bones[b].is_some() || by_extension {
                continue;
            }
            if let Some(j) = (0..c.len())
                .find(|&j| c.joints[j].name.rsplit(':').next() == Some(*name) && !used(&bones, j))
            {
                bones[b] = Some(j);
                how[b] = Some(MappedBy::Name);
            }
        }
        let mut pose = PoseSpec::default();
        if let Some(f) = file {
            for (b, j) in &f.bones {
                let bi = bone_index(b).expect("checked at parse");
                if j.is_empty() {
                    bones[bi] = None;
                    how[bi] = None;
                    continue;
                }
                let ji = c
                    .index_of(j)
                    .with_context(|| format!("[bones] {b} = {j:?}: no such joint in {}", c.name))?;
                // The joint now plays only this bone.
                for k in 0..55 {
                    if bones[k] == Some(ji) {
                        bones[k] = None;
                        how[k] = None;
                    }
                }
                bones[bi] = Some(ji);
                how[bi] = Some(MappedBy::File);
                let spine = [idx::SPINE, idx::CHEST, idx::UPPER_CHEST];
                chains.retain(|ch| {
                    !(ch.bones.contains(&bi)
                        || (spine.contains(&bi) && ch.bones.contains(&idx::SPINE)))
                });
            }
            if let Some(p) = &f.pose {
                pose.bind_is_t_pose = match p.rest.as_deref() {
                    None | Some("auto") => false,
                    Some("bind") => true,
                    Some(o) => bail!("[pose] rest = {o:?}: expected \"auto\" or \"bind\""),
                };
                for (j, q) in &p.rotations {
                    let ji = c
                        .index_of(j)
                        .with_context(|| format!("[pose.rotations] {j:?}: no such joint"))?;
                    let q = Quat::from_array(*q);
                    if !q.is_finite() || !q.length().is_finite() || q.length() <= 0.5 {
                        bail!("[pose.rotations] {j:?}: not a rotation [x, y, z, w]");
                    }
                    pose.rotations.push((ji, q.normalize()));
                }
            }
        }
        let Some(hips) = bones[idx::HIPS] else {
            bail!(
                "{}: no hips joint found (map one in a mapping file: [bones] Hips = \"...\")",
                c.name
            );
        };
        let ancestors = |mut j: usize| {
            let mut v = vec![j];
            while let Some(p) = c.joints[j].parent {
                v.push(p);
                j = p;
            }
            v
        };
        let mut root_motion = hips;
        for leg in [idx::L_UPPER_LEG, idx::R_UPPER_LEG] {
            if let Some(l) = bones[leg] {
                let up = ancestors(l);
                root_motion = *ancestors(root_motion)
                    .iter()
                    .find(|a| up.contains(a))
                    .unwrap_or(&root_motion);
            }
        }
        // Shoulders and a neck the rig has no joint for: the upper arm (the head) hangs straight from the
        // chest, skipping only helpers.
        let kept_parent = |j: usize| {
            let mut a = c.joints[j].parent;
            while let Some(p) = a {
                let i = names::read(&c.joints[p].name);
                if c.joints[p].skinned && !i.helper {
                    return Some(p);
                }
                a = c.joints[p].parent;
            }
            None
        };
        let torso: Vec<usize> = [idx::HIPS, idx::SPINE, idx::CHEST, idx::UPPER_CHEST]
            .iter()
            .filter_map(|&b| bones[b])
            .chain(
                chains
                    .iter()
                    .filter(|ch| ch.bones.contains(&idx::SPINE))
                    .flat_map(|ch| ch.joints.iter().copied()),
            )
            .collect();
        let mut absent = Vec::new();
        for (gap, below) in [
            (idx::L_SHOULDER, idx::L_UPPER_ARM),
            (idx::R_SHOULDER, idx::R_UPPER_ARM),
            (idx::NECK, idx::HEAD),
        ] {
            let in_chain = chains.iter().any(|ch| ch.bones.contains(&gap));
            if bones[gap].is_none() && !in_chain {
                if let Some(p) = bones[below].and_then(kept_parent) {
                    if torso.contains(&p) {
                        absent.push(gap);
                    }
                }
            }
        }
        let facing = crate::retarget::facing_from_map(c, &bones);
        Ok(BoneMap {
            bones,
            how,
            chains,
            pose,
            root_motion,
            absent,
            facing,
        })
    }

    /// Core body bones (see [`CORE`]) neither mapped, nor in a chain, nor absent from the rig.
    pub fn missing_core(&self) -> Vec<&'static str> {
        CORE.iter()
            .filter(|&&b| {
                self.bones[b].is_none()
                    && !self.absent.contains(&b)
                    && !self.chains.iter().any(|ch| ch.bones.contains(&b))
            })
            .map(|&b| BONES[b])
            .collect()
    }

    /// An error naming the core bones that did not map, unless `partial` accepts them.
    pub fn require_core(&self, c: &Character, partial: bool) -> anyhow::Result<()> {
        let missing = self.missing_core();
        if !missing.is_empty() && !partial {
            bail!(
                "{}: core bones not mapped: {} (map them with --map MAP.toml, or pass --partial to retarget what mapped)",
                c.name,
                missing.join(", ")
            );
        }
        Ok(())
    }

    /// What mapped, what did not.
    pub fn report(&self, c: &Character) -> MappingReport {
        let absent_or_chained = |b: usize| {
            self.absent.contains(&b) || self.chains.iter().any(|ch| ch.bones.contains(&b))
        };
        let mut mapped = Vec::new();
        let mut unfilled = Vec::new();
        for (b, name) in BONES.iter().enumerate() {
            match (self.bones[b], self.how[b]) {
                (Some(j), Some(h)) => mapped.push((name.to_string(), c.joints[j].name.clone(), h)),
                _ => {
                    if !absent_or_chained(b) {
                        unfilled.push(name.to_string());
                    }
                }
            }
        }
        let driven = |j: usize| {
            self.bones.contains(&Some(j)) || self.chains.iter().any(|ch| ch.joints.contains(&j))
        };

        let unmapped = (0..c.len())
            .filter(|&j| !driven(j))
            .map(|j| c.joints[j].name.clone())
            .collect();
        let chains = self
            .chains
            .iter()
            .map(|ch| {
                (
                    ch.bones.iter().map(|&b| BONES[b].to_string()).collect(),
                    ch.joints
                        .iter()
                        .map(|&j| c.joints[j].name.clone())
                        .collect(),
                )
            })
            .collect();
        MappingReport {
            character: c.name.clone(),
            absent: self.absent.iter().map(|&b| BONES[b].to_string()).collect(),
            missing_core: self.missing_core().iter().map(|b| b.to_string()).collect(),
            mapped,
            chains,
            unmapped_joints: unmapped,
            unfilled_bones: unfilled,
        }
    }
}

/// The chest branch of a body map: the shoulders' (or upper arms') parent.
fn branch_of(m: &JointMap) -> Option<usize> {
    m[idx::UPPER_CHEST].or(m[idx::CHEST]).or(m[idx::SPINE])
}

/// What a mapping found and what it left out.
#[derive(Debug, Clone, PartialEq)]
pub struct MappingReport {
    pub character: String,
    /// (humanoid bone, character joint, how).
    pub mapped: Vec<(String, String, MappedBy)>,
    /// (humanoid bones, character joints) spread over each other.
    pub chains: Vec<(Vec<String>, Vec<String>)>,
    /// Character joints no humanoid bone drives (they keep their pose relative to their parent).
    pub unmapped_joints: Vec<String>,
    /// Humanoid bones with no character joint (their motion is not transferred).
    pub unfilled_bones: Vec<String>,
    /// Core bones the rig has no joint for (the limb hangs straight from the chest).
    pub absent: Vec<String>,
    /// Core bones that did not map (an error unless `--partial`).
    pub missing_core: Vec<String>,
}

impl MappingReport {
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "mapping onto {}: {} bones mapped, {} chains, {} humanoid bones unfilled, {} character joints unmapped",
            self.character,
            self.mapped.len(),
            self.chains.len(),
            self.unfilled_bones.len(),
            self.unmapped_joints.len()
        );
        for (b, j, h) in &self.mapped {
            let _ = writeln!(s, "  {b:<24} <- {j} ({})", h.as_str());
        }
        for (b, j) in &self.chains {
            let _ = writeln!(s, "  {:<24} <- spread over {}", b.join("+"), j.join(", "));
        }
        if !self.absent.is_empty() {
            let _ = writeln!(
                s,
                "  no joint in the rig (the parent carries it): {}",
                self.absent.join(", ")
            );
        }
        if !self.missing_core.is_empty() {
            let _ = writeln!(
                s,
                "  core bones NOT mapped: {}",
                self.missing_core.join(", ")
            );
        }
        if !self.unfilled_bones.is_empty() {
            let _ = writeln!(s, "  unfilled: {}", self.unfilled_bones.join(", "));
        }
        if !self.unmapped_joints.is_empty() {
            let _ = writeln!(s, "  unmapped joints: {}", self.unmapped_joints.join(", "));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_across_conventions() {
        for (n, s) in [
            ("mixamorig:LeftHand", Side::Left),
            ("LHipJoint", Side::Left),
            ("Hand_R", Side::Right),
            ("UpperArm.L", Side::Left),
            ("arm_joint_L_1", Side::Left),
            ("Skeleton_arm_joint_R__2_", Side::Right),
            ("b_RightForeArm_07", Side::Right),
            ("Head", Side::None),
            ("torso_joint_2", Side::None),
        ] {
            assert_eq!(side_of(n), s, "{n}");
        }
    }

    #[test]
    fn mapping_file_rejects_unknown_bones() {
        assert!(MappingFile::parse("[bones]\nLeftUpperArm = \"a\"\n").is_ok());
        let e = MappingFile::parse("[bones]\nLeftArm = \"a\"\n").unwrap_err();
        assert!(format!("{e:#}").contains("LeftArm"), "{e:#}");
        assert!(MappingFile::parse("[bonez]\n").is_err());
    }
}
