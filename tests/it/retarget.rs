//! Retargeting onto characters: every shared character loads and maps (the Fox maps what maps), the
//! performer's own skeleton round-trips within 1e-4 rad, A-poses land on the T-pose, feet plant, mapping files
//! override, and every export passes third-party readers (Khronos glTF-Validator, three.js BVHLoader, bvhio).

use glam::{Quat, Vec3};
use mocap_solve::humanoid::{bone_index, BONES};
use mocap_solve::skeleton::rotation_angle;
use mocapd::formats::bvh::Bvh;
use mocapd::formats::character::Character;
use mocapd::recording::Take;
use mocapd::retarget::bonemap::{BoneMap, MappedBy, MappingFile};
use mocapd::retarget::motion::{self, HumanoidMotion};
use mocapd::retarget::{CharacterPose, RetargetInput, Retargeter};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::support::six_channel;
use crate::support::temp_dir;

const CHARACTERS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/characters");
const MOTION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");
const HUMANOIDS: [&str; 3] = [
    "RiggedFigure.glb",
    "CesiumMan.glb",
    "quaternius_modular_women_Soldier.glb",
];

fn character(file: &str) -> Character {
    Character::load(&Path::new(CHARACTERS).join(file)).unwrap_or_else(|e| panic!("{file}: {e:#}"))
}

/// The CMU walk as humanoid motion (read once per test binary).
fn walk() -> &'static HumanoidMotion {
    static W: OnceLock<HumanoidMotion> = OnceLock::new();
    W.get_or_init(|| {
        let p = format!("{MOTION}/cmu_max_131_01_mj_walk.bvh");
        let bvh = Bvh::from_path(Path::new(&p)).expect("clip");
        motion::from_bvh(&bvh, "walk", motion::Hinges::default()).expect("motion")
    })
}

/// Frames `range` of a motion as (root, local rotations).
fn frames(m: &HumanoidMotion, range: std::ops::Range<usize>) -> Vec<(Vec3, [Quat; 55])> {
    range
        .map(|f| {
            let mut l = [Quat::IDENTITY; 55];
            m.local(f, &mut l);
            (m.root[f], l)
        })
        .collect()
}

fn retarget(
    m: &HumanoidMotion,
    c: &Character,
    map: &BoneMap,
    range: std::ops::Range<usize>,
) -> (
    Retargeter,
    Vec<CharacterPose>,
    Vec<mocapd::retarget::IkGoals>,
) {
    let mut r = Retargeter::new(&m.skeleton, c, map).expect("retargeter");
    let mut poses = Vec::new();
    let mut goals = Vec::new();
    for (root, local) in frames(m, range) {
        let mut p = CharacterPose {
            local: Vec::new(),
            translated_joint: 0,
            translation: Vec3::ZERO,
        };
        let input = RetargetInput {
            root,
            local: &local,
            feet: None,
            dt: m.frame_time as f32,
        };
        r.step(&input, &mut p, None);
        goals.push(*r.goals());
        poses.push(p);
    }
    (r, poses, goals)
}

fn joint<'a>(c: &'a Character, map: &BoneMap, bone: &str) -> Option<&'a str> {
    map.bones[bone_index(bone).expect("bone")].map(|j| c.joints[j].name.as_str())
}

/// A BVH character with six channels per joint and `_L`/`_R` names (the convention of the non-commercial Bandai
/// Namco clips, which are not in the repository): the CMU walk rewritten in code, 30 fps, written to `dir`.
fn six_channel_character(dir: &Path) -> Character {
    let cmu = Bvh::from_path(&Path::new(MOTION).join("cmu_max_131_01_mj_walk.bvh")).unwrap();
    let (text, _) = six_channel::bandai_style(&cmu, six_channel::CMU_TO_CM, 4);
    let path = dir.join("six_channel_walk.bvh");
    std::fs::write(&path, text).unwrap();
    Character::load(&path).unwrap()
}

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

// ---------------------------------------------------------------------------------------------
// Exports, read by third-party tools

/// Where `.ci/install-checkers` put the checkers, or `None` when `MOCAPD_SKIP_CHECKERS=1`.
fn checkers() -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("third-party glTF/BVH checkers skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    let installed = dir.join("py/bvhio").is_dir()
        && dir.join("node/node_modules/gltf-validator").is_dir()
        && dir.join("node/node_modules/three").is_dir();
    assert!(
        installed,
        "third-party glTF/BVH checkers are not installed in {}: run .ci/install-checkers \
         (or set MOCAPD_SKIP_CHECKERS=1 to skip them)",
        dir.display()
    );
    Some(dir)
}

fn run_checker(dir: &Path, script: &str, files: &[PathBuf]) -> Vec<Value> {
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers");
    let mut cmd = if script.ends_with(".py") {
        let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
        let mut cmd = Command::new(python);
        cmd.env("PYTHONPATH", dir.join("py"));
        cmd
    } else {
        let mut cmd = Command::new("node");
        cmd.env("MOCAPD_CHECKERS", dir);
        cmd
    };
    let out = cmd
        .arg(scripts.join(script))
        .args(files)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    assert!(
        out.status.success(),
        "{script} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{script} printed bad JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    let a = v.as_array().expect("a report per file").clone();
    assert_eq!(a.len(), files.len());
    a
}

#[test]
fn exports_pass_the_gltf_validator_bvhloader_and_bvhio() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "exports");
    let m = walk();
    let range = 0..120;
    let nf = range.len();
    let simple = MappingFile::parse("[bones]\nHips = \"node1\"\nSpine = \"node2\"\n").unwrap();
    let rigged = MappingFile::parse("[bones]\nHips = \"Bone\"\nSpine = \"Bone.001\"\n").unwrap();
    let mut cases: Vec<(Character, Option<&MappingFile>)> = vec![
        (character("RiggedSimple.glb"), Some(&rigged)),
        (character("SimpleSkin.gltf"), Some(&simple)),
        (character("Fox.glb"), None),
        (Character::from_skeleton(&m.skeleton), None),
        (six_channel_character(&d), None),
    ];
    for f in HUMANOIDS {
        cases.push((character(f), None));
    }
    let mut gltfs = Vec::new();
    let mut bvhs = Vec::new();
    let mut ours = Vec::new();
    for (k, (c, file)) in cases.iter().enumerate() {
        let map = BoneMap::new(c, *file).unwrap_or_else(|e| panic!("{}: {e:#}", c.name));
        let (_, poses, _) = retarget(m, c, &map, range.clone());
        for ext in ["glb", "gltf"] {
            if ext == "gltf" && k % 2 == 1 {
                continue;
            }
            let out = d.join(format!("{k}-{}.{ext}", c.name));
            let info =
                mocapd::formats::gltf_export::write(c, &poses, m.frame_time, "walk", &out).unwrap();
            assert_eq!(info.frames, nf);
            gltfs.push(out);
        }
        let (bvh, _) = mocapd::offline::export::character_bvh(c, &poses, m.frame_time).unwrap();
        let out = d.join(format!("{k}-{}.bvh", c.name));
        let text = bvh.write();
        std::fs::write(&out, &text).unwrap();
        ours.push(Bvh::parse(&text).unwrap());
        bvhs.push(out);
    }
    let Some(dir) = checkers() else { return };
    for r in run_checker(&dir, "gltf_validate.mjs", &gltfs) {
        assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
        assert!(r["animations"].as_u64().unwrap() >= 1, "{}", r["file"]);
    }
    // The exported animation re-reads with our own loader onto the same joints.
    for g in &gltfs {
        let back = Character::load(g).unwrap();
        assert!(back.len() >= 2);
    }
    for (r, b) in run_checker(&dir, "bvh_three.mjs", &bvhs).iter().zip(&ours) {
        assert_eq!(
            r["problems"].as_array().unwrap().len(),
            0,
            "{}: {}",
            r["file"],
            r["problems"]
        );
        assert_eq!(r["times"], serde_json::json!([nf]), "{}", r["file"]);
        assert_eq!(r["tracks"].as_u64().unwrap() as usize, 2 * b.joints.len());
        let dur = r["duration"].as_f64().unwrap();
        assert!(
            (dur - (nf - 1) as f64 * m.frame_time).abs() < 1e-3,
            "{}: {dur}",
            r["file"]
        );
    }
    for (r, b) in run_checker(&dir, "bvh_check.py", &bvhs).iter().zip(&ours) {
        assert!(r.get("error").is_none(), "{}: {}", r["file"], r["error"]);
        assert_eq!(r["frames"].as_u64().unwrap() as usize, nf, "{}", r["file"]);
        assert_eq!(r["joints"].as_u64().unwrap() as usize, b.joints.len());
        // bvhio's forward kinematics agree with ours.
        let mut fk = Vec::new();
        for f in [0, nf - 1] {
            b.world_pose(f, &mut fk);
            let size = fk
                .iter()
                .map(|p| p.1.length())
                .fold(0.0f32, f32::max)
                .max(1e-3);
            for (j, (_, p)) in b.joints.iter().zip(&fk) {
                let v = &r["positions"][f.to_string()][&j.name];
                let q = Vec3::new(
                    v[0].as_f64().unwrap() as f32,
                    v[1].as_f64().unwrap() as f32,
                    v[2].as_f64().unwrap() as f32,
                );
                assert!(
                    (q - *p).length() < 1e-3 * size,
                    "{}: {} at frame {f}: bvhio {q} vs ours {p}",
                    r["file"],
                    j.name
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(d);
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

#[test]
fn retarget_command_writes_glb_and_bvh_and_prints_the_report() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "cli");
    let clip = format!("{MOTION}/cmu_max_jumping_jacks.bvh");
    let figure = format!("{CHARACTERS}/RiggedFigure.glb");
    let map = d.join("map.toml");
    std::fs::write(&map, "[bones]\nLeftToes = \"\"\n").unwrap();
    for out in [d.join("jj.glb"), d.join("jj.bvh")] {
        let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["retarget", &clip, "--character", &figure, "--out"])
            .arg(&out)
            .arg("--map")
            .arg(&map)
            .output()
            .unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        assert!(o.status.success(), "{stderr}");
        assert!(stdout.contains("mapping onto RiggedFigure"), "{stdout}");
        assert!(
            stdout.contains("LeftUpperArm") && stdout.contains("arm_joint_L_1"),
            "{stdout}"
        );
        assert!(
            stdout.contains("unfilled:") && stdout.contains("LeftToes"),
            "{stdout}"
        );
        assert!(stderr.contains("125 frames"), "{stderr}");
    }
    let bvh = Bvh::from_path(&d.join("jj.bvh")).unwrap();
    assert_eq!(bvh.num_frames(), 125);
    assert_eq!(bvh.joints[0].name, "torso_joint_1");
    let back = Character::load(&d.join("jj.glb")).unwrap();
    assert_eq!(back.len(), 19);
    // A wrong output extension is refused before anything is written.
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["retarget", &clip, "--character", &figure, "--out"])
        .arg(d.join("jj.obj"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains(".glb, .gltf, .bvh, .fbx or .vrm"));
    assert!(!d.join("jj.obj").exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn replay_exports_a_take_on_a_character() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("retarget", "replay");
    let take = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-walk.mcap");
    let out = d.join("walk.glb");
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(["replay", take, "--character"])
        .arg(format!("{CHARACTERS}/CesiumMan.glb"))
        .arg("--export")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("mapping onto CesiumMan"));
    let c = Character::load(&out).unwrap();
    let mocapd::formats::character::CharacterSource::Gltf { document, .. } = &c.source else {
        panic!("not glTF")
    };
    let anims = document["animations"].as_array().unwrap();
    assert_eq!(anims.len(), 2, "CesiumMan's own animation plus ours");
    let ours = &anims[1];
    let t = &document["accessors"][ours["samplers"][0]["input"].as_u64().unwrap() as usize];
    let frames = t["count"].as_u64().unwrap();
    assert!(stderr.contains(&format!("{frames} frames")), "{stderr}");
    assert!(frames > 240, "{frames} frames");
    assert_eq!(
        ours["channels"].as_array().unwrap().len(),
        c.len() + 1,
        "a rotation per joint and the root translation"
    );
    let _ = std::fs::remove_dir_all(d);
}

/// `N frames` in a command's stderr line about `out`.
fn frames_written(stderr: &str, out: &Path) -> usize {
    let name = out.display().to_string();
    let line = stderr
        .lines()
        .find(|l| l.starts_with(&format!("{name}: ")) && l.contains(" frames"))
        .unwrap_or_else(|| panic!("no frame count for {name} in:\n{stderr}"));
    line[name.len() + 2..]
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"))
}

fn mocapd(args: &[&std::ffi::OsStr]) -> (String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "mocapd {args:?}: {stderr}");
    (stdout, stderr)
}

#[test]
fn command_exports_through_ik_pass_the_checkers() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
                                          // Every entry point now retargets through the IK stage: `retarget`, `replay --character` and the live
                                          // `demo --character --export`; their files must still pass the validator and the BVH readers.
    let d = temp_dir("retarget", "cli-ik");
    let walk_bvh = format!("{MOTION}/cmu_max_131_01_mj_walk.bvh");
    let take = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/exo1-walk.mcap");
    let ch = |f: &str| std::ffi::OsString::from(format!("{CHARACTERS}/{f}"));
    let os = |s: &str| std::ffi::OsString::from(s);
    let mut gltfs = Vec::new();
    let mut bvhs = Vec::new();
    let mut run = |args: Vec<std::ffi::OsString>, out: PathBuf| {
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let (stdout, stderr) = mocapd(&refs);
        let n = frames_written(&stderr, &out);
        let both = format!("{stdout}{stderr}");
        assert!(both.contains("mapping onto "), "{both}");
        assert!(both.contains("retarget quality on"), "{both}");
        assert!(both.contains("two-bone solves"), "{both}");
        if out.extension().unwrap() == "bvh" {
            bvhs.push((out, n));
        } else {
            gltfs.push((out, n));
        }
    };
    for (character, ext) in [
        ("quaternius_modular_women_Soldier.glb", "glb"),
        ("RiggedFigure.glb", "bvh"),
    ] {
        let out = d.join(format!("walk-{ext}.{ext}"));
        run(
            vec![
                os("retarget"),
                os(&walk_bvh),
                os("--character"),
                ch(character),
                os("--out"),
                out.clone().into(),
            ],
            out,
        );
    }
    for (character, ext) in [("CesiumMan.glb", "gltf"), ("RiggedFigure.glb", "bvh")] {
        let out = d.join(format!("replay-{ext}.{ext}"));
        run(
            vec![
                os("replay"),
                os(take),
                os("--character"),
                ch(character),
                os("--export"),
                out.clone().into(),
            ],
            out,
        );
    }
    let out = d.join("demo.glb");
    run(
        vec![
            os("demo"),
            os("--seconds"),
            os("2.5"),
            os("--record"),
            d.join("demo.mcap").into(),
            os("--character"),
            ch("CesiumMan.glb"),
            os("--export"),
            out.clone().into(),
        ],
        out.clone(),
    );
    let back = Character::load(&out).unwrap();
    let mocapd::formats::character::CharacterSource::Gltf { document, .. } = &back.source else {
        panic!("not glTF")
    };
    assert_eq!(document["animations"].as_array().unwrap().len(), 2);
    let Some(dir) = checkers() else { return };
    let files: Vec<PathBuf> = gltfs.iter().map(|g| g.0.clone()).collect();
    for (r, (_, n)) in run_checker(&dir, "gltf_validate.mjs", &files)
        .iter()
        .zip(&gltfs)
    {
        assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
        assert!(r["animations"].as_u64().unwrap() >= 1);
        assert!(*n > 100, "{}: {n} frames", r["file"]);
    }
    let files: Vec<PathBuf> = bvhs.iter().map(|b| b.0.clone()).collect();
    for (r, (_, n)) in run_checker(&dir, "bvh_three.mjs", &files).iter().zip(&bvhs) {
        assert_eq!(
            r["problems"].as_array().unwrap().len(),
            0,
            "{}",
            r["problems"]
        );
        assert_eq!(r["times"], serde_json::json!([n]), "{}", r["file"]);
    }
    for (r, (_, n)) in run_checker(&dir, "bvh_check.py", &files).iter().zip(&bvhs) {
        assert!(r.get("error").is_none(), "{}: {}", r["file"], r["error"]);
        assert_eq!(r["frames"].as_u64().unwrap() as usize, *n, "{}", r["file"]);
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn run_retargets_a_live_suit_onto_a_character() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
                                          // A virtual suit (the bundled walk's bytes, in real time) on a pseudo-terminal; `mocapd run` opens the
                                          // other end by its path, retargets every pose live and writes the character take at the end.
    use crate::support::suit::{pty_pair, VirtualSuit};
    use mocap_drivers::exo1::EmulatorConfig;
    use mocap_drivers::SerialTransport;
    let d = temp_dir("retarget", "run");
    let take = Take::open(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/recordings/exo1-walk.mcap"
    )))
    .unwrap();
    let dev = take.devices.iter().find(|d| d.name == "exo").unwrap();
    let (descriptor, samples) =
        mocapd::capture::suit_session(dev.raw.iter().map(|(_, b)| b.as_slice())).unwrap();
    let (suit, port) = pty_pair();
    let path = serialport::SerialPort::name(&port).expect("pty path");
    let cfg = EmulatorConfig {
        descriptor,
        realtime: true,
        ..EmulatorConfig::default()
    };
    let emulator = VirtualSuit::spawn(SerialTransport::from_tty(suit), samples, false, cfg);
    let out = d.join("live.bvh");
    let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args([
            "run",
            "--exo",
            &path,
            "--seconds",
            "2.5",
            "--quiet",
            "--character",
        ])
        .arg(format!("{CHARACTERS}/RiggedFigure.glb"))
        .arg("--export")
        .arg(&out)
        .output()
        .unwrap();
    let _ = emulator.finish_with_transport();
    drop(port);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    // --quiet: no mapping report or figures, only the take.
    assert!(!stderr.contains("retarget quality"), "{stderr}");
    let bvh = Bvh::from_path(&out).unwrap();
    assert!(bvh.num_frames() > 240, "{} frames", bvh.num_frames());
    assert_eq!(bvh.joints[0].name, "torso_joint_1");
    let _ = std::fs::remove_dir_all(d);
}
