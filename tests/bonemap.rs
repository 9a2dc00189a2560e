//! Bone mapping (issue 12): the structure alone maps every shared humanoid as the names do, names map across
//! rig conventions with helper joints in the way, VRM files map from their extensions, and a mapping that
//! misses core bones is an error unless `--partial`.

use glam::Vec3;
use mocapd::bonemap::{BoneMap, MappedBy, CORE};
use mocapd::character::Character;
use mocapd::humanoid::BONES;
use std::path::Path;

fn load(path: &str) -> Character {
    Character::load(Path::new(path)).unwrap_or_else(|e| panic!("{path}: {e:#}"))
}

fn renamed(c: &Character) -> Character {
    let mut r = c.clone();
    for (i, j) in r.joints.iter_mut().enumerate() {
        j.name = format!("joint_{i:03}");
    }
    r
}

#[test]
fn structure_alone_maps_every_shared_humanoid_as_the_names_do() {
    let cases: &[(&str, bool)] = &[
        // (file, five-finger hands)
        ("characters/RiggedFigure.glb", false),
        ("characters/CesiumMan.glb", false),
        ("characters/quaternius_modular_women_Soldier.glb", true),
        ("motion/cmu_max_131_01_mj_walk.bvh", false),
        ("motion/cmu_max_jumping_jacks.bvh", false),
        ("motion/animdraw_fair1_zombie.bvh", false),
        ("motion/animdraw_fair1_wave_hello.bvh", false),
    ];
    for &(file, fingers) in cases {
        let path = format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR"));
        let c = load(&path);
        let named = BoneMap::new(&c, None).unwrap_or_else(|e| panic!("{file}: {e:#}"));
        let text = named.report(&c).to_text();
        eprintln!("{file}\n{text}");
        assert!(named.missing_core().is_empty(), "{file}: {text}");
        let r = renamed(&c);
        let blind = BoneMap::new(&r, None).unwrap_or_else(|e| panic!("{file} renamed: {e:#}"));
        assert!(
            blind.missing_core().is_empty(),
            "{file} renamed: {}",
            blind.report(&r).to_text()
        );
        let mut bones: Vec<usize> = CORE.to_vec();
        bones.extend([3, 20, 24]);
        if fingers {
            bones.extend(25..55);
        }
        for b in bones {
            assert_eq!(
                blind.bones[b],
                named.bones[b],
                "{file}: {} by structure {:?}, by name {:?}",
                BONES[b],
                blind.bones[b].map(|j| &c.joints[j].name),
                named.bones[b].map(|j| &c.joints[j].name)
            );
        }
        assert_eq!(blind.chains, named.chains, "{file}: chains");
        assert_eq!(blind.absent, named.absent, "{file}: absent");
        // Renamed, every bone is the structure's; named, the core ones are the names' where they fit.
        assert!(blind
            .how
            .iter()
            .flatten()
            .all(|h| *h == MappedBy::Structure));
    }
}

// ---------------------------------------------------------------------------------------------
// Names across conventions, on skeletons built from a template with helper joints in the way

/// A template joint: its role, its parent's role, its rest position (metres, Y up, facing +Z, left +X).
struct Role {
    role: String,
    parent: Option<String>,
    pos: Vec3,
}

/// The template body: `side` roles end in `.l`/`.r`; `a_pose` lowers the arms 40°; `upper_chest` adds a
/// third spine joint; helpers: twist leaves, pole targets, metacarpals, in-series twist segments (Rigify).
struct Template {
    a_pose: bool,
    upper_chest: bool,
    metacarpals: bool,
    serial_twist: bool,
    root: bool,
}

fn template(t: &Template) -> Vec<Role> {
    let mut v: Vec<Role> = Vec::new();
    let mut add = |role: &str, parent: Option<&str>, pos: Vec3| {
        v.push(Role {
            role: role.into(),
            parent: parent.map(|p| p.into()),
            pos,
        })
    };
    let hips_parent = if t.root {
        add("root", None, Vec3::ZERO);
        Some("root")
    } else {
        None
    };
    add("hips", hips_parent, Vec3::new(0.0, 1.0, 0.0));
    add("spine", Some("hips"), Vec3::new(0.0, 1.1, -0.01));
    add("chest", Some("spine"), Vec3::new(0.0, 1.25, -0.01));
    let top = if t.upper_chest {
        add("upperchest", Some("chest"), Vec3::new(0.0, 1.38, -0.01));
        "upperchest"
    } else {
        "chest"
    };
    add("neck", Some(top), Vec3::new(0.0, 1.5, 0.0));
    add("head", Some("neck"), Vec3::new(0.0, 1.6, 0.01));
    for (s, x) in [("l", 1.0f32), ("r", -1.0)] {
        let r = |n: &str| format!("{n}.{s}");
        let shoulder = Vec3::new(0.15 * x, 1.42, 0.0);
        // The arm from the shoulder outwards, lowered in an A-pose.
        let arm = |d: f32, y: f32, z: f32| {
            let (c, sn) = if t.a_pose {
                (40f32.to_radians().cos(), 40f32.to_radians().sin())
            } else {
                (1.0, 0.0)
            };
            let out = d * c - y * sn;
            let up = d * sn + y * c;
            shoulder + Vec3::new(out * x, up, z)
        };
        add(&r("clavicle"), Some(top), Vec3::new(0.03 * x, 1.42, 0.02));
        add(&r("upperarm"), Some(&r("clavicle")), arm(0.0, 0.0, 0.0));
        let lower_parent = if t.serial_twist {
            add(
                &r("upperarm_seg"),
                Some(&r("upperarm")),
                arm(0.13, 0.0, 0.0),
            );
            r("upperarm_seg")
        } else {
            add(
                &r("upperarm_twist"),
                Some(&r("upperarm")),
                arm(0.13, 0.0, 0.0),
            );
            r("upperarm")
        };
        add(&r("lowerarm"), Some(&lower_parent), arm(0.27, 0.0, -0.01));
        let hand_parent = if t.serial_twist {
            add(
                &r("lowerarm_seg"),
                Some(&r("lowerarm")),
                arm(0.39, 0.0, 0.0),
            );
            r("lowerarm_seg")
        } else {
            add(
                &r("lowerarm_twist"),
                Some(&r("lowerarm")),
                arm(0.39, 0.0, 0.0),
            );
            r("lowerarm")
        };
        add(&r("hand"), Some(&hand_parent), arm(0.51, 0.0, 0.0));
        for (f, z) in [
            ("index", 0.03f32),
            ("middle", 0.01),
            ("ring", -0.01),
            ("little", -0.03),
        ] {
            let mut parent = r("hand");
            if t.metacarpals {
                add(&r(&format!("{f}0")), Some(&parent), arm(0.53, 0.0, z * 0.5));
                parent = r(&format!("{f}0"));
            }
            for k in 1..=3 {
                let role = r(&format!("{f}{k}"));
                add(&role, Some(&parent), arm(0.59 + 0.03 * k as f32, 0.0, z));
                parent = role;
            }
        }
        let mut parent = r("hand");
        for k in 1..=3 {
            let role = r(&format!("thumb{k}"));
            let d = 0.53 + 0.025 * k as f32;
            add(
                &role,
                Some(&parent),
                arm(d, -0.01 * k as f32, 0.03 + 0.02 * k as f32),
            );
            parent = role;
        }
        add(&r("upperleg"), Some("hips"), Vec3::new(0.1 * x, 0.95, 0.0));
        let knee_parent = if t.serial_twist {
            add(
                &r("upperleg_seg"),
                Some(&r("upperleg")),
                Vec3::new(0.1 * x, 0.74, 0.01),
            );
            r("upperleg_seg")
        } else {
            add(
                &r("upperleg_twist"),
                Some(&r("upperleg")),
                Vec3::new(0.1 * x, 0.74, 0.01),
            );
            r("upperleg")
        };
        add(
            &r("lowerleg"),
            Some(&knee_parent),
            Vec3::new(0.1 * x, 0.52, 0.02),
        );
        let foot_parent = if t.serial_twist {
            add(
                &r("lowerleg_seg"),
                Some(&r("lowerleg")),
                Vec3::new(0.1 * x, 0.3, 0.01),
            );
            r("lowerleg_seg")
        } else {
            r("lowerleg")
        };
        add(
            &r("foot"),
            Some(&foot_parent),
            Vec3::new(0.1 * x, 0.08, 0.0),
        );
        add(&r("toes"), Some(&r("foot")), Vec3::new(0.1 * x, 0.01, 0.12));
        // An IK pole target in front of the knee, hanging from the hips.
        add(&r("pole"), Some("hips"), Vec3::new(0.1 * x, 0.52, 0.5));
    }
    v
}

/// The humanoid bone a template role plays.
fn bone_of(role: &str) -> Option<&'static str> {
    let (base, side) = match role.split_once('.') {
        Some((b, "l")) => (b, "Left"),
        Some((b, _)) => (b, "Right"),
        None => (role, ""),
    };
    let name = match base {
        "hips" => "Hips",
        "spine" => "Spine",
        "chest" => "Chest",
        "upperchest" => "UpperChest",
        "neck" => "Neck",
        "head" => "Head",
        "clavicle" => "Shoulder",
        "upperarm" => "UpperArm",
        "lowerarm" => "LowerArm",
        "hand" => "Hand",
        "upperleg" => "UpperLeg",
        "lowerleg" => "LowerLeg",
        "foot" => "Foot",
        "toes" => "Toes",
        _ => {
            let (f, k) = base.split_at(base.len() - 1);
            let seg = match k {
                "1" => "Proximal",
                "2" => "Intermediate",
                "3" => "Distal",
                _ => return None,
            };
            let finger = match f {
                "thumb" => "Thumb",
                "index" => "Index",
                "middle" => "Middle",
                "ring" => "Ring",
                "little" => "Little",
                _ => return None,
            };
            return BONES
                .iter()
                .copied()
                .find(|b| *b == format!("{side}{finger}{seg}"));
        }
    };
    BONES
        .iter()
        .copied()
        .find(|b| *b == format!("{side}{name}"))
}

/// A character from the template with a convention's names.
fn build(roles: &[Role], name: &dyn Fn(&str, &str, &str) -> String) -> Character {
    use mocapd::character::{CharacterJoint, CharacterSource, Trs};
    let mut joints: Vec<CharacterJoint> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for r in roles {
        let (base, side) = r.role.split_once('.').unwrap_or((&r.role, ""));
        let parent = r.parent.as_ref().map(|p| index[p.as_str()]);
        let ppos = parent.map(|p: usize| roles[p].pos).unwrap_or(Vec3::ZERO);
        let rest = Trs {
            translation: r.pos - ppos,
            ..Trs::default()
        };
        index.insert(r.role.as_str(), joints.len());
        joints.push(CharacterJoint {
            name: name(base, side, &r.role),
            parent,
            node: None,
            skinned: true,
            rest,
            bind_local: rest,
            bind_world: glam::Mat4::from_translation(r.pos),
            tail: None,
        });
    }
    Character {
        name: "built".into(),
        joints,
        root_transform: glam::Mat4::IDENTITY,
        source: CharacterSource::Skeleton,
    }
}

fn cap(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
        .unwrap_or_default()
}

/// The part of a role in a convention's vocabulary: (clavicle, upper arm, lower arm, hand, thigh, shin,
/// foot, toes, finger stem, twist word, pole word, metacarpal word).
type Vocab = [&'static str; 12];

fn part<'a>(v: &'a Vocab, base: &'a str) -> (String, Option<u32>) {
    let digit = base.chars().last().and_then(|c| c.to_digit(10));
    let stem = base.trim_end_matches(|c: char| c.is_ascii_digit());
    let p = match stem {
        "clavicle" => v[0],
        "upperarm" => v[1],
        "lowerarm" => v[2],
        "hand" => v[3],
        "upperleg" => v[4],
        "lowerleg" => v[5],
        "foot" => v[6],
        "toes" => v[7],
        other => other,
    };
    (p.to_string(), digit)
}

#[test]
fn names_map_every_convention_with_helpers_in_the_way() {
    // Each convention names a role (base without side, side "l"/"r"/"", the full role).
    type Namer = Box<dyn Fn(&str, &str, &str) -> String>;
    let helper = |base: &str| -> Option<(&'static str, String)> {
        // (kind, the limb it belongs to)
        for (suffix, kind) in [("_twist", "twist"), ("_seg", "seg")] {
            if let Some(limb) = base.strip_suffix(suffix) {
                return Some((kind, limb.to_string()));
            }
        }
        (base == "pole").then(|| ("pole", "knee".to_string()))
    };
    let _ = helper;
    let conventions: Vec<(&str, Namer)> = vec![
        (
            "UpperArmL (suffix, no separator)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let v: Vocab = [
                    "Shoulder",
                    "UpperArm",
                    "LowerArm",
                    "Hand",
                    "UpperLeg",
                    "LowerLeg",
                    "Foot",
                    "Toes",
                    "",
                    "Twist",
                    "KneePole",
                    "Metacarpal",
                ];
                named(b, &v, &|p: &str| format!("{p}{sd}"))
            }),
        ),
        (
            "L_UpperArm (prefix)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let v: Vocab = [
                    "Clavicle",
                    "UpperArm",
                    "ForeArm",
                    "Hand",
                    "Thigh",
                    "Calf",
                    "Foot",
                    "Toe",
                    "",
                    "_Twist",
                    "Knee_Target",
                    "_Meta",
                ];
                named(b, &v, &|p: &str| {
                    if sd.is_empty() {
                        p.to_string()
                    } else {
                        format!("{sd}_{p}")
                    }
                })
            }),
        ),
        (
            "upperarm_l (Unreal)",
            Box::new(|b: &str, s: &str, _: &str| {
                let v: Vocab = [
                    "clavicle",
                    "upperarm",
                    "lowerarm",
                    "hand",
                    "thigh",
                    "calf",
                    "foot",
                    "ball",
                    "_0",
                    "_twist_01",
                    "ik_knee_target",
                    "_metacarpal",
                ];
                let spine = match b {
                    "hips" => Some("pelvis".to_string()),
                    "spine" => Some("spine_01".into()),
                    "chest" => Some("spine_02".into()),
                    "upperchest" => Some("spine_03".into()),
                    "neck" => Some("neck_01".into()),
                    _ => None,
                };
                spine.unwrap_or_else(|| {
                    named(b, &v, &|p: &str| {
                        if s.is_empty() {
                            p.to_lowercase()
                        } else {
                            format!("{}_{s}", p.to_lowercase())
                        }
                    })
                })
            }),
        ),
        (
            "Arm.L (Blender)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let v: Vocab = [
                    "Shoulder", "Arm", "Forearm", "Hand", "Thigh", "Shin", "Foot", "Toe", ".0",
                    ".Twist", "Knee.IK", ".Palm",
                ];
                named(b, &v, &|p: &str| {
                    if sd.is_empty() {
                        p.to_string()
                    } else {
                        format!("{p}.{sd}")
                    }
                })
            }),
        ),
        (
            "DEF-upper_arm.L (Rigify)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let spine = match b {
                    "hips" => Some("DEF-spine".to_string()),
                    "spine" => Some("DEF-spine.001".into()),
                    "chest" => Some("DEF-spine.002".into()),
                    "upperchest" => Some("DEF-spine.003".into()),
                    "neck" => Some("DEF-spine.004".into()),
                    "head" => Some("DEF-spine.006".into()),
                    _ => None,
                };
                if let Some(n) = spine {
                    return n;
                }
                if b == "pole" {
                    return format!("MCH-thigh_ik_target.{sd}");
                }
                if let Some(limb) = b.strip_suffix("_seg") {
                    let p = match limb {
                        "upperarm" => "upper_arm",
                        "lowerarm" => "forearm",
                        "upperleg" => "thigh",
                        _ => "shin",
                    };
                    return format!("DEF-{p}.{sd}.001");
                }
                let v: Vocab = [
                    "shoulder",
                    "upper_arm",
                    "forearm",
                    "hand",
                    "thigh",
                    "shin",
                    "foot",
                    "toe",
                    ".0",
                    "",
                    "",
                    "palm",
                ];
                let f = |p: &str| format!("DEF-{p}.{sd}");
                match b.trim_end_matches(|c: char| c.is_ascii_digit()) {
                    "index" | "middle" | "ring" | "little" => {
                        let (stem, k) = part(&v, b);
                        let stem = if stem == "little" {
                            "pinky".into()
                        } else {
                            stem
                        };
                        if k == Some(0) {
                            format!(
                                "DEF-palm.0{}.{sd}",
                                ["index", "middle", "ring", "pinky"]
                                    .iter()
                                    .position(|x| *x == stem)
                                    .unwrap()
                                    + 1
                            )
                        } else {
                            format!("DEF-f_{stem}.0{}.{sd}", k.unwrap())
                        }
                    }
                    "thumb" => format!("DEF-thumb.0{}.{sd}", part(&v, b).1.unwrap()),
                    _ => named(b, &v, &f),
                }
            }),
        ),
        (
            "mixamorig:LeftArm (Mixamo)",
            Box::new(|b: &str, s: &str, _: &str| {
                let side = match s {
                    "l" => "Left",
                    "r" => "Right",
                    _ => "",
                };
                let n = match b {
                    "hips" => "Hips".to_string(),
                    "spine" => "Spine".into(),
                    "chest" => "Spine1".into(),
                    "upperchest" => "Spine2".into(),
                    "neck" => "Neck".into(),
                    "head" => "Head".into(),
                    "pole" => format!("{side}KneePole"),
                    _ => {
                        let v: Vocab = [
                            "Shoulder",
                            "Arm",
                            "ForeArm",
                            "Hand",
                            "UpLeg",
                            "Leg",
                            "Foot",
                            "ToeBase",
                            "Hand",
                            "Twist",
                            "",
                            "Metacarpal",
                        ];
                        named(b, &v, &|p: &str| format!("{side}{p}"))
                    }
                };
                format!("mixamorig:{n}")
            }),
        ),
        (
            "Bip01 L UpperArm (3ds Max Biped)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let n = match b {
                    "hips" => "Pelvis".to_string(),
                    "spine" => "Spine".into(),
                    "chest" => "Spine1".into(),
                    "upperchest" => "Spine2".into(),
                    "neck" => "Neck".into(),
                    "head" => "Head".into(),
                    "root" => return "Bip01".into(),
                    _ => {
                        let stem = b.trim_end_matches(|c: char| c.is_ascii_digit());
                        let k: Option<u32> = b[stem.len()..].parse().ok();
                        let digit = ["thumb", "index", "middle", "ring", "little"]
                            .iter()
                            .position(|f| *f == stem);
                        match (digit, k) {
                            (Some(d), Some(0)) => format!("{sd} Finger{d}Nub Meta"),
                            (Some(d), Some(1)) => format!("{sd} Finger{d}"),
                            (Some(d), Some(k)) => format!("{sd} Finger{d}{}", k - 1),
                            _ => {
                                let v: Vocab = [
                                    "Clavicle",
                                    "UpperArm",
                                    "Forearm",
                                    "Hand",
                                    "Thigh",
                                    "Calf",
                                    "Foot",
                                    "Toe0",
                                    "",
                                    "Twist",
                                    "Knee Target",
                                    "",
                                ];
                                named(b, &v, &|p: &str| format!("{sd} {p}"))
                            }
                        }
                    }
                };
                format!("Bip01 {n}")
            }),
        ),
        (
            "CC_Base_L_Upperarm (Character Creator)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = s.to_uppercase();
                let n = match b {
                    "hips" => "Hip".to_string(),
                    "spine" => "Waist".into(),
                    "chest" => "Spine01".into(),
                    "upperchest" => "Spine02".into(),
                    "neck" => "NeckTwist01".into(),
                    "head" => "Head".into(),
                    _ => {
                        let v: Vocab = [
                            "Clavicle",
                            "Upperarm",
                            "Forearm",
                            "Hand",
                            "Thigh",
                            "Calf",
                            "Foot",
                            "ToeBase",
                            "",
                            "Twist01",
                            "KneeTarget",
                            "Metacarpal",
                        ];
                        named(b, &v, &|p: &str| format!("{sd}_{p}"))
                    }
                };
                format!("CC_Base_{n}")
            }),
        ),
        (
            "J_Bip_L_UpperArm (VRoid)",
            Box::new(|b: &str, s: &str, _: &str| {
                let sd = if s.is_empty() {
                    "C".to_string()
                } else {
                    s.to_uppercase()
                };
                if b == "pole" {
                    return format!("J_Sec_{sd}_KneeTarget");
                }
                let v: Vocab = [
                    "Shoulder",
                    "UpperArm",
                    "LowerArm",
                    "Hand",
                    "UpperLeg",
                    "LowerLeg",
                    "Foot",
                    "ToeBase",
                    "",
                    "Twist",
                    "",
                    "Metacarpal",
                ];
                named(b, &v, &|p: &str| format!("J_Bip_{sd}_{p}"))
            }),
        ),
        (
            "LeftUpperArm (Unity Humanoid)",
            Box::new(|b: &str, s: &str, role: &str| {
                let side = match s {
                    "l" => "Left",
                    "r" => "Right",
                    _ => "",
                };
                match bone_of(role) {
                    Some(bone) => bone.to_string(),
                    None => {
                        let v: Vocab = [
                            "",
                            "",
                            "",
                            "",
                            "",
                            "",
                            "",
                            "",
                            "",
                            "UpperArm Twist",
                            "Knee Pole",
                            "Metacarpal",
                        ];
                        named(b, &v, &|p: &str| format!("{side} {p}"))
                    }
                }
            }),
        ),
        (
            "arm_joint_L_2 (numbered)",
            Box::new(|b: &str, s: &str, role: &str| {
                let sd = s.to_uppercase();
                let (chain, k) = match b {
                    "root" => return "root".into(),
                    "hips" => ("torso", 1),
                    "spine" => ("torso", 2),
                    "chest" => ("torso", 3),
                    "upperchest" => ("torso", 4),
                    "neck" => ("neck", 1),
                    "head" => ("neck", 2),
                    "clavicle" => ("arm", 1),
                    "upperarm" => ("arm", 2),
                    "lowerarm" => ("arm", 3),
                    "hand" => ("arm", 4),
                    "upperleg" => ("leg", 1),
                    "lowerleg" => ("leg", 2),
                    "foot" => ("leg", 3),
                    "toes" => ("leg", 4),
                    "pole" => return format!("leg_pole_{sd}"),
                    b if b.ends_with("_twist") => {
                        return format!("{}_twist_{sd}", &b[..b.len() - 6])
                    }
                    b => {
                        // Fingers numbered from the hand: 0 the metacarpal.
                        let stem = b.trim_end_matches(|c: char| c.is_ascii_digit());
                        return format!("{stem}_joint_{sd}_{}", &b[stem.len()..]);
                    }
                };
                if sd.is_empty() {
                    format!("{chain}_joint_{k}")
                } else {
                    format!("{chain}_joint_{sd}_{k}")
                }
            }),
        ),
    ];
    let variants = [
        Template {
            a_pose: false,
            upper_chest: true,
            metacarpals: false,
            serial_twist: false,
            root: false,
        },
        Template {
            a_pose: true,
            upper_chest: false,
            metacarpals: true,
            serial_twist: false,
            root: true,
        },
    ];
    let mut checked = 0;
    for (conv, namer) in &conventions {
        let rigify = conv.contains("Rigify");
        for (k, t) in variants.iter().enumerate() {
            let t = Template {
                serial_twist: rigify && k == 1,
                ..*t
            };
            let roles = template(&t);
            let c = build(&roles, namer.as_ref());
            let what = format!("{conv} #{k}");
            let m = BoneMap::new(&c, None).unwrap_or_else(|e| panic!("{what}: {e:#}"));
            let text = m.report(&c).to_text();
            assert!(m.missing_core().is_empty(), "{what}: {text}");
            for (j, r) in roles.iter().enumerate() {
                let Some(bone) = bone_of(&r.role) else {
                    // A helper plays no bone.
                    assert!(
                        !m.bones.contains(&Some(j)),
                        "{what}: helper {} mapped\n{text}",
                        c.joints[j].name
                    );
                    continue;
                };
                let b = BONES.iter().position(|x| *x == bone).unwrap();
                if bone == "UpperChest" || (bone == "Chest" && !t.upper_chest) {
                    continue;
                }
                assert_eq!(
                    m.bones[b],
                    Some(j),
                    "{what}: {bone} should be {}\n{text}",
                    c.joints[j].name
                );
                checked += 1;
                // The limbs' names were read, not just their places in the tree.
                let limb = [
                    "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot",
                ]
                .iter()
                .any(|p| bone.ends_with(p));
                if limb {
                    assert_eq!(m.how[b], Some(MappedBy::Name), "{what}: {bone}\n{text}");
                }
            }
        }
    }
    eprintln!(
        "{checked} bones checked over {} conventions",
        conventions.len()
    );
    assert!(checked > conventions.len() * 2 * 40);
}

/// A role named in a vocabulary (see [`Vocab`]); `f` adds the side the convention's way.
fn named(base: &str, v: &Vocab, f: &dyn Fn(&str) -> String) -> String {
    let body = [
        "hips",
        "spine",
        "chest",
        "upperchest",
        "neck",
        "head",
        "root",
    ];
    if body.contains(&base) {
        return match base {
            "upperchest" => "UpperChest".into(),
            b => cap(b),
        };
    }
    if base == "pole" {
        return f(v[10]);
    }
    if let Some(limb) = base.strip_suffix("_twist") {
        let (p, _) = part(v, limb);
        return f(&format!("{p}{}", v[9]));
    }
    let (p, digit) = part(v, base);
    match digit {
        Some(0) => f(&format!("{}{}", cap(&p), v[11])),
        Some(k) => f(&format!("{}{}{k}", v[8], cap(&p))),
        None => f(&p),
    }
}
