//! The rest-pose alignment a [`Retargeter`] is built with: the character's facing from its bind pose, and per
//! mapped bone the smallest rotation that takes its bind direction to the performer's T-pose direction (so an
//! A-pose lands on the T-pose), the hip-height scale, the arm-length ratio and the foot points.

use super::*;

/// The character's facing: the rotation from humanoid axes (left +X, up +Y, forward +Z) to its world, from
/// which side its named joints are on (up is +Y); snapped to the nearest axis when within 10°.
pub fn facing_from_bind(c: &Character) -> Quat {
    let sides = c
        .joints
        .iter()
        .map(|j| (side_of(&j.name), j.bind_position()));
    facing_between(sides)
}

/// The character's facing from its mapped limbs (left bones against right ones), or from the joint names
/// when no limb is mapped on both sides.
pub fn facing_from_map(c: &Character, bones: &crate::retarget::bonemap::JointMap) -> Quat {
    let side = |b: usize| match b {
        9..=12 | 17..=20 | 25..=39 => Side::Left,
        13..=16 | 21..=24 | 40..=54 => Side::Right,
        _ => Side::None,
    };
    let mapped: Vec<(Side, Vec3)> = (0..55)
        .filter_map(|b| bones[b].map(|j| (side(b), c.joints[j].bind_position())))
        .collect();
    let both =
        mapped.iter().any(|m| m.0 == Side::Left) && mapped.iter().any(|m| m.0 == Side::Right);
    if both {
        facing_between(mapped.into_iter())
    } else {
        facing_from_bind(c)
    }
}

fn facing_between(sides: impl Iterator<Item = (Side, Vec3)>) -> Quat {
    let (mut l, mut r) = (Vec3::ZERO, Vec3::ZERO);
    let (mut nl, mut nr) = (0, 0);
    for (s, p) in sides {
        match s {
            Side::Left => {
                l += p;
                nl += 1;
            }
            Side::Right => {
                r += p;
                nr += 1;
            }
            Side::None => {}
        }
    }
    if nl == 0 || nr == 0 {
        return Quat::IDENTITY;
    }
    let left = l / nl as f32 - r / nr as f32;
    let left = Vec3::new(left.x, 0.0, left.z);
    if left.length() < 1e-9 {
        return Quat::IDENTITY;
    }
    let mut left = left.normalize();
    let yaw = (-left.z).atan2(left.x);
    let snapped = (yaw / std::f32::consts::FRAC_PI_2).round() * std::f32::consts::FRAC_PI_2;
    if (yaw - snapped).abs() < 10f32.to_radians() {
        left = Vec3::new(snapped.cos(), 0.0, -snapped.sin());
    }
    let fwd = left.cross(Vec3::Y).normalize();
    Quat::from_mat3(&Mat3::from_cols(left, Vec3::Y, fwd)).normalize()
}

/// The rotation taking unit axes (`a` primary, `b` secondary) onto (`u`, `v`).
fn frame_rotation(a: Vec3, b: Vec3, u: Vec3, v: Vec3) -> Quat {
    let ortho = |p: Vec3, s: Vec3| {
        let p = p.normalize();
        let s = s - p * p.dot(s);
        let s = if s.length() < 1e-6 {
            p.any_orthonormal_vector()
        } else {
            s.normalize()
        };
        Mat3::from_cols(p, s, p.cross(s))
    };
    Quat::from_mat3(&(ortho(u, v) * ortho(a, b).transpose())).normalize()
}

fn rotation_arc(from: Vec3, to: Vec3) -> Quat {
    let (f, t) = (from.normalize(), to.normalize());
    if f.dot(t) > 1.0 - 1e-7 {
        Quat::IDENTITY
    } else {
        Quat::from_rotation_arc(f, t)
    }
}

impl Retargeter {
    /// Prepares retargeting from a performer skeleton (humanoid, T-pose rest) onto a character.
    pub fn new(source: &Skeleton, character: &Character, map: &BoneMap) -> anyhow::Result<Self> {
        anyhow::ensure!(
            source.len() == 55 && source.joints().iter().zip(BONES).all(|(j, b)| j.name == b),
            "the source skeleton is not the humanoid template"
        );
        let c = character;
        let n = c.len();
        let hips = map.bones[idx::HIPS].context("no hips joint mapped")?;
        let facing = map.facing;
        // Source T-pose heads (hips at the origin).
        let mut head = [Vec3::ZERO; 55];
        for (b, j) in source.joints().iter().enumerate() {
            head[b] = j.parent.map(|p| head[p] + j.offset).unwrap_or(Vec3::ZERO);
        }
        // The character's retarget pose before alignment: bind pose with the user's rotations.
        let mut local: Vec<Trs> = c.joints.iter().map(|j| j.bind_local).collect();
        for &(j, q) in &map.pose.rotations {
            local[j].rotation = q;
        }
        let mut world: Vec<Mat4> = Vec::with_capacity(n);
        for (i, j) in c.joints.iter().enumerate() {
            let p = j.parent.map(|p| world[p]).unwrap_or(c.root_transform);
            world.push(p * local[i].matrix());
        }
        let pos = |j: usize| world[j].w_axis.truncate();
        let rot = |j: usize| Trs::from_matrix(&world[j]).rotation;
        let is_below = |j: usize, anc: usize| {
            let mut a = c.joints[j].parent;
            while let Some(p) = a {
                if p == anc {
                    return true;
                }
                a = c.joints[p].parent;
            }
            false
        };
        // Drivers.
        let mut driver = vec![Driver::Ride; n];
        for b in 0..55 {
            if let Some(j) = map.bones[b] {
                driver[j] = Driver::Bone(b);
            }
        }
        // Which child continues each bone: structure only, from the template (a clip's skeleton has tails
        // along the T-pose directions, not at its children).
        let primary = primary_children(&mocap_solve::humanoid::skeleton(&Proportions::for_height(
            1.75,
        )));
        let mut chains = Vec::new();
        // For each chain: the direction of the whole chain in the source T-pose and its end joint.
        let mut chain_dir: Vec<(Vec3, Option<usize>)> = Vec::new();
        for ch in &map.chains {
            let bone_len = |b: usize| -> f32 {
                primary[b]
                    .map(|k| source.joints()[k].offset.length())
                    .unwrap_or(0.1)
            };
            let total: f32 = ch.bones.iter().map(|&b| bone_len(b)).sum();
            let mut acc = 0.0;
            let mut knots = Vec::new();
            for &b in &ch.bones {
                let l = bone_len(b);
                knots.push(((acc + l / 2.0) / total.max(1e-9), b));
                acc += l;
            }
            let top = *ch.bones.last().expect("chain bone");
            let next_bone = if top == idx::NECK {
                idx::HEAD
            } else {
                idx::NECK
            };
            let dir = head[next_bone] - head[ch.bones[0]];
            let end = ch.joints.last().and_then(|&last| {
                [idx::NECK, idx::HEAD]
                    .iter()
                    .filter_map(|&b| map.bones[b])
                    .find(|&j| is_below(j, last))
                    .or_else(|| c.children(last).next())
            });
            let mut lens = Vec::new();
            for (k, &j) in ch.joints.iter().enumerate() {
                let next = ch.joints.get(k + 1).copied().or(end);
                lens.push(next.map(|nj| (pos(nj) - pos(j)).length()).unwrap_or(0.0));
            }
            let ctotal: f32 = lens.iter().sum::<f32>().max(1e-9);
            let mut acc = 0.0;
            for (k, &j) in ch.joints.iter().enumerate() {
                let s = if ctotal > 1e-8 {
                    (acc + lens[k] / 2.0) / ctotal
                } else {
                    (k as f32 + 0.5) / ch.joints.len() as f32
                };
                acc += lens[k];
                driver[j] = Driver::Chain(chains.len(), s);
            }
            chains.push(ChainKnots { knots });
            chain_dir.push((dir, end));
        }
        // T-pose world rotations, parents first.
        let tail_bone = |b: usize, j: usize| -> Option<usize> {
            let mut candidates: Vec<usize> = Vec::new();
            let mut k = primary[b];
            while let Some(kb) = k {
                candidates.push(kb);
                k = primary[kb];
            }
            if b == idx::L_HAND || b == idx::R_HAND {
                let side = if b == idx::L_HAND { "Left" } else { "Right" };
                for f in ["Middle", "Index", "Ring", "Little"] {
                    if let Some(fb) =
                        mocap_solve::humanoid::bone_index(&format!("{side}{f}Proximal"))
                    {
                        candidates.push(fb);
                    }
                }
            }
            candidates
                .into_iter()
                .find(|&kb| map.bones[kb].is_some_and(|kj| is_below(kj, j)))
        };
        let mut t_world = vec![Quat::IDENTITY; n];
        let root_rot = Trs::from_matrix(&c.root_transform).rotation;
        let auto = !map.pose.bind_is_t_pose;
        for j in 0..n {
            let parent_t = c.joints[j].parent.map(|p| t_world[p]).unwrap_or(root_rot);
            let bind = rot(j);
            let ride = (parent_t
                * c.joints[j]
                    .parent
                    .map(|p| rot(p).conjugate())
                    .unwrap_or(root_rot.conjugate())
                * bind)
                .normalize();
            t_world[j] = match driver[j] {
                _ if !auto => bind,
                Driver::Bone(idx::HIPS) => {
                    let up_end = [idx::NECK, idx::HEAD]
                        .iter()
                        .filter_map(|&b| map.bones[b].map(|cj| (b, cj)))
                        .next()
                        .or_else(|| {
                            chain_dir
                                .first()
                                .and_then(|(_, e)| e.map(|e| (idx::NECK, e)))
                        });
                    let legs = (map.bones[idx::L_UPPER_LEG], map.bones[idx::R_UPPER_LEG]);
                    match (up_end, legs) {
                        (Some((ub, uj)), (Some(l), Some(r))) => {
                            let a = frame_rotation(
                                pos(uj) - pos(j),
                                pos(l) - pos(r),
                                facing * (head[ub] - head[idx::HIPS]),
                                facing * (head[idx::L_UPPER_LEG] - head[idx::R_UPPER_LEG]),
                            );
                            (a * bind).normalize()
                        }
                        _ => (facing * bind).normalize(),
                    }
                }
                Driver::Bone(b) => {
                    let pair = tail_bone(b, j)
                        .map(|kb| {
                            let kj = map.bones[kb].expect("mapped");
                            (pos(kj) - pos(j), head[kb] - head[b])
                        })
                        .or_else(|| {
                            c.joints[j]
                                .tail
                                .map(|t| (world[j].transform_vector3(t), source.joints()[b].tail))
                        });
                    match pair {
                        Some((vc, vs)) if vc.length() > 1e-9 && vs.length() > 1e-9 => {
                            (rotation_arc(vc, facing * vs) * bind).normalize()
                        }
                        _ => ride,
                    }
                }
                Driver::Chain(k, _) => {
                    let (dir, end) = chain_dir[k];
                    let ch = &map.chains[k];
                    let at = ch.joints.iter().position(|&x| x == j).expect("in chain");
                    let next = ch.joints.get(at + 1).copied().or(end);
                    match next {
                        Some(nj) if (pos(nj) - pos(j)).length() > 1e-9 => {
                            (rotation_arc(pos(nj) - pos(j), facing * dir) * bind).normalize()
                        }
                        _ => ride,
                    }
                }
                Driver::Ride => ride,
            };
        }
        let t_rel: Vec<Quat> = (0..n)
            .map(|j| {
                let p = c.joints[j].parent.map(|p| t_world[p]).unwrap_or(root_rot);
                (p.conjugate() * t_world[j]).normalize()
            })
            .collect();
        // Root scale: the leg height (hips above the ankles, T-pose) ratio. Heights map so that an ankle at
        // standing height on the performer's floor is at standing height on the character's: the source's
        // ankle height comes from its toes offset (the template puts the ball 0.75 ankle heights below the
        // ankle); the character stands on y = 0 when no foot joint is below it, else it is scaled alike.
        let mut tpose = Vec::with_capacity(n);
        for (i, j) in c.joints.iter().enumerate() {
            let p = j.parent.map(|p| tpose[p]).unwrap_or(c.root_transform);
            let mut t = j.rest;
            t.rotation = t_rel[i];
            tpose.push(p * t.matrix());
        }
        let tpos = |j: usize| facing.inverse() * tpose[j].w_axis.truncate();
        let src_leg = -(head[idx::L_FOOT].y + head[idx::R_FOOT].y) / 2.0;
        let toes_drop =
            -(source.joints()[idx::L_TOES].offset.y + source.joints()[idx::R_TOES].offset.y) / 2.0;
        let src_ankle = if toes_drop > 1e-4 {
            toes_drop / 0.75
        } else {
            0.075 * src_leg / 0.85
        };
        let feet = (map.bones[idx::L_FOOT], map.bones[idx::R_FOOT]);
        let (scale, chr_ankle) = match feet {
            (Some(l), Some(r)) if src_leg > 1e-6 => {
                let ankle = (tpos(l).y + tpos(r).y) / 2.0;
                let leg = tpos(hips).y - ankle;
                let lowest = [idx::L_FOOT, idx::R_FOOT, idx::L_TOES, idx::R_TOES]
                    .iter()
                    .filter_map(|&b| map.bones[b])
                    .map(|j| tpos(j).y)
                    .fold(f32::INFINITY, f32::min);
                let s = if leg > 1e-6 { leg / src_leg } else { 1.0 };
                let a = if lowest > -0.02 * leg {
                    ankle
                } else {
                    src_ankle * s
                };
                (s, a)
            }
            _ => {
                // No legs: scale by overall size (hips to head) when possible, else 1.
                let s = match map.bones[idx::HEAD] {
                    Some(hj) if head[idx::HEAD].y > 1e-6 => {
                        (tpos(hj) - tpos(hips)).length() / head[idx::HEAD].y
                    }
                    _ => 1.0,
                };
                (s, src_ankle * s)
            }
        };
        let hp = tpos(hips);
        let ground = facing * Vec3::new(hp.x, chr_ankle - scale * src_ankle, hp.z);
        // Foot points: the ankles stand at `chr_ankle` on average; the heel is the performer's heel point
        // scaled (so it stands on the floor), the ball the toes joint at its T-pose height above the ankle.
        let mut foot_points = [None; 2];
        if let (Some(l), Some(r)) = feet {
            let mean = (tpos(l).y + tpos(r).y) / 2.0;
            let heel_src = Vec3::new(0.0, -src_ankle, -src_ankle * (0.05 / 0.075));
            for (k, (f, t)) in [(l, idx::L_TOES), (r, idx::R_TOES)].into_iter().enumerate() {
                let ankle_y = chr_ankle + tpos(f).y - mean;
                let node = |j: usize, world_offset: Vec3| {
                    tpose[j].inverse().transform_vector3(facing * world_offset)
                };
                let heel = FootPoint {
                    joint: f,
                    offset: node(f, heel_src * scale),
                    standing_y: ankle_y + heel_src.y * scale,
                };
                let ball = match map.bones[t] {
                    Some(tj) => FootPoint {
                        joint: tj,
                        offset: Vec3::ZERO,
                        standing_y: ankle_y + tpos(tj).y - tpos(f).y,
                    },
                    None => {
                        let o = source.joints()[t].offset * scale;
                        FootPoint {
                            joint: f,
                            offset: node(f, o),
                            standing_y: ankle_y + o.y,
                        }
                    }
                };
                foot_points[k] = Some(FootPoints { heel, ball });
            }
        }
        // Arm lengths (shoulder joint to wrist, T-pose).
        let mut arm_ratio = [scale; 2];
        for (k, (u, h)) in [
            (idx::L_UPPER_ARM, idx::L_HAND),
            (idx::R_UPPER_ARM, idx::R_HAND),
        ]
        .into_iter()
        .enumerate()
        {
            if let (Some(uj), Some(hj)) = (map.bones[u], map.bones[h]) {
                let lc = (tpos(hj) - tpos(uj)).length();
                let ls = (head[h] - head[u]).length();
                if lc > 1e-9 && ls > 1e-9 {
                    arm_ratio[k] = lc / ls;
                }
            }
        }
        // Standing heights of the performer's ankles and toes above its floor (contact detection).
        let source_rest_y = [
            (idx::L_FOOT, idx::L_FOOT),
            (idx::L_TOES, idx::L_FOOT),
            (idx::R_FOOT, idx::R_FOOT),
            (idx::R_TOES, idx::R_FOOT),
        ]
        .map(|(b, ankle)| src_ankle + head[b].y - head[ankle].y);
        // The template's heel and ball points (`humanoid::contact_points`), sized by the ankle height.
        let heel_point = Vec3::new(0.0, -src_ankle, -src_ankle * (0.05 / 0.075));
        let ball_point = Vec3::new(0.0, -0.25 * src_ankle, 0.0);
        let rig = Rig::new(c, map, facing, &t_world, &tpose, &driver, source);
        Ok(Retargeter {
            character: c.clone(),
            map: map.clone(),
            source: source.clone(),
            facing,
            t_world,
            t_rel,
            driver,
            chains,
            hips,
            scale,
            ground,
            arm_ratio,
            source_rest_y,
            foot_points,
            heel_point,
            ball_point,
            rig,
            plant: PlantSettings::default(),
            feet: [FootState::default(); 2],
            goals: IkGoals::default(),
            src_world: [Quat::IDENTITY; 55],
            src_fk: [WorldTransform::default(); 55],
            world_rot: vec![Quat::IDENTITY; n],
            fk: Vec::with_capacity(n),
        })
    }
}
