//! Names map across rig conventions with helper joints in the way.

use super::template::*;
use mocap_solve::humanoid::BONES;
use mocapd::retarget::bonemap::{BoneMap, MappedBy};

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
