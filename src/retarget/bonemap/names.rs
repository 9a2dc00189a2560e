//! Joint names read as tokens (side, body part, index, helper marks), across rig conventions: `UpperArmL`,
//! `L_UpperArm`, `upperarm_l` (Unreal), `Arm.L`, `DEF-upper_arm.L` (Blender, Rigify), `mixamorig:LeftArm`,
//! `Bip01 L UpperArm` (3ds Max Biped), `CC_Base_L_Upperarm` (Character Creator), `J_Bip_L_UpperArm` (VRoid),
//! `Left Upper Arm` (Unity Humanoid), `arm_joint_L_1` (numbered joints).
//!
//! A name never decides a side on its own: the structural mapper takes sides from the rest pose and uses a
//! name's part to settle which joint of a chain plays a bone, and its helper marks to skip twist bones, pole
//! targets, metacarpals, props and end markers.

use super::Side;

/// What a joint name says the joint is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Root,
    Hips,
    Spine,
    Chest,
    Neck,
    Head,
    Eye,
    Jaw,
    Clavicle,
    /// `Shoulder`: the clavicle in most rigs, the upper arm in CMU's.
    Shoulder,
    UpperArm,
    LowerArm,
    Hand,
    /// `arm` alone: the upper arm (Blender, Mixamo), or any arm joint when numbered.
    Arm,
    UpperLeg,
    LowerLeg,
    Foot,
    Toes,
    /// `leg` alone: the lower leg (Mixamo), or any leg joint when numbered.
    Leg,
    Thumb,
    Index,
    Middle,
    Ring,
    Little,
}

/// A joint name, read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NameInfo {
    pub side: Side,
    pub part: Option<Part>,
    /// The last number in the name (not a rig prefix's, like `Bip01`).
    pub index: Option<u32>,
    /// IK and pole targets, controls, props, sockets, secondary (hair, cloth) and adjustment bones: never a
    /// humanoid bone.
    pub helper: bool,
    /// Twist and roll bones: helpers when they are leaves (Character Creator's `NeckTwist01` is its neck).
    pub twist: bool,
    /// An end marker (`_End`, `Nub`, `Tip`, `HeadTop`): a leaf that only gives the last bone its length.
    pub end: bool,
    /// A metacarpal or palm joint between the hand and a finger.
    pub metacarpal: bool,
}

/// The name split into lower-case tokens: at separators, camelCase humps and letter/digit boundaries; a
/// namespace (`mixamorig:`) dropped.
pub fn tokens(name: &str) -> Vec<String> {
    let base = name.rsplit(':').next().unwrap_or(name);
    let mut out = Vec::new();
    for word in base.split(|c: char| !c.is_ascii_alphanumeric()) {
        let chars: Vec<char> = word.chars().collect();
        let mut cur = String::new();
        for (i, &c) in chars.iter().enumerate() {
            if i > 0 {
                let p = chars[i - 1];
                let next_lower = chars.get(i + 1).is_some_and(|n| n.is_ascii_lowercase());
                let boundary = (p.is_ascii_lowercase() && c.is_ascii_uppercase())
                    || (p.is_ascii_digit() != c.is_ascii_digit())
                    || (p.is_ascii_uppercase() && c.is_ascii_uppercase() && next_lower);
                if boundary && !cur.is_empty() {
                    out.push(cur.to_ascii_lowercase());
                    cur.clear();
                }
            }
            cur.push(c);
        }
        if !cur.is_empty() {
            out.push(cur.to_ascii_lowercase());
        }
    }
    out
}

fn single(t: &str) -> Option<Part> {
    Some(match t {
        "root" => Part::Root,
        "hips" | "pelvis" | "hip" => Part::Hips,
        "spine" | "abdomen" | "waist" | "torso" | "belly" | "back" | "lowerback" | "stomach" => {
            Part::Spine
        }
        "chest" | "upperchest" | "ribcage" | "ribs" => Part::Chest,
        "neck" | "lowerneck" | "upperneck" => Part::Neck,
        "head" => Part::Head,
        "eye" | "eyes" => Part::Eye,
        "jaw" => Part::Jaw,
        "clavicle" | "collar" | "clav" | "collarbone" => Part::Clavicle,
        "shoulder" => Part::Shoulder,
        "upperarm" | "uparm" | "humerus" => Part::UpperArm,
        "arm" => Part::Arm,
        "forearm" | "lowerarm" | "elbow" | "ulna" => Part::LowerArm,
        "hand" | "wrist" => Part::Hand,
        "thigh" | "upleg" | "upperleg" | "femur" => Part::UpperLeg,
        "calf" | "shin" | "knee" | "lowerleg" | "tibia" => Part::LowerLeg,
        "leg" => Part::Leg,
        "foot" | "ankle" => Part::Foot,
        "toe" | "toes" | "ball" | "toebase" => Part::Toes,
        "thumb" => Part::Thumb,
        "index" | "pointer" | "forefinger" => Part::Index,
        "middle" => Part::Middle,
        "ring" => Part::Ring,
        "pinky" | "little" | "pinkie" | "small" => Part::Little,
        _ => return None,
    })
}

fn pair(a: &str, b: &str) -> Option<Part> {
    Some(match (a, b) {
        ("upper", "arm") | ("up", "arm") => Part::UpperArm,
        ("fore", "arm") | ("lower", "arm") | ("low", "arm") => Part::LowerArm,
        ("up", "leg") | ("upper", "leg") => Part::UpperLeg,
        ("lower", "leg") | ("low", "leg") => Part::LowerLeg,
        ("upper", "chest") => Part::Chest,
        ("lower", "back") => Part::Spine,
        ("toe", "base") => Part::Toes,
        _ => return None,
    })
}

const HELPER: &[&str] = &[
    "pole",
    "target",
    "ik",
    "fk",
    "ctrl",
    "control",
    "helper",
    "prop",
    "weapon",
    "socket",
    "attach",
    "corrective",
    "adj",
    "sec",
    "mch",
    "org",
    "wgt",
    "dummy",
    "hair",
    "skirt",
    "bust",
    "breast",
    "tail",
];
const END: &[&str] = &["end", "nub", "tip", "site", "top"];
const META: &[&str] = &["metacarpal", "meta", "palm", "carpal"];

/// Reads a joint name (see the module doc).
pub fn read(name: &str) -> NameInfo {
    let t = tokens(name);
    let mut info = NameInfo {
        side: Side::None,
        part: None,
        index: None,
        helper: false,
        twist: false,
        end: false,
        metacarpal: false,
    };
    let mut i = 0;
    while i < t.len() {
        let w = t[i].as_str();
        match w {
            "l" | "left" => info.side = Side::Left,
            "r" | "right" => info.side = Side::Right,
            _ => {}
        }
        if HELPER.contains(&w) {
            info.helper = true;
        }
        if w == "twist" || w == "roll" {
            info.twist = true;
        }
        if END.contains(&w) {
            info.end = true;
        }
        if META.contains(&w) {
            info.metacarpal = true;
        }
        if w.bytes().all(|b| b.is_ascii_digit()) {
            // Bip01's number names the rig, not the joint.
            if i == 0 || t[i - 1] != "bip" {
                info.index = w.parse().ok();
            }
        }
        // 3ds Max Biped fingers: Finger0 is the thumb, Finger1..4 index to little; Finger01 its 2nd segment.
        if w == "finger" && info.part.is_none() {
            let digit = t.get(i + 1).and_then(|d| d.bytes().next());
            info.part = match digit {
                Some(b'0') => Some(Part::Thumb),
                Some(b'1') => Some(Part::Index),
                Some(b'2') => Some(Part::Middle),
                Some(b'3') => Some(Part::Ring),
                Some(b'4') => Some(Part::Little),
                _ => None,
            };
        }
        if let Some(p) = t.get(i + 1).and_then(|n| pair(w, n)) {
            // A finger part wins over the hand it is named after (LeftHandThumb1).
            if !is_finger(info.part) {
                info.part = Some(p);
            }
            i += 2;
            continue;
        }
        let part = single(w).or_else(|| {
            // lhand, rfoot: a side letter glued to the part.
            let (s, rest) = w.split_at(1.min(w.len()));
            let p = single(rest).filter(|_| rest.len() >= 3)?;
            info.side = match s {
                "l" => Side::Left,
                "r" => Side::Right,
                _ => return None,
            };
            Some(p)
        });
        if let Some(p) = part {
            let keep = is_finger(info.part) || (info.part == Some(Part::Toes) && p == Part::Foot);
            if !keep {
                info.part = Some(p);
            }
        }
        i += 1;
    }
    // CMU: LeftHip is the thigh.
    if info.part == Some(Part::Hips) && info.side != Side::None {
        info.part = Some(Part::UpperLeg);
    }
    info
}

fn is_finger(p: Option<Part>) -> bool {
    matches!(
        p,
        Some(Part::Thumb | Part::Index | Part::Middle | Part::Ring | Part::Little)
    )
}

/// Whether a name's part fits a humanoid body bone (by its HumanBodyBones index).
pub(crate) fn fits(part: Option<Part>, bone: usize) -> bool {
    use mocap_solve::humanoid::idx;
    let Some(p) = part else { return false };
    let arm = |k: usize| bone == idx::L_SHOULDER + k || bone == idx::R_SHOULDER + k;
    let leg = |k: usize| bone == idx::L_UPPER_LEG + k || bone == idx::R_UPPER_LEG + k;
    match p {
        Part::Hips => bone == idx::HIPS,
        Part::Spine | Part::Chest => [idx::SPINE, idx::CHEST, idx::UPPER_CHEST].contains(&bone),
        Part::Neck => bone == idx::NECK,
        Part::Head => bone == idx::HEAD,
        Part::Clavicle => arm(0),
        Part::Shoulder => arm(0) || arm(1),
        Part::UpperArm => arm(1),
        Part::LowerArm => arm(2),
        Part::Hand => arm(3),
        Part::Arm => arm(1) || arm(2) || arm(3),
        Part::UpperLeg => leg(0),
        Part::LowerLeg => leg(1),
        Part::Foot => leg(2),
        Part::Toes => leg(3),
        Part::Leg => leg(0) || leg(1) || leg(2),
        _ => false,
    }
}

/// The finger a part names: 0 thumb .. 4 little.
pub(crate) fn finger(part: Option<Part>) -> Option<usize> {
    Some(match part? {
        Part::Thumb => 0,
        Part::Index => 1,
        Part::Middle => 2,
        Part::Ring => 3,
        Part::Little => 4,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_split_every_convention() {
        for (n, t) in [
            ("UpperArmL", &["upper", "arm", "l"][..]),
            ("LHipJoint", &["l", "hip", "joint"]),
            ("mixamorig:LeftForeArm", &["left", "fore", "arm"]),
            ("Bip01 L UpperArm", &["bip", "01", "l", "upper", "arm"]),
            ("DEF-upper_arm.L.001", &["def", "upper", "arm", "l", "001"]),
            ("CC_Base_L_Upperarm", &["cc", "base", "l", "upperarm"]),
        ] {
            assert_eq!(tokens(n), t, "{n}");
        }
    }

    #[test]
    fn names_read_as_side_part_and_marks() {
        for (n, side, part) in [
            ("UpperArmL", Side::Left, Part::UpperArm),
            ("L_UpperArm", Side::Left, Part::UpperArm),
            ("upperarm_r", Side::Right, Part::UpperArm),
            ("Arm.L", Side::Left, Part::Arm),
            ("DEF-forearm.R", Side::Right, Part::LowerArm),
            ("mixamorig:LeftHandThumb1", Side::Left, Part::Thumb),
            ("Bip01 R Finger2", Side::Right, Part::Middle),
            ("Bip01 L Toe0", Side::Left, Part::Toes),
            ("J_Bip_L_LowerLeg", Side::Left, Part::LowerLeg),
            ("Left Upper Leg", Side::Left, Part::UpperLeg),
            ("LeftHip", Side::Left, Part::UpperLeg),
            ("lhand", Side::Left, Part::Hand),
            ("lowerback", Side::None, Part::Spine),
            ("RightToeBase", Side::Right, Part::Toes),
        ] {
            let i = read(n);
            assert_eq!((i.side, i.part), (side, Some(part)), "{n}");
        }
        assert!(read("upperarm_twist_01_l").twist);
        assert!(read("knee_pole.L").helper);
        assert!(read("HeadTop_End").end);
        assert!(read("index_metacarpal_l").metacarpal);
        assert_eq!(read("Bip01 Spine1").index, Some(1));
    }
}
