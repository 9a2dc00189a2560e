//! The body by keywords and structure, for motion clips and for trees the structural mapper does not take: the
//! side a joint name says ([`side_of`]), and [`map_body`] (hips, legs, spine, chest, neck, head and arms from the
//! names and the tree; with bind positions, sides from the X sign and a foot's single child as its toes).

use super::*;

/// Which side a joint name says it is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
    None,
}

/// The side a joint name says, across conventions.
pub fn side_of(name: &str) -> Side {
    let base = name.rsplit(':').next().unwrap_or(name);
    let lower = base.to_ascii_lowercase();
    if lower.starts_with("left") || lower.contains("_left") || lower.contains(".left") {
        return Side::Left;
    }
    if lower.starts_with("right") || lower.contains("_right") || lower.contains(".right") {
        return Side::Right;
    }
    for (suffix, side) in [
        ("_l", Side::Left),
        (".l", Side::Left),
        ("-l", Side::Left),
        ("_r", Side::Right),
        (".r", Side::Right),
        ("-r", Side::Right),
    ] {
        if lower.ends_with(suffix) {
            return side;
        }
    }
    for (prefix, side) in [
        ("l_", Side::Left),
        ("l.", Side::Left),
        ("r_", Side::Right),
        ("r.", Side::Right),
    ] {
        if lower.starts_with(prefix) {
            return side;
        }
    }
    // CamelCase single-letter prefix: LHipJoint, RThumb; lowercase lhand/rhand.
    let b = base.as_bytes();
    if b.len() > 1 && (b[0] == b'L' || b[0] == b'R') && b[1].is_ascii_uppercase() {
        return if b[0] == b'L' {
            Side::Left
        } else {
            Side::Right
        };
    }
    for (prefix, side) in [
        ("lhand", Side::Left),
        ("rhand", Side::Right),
        ("lfoot", Side::Left),
        ("rfoot", Side::Right),
    ] {
        if lower.starts_with(prefix) {
            return side;
        }
    }
    // A separate token: arm_joint_L_1, Skeleton_arm_joint_R__2_, b_Left_Arm.
    for t in lower.split(|c: char| !c.is_ascii_alphanumeric()) {
        match t {
            "l" | "left" => return Side::Left,
            "r" | "right" => return Side::Right,
            _ => {}
        }
    }
    Side::None
}

/// The name without a namespace (`mixamorig:`), lower case.
fn base_lower(name: &str) -> String {
    name.rsplit(':').next().unwrap_or(name).to_ascii_lowercase()
}

pub(super) fn has(name: &str, words: &[&str]) -> bool {
    let lower = base_lower(name);
    words.iter().any(|w| lower.contains(w))
}

/// Finds the joint behind each humanoid body bone by structure (see the module doc). `positions` (bind-pose
/// world positions, +X the character's left) enable the fallbacks for characters: sides from the X sign and
/// a foot's single child as its toes; motion clips pass `None`. Fingers, eyes and jaw are not mapped here.
pub fn map_body(
    names: &[&str],
    parents: &[Option<usize>],
    positions: Option<&[Vec3]>,
) -> anyhow::Result<JointMap> {
    let n = names.len();
    let parent = |j: usize| parents[j];
    let ancestors = |mut j: usize| {
        let mut v = vec![j];
        while let Some(p) = parent(j) {
            v.push(p);
            j = p;
        }
        v
    };
    let root_x = positions.map(|p| p[0].x).unwrap_or(0.0);
    let side = |j: usize| match (side_of(names[j]), positions) {
        (Side::None, Some(p)) if (p[j].x - root_x).abs() > 1e-4 * (1.0 + root_x.abs()) => {
            if p[j].x > root_x {
                Side::Left
            } else {
                Side::Right
            }
        }
        (s, _) => s,
    };
    let named_side = |j: usize| side_of(names[j]);
    let find = |words: &[&str], s: Side, not: &[&str]| {
        (0..n).find(|&j| has(names[j], words) && !has(names[j], not) && named_side(j) == s)
    };
    // Numeric conventions: the k-th joint (from the body) of the chain whose names say `word` and side.
    let chain_nth = |word: &str, s: Side, k: usize| {
        let chain: Vec<usize> = (0..n)
            .filter(|&j| has(names[j], &[word]) && side(j) == s)
            .collect();
        chain.get(k).copied()
    };
    let mut map: JointMap = [None; 55];
    let wrist = |s| {
        find(&["wrist"], s, &[])
            .or_else(|| find(&["hand"], s, &["end", "thumb", "finger", "index"]))
            .or_else(|| positions.and_then(|_| chain_nth("arm", s, 2)))
    };
    let ankle = |s| {
        find(&["ankle"], s, &[])
            .or_else(|| find(&["foot"], s, &["end", "toe"]))
            .or_else(|| positions.and_then(|_| chain_nth("leg", s, 2)))
    };
    let (Some(lw), Some(rw), Some(la), Some(ra)) = (
        wrist(Side::Left),
        wrist(Side::Right),
        ankle(Side::Left),
        ankle(Side::Right),
    ) else {
        bail!("cannot find both hands and both feet among the joints");
    };
    let head = find(&["head"], Side::None, &["end", "top", "site"])
        .or_else(|| {
            positions.and_then(|_| {
                let necks: Vec<usize> = (0..n)
                    .filter(|&j| has(names[j], &["neck"]) && side_of(names[j]) == Side::None)
                    .collect();
                (necks.len() >= 2).then(|| necks[necks.len() - 1])
            })
        })
        .context("no head joint")?;
    // Legs: foot, knee, hip upwards; arms: hand, elbow, shoulder, clavicle upwards.
    for (foot, base) in [(la, idx::L_UPPER_LEG), (ra, idx::R_UPPER_LEG)] {
        let knee = parent(foot).context("foot has no parent")?;
        let hip = parent(knee).context("knee has no parent")?;
        map[base] = Some(hip);
        map[base + 1] = Some(knee);
        map[base + 2] = Some(foot);
        let kids: Vec<usize> = (0..n).filter(|&j| parent(j) == Some(foot)).collect();
        map[base + 3] = kids
            .iter()
            .copied()
            .find(|&j| has(names[j], &["toe"]))
            .or_else(|| positions.and_then(|_| (kids.len() == 1).then(|| kids[0])));
    }
    // The chest branch: where the two arms and the head part.
    let (al, ar, ah) = (ancestors(lw), ancestors(rw), ancestors(head));
    let branch = *al
        .iter()
        .find(|j| ar.contains(j) && ah.contains(j))
        .context("arms and head share no ancestor")?;
    for (hand, base) in [(lw, idx::L_SHOULDER), (rw, idx::R_SHOULDER)] {
        let elbow = parent(hand).context("hand has no parent")?;
        let shoulder = parent(elbow).context("elbow has no parent")?;
        map[base + 3] = Some(hand);
        map[base + 2] = Some(elbow);
        map[base + 1] = Some(shoulder);
        if let Some(clav) = parent(shoulder).filter(|&c| c != branch) {
            map[base] = Some(clav);
        }
    }
    // Hips: the lowest joint above both legs and the chest.
    let (ll, lr) = (ancestors(la), ancestors(ra));
    let hips = *ancestors(branch)
        .iter()
        .find(|j| ll.contains(j) && lr.contains(j))
        .context("legs and spine share no ancestor")?;
    // A character may hang its legs from a root below a named pelvis (Quaternius: Root → Hips, Root → legs):
    // the named one is the humanoid's Hips, the common ancestor carries the root motion (see [`BoneMap`]).
    let hips = match positions {
        Some(_) => ancestors(branch)
            .into_iter()
            .take_while(|&j| j != parent(hips).unwrap_or(usize::MAX))
            .find(|&j| {
                let b = base_lower(names[j]);
                ["hips", "pelvis", "hip"].contains(&b.as_str())
                    || b.ends_with("_hips")
                    || b.ends_with("_pelvis")
            })
            .unwrap_or(hips),
        None => hips,
    };
    map[idx::HIPS] = Some(hips);
    // Spine chain: hips (exclusive) to branch (inclusive), spread over Spine, Chest, UpperChest.
    let chain = spine_chain(parents, hips, branch);
    match chain.len() {
        0 => bail!("no spine joints between the hips and the chest"),
        1 => map[idx::SPINE] = Some(chain[0]),
        2 => {
            map[idx::SPINE] = Some(chain[0]);
            map[idx::CHEST] = Some(chain[1]);
        }
        n => {
            map[idx::SPINE] = Some(chain[0]);
            map[idx::CHEST] = Some(chain[1]);
            map[idx::UPPER_CHEST] = Some(chain[n - 1]);
        }
    }
    let neck = spine_chain(parents, branch, head);
    map[idx::HEAD] = Some(head);
    if neck.len() >= 2 {
        map[idx::NECK] = Some(neck[0]);
    }
    Ok(map)
}

/// The joints strictly below `from` down to `to` inclusive, top first (empty if `to` is not below `from`).
pub(super) fn spine_chain(parents: &[Option<usize>], from: usize, to: usize) -> Vec<usize> {
    let mut v = Vec::new();
    let mut j = to;
    while j != from {
        v.push(j);
        match parents[j] {
            Some(p) => j = p,
            None => return Vec::new(),
        }
    }
    v.reverse();
    v
}
