//! The template body and the naming conventions' vocabularies the names test builds its skeletons from.

use glam::Vec3;
use mocap_solve::humanoid::BONES;
use mocapd::formats::character::Character;

/// A template joint: its role, its parent's role, its rest position (metres, Y up, facing +Z, left +X).
pub(super) struct Role {
    pub(super) role: String,
    pub(super) parent: Option<String>,
    pub(super) pos: Vec3,
}

/// The template body: `side` roles end in `.l`/`.r`; `a_pose` lowers the arms 40°; `upper_chest` adds a
/// third spine joint; helpers: twist leaves, pole targets, metacarpals, in-series twist segments (Rigify).
pub(super) struct Template {
    pub(super) a_pose: bool,
    pub(super) upper_chest: bool,
    pub(super) metacarpals: bool,
    pub(super) serial_twist: bool,
    pub(super) root: bool,
}

pub(super) fn template(t: &Template) -> Vec<Role> {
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
pub(super) fn bone_of(role: &str) -> Option<&'static str> {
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
pub(super) fn build(roles: &[Role], name: &dyn Fn(&str, &str, &str) -> String) -> Character {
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

pub(super) fn cap(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
        .unwrap_or_default()
}

/// The part of a role in a convention's vocabulary: (clavicle, upper arm, lower arm, hand, thigh, shin,
/// foot, toes, finger stem, twist word, pole word, metacarpal word).
pub(super) type Vocab = [&'static str; 12];

pub(super) fn part<'a>(v: &'a Vocab, base: &'a str) -> (String, Option<u32>) {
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
