//! The humanoid found from a skeleton's tree and rest-pose geometry, with names only settling which joint of
//! a chain plays a bone (see the [`super`] module doc for the rules).

use super::names::{self, NameInfo, Part};
use super::{JointMap, Side};
use glam::Vec3;
use mocap_solve::humanoid::idx;

/// What the structure gave.
#[derive(Debug, Clone)]
pub(crate) struct Found {
    pub bones: JointMap,
    /// The joint's name fits the bone it plays (the report says `name`, else `structure`).
    pub by_name: [bool; 55],
    /// Hips (exclusive) to the chest (inclusive), helpers skipped.
    pub spine: Vec<usize>,
    /// The chest (exclusive) to the head (exclusive).
    pub neck: Vec<usize>,
}

/// The skeleton as the mapper sees it: helpers skipped (children hang from the nearest kept ancestor).
struct Tree<'a> {
    pos: &'a [Vec3],
    info: Vec<NameInfo>,
    /// Kept joints' children (kept joints only).
    kids: Vec<Vec<usize>>,
    keep: Vec<bool>,
    /// Longest chain below a joint, counting itself.
    height: Vec<usize>,
    parent: Vec<Option<usize>>,
}

impl Tree<'_> {
    fn below(&self, j: usize) -> Vec<usize> {
        let mut out = vec![j];
        let mut k = 0;
        while k < out.len() {
            out.extend(self.kids[out[k]].iter().copied());
            k += 1;
        }
        out
    }

    /// A joint with two long branches and at least one more (a pelvis, a chest, a hand).
    fn forks(&self, j: usize) -> bool {
        let k = &self.kids[j];
        k.len() >= 3 && k.iter().filter(|&&c| self.height[c] >= 3).count() >= 2
    }

    /// A leaf lying inside the segment from `j` to its chain child `next` (a twist bone).
    fn in_segment(&self, leaf: usize, j: usize, next: usize) -> bool {
        if !self.kids[leaf].is_empty() {
            return false;
        }
        let (a, b, p) = (self.pos[j], self.pos[next], self.pos[leaf]);
        let d = b - a;
        let l2 = d.length_squared();
        if l2 < 1e-12 {
            return false;
        }
        let t = (p - a).dot(d) / l2;
        let off = (p - a - d * t).length();
        (0.15..0.85).contains(&t) && off < 0.1 * l2.sqrt()
    }

    /// The chain from `from` down: each step the child with the longest chain (ties: the larger `score`).
    fn chain(&self, from: usize, score: impl Fn(usize) -> f32) -> Vec<usize> {
        let mut v = vec![from];
        let mut j = from;
        while let Some(&n) = self.kids[j].iter().max_by(|&&a, &&b| {
            self.height[a]
                .cmp(&self.height[b])
                .then(score(a).total_cmp(&score(b)))
        }) {
            v.push(n);
            j = n;
        }
        v
    }

    /// Children of `j` that branch off its chain (in-segment twist leaves left out).
    fn branches(&self, j: usize, next: Option<usize>) -> usize {
        self.kids[j]
            .iter()
            .filter(|&&k| next.is_none_or(|n| k == n || !self.in_segment(k, j, n)))
            .count()
    }
}

/// Maps the body (and five-finger hands) by structure; `None` when the tree is not a humanoid's.
pub(crate) fn map(
    names_: &[&str],
    parents: &[Option<usize>],
    pos: &[Vec3],
    deforming: &[bool],
) -> Option<Found> {
    let n = names_.len();
    let info: Vec<NameInfo> = names_.iter().map(|s| names::read(s)).collect();
    let mut real_kids = vec![0usize; n];
    for p in parents.iter().flatten() {
        real_kids[*p] += 1;
    }
    let limb = |p: Option<Part>| {
        matches!(
            p,
            Some(Part::UpperArm | Part::LowerArm | Part::UpperLeg | Part::LowerLeg)
        )
    };
    let keep: Vec<bool> = (0..n)
        .map(|j| {
            let i = &info[j];
            // Rigify's DEF-upper_arm.L.001: a second segment of the same limb part.
            let serial = parents[j].is_some_and(|p| {
                limb(i.part)
                    && info[p].part == i.part
                    && info[p].side == i.side
                    && i.index.is_some()
            });
            let leaf = real_kids[j] == 0;
            let skip = i.helper
                || serial
                || ((i.twist || i.end) && leaf)
                || (i.metacarpal && i.part != Some(Part::Thumb));
            deforming[j] && !skip
        })
        .collect();
    let mut parent = vec![None; n];
    let mut kids = vec![Vec::new(); n];
    for j in 0..n {
        if !keep[j] {
            continue;
        }
        let mut a = parents[j];
        while let Some(p) = a {
            if keep[p] {
                break;
            }
            a = parents[p];
        }
        parent[j] = a;
        if let Some(p) = a {
            kids[p].push(j);
        }
    }
    // Parents come before children, so one backward pass gives the chain heights.
    let mut height = vec![0usize; n];
    for j in (0..n).rev() {
        if keep[j] {
            height[j] = 1 + kids[j].iter().map(|&k| height[k]).max().unwrap_or(0);
        }
    }
    let t = Tree {
        pos,
        info,
        kids,
        keep,
        height,
        parent,
    };
    // The shallowest few joints with two long branches (a bounded search on hostile trees).
    (0..n)
        .filter(|&p| t.keep[p] && t.kids[p].iter().filter(|&&k| t.height[k] >= 3).count() >= 2)
        .take(16)
        .collect::<Vec<_>>()
        .into_iter()
        .find_map(|p| body(&t, p, false))
        .or_else(|| {
            // No chest with two arms: the legs, hips, spine and head of a rig without arms.
            (0..n)
                .filter(|&p| {
                    t.keep[p] && t.kids[p].iter().filter(|&&k| t.height[k] >= 3).count() >= 2
                })
                .take(16)
                .find_map(|p| body(&t, p, true))
        })
}

/// What the torso search found: the spine branch, the chest, the arm branches, the head branch, up, the legs.
type Torso = (usize, usize, Vec<usize>, usize, Vec3, [usize; 2]);

/// The body with `p` as the joint where the legs and the spine part.
fn body(t: &Tree<'_>, p: usize, armless: bool) -> Option<Found> {
    let pos = t.pos;
    // The spine branch holds the chest: the shallowest fork with two arms reaching out on opposite sides.
    let mut best: Option<Torso> = None;
    // The spine is one of the fork's few tallest branches; a few chest candidates in it (bounded work on
    // hostile trees: a few thousand joints with many forks).
    let mut tall: Vec<usize> = t.kids[p].clone();
    tall.sort_by_key(|&k| std::cmp::Reverse(t.height[k]));
    tall.truncate(4);
    for s in tall {
        if t.height[s] < 3 {
            continue;
        }
        // Legs hang from the fork, or from a pelvis joint beside the spine (Character Creator's
        // CC_Base_Hip → CC_Base_Pelvis → thighs).
        let mut legs: Vec<usize> = Vec::new();
        for &k in &t.kids[p] {
            if k == s || t.height[k] < 3 {
                continue;
            }
            let long: Vec<usize> = t.kids[k]
                .iter()
                .copied()
                .filter(|&g| t.height[g] >= 3)
                .collect();
            if long.len() >= 2 {
                legs.extend(long);
            } else {
                legs.push(k);
            }
        }
        if legs.len() < 2 {
            continue;
        }
        // Armless: the chest two below the top of the spine's longest chain.
        let candidates = if armless {
            let ch = t.chain(s, |j| t.height[j] as f32);
            (ch.len() >= 3)
                .then(|| ch[ch.len() - 3])
                .into_iter()
                .collect()
        } else {
            t.below(s)
        };
        for c in candidates
            .into_iter()
            .filter(|&c| armless || t.forks(c))
            .take(16)
        {
            // Up: from between the legs' tops to the chest (two legs chosen below, lowest reaching).
            let mid0 = legs.iter().map(|&l| pos[l]).sum::<Vec3>() / legs.len() as f32;
            let up0 = (pos[c] - mid0).normalize_or_zero();
            if up0 == Vec3::ZERO {
                continue;
            }
            let low = |l: usize| {
                t.below(l)
                    .iter()
                    .map(|&j| (pos[j] - pos[l]).dot(up0))
                    .fold(f32::INFINITY, f32::min)
            };
            let mut ls = legs.clone();
            ls.sort_by(|&a, &b| low(a).total_cmp(&low(b)));
            let two = [ls[0], ls[1]];
            let mid = (pos[two[0]] + pos[two[1]]) / 2.0;
            let torso = (pos[c] - mid).length();
            let up = (pos[c] - mid).normalize_or_zero();
            if torso < 1e-6 || up == Vec3::ZERO {
                continue;
            }
            let drop = |l: usize| -low(l);
            if two.iter().any(|&l| drop(l) < 0.8 * torso) {
                continue;
            }
            // Arms: the two long branches of the chest reaching farthest sideways, on opposite sides.
            let lateral = |k: usize| {
                t.below(k)
                    .iter()
                    .map(|&j| {
                        let d = pos[j] - pos[c];
                        d - up * d.dot(up)
                    })
                    .max_by(|a, b| a.length().total_cmp(&b.length()))
                    .unwrap_or(Vec3::ZERO)
            };
            let mut arms: Vec<(usize, Vec3)> = t.kids[c]
                .iter()
                .filter(|&&k| t.height[k] >= 3)
                .map(|&k| (k, lateral(k)))
                .filter(|(_, l)| l.length() >= 0.4 * torso)
                .collect();
            arms.sort_by(|a, b| b.1.length().total_cmp(&a.1.length()));
            let pair = arms.first().and_then(|&(a0, l0)| {
                let &(a1, _) = arms.iter().skip(1).find(|(_, l)| l.dot(l0) < 0.0)?;
                Some([a0, a1])
            });
            let arms: Vec<usize> = match (pair, armless) {
                (Some(a), false) => a.to_vec(),
                (_, true) => Vec::new(),
                (None, false) => continue,
            };
            // The head: the remaining branch reaching highest.
            let reach = |k: usize| {
                t.below(k)
                    .iter()
                    .map(|&j| (pos[j] - pos[c]).dot(up))
                    .fold(f32::NEG_INFINITY, f32::max)
            };
            let Some(h) = t.kids[c]
                .iter()
                .copied()
                .filter(|k| !arms.contains(k))
                .max_by(|&a, &b| reach(a).total_cmp(&reach(b)))
                .filter(|&h| reach(h) > 0.05 * torso)
            else {
                continue;
            };
            best = Some((s, c, arms, h, up, two));
            break;
        }
        if best.is_some() {
            break;
        }
    }
    let (s, chest, arms, head_branch, up, legs) = best?;
    let mut bones: JointMap = [None; 55];
    let named = |j: usize, part: Part| t.info[j].part == Some(part) && !t.info[j].end;
    let height_of = |j: usize| pos[j].dot(up);

    // Legs: foot by name, else the first joint (two below the chain's top or lower) near the chain's floor.
    let mut leg_chains = Vec::new();
    for &l in &legs {
        let ch = t.chain(l, |j| -height_of(j));
        let top = height_of(ch[0]);
        let floor = ch
            .iter()
            .map(|&j| height_of(j))
            .fold(f32::INFINITY, f32::min);
        let foot = (2..ch.len())
            .find(|&i| named(ch[i], Part::Foot))
            .or_else(|| (2..ch.len()).find(|&i| height_of(ch[i]) - floor < 0.2 * (top - floor)))?;
        let toes = ch
            .get(foot + 1)
            .copied()
            .filter(|&j| !t.info[j].end && t.info[j].part != Some(Part::Hips));
        leg_chains.push((ch[foot - 2], ch[foot - 1], ch[foot], toes));
    }
    // Forward: toes ahead of the feet; else knees bent forward; else glTF's +Z.
    let flat = |v: Vec3| v - up * v.dot(up);
    let mut fwd = Vec3::ZERO;
    for &(_, _, f, toes) in &leg_chains {
        if let Some(to) = toes {
            fwd += flat(pos[to] - pos[f]).normalize_or_zero();
        }
    }
    if fwd.length() < 0.5 {
        fwd = Vec3::ZERO;
        for &(u, k, f, _) in &leg_chains {
            let (a, b) = (pos[u], pos[f]);
            let d = b - a;
            let s = (pos[k] - a).dot(d) / d.length_squared().max(1e-12);
            let off = flat(pos[k] - a - d * s);
            if off.length() > 0.02 * d.length() {
                fwd += off.normalize();
            }
        }
    }
    if fwd.length() < 0.5 {
        fwd = flat(Vec3::Z);
    }
    let fwd = fwd.normalize_or_zero();
    let left = up.cross(fwd).normalize_or_zero();
    if left == Vec3::ZERO {
        return None;
    }
    let (li, ri) = if (pos[leg_chains[0].2] - pos[leg_chains[1].2]).dot(left) >= 0.0 {
        (0, 1)
    } else {
        (1, 0)
    };
    for (k, base) in [(li, idx::L_UPPER_LEG), (ri, idx::R_UPPER_LEG)] {
        let (u, l, f, toes) = leg_chains[k];
        bones[base] = Some(u);
        bones[base + 1] = Some(l);
        bones[base + 2] = Some(f);
        bones[base + 3] = toes;
    }
    // Arms: hand by name, else the first joint (two below the chain's top or lower) where the chain forks,
    // else its end.
    let mut arm_chains = Vec::new();
    for &a in &arms {
        let ch = t.chain(a, |j| flat(pos[j] - pos[chest]).length());
        let hand = (2..ch.len())
            .find(|&i| named(ch[i], Part::Hand))
            .or_else(|| (2..ch.len()).find(|&i| t.branches(ch[i], ch.get(i + 1).copied()) >= 2))
            .unwrap_or(ch.len() - 1);
        if hand < 2 {
            return None;
        }
        arm_chains.push((hand >= 3).then(|| ch[hand - 3]).into_iter().chain([
            ch[hand - 2],
            ch[hand - 1],
            ch[hand],
        ]));
    }
    let arm_chains: Vec<Vec<usize>> = arm_chains.into_iter().map(|c| c.collect()).collect();
    let hand_of = |c: &Vec<usize>| *c.last().expect("hand");
    let sides = match arm_chains.as_slice() {
        [a, b] if (pos[hand_of(a)] - pos[hand_of(b)]).dot(left) >= 0.0 => {
            vec![(0, idx::L_SHOULDER), (1, idx::R_SHOULDER)]
        }
        [_, _] => vec![(1, idx::L_SHOULDER), (0, idx::R_SHOULDER)],
        _ => Vec::new(),
    };
    for (k, base) in sides {
        let c = &arm_chains[k];
        let off = 4 - c.len();
        for (i, &j) in c.iter().enumerate() {
            bones[base + off + i] = Some(j);
        }
    }
    // Head: by name, else where its chain forks (eyes, jaw), else its end.
    let hc = t.chain(head_branch, height_of);
    let head = (0..hc.len())
        .find(|&i| named(hc[i], Part::Head))
        .or_else(|| (0..hc.len()).find(|&i| t.branches(hc[i], None) >= 2))
        .unwrap_or(hc.len() - 1);
    bones[idx::HEAD] = Some(hc[head]);
    let neck = hc[..head].to_vec();
    if let Some(&nk) = neck.first() {
        bones[idx::NECK] = Some(nk);
    }
    // Hips: the fork, unless it sits far below the legs' tops (a floor-level root the legs hang from) and the
    // spine starts at them, or names call the spine's first joint the hips.
    let legs_top = (pos[legs[0]] + pos[legs[1]]) / 2.0;
    let torso = (pos[chest] - legs_top).length();
    let hips = if s != chest
        && t.info[p].part != Some(Part::Hips)
        && ((legs_top - pos[p]).dot(up) > 0.5 * torso || t.info[s].part == Some(Part::Hips))
    {
        s
    } else {
        p
    };
    bones[idx::HIPS] = Some(hips);
    let mut spine = Vec::new();
    let mut j = chest;
    while j != hips {
        spine.push(j);
        j = t.parent[j]?;
    }
    spine.reverse();
    match spine.len() {
        0 => {}
        1 => bones[idx::SPINE] = Some(spine[0]),
        2 => {
            bones[idx::SPINE] = Some(spine[0]);
            bones[idx::CHEST] = Some(spine[1]);
        }
        k => {
            bones[idx::SPINE] = Some(spine[0]);
            bones[idx::CHEST] = Some(spine[1]);
            bones[idx::UPPER_CHEST] = Some(spine[k - 1]);
        }
    }
    // Fingers: five chains at the hand (or at a palm joint below it).
    for (hand_bone, base) in [(idx::L_HAND, 25), (idx::R_HAND, 40)] {
        let Some(hand) = bones[hand_bone] else {
            continue;
        };
        if let Some(f) = fingers(t, hand, bones[hand_bone - 1], fwd) {
            for (finger, joints) in f.iter().enumerate() {
                for (seg, &j) in joints.iter().enumerate() {
                    bones[base + finger * 3 + seg] = Some(j);
                }
            }
        }
    }
    let mut by_name = [false; 55];
    for (b, j) in bones.iter().enumerate() {
        let Some(j) = *j else { continue };
        let i = &t.info[j];
        let side = match b {
            9..=12 | 17..=20 | 25..=39 => Side::Left,
            13..=16 | 21..=24 | 40..=54 => Side::Right,
            _ => Side::None,
        };
        let fits = if b >= 25 {
            names::finger(i.part) == Some((b - 25) % 15 / 3)
        } else {
            names::fits(i.part, b)
        };
        by_name[b] = fits && i.side == side;
    }
    Some(Found {
        bones,
        by_name,
        spine,
        neck,
    })
}

/// Thumb, index, middle, ring, little: up to three joints each, metacarpals skipped.
fn fingers(t: &Tree<'_>, hand: usize, elbow: Option<usize>, fwd: Vec3) -> Option<Vec<Vec<usize>>> {
    let pos = t.pos;
    let mut roots = t.kids[hand].clone();
    if roots.len() == 1 && t.kids[roots[0]].len() >= 4 {
        roots = t.kids[roots[0]].clone();
    }
    if roots.len() != 5 {
        return None;
    }
    let along = (pos[hand] - pos[elbow?]).normalize_or_zero();
    let chains: Vec<Vec<usize>> = roots
        .iter()
        .map(|&r| t.chain(r, |j| (pos[j] - pos[hand]).length()))
        .collect();
    let dir = |c: &Vec<usize>| {
        let end = pos[*c.last().expect("joint")];
        (end - pos[hand]).normalize_or_zero().dot(along)
            + (end - pos[c[0]]).normalize_or_zero().dot(along)
    };
    let thumb = (0..5).min_by(|&a, &b| dir(&chains[a]).total_cmp(&dir(&chains[b])))?;
    let mut rest: Vec<usize> = (0..5).filter(|&k| k != thumb).collect();
    rest.sort_by(|&a, &b| {
        pos[chains[b][0]]
            .dot(fwd)
            .total_cmp(&pos[chains[a][0]].dot(fwd))
    });
    let mut out = Vec::new();
    for (f, k) in std::iter::once(thumb).chain(rest).enumerate() {
        let mut c = chains[k].clone();
        let span = (pos[*c.last().expect("joint")] - pos[hand]).length();
        if f > 0 && c.len() >= 4 && (pos[c[0]] - pos[hand]).length() < 0.35 * span {
            c.remove(0);
        }
        c.truncate(3);
        out.push(c);
    }
    Some(out)
}
