//! Bone mapping (issue 12): the structure alone maps every shared humanoid as the names do, names map across
//! rig conventions with helper joints in the way, VRM files map from their extensions, and a mapping that
//! misses core bones is an error unless `--partial`.

use crate::support::temp_dir;
use glam::Vec3;
use mocap_solve::humanoid::BONES;
use mocapd::formats::character::Character;
use mocapd::retarget::bonemap::{BoneMap, MappedBy, CORE};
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
    use mocapd::formats::character::{CharacterJoint, CharacterSource, Trs};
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
            Box::new(|b: &str, s: &str, _role: &str| {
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

// ---------------------------------------------------------------------------------------------
// VRM: the file's own humanoid mapping; quality on every humanoid

use mocapd::retarget::{CharacterIk, CharacterPose, QualityMeter, QualityReport, Retargeter};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::Command;

fn glb_split(b: &[u8]) -> (Value, Vec<u8>) {
    let jl = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let json: Value = serde_json::from_slice(&b[20..20 + jl]).unwrap();
    let rest = &b[20 + jl..];
    let bl = u32::from_le_bytes(rest[0..4].try_into().unwrap()) as usize;
    (json, rest[8..8 + bl].to_vec())
}

fn glb_join(json: &Value, bin: &[u8]) -> Vec<u8> {
    let mut j = serde_json::to_vec(json).unwrap();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut bin = bin.to_vec();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut v = Vec::new();
    v.extend_from_slice(b"glTF");
    v.extend_from_slice(&2u32.to_le_bytes());
    v.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    v.extend_from_slice(&(j.len() as u32).to_le_bytes());
    v.extend_from_slice(b"JSON");
    v.extend_from_slice(&j);
    v.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    v.extend_from_slice(b"BIN\0");
    v.extend_from_slice(&bin);
    v
}

/// The CC0 Quaternius Soldier as a VRM file (`version` 0: the `VRM` extension, facing -Z as VRM 0.x
/// models do; 1: `VRMC_vrm`): every node renamed `n<index>` so that only the extension can map it.
fn soldier_vrm(version: u32, dir: &Path) -> PathBuf {
    let path = format!("{}/characters/quaternius_modular_women_Soldier.glb", DATA);
    let c = load(&path);
    let named = BoneMap::new(&c, None).unwrap();
    let (mut json, bin) = glb_split(&std::fs::read(&path).unwrap());
    for (i, n) in json["nodes"].as_array_mut().unwrap().iter_mut().enumerate() {
        n["name"] = json!(format!("n{i}"));
    }
    let lower = |b: &str| {
        let mut s = b.to_string();
        s[..1].make_ascii_lowercase();
        s
    };
    let bones: Vec<(String, usize)> = (0..55)
        .filter_map(|b| {
            let node = c.joints[named.bones[b]?].node.unwrap();
            let mut name = lower(BONES[b]);
            if version == 1 {
                for (from, to) in [
                    ("ThumbProximal", "ThumbMetacarpal"),
                    ("ThumbIntermediate", "ThumbProximal"),
                ] {
                    if name.ends_with(from) {
                        name = name.replace(from, to);
                        break;
                    }
                }
            }
            Some((name, node))
        })
        .collect();
    let used = if version == 0 { "VRM" } else { "VRMC_vrm" };
    json["extensionsUsed"] = json!([used]);
    if version == 0 {
        json["extensions"] = json!({"VRM": {
            "exporterVersion": "mocapd test",
            "specVersion": "0.0",
            "meta": {"title": "Soldier (Quaternius, CC0)", "author": "Quaternius", "licenseName": "CC0"},
            "humanoid": {"humanBones": bones.iter().map(|(b, n)| json!({"bone": b, "node": n})).collect::<Vec<_>>()}
        }});
        // VRM 0.x models face -Z.
        json["nodes"][0]["rotation"] = json!([0.0, 1.0, 0.0, 0.0]);
    } else {
        let map: serde_json::Map<String, Value> = bones
            .iter()
            .map(|(b, n)| (b.clone(), json!({"node": n})))
            .collect();
        json["extensions"] = json!({"VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {"name": "Soldier (Quaternius, CC0)", "authors": ["Quaternius"],
                     "licenseUrl": "https://creativecommons.org/publicdomain/zero/1.0/"},
            "humanoid": {"humanBones": map}
        }});
    }
    let out = dir.join(format!("soldier-vrm{version}.vrm"));
    std::fs::write(&out, glb_join(&json, &bin)).unwrap();
    out
}

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");

#[test]
fn vrm_files_map_from_their_extension_exactly() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "vrm-map");
    let soldier = load(&format!(
        "{DATA}/characters/quaternius_modular_women_Soldier.glb"
    ));
    let named = BoneMap::new(&soldier, None).unwrap();
    for version in [0, 1] {
        let c = load(soldier_vrm(version, &d).to_str().unwrap());
        let m = BoneMap::new(&c, None).unwrap();
        let text = m.report(&c).to_text();
        assert!(text.contains("(file extension)"), "{text}");
        assert!(m.missing_core().is_empty(), "VRM {version}: {text}");
        for (b, bone) in BONES.iter().enumerate() {
            assert_eq!(
                m.bones[b], named.bones[b],
                "VRM {version}: {}\n{text}",
                bone
            );
            if m.bones[b].is_some() {
                assert_eq!(
                    m.how[b],
                    Some(MappedBy::Extension),
                    "VRM {version}: {}",
                    bone
                );
            }
        }
        // The renamed joints alone say nothing: the extension did it (no names, no keyword fingers).
        assert!(c.joints.iter().all(|j| j.name.starts_with('n')));
        // Facing from the mapped sides: VRM 0.x faces -Z.
        let fwd = m.facing * Vec3::Z;
        let want = if version == 0 { -1.0 } else { 1.0 };
        assert!((fwd.z - want).abs() < 1e-3, "VRM {version}: facing {fwd}");
    }
    // As a user runs it: `retarget` onto the .vrm, written as .vrm (GLB, the extension kept).
    for version in [0, 1] {
        let vrm = soldier_vrm(version, &d);
        let out = d.join(format!("walk-{version}.vrm"));
        let o = Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args([
                "retarget",
                &format!("{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh"),
                "--character",
            ])
            .arg(&vrm)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            stdout.contains("LeftUpperArm") && stdout.contains("(file extension)"),
            "{stdout}"
        );
        let (json, _) = glb_split(&std::fs::read(&out).unwrap());
        let ext = if version == 0 { "VRM" } else { "VRMC_vrm" };
        assert!(
            json["extensions"][ext]["humanoid"]["humanBones"].is_array()
                || json["extensions"][ext]["humanoid"]["humanBones"].is_object()
        );
        assert_eq!(json["animations"].as_array().map(|a| a.len()), Some(1));
        let back = load(out.to_str().unwrap());
        assert_eq!(
            BoneMap::new(&back, None).unwrap().bones,
            BoneMap::new(&load(vrm.to_str().unwrap()), None)
                .unwrap()
                .bones
        );
    }
    // A humanBones node that is no joint of the skin is an error naming it.
    let p = soldier_vrm(1, &d);
    let (mut json, bin) = glb_split(&std::fs::read(&p).unwrap());
    json["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"]["head"]["node"] = json!(53);
    std::fs::write(&p, glb_join(&json, &bin)).unwrap();
    let e = BoneMap::new(&load(p.to_str().unwrap()), None).unwrap_err();
    assert!(format!("{e:#}").contains("head"), "{e:#}");
    let _ = std::fs::remove_dir_all(d);
}

/// A walk to retarget: the performer skeleton, frames (root, local rotations), the suit's foot switches.
struct Walk {
    name: &'static str,
    skeleton: mocap_solve::skeleton::Skeleton,
    frames: Vec<(Vec3, [glam::Quat; 55])>,
    feet: Option<Vec<u8>>,
    dt: f64,
}

/// The CMU walk clip, and the bundled EXO-1 walk take re-solved from its bytes with its foot switches.
fn walks() -> &'static [Walk] {
    static W: std::sync::OnceLock<Vec<Walk>> = std::sync::OnceLock::new();
    W.get_or_init(|| {
        let bvh = mocapd::formats::bvh::Bvh::from_path(Path::new(&format!(
            "{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh"
        )))
        .unwrap();
        let m = mocapd::retarget::motion::from_bvh(
            &bvh,
            "walk",
            mocapd::retarget::motion::Hinges::default(),
        )
        .unwrap();
        let mut l = [glam::Quat::IDENTITY; 55];
        let frames = (0..m.frames())
            .map(|f| {
                m.local(f, &mut l);
                (m.root[f], l)
            })
            .collect();
        let clip = Walk {
            name: "CMU walk",
            skeleton: m.skeleton.clone(),
            frames,
            feet: None,
            dt: m.frame_time,
        };
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/exo1-walk.mcap");
        let take = mocapd::recording::Take::open(&path).unwrap();
        let r = mocapd::offline::resolve(&take, None).unwrap();
        let rate = 240.0;
        let frames = mocapd::offline::take_frames(&r, rate).unwrap();
        let feet = mocapd::offline::feet_of(&frames);
        assert!(feet.is_some(), "the take has foot switches");
        let frames = frames.iter().map(|f| (f.root, f.local)).collect();
        let take = Walk {
            name: "exo1-walk take",
            skeleton: r.skeleton.unwrap(),
            frames,
            feet,
            dt: 1.0 / rate,
        };
        vec![clip, take]
    })
}

/// A walk retargeted onto a character through the IK stage, measured.
fn walk_onto(w: &Walk, c: &Character) -> (QualityReport, Vec<CharacterPose>) {
    let map = BoneMap::new(c, None).unwrap();
    let mut r = Retargeter::new(&w.skeleton, c, &map).unwrap();
    let mut ik = CharacterIk::new(&r);
    let mut meter = QualityMeter::new(&r, w.frames.len());
    let mut poses = Vec::new();
    let frames = w
        .frames
        .iter()
        .enumerate()
        .map(|(f, (root, local))| (*root, *local, w.feet.as_ref().map(|b| b[f])));
    mocapd::retarget::retarget_clip(
        &mut r,
        frames,
        w.dt as f32,
        Some(&mut ik),
        Some(&mut meter),
        |p| poses.push(p),
    );
    (meter.report(Some(ik.stats())), poses)
}

const MOTION_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/motion");

/// Where `.ci/install-checkers` put the checkers, or `None` when `MOCAPD_SKIP_CHECKERS=1`.
fn checkers() -> Option<PathBuf> {
    if std::env::var("MOCAPD_SKIP_CHECKERS").as_deref() == Ok("1") {
        eprintln!("glTF-Validator skipped (MOCAPD_SKIP_CHECKERS=1)");
        return None;
    }
    let dir = std::env::var_os("MOCAPD_CHECKERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/checkers"));
    assert!(
        dir.join("node/node_modules/gltf-validator").is_dir(),
        "glTF-Validator is not installed in {}: run .ci/install-checkers (or set MOCAPD_SKIP_CHECKERS=1)",
        dir.display()
    );
    Some(dir)
}

fn validate(files: &[PathBuf]) -> Option<Vec<Value>> {
    let dir = checkers()?;
    let out = Command::new("node")
        .env("MOCAPD_CHECKERS", &dir)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/checkers/gltf_validate.mjs"))
        .args(files)
        .output()
        .expect("node");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    Some(v.as_array().unwrap().clone())
}

#[test]
fn every_humanoid_and_both_vrms_walk_with_planted_feet_within_the_limits() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "quality");
    let mut cases: Vec<(String, PathBuf)> = [
        "RiggedFigure.glb",
        "CesiumMan.glb",
        "quaternius_modular_women_Soldier.glb",
    ]
    .iter()
    .map(|f| {
        (
            f.to_string(),
            PathBuf::from(format!("{DATA}/characters/{f}")),
        )
    })
    .collect();
    for v in [0, 1] {
        cases.push((
            format!("Soldier as VRM {}", if v == 0 { "0.x" } else { "1.0" }),
            soldier_vrm(v, &d),
        ));
    }
    let mut files = Vec::new();
    let mut summary = Vec::new();
    for (what, path) in &cases {
        let c = load(path.to_str().unwrap());
        let map = BoneMap::new(&c, None).unwrap();
        assert!(
            map.missing_core().is_empty(),
            "{what}: {}",
            map.report(&c).to_text()
        );
        for w in walks() {
            let (q, poses) = walk_onto(w, &c);
            let ours = &q.character_quality;
            let planted: usize = q.planted_frames.iter().sum();
            summary.push(format!(
                "{:<15} onto {what:<37} {planted:>4} foot-frames planted in {:>4} frames; skate mean {:.3} p95 {:.2} max {:.2} mm/s; violations {} of {}",
                w.name,
                q.frames,
                ours.foot_skate_mm_s.mean,
                ours.foot_skate_mm_s.p95,
                ours.foot_skate_mm_s.max,
                ours.limit_violations,
                ours.joint_frames_checked
            ));
            let what = format!("{} onto {what}", w.name);
            assert!(
                planted as f32 >= 0.3 * q.frames as f32,
                "{what}: {planted} planted frames"
            );
            assert!(ours.foot_skate_mm_s.mean <= 2.0, "{what}: {}", q.to_text());
            assert!(ours.foot_skate_mm_s.max <= 50.0, "{what}: {}", q.to_text());
            assert_eq!(ours.limit_violations, 0, "{what}: {}", q.to_text());
            let ext = if path.extension().unwrap() == "vrm" {
                "vrm"
            } else {
                "glb"
            };
            let out = d.join(format!("{}.{ext}", files.len()));
            mocapd::formats::gltf_export::write(&c, &poses, w.dt, "walk", &out).unwrap();
            files.push(out);
        }
    }
    eprintln!("{}", summary.join("\n"));
    if let Some(reports) = validate(&files) {
        for r in reports {
            assert_eq!(r["errors"], 0, "{}: {:#}", r["file"], r["messages"]);
            assert!(r["animations"].as_u64().unwrap() >= 1, "{}", r["file"]);
        }
    }
    let _ = std::fs::remove_dir_all(d);
}

// ---------------------------------------------------------------------------------------------
// A mapping that misses core bones is an error, unless --partial

/// A BVH hierarchy with the named joints' subtrees cut out, and one frame of zeros.
fn bvh_without(text: &str, cut: &[&str]) -> String {
    let hierarchy = &text[..text.find("MOTION").unwrap()];
    let mut out = String::new();
    let mut skip_depth: Option<usize> = None;
    let mut depth = 0usize;
    for line in hierarchy.lines() {
        let t = line.trim();
        let starts = t.starts_with("JOINT ") && cut.contains(&t[6..].trim());
        if skip_depth.is_none() && starts {
            skip_depth = Some(depth);
        }
        if t == "{" {
            depth += 1;
        }
        if t == "}" {
            depth -= 1;
        }
        if let Some(d) = skip_depth {
            if t == "}" && depth == d {
                skip_depth = None;
            }
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    let channels: usize = out
        .lines()
        .filter_map(|l| l.trim().strip_prefix("CHANNELS "))
        .map(|c| {
            c.split_whitespace()
                .next()
                .unwrap()
                .parse::<usize>()
                .unwrap()
        })
        .sum();
    out.push_str("MOTION\nFrames: 1\nFrame Time: 0.0333333\n");
    out.push_str(&vec!["0"; channels].join(" "));
    out.push('\n');
    out
}

#[test]
fn retarget_onto_a_character_missing_core_bones_fails_unless_partial() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("bonemap", "partial");
    let cmu = std::fs::read_to_string(format!("{MOTION_DIR}/cmu_max_jumping_jacks.bvh")).unwrap();
    let armless = d.join("armless.bvh");
    std::fs::write(&armless, bvh_without(&cmu, &["LeftCollar", "RightCollar"])).unwrap();
    assert_eq!(load(armless.to_str().unwrap()).len(), 31 - 14);
    let clip = format!("{MOTION_DIR}/cmu_max_131_01_mj_walk.bvh");
    let mocapd = |out: &Path, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_mocapd"))
            .args(["retarget", &clip, "--character"])
            .arg(&armless)
            .arg("--out")
            .arg(out)
            .args(extra)
            .output()
            .unwrap()
    };
    for ext in ["bvh", "glb"] {
        let out = d.join(format!("out.{ext}"));
        let o = mocapd(&out, &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "one line: {stderr}");
        for b in [
            "LeftShoulder",
            "LeftUpperArm",
            "LeftLowerArm",
            "LeftHand",
            "RightShoulder",
            "RightUpperArm",
            "RightLowerArm",
            "RightHand",
        ] {
            assert!(lines[0].contains(b), "{b}: {stderr}");
        }
        assert!(lines[0].contains("--partial"), "{stderr}");
        assert!(
            !lines[0].contains("Hips") && !lines[0].contains("LeftFoot"),
            "{stderr}"
        );
        assert!(!out.exists(), "{} written", out.display());
    }
    // --partial retargets what mapped.
    let out = d.join("out.bvh");
    let o = mocapd(&out, &["--partial"]);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{stderr}");
    assert!(
        stdout.contains("core bones NOT mapped: LeftShoulder"),
        "{stdout}"
    );
    let back = mocapd::formats::bvh::Bvh::from_path(&out).unwrap();
    assert!(back.num_frames() > 100);
    // A mapping file that fills them is as good: here it maps the arms' bones onto what is left, which a
    // user may do (the hands ride on the chest).
    let map = d.join("map.toml");
    std::fs::write(
        &map,
        "[bones]\nLeftShoulder = \"Chest2\"\nRightShoulder = \"lowerneck\"\nLeftUpperArm = \"LHipJoint\"\n",
    )
    .unwrap();
    let o = mocapd(&d.join("still.bvh"), &["--map", map.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("LeftLowerArm") && !stderr.contains("LeftUpperArm,"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn non_humanoids_map_by_names_or_not_at_all() {
    // The Fox is a quadruped: its rest pose is no standing humanoid's, so the structure does not take it,
    // but its rig names a humanoid's bones (b_LeftUpperArm_09, b_LeftForeArm_010, ...): the names map them
    // all, and retargeting onto it is allowed as before.
    let fox = load(&format!("{DATA}/characters/Fox.glb"));
    let m = BoneMap::new(&fox, None).unwrap();
    assert!(
        m.require_core(&fox, false).is_ok(),
        "{}",
        m.report(&fox).to_text()
    );
    assert!(m.how.iter().flatten().all(|h| *h == MappedBy::Name));
    // Renamed, nothing says what it is: no humanoid, so no mapping.
    let blind = renamed(&fox);
    match BoneMap::new(&blind, None) {
        Err(_) => {}
        Ok(m) => assert!(!m.missing_core().is_empty()),
    }
    // The two-joint rigs map nothing without a file.
    for f in ["RiggedSimple.glb", "SimpleSkin.gltf"] {
        let c = load(&format!("{DATA}/characters/{f}"));
        match BoneMap::new(&c, None) {
            Err(_) => {}
            Ok(m) => assert!(!m.missing_core().is_empty(), "{f}"),
        }
    }
}
