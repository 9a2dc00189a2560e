//! The humanoid mapping a VRM file carries: VRM 0.x (`extensions.VRM.humanoid.humanBones`, an array of
//! `{bone, node}`) and VRM 1.0 (`extensions.VRMC_vrm.humanoid.humanBones`, a map of bone → `{node}`).
//! VRM bone names are HumanBodyBones in lower camel case, except VRM 1.0's thumbs: its `ThumbMetacarpal`,
//! `ThumbProximal`, `ThumbDistal` are Unity's `ThumbProximal`, `ThumbIntermediate`, `ThumbDistal`.

use crate::formats::character::{Character, CharacterSource};
use anyhow::{bail, Context};
use mocap_solve::humanoid::bone_index;
use serde_json::Value;

/// (humanoid bone, character joint) for every bone the file's VRM extension names; `None` without one.
pub(crate) fn human_bones(c: &Character) -> anyhow::Result<Option<Vec<(usize, usize)>>> {
    let CharacterSource::Gltf { document, .. } = &c.source else {
        return Ok(None);
    };
    let ext = &document["extensions"];
    let (list, v1): (Vec<(String, &Value)>, bool) =
        if let Some(h) = ext["VRMC_vrm"]["humanoid"]["humanBones"].as_object() {
            (
                h.iter().map(|(k, v)| (k.clone(), &v["node"])).collect(),
                true,
            )
        } else if let Some(h) = ext["VRM"]["humanoid"]["humanBones"].as_array() {
            let list = h
                .iter()
                .map(|b| (b["bone"].as_str().unwrap_or("").to_string(), &b["node"]))
                .collect();
            (list, false)
        } else {
            return Ok(None);
        };
    let which = if v1 { "VRMC_vrm" } else { "VRM" };
    let mut out = Vec::new();
    for (bone, node) in list {
        let name = unity_name(&bone, v1);
        let Some(b) = bone_index(&name) else {
            // Bones outside HumanBodyBones (VRM's `leftToes` are in; a future bone may not be): skipped.
            continue;
        };
        let node = node
            .as_u64()
            .with_context(|| format!("{which} humanBones {bone}: no node index"))?;
        let Some(j) = c.joints.iter().position(|j| j.node == Some(node as usize)) else {
            bail!("{which} humanBones {bone}: node {node} is not a joint of the character's skin");
        };
        if out.iter().any(|&(_, k)| k == j) {
            bail!("{which} humanBones {bone}: node {node} already plays another bone");
        }
        out.push((b, j));
    }
    Ok(Some(out))
}

/// `leftUpperArm` → `LeftUpperArm`; VRM 1.0's thumbs renamed to Unity's.
fn unity_name(bone: &str, v1: bool) -> String {
    let mut s: String = bone
        .chars()
        .enumerate()
        .map(|(i, ch)| if i == 0 { ch.to_ascii_uppercase() } else { ch })
        .collect();
    if v1 {
        for (from, to) in [
            ("ThumbProximal", "ThumbIntermediate"),
            ("ThumbMetacarpal", "ThumbProximal"),
        ] {
            if s.ends_with(from) {
                s = s.replace(from, to);
                break;
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn vrm_names_become_humanbodybones() {
        assert_eq!(super::unity_name("leftUpperArm", false), "LeftUpperArm");
        assert_eq!(
            super::unity_name("leftThumbProximal", false),
            "LeftThumbProximal"
        );
        assert_eq!(
            super::unity_name("leftThumbMetacarpal", true),
            "LeftThumbProximal"
        );
        assert_eq!(
            super::unity_name("rightThumbProximal", true),
            "RightThumbIntermediate"
        );
        assert_eq!(super::unity_name("upperChest", true), "UpperChest");
    }
}
