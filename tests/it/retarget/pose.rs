//! The performer's own skeleton round-trips within 1e-4 rad, A-poses land on the T-pose, feet plant, bone directions and the floor carry over.

use super::*;
use crate::support::temp_dir;
use glam::Vec3;
use mocap_solve::humanoid::{bone_index, BONES};
use mocap_solve::skeleton::rotation_angle;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::BoneMap;
use mocapd::retarget::motion::{self, HumanoidMotion};
use mocapd::retarget::Retargeter;

/// The acceptance: the performer's own skeleton as the character reproduces the input within 1e-4 rad.
fn assert_round_trip(m: &HumanoidMotion, c: &Character, what: &str) {
    let map = BoneMap::new(c, None).unwrap();
    let r = map.report(c);
    assert_eq!(r.mapped.len(), 55, "{what}: {}", r.to_text());
    assert!(
        r.unmapped_joints.is_empty() && r.chains.is_empty(),
        "{what}"
    );
    let n = m.frames();
    let range = 0..n;
    let (_, poses, _) = retarget(m, c, &map, range.clone());
    let mut worst = 0.0f32;
    for (f, (root, local)) in frames(m, range).into_iter().enumerate() {
        for (b, name) in BONES.iter().enumerate() {
            let j = c.index_of(name).unwrap();
            worst = worst.max(rotation_angle(poses[f].local[j], local[b]));
        }
        let hips = c.index_of("Hips").unwrap();
        assert_eq!(poses[f].translated_joint, hips);
        assert!(
            (poses[f].translation - root).length() < 1e-5,
            "{what}: frame {f} root {} vs {root}",
            poses[f].translation
        );
    }
    assert!(worst < 1e-4, "{what}: worst joint error {worst} rad");
}

#[test]
fn own_skeleton_round_trip_within_1e_4_rad() {
    let m = walk();
    assert_round_trip(m, &Character::from_skeleton(&m.skeleton), "walk skeleton");
}

#[test]
fn own_skeleton_round_trip_through_our_bvh_writer() {
    // The performer skeleton written as BVH on its own (our writer keeps 6 decimals: quantise first, so the
    // file holds exactly this skeleton), read back as a BVH character.
    let mut m = walk().clone();
    let q = |v: Vec3| (v * 1e6).round() / 1e6;
    for j in m.skeleton.joints_mut() {
        j.offset = q(j.offset);
        j.tail = q(j.tail);
    }
    let c = Character::from_skeleton(&m.skeleton);
    let map = BoneMap::new(&c, None).unwrap();
    let (_, poses, _) = retarget(&m, &c, &map, 0..2);
    let (bvh, info) = mocapd::offline::export::character_bvh(&c, &poses, m.frame_time).unwrap();
    assert!(info.dropped.is_empty());
    let d = temp_dir("retarget", "own-bvh");
    let path = d.join("performer.bvh");
    std::fs::write(&path, bvh.write()).unwrap();
    let back = Character::load(&path).unwrap();
    assert_eq!(back.len(), 55);
    assert_round_trip(&m, &back, "performer.bvh");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_pose_lands_on_the_t_pose() {
    let mut bent = 0;
    for file in HUMANOIDS {
        let c = character(file);
        let map = BoneMap::new(&c, None).unwrap();
        let r = Retargeter::new(&walk().skeleton, &c, &map).unwrap();
        let f = r.facing().inverse();
        let dir = |world: &[glam::Mat4], a: &str, b: &str| {
            let p = |n: &str| {
                f * world[map.bones[bone_index(n).unwrap()].unwrap()]
                    .w_axis
                    .truncate()
            };
            (p(b) - p(a)).normalize()
        };
        let bind: Vec<glam::Mat4> = c.joints.iter().map(|j| j.bind_world).collect();
        let t = r.t_pose();
        let mut world = Vec::new();
        c.forward(&t.local, None, &mut world);
        for (a, b, want) in [
            ("LeftUpperArm", "LeftLowerArm", Vec3::X),
            ("LeftLowerArm", "LeftHand", Vec3::X),
            ("RightUpperArm", "RightLowerArm", -Vec3::X),
            ("LeftUpperLeg", "LeftLowerLeg", -Vec3::Y),
            ("RightLowerLeg", "RightFoot", -Vec3::Y),
        ] {
            let got = dir(&world, a, b);
            let deg = got.angle_between(want).to_degrees();
            assert!(deg < 1.0, "{file}: {a}->{b} is {deg:.2}° off the T-pose");
            if dir(&bind, a, b).angle_between(want).to_degrees() > 20.0 {
                bent += 1;
            }
        }
    }
    assert!(
        bent >= 2,
        "no character's bind pose was far from the T-pose ({bent})"
    );
}

#[test]
fn feet_plant_while_in_contact_and_hands_reach_scaled() {
    let c = character("RiggedFigure.glb");
    let map = BoneMap::new(&c, None).unwrap();
    let m = walk();
    let (r, poses, goals) = retarget(m, &c, &map, 0..m.frames());
    assert!(r.scale() > 0.3 && r.scale() < 1.5, "scale {}", r.scale());
    for side in 0..2 {
        let feet: Vec<_> = goals.iter().map(|g| g.feet[side].unwrap()).collect();
        let contact = feet.iter().filter(|g| g.contact).count() as f32 / feet.len() as f32;
        assert!(
            contact > 0.2 && contact < 0.95,
            "side {side}: contact {contact}"
        );
        let planted = feet.iter().filter(|g| g.anchor.is_some()).count();
        assert!(
            planted as f32 > 0.3 * feet.iter().filter(|g| g.contact).count() as f32,
            "side {side}: {planted} planted frames"
        );
        for w in feet.windows(2) {
            if let (Some(a), Some(b)) = (w[0].anchor, w[1].anchor) {
                assert!(w[1].contact, "only a foot that is down plants");
                if a.pivot == b.pivot {
                    assert_eq!(a.position, b.position, "a planted point never slides");
                }
                // The ankle's goal puts the planted point on its anchor, the foot turned as transferred.
                assert!((b.position.y - b.point.standing_y).abs() < 1e-6);
            }
            if w[1].anchor.is_none() {
                // Released or swinging: the goal eases onto the transfer, never away from it.
                let off = |g: &mocapd::retarget::LimbGoal| (g.target - g.current).length();
                assert!(
                    off(&w[1]) <= off(&w[0]) + 1e-4 || w[0].anchor.is_some(),
                    "side {side}: a released goal moves away from the transfer"
                );
            }
        }
        // Where the transfer alone lets the planted foot slide, the goal holds it.
        let slide: f32 = feet
            .iter()
            .filter(|g| g.contact)
            .map(|g| (g.current - g.target).length())
            .fold(0.0, f32::max);
        assert!(slide < 0.3 * r.scale(), "side {side}: slide {slide}");
    }
    // Hands: the performer's shoulder-to-hand reach, scaled to the character's arm.
    let g = goals[100].hands[0].unwrap();
    let mut fk = Vec::new();
    c.forward(
        &poses[100].local,
        Some((poses[100].translated_joint, poses[100].translation)),
        &mut fk,
    );
    let shoulder = fk[g.joints[0]].w_axis.truncate();
    let reach = (g.target - shoulder).length();
    let arm = (fk[g.joints[1]].w_axis.truncate() - shoulder).length()
        + (fk[g.joints[2]].w_axis.truncate() - fk[g.joints[1]].w_axis.truncate()).length();
    assert!(
        reach <= arm * 1.001 && reach > 0.3 * arm,
        "reach {reach} arm {arm}"
    );
}

#[test]
fn transfer_keeps_the_performers_bone_directions_and_floor() {
    let m = walk();
    for file in HUMANOIDS {
        let c = character(file);
        let map = BoneMap::new(&c, None).unwrap();
        let range = 0..m.frames();
        let (r, poses, _) = retarget(m, &c, &map, range.clone());
        let f = r.facing().inverse();
        let j = |b: &str| map.bones[bone_index(b).unwrap()].unwrap();
        let mut src = [mocap_solve::skeleton::WorldTransform::default(); 55];
        let mut fk = Vec::new();
        let mut worst = 0.0f32;
        let mut lowest = f32::INFINITY;
        for (k, fr) in range.clone().step_by(7).enumerate() {
            let _ = k;
            motion::frame_fk(&m.skeleton, &m.world[fr], m.root[fr], &mut src);
            let p = &poses[fr];
            c.forward(&p.local, Some((p.translated_joint, p.translation)), &mut fk);
            let cp = |b: &str| f * fk[j(b)].w_axis.truncate();
            let sp = |b: &str| src[bone_index(b).unwrap()].position;
            for (a, b) in [
                ("LeftUpperArm", "LeftLowerArm"),
                ("RightLowerArm", "RightHand"),
                ("LeftUpperLeg", "LeftLowerLeg"),
                ("RightLowerLeg", "RightFoot"),
                ("LeftLowerLeg", "LeftFoot"),
            ] {
                let got = (cp(b) - cp(a)).normalize();
                let want = (sp(b) - sp(a)).normalize();
                worst = worst.max(got.angle_between(want).to_degrees());
            }
            lowest = lowest.min(cp("LeftFoot").y.min(cp("RightFoot").y));
        }
        eprintln!(
            "{file}: worst limb {worst:.3}°, lowest foot {lowest:.4}, scale {:.3}",
            r.scale()
        );
        assert!(
            worst < 1.0,
            "{file}: a limb is {worst:.2}° off the performer's"
        );
        // The feet come down to where they stand in the T-pose (the floor), scaled to the character.
        let t = r.t_pose();
        c.forward(&t.local, None, &mut fk);
        let stand = (f * fk[j("LeftFoot")].w_axis.truncate()).y;
        eprintln!("{file}: standing foot {stand:.4}");
        assert!(
            (lowest - stand).abs() < 0.03 * r.scale(),
            "{file}: lowest foot {lowest} vs standing {stand}"
        );
    }
}
