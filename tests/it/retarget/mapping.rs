//! Every shared character loads and maps across conventions, the Fox maps what maps, and mapping files override.

use super::*;
use crate::support::temp_dir;
use glam::Vec3;
use mocap_solve::humanoid::bone_index;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::{BoneMap, MappedBy, MappingFile};
use std::path::Path;

#[test]
fn every_character_loads_with_its_hierarchy() {
    let expect = [
        ("RiggedSimple.glb", 2, true),
        ("RiggedFigure.glb", 19, true),
        ("CesiumMan.glb", 19, true),
        ("Fox.glb", 24, false),
        ("quaternius_modular_women_Soldier.glb", 51, true),
        ("SimpleSkin.gltf", 2, false),
    ];
    for (file, n, z_up) in expect {
        let c = character(file);
        assert_eq!(c.len(), n, "{file}: joints");
        assert!(c.joints[0].parent.is_none(), "{file}: root first");
        for (i, j) in c.joints.iter().enumerate().skip(1) {
            assert!(
                j.parent.unwrap() < i,
                "{file}: {} before its parent",
                j.name
            );
        }
        // The Z-up COLLADA exports hang from a matrix root that turns Z up into Y up.
        let up = c.root_transform.transform_vector3(Vec3::Z);
        assert_eq!(
            up.y > 0.9,
            z_up,
            "{file}: root transform {:?}",
            c.root_transform
        );
    }
    // Humanoids stand up in the world (Y up) in their bind pose, whatever their file's axes.
    for file in HUMANOIDS {
        let c = character(file);
        let map = BoneMap::new(&c, None).unwrap();
        let y = |b: &str| {
            c.joints[map.bones[bone_index(b).unwrap()].unwrap()]
                .bind_position()
                .y
        };
        assert!(y("Head") > y("Hips") && y("Hips") > y("LeftFoot"), "{file}");
    }
}

#[test]
fn mapping_finds_the_humanoid_across_conventions() {
    // COLLADA2GLTF numeric names: structure and chain positions.
    let c = character("RiggedFigure.glb");
    let m = BoneMap::new(&c, None).unwrap();
    for (b, j) in [
        ("Hips", "torso_joint_1"),
        ("LeftUpperArm", "arm_joint_L_1"),
        ("LeftLowerArm", "arm_joint_L_2"),
        ("LeftHand", "arm_joint_L_3"),
        ("RightHand", "arm_joint_R_3"),
        ("LeftUpperLeg", "leg_joint_L_1"),
        ("LeftLowerLeg", "leg_joint_L_2"),
        ("LeftFoot", "leg_joint_L_3"),
        ("LeftToes", "leg_joint_L_5"),
        ("RightFoot", "leg_joint_R_3"),
        ("Neck", "neck_joint_1"),
        ("Head", "neck_joint_2"),
    ] {
        assert_eq!(joint(&c, &m, b), Some(j), "RiggedFigure {b}");
    }
    let r = m.report(&c);
    assert_eq!(r.chains.len(), 1, "{}", r.to_text());
    assert_eq!(r.chains[0].1, ["torso_joint_2", "torso_joint_3"]);
    assert!(r.unmapped_joints.is_empty(), "{}", r.to_text());
    assert!(r.unfilled_bones.contains(&"LeftIndexProximal".to_string()));

    // The same convention with Skeleton_ prefixes and COLLADA's renamed duplicates.
    let c = character("CesiumMan.glb");
    let m = BoneMap::new(&c, None).unwrap();
    for (b, j) in [
        ("Hips", "Skeleton_torso_joint_1"),
        ("LeftUpperArm", "Skeleton_arm_joint_L__4_"),
        ("LeftHand", "Skeleton_arm_joint_L__2_"),
        ("RightUpperArm", "Skeleton_arm_joint_R"),
        ("RightHand", "Skeleton_arm_joint_R__3_"),
        ("LeftFoot", "leg_joint_L_3"),
        ("Head", "Skeleton_neck_joint_2"),
    ] {
        assert_eq!(joint(&c, &m, b), Some(j), "CesiumMan {b}");
    }

    // Blender .L/.R names (Quaternius), fingers included.
    let c = character("quaternius_modular_women_Soldier.glb");
    let m = BoneMap::new(&c, None).unwrap();
    for (b, j) in [
        ("Hips", "Hips"),
        ("Spine", "Abdomen"),
        ("Chest", "Torso"),
        ("UpperChest", "Chest"),
        ("Neck", "Neck"),
        ("LeftShoulder", "Shoulder.L"),
        ("LeftUpperArm", "UpperArm.L"),
        ("RightLowerArm", "LowerArm.R"),
        ("LeftThumbProximal", "Thumb1.L"),
        ("LeftIndexDistal", "Index3.L"),
        ("RightLittleProximal", "Pinky1.R"),
        ("RightRingIntermediate", "Ring2.R"),
        ("LeftFoot", "Foot.L"),
    ] {
        assert_eq!(joint(&c, &m, b), Some(j), "Soldier {b}");
    }
    let r = m.report(&c);
    assert_eq!(r.unmapped_joints, ["Root"], "{}", r.to_text());
    assert!(r
        .mapped
        .iter()
        .any(|(b, _, h)| b == "LeftThumbProximal" && *h == MappedBy::Name));

    // BVH characters: CMU (LeftHip = upper leg, LeftShoulder = upper arm) and Bandai-style (_L/_R).
    let cmu = Character::load(Path::new(&format!("{MOTION}/cmu_max_jumping_jacks.bvh"))).unwrap();
    let m = BoneMap::new(&cmu, None).unwrap();
    for (b, j) in [
        ("LeftUpperLeg", "LeftHip"),
        ("LeftShoulder", "LeftCollar"),
        ("LeftUpperArm", "LeftShoulder"),
        ("LeftHand", "LeftWrist"),
        ("RightToes", "RightToe"),
    ] {
        assert_eq!(joint(&cmu, &m, b), Some(j), "CMU {b}");
    }
    let bandai = six_channel_character(&temp_dir("retarget", "six-channel-map"));
    let m = BoneMap::new(&bandai, None).unwrap();
    for (b, j) in [("LeftUpperArm", "UpperArm_L"), ("RightToes", "Toes_R")] {
        assert_eq!(joint(&bandai, &m, b), Some(j), "Bandai {b}");
    }
    // Every mapped left limb is on the character's left (+X in its facing frame).
    for file in HUMANOIDS {
        let c = character(file);
        let m = BoneMap::new(&c, None).unwrap();
        let f = mocapd::retarget::facing_from_bind(&c).inverse();
        let x =
            |b: &str| (f * c.joints[m.bones[bone_index(b).unwrap()].unwrap()].bind_position()).x;
        assert!(x("LeftHand") > x("RightHand"), "{file}: hands");
        assert!(x("LeftFoot") > x("RightFoot"), "{file}: feet");
    }
}

#[test]
fn fox_maps_what_maps_and_reports_the_rest() {
    let c = character("Fox.glb");
    let map = BoneMap::new(&c, None).unwrap();
    let r = map.report(&c);
    let text = r.to_text();
    assert_eq!(joint(&c, &map, "Hips"), Some("b_Hip_01"), "{text}");
    assert_eq!(
        joint(&c, &map, "LeftFoot"),
        Some("b_LeftFoot01_017"),
        "{text}"
    );
    assert_eq!(
        joint(&c, &map, "RightHand"),
        Some("b_RightHand_08"),
        "{text}"
    );
    for tail in ["b_Tail01_012", "b_Tail02_013", "b_Tail03_014", "_rootJoint"] {
        assert!(
            r.unmapped_joints.iter().any(|j| j == tail),
            "{tail}: {text}"
        );
    }
    assert!(r.unfilled_bones.iter().any(|b| b == "LeftThumbProximal"));
    // Retargeting a human walk onto it runs and gives finite rotations.
    let (_, poses, _) = retarget(walk(), &c, &map, 0..60);
    assert!(poses.iter().all(|p| p
        .local
        .iter()
        .all(|q| q.is_finite() && (q.length() - 1.0).abs() < 1e-4)));
}

#[test]
fn mapping_files_override_and_are_checked() {
    let c = character("RiggedFigure.glb");
    let f = MappingFile::parse(
        "[bones]\nLeftToes = \"\"\nSpine = \"torso_joint_2\"\nUpperChest = \"torso_joint_3\"\n\
         [pose]\nrest = \"auto\"\n[pose.rotations]\nneck_joint_2 = [0.0, 0.0, 0.0, 1.0]\n",
    )
    .unwrap();
    let m = BoneMap::new(&c, Some(&f)).unwrap();
    let r = m.report(&c);
    assert!(r.chains.is_empty(), "{}", r.to_text());
    assert!(r.unfilled_bones.iter().any(|b| b == "LeftToes"));
    assert!(r.unmapped_joints.iter().any(|j| j == "leg_joint_L_5"));
    assert!(r
        .mapped
        .iter()
        .any(|(b, j, h)| b == "UpperChest" && j == "torso_joint_3" && *h == MappedBy::File));
    assert_eq!(m.pose.rotations.len(), 1);
    let e = BoneMap::new(
        &c,
        Some(&MappingFile::parse("[bones]\nHead = \"no_such_joint\"\n").unwrap()),
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("no_such_joint"), "{e:#}");
    // A bad `rest` is refused as the file is read.
    let e = MappingFile::parse("[pose]\nrest = \"sideways\"\n").unwrap_err();
    assert!(format!("{e:#}").contains("sideways"), "{e:#}");
    // A two-bone rig maps only through a file.
    let s = character("SimpleSkin.gltf");
    assert!(BoneMap::new(&s, None).is_err());
}
