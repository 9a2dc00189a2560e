//! The performer's calibrated skeleton as URDF: the hips as the root link, each further bone three revolute
//! joints (Z, Y, X, at the bone's offset from its parent: the calibrated limb lengths) and a link with a cylinder
//! from its joint to its tail, so `robot_state_publisher`, RViz and Foxglove draw the performer. Link frames are
//! mocapd's (Y up, Z forward): `/tf`'s `world` → `<performer>/root` rotation stands them up in ROS's Z-up world.

use super::bones_of;
use crate::sinks::body::Body;
use glam::{EulerRot, Quat, Vec3};
use mocap_solve::humanoid::BONES;
use std::fmt::Write;

/// A joint angle's limits (radians): half a turn each way and a little more (the Euler angles' range, rounding).
const LIMIT: f64 = std::f64::consts::PI + 1e-4;

fn v3(v: Vec3) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

/// Bones thinner than the body's: the fingers, the eyes, the toes, the jaw.
fn thin(name: &str) -> bool {
    [
        "Thumb", "Index", "Middle", "Ring", "Little", "Eye", "Toes", "Jaw",
    ]
    .iter()
    .any(|s| name.contains(s))
}

fn visual(out: &mut String, tail: Vec3, name: &str) {
    let r = if thin(name) { 0.008 } else { 0.025 };
    let len = tail.length();
    out.push_str("    <visual>\n");
    if len < 1e-4 {
        let _ = writeln!(out, "      <geometry><sphere radius=\"{r}\"/></geometry>");
    } else {
        let q = Quat::from_rotation_arc(Vec3::Z, tail / len);
        let (yaw, pitch, roll) = q.to_euler(EulerRot::ZYX);
        let _ = writeln!(
            out,
            "      <origin xyz=\"{}\" rpy=\"{roll} {pitch} {yaw}\"/>",
            v3(tail * 0.5)
        );
        let _ = writeln!(
            out,
            "      <geometry><cylinder radius=\"{r}\" length=\"{len}\"/></geometry>"
        );
    }
    out.push_str("      <material name=\"mocapd\"/>\n    </visual>\n");
}

fn revolute(out: &mut String, name: &str, parent: &str, child: &str, at: Vec3, axis: &str) {
    let _ = writeln!(
        out,
        "  <joint name=\"{name}\" type=\"revolute\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    \
         <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n    <axis xyz=\"{axis}\"/>\n    \
         <limit lower=\"{}\" upper=\"{LIMIT}\" effort=\"0\" velocity=\"100\"/>\n  </joint>",
        v3(at),
        -LIMIT
    );
}

/// The URDF of `body` for `performer` (see the module doc for the names).
pub fn urdf(performer: &str, body: &Body) -> String {
    let mut out = String::with_capacity(64 * 1024);
    let _ = writeln!(
        out,
        "<?xml version=\"1.0\"?>\n<robot name=\"{performer}\">\n  \
         <material name=\"mocapd\"><color rgba=\"0.2 0.6 0.9 1\"/></material>"
    );
    let link = |i: usize| format!("{performer}/{}", BONES[i]);
    for i in bones_of(body) {
        let name = link(i);
        if let Some(p) = body.parent[i] {
            let (rz, ry) = (format!("{name}_rz"), format!("{name}_ry"));
            let _ = writeln!(out, "  <link name=\"{rz}\"/>\n  <link name=\"{ry}\"/>");
            revolute(&mut out, &rz, &link(p), &rz, body.offset[i], "0 0 1");
            revolute(&mut out, &ry, &rz, &ry, Vec3::ZERO, "0 1 0");
            revolute(
                &mut out,
                &format!("{name}_rx"),
                &ry,
                &name,
                Vec3::ZERO,
                "1 0 0",
            );
        }
        let _ = writeln!(out, "  <link name=\"{name}\">");
        visual(&mut out, body.tail[i], BONES[i]);
        out.push_str("  </link>\n");
    }
    out.push_str("</robot>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urdf_has_a_link_per_bone_and_three_joints_per_child_bone() {
        let body = Body::template();
        let u = urdf("ana", &body);
        let n = bones_of(&body).len();
        assert_eq!(u.matches("<link name=").count(), 3 * (n - 1) + 1);
        assert_eq!(u.matches("type=\"revolute\"").count(), 3 * (n - 1));
        assert!(u.contains("<link name=\"ana/LeftUpperArm\">"));
        assert!(u.contains("<joint name=\"ana/LeftUpperArm_rz\""));
        // The upper arm's joint sits at the calibrated offset from the shoulder.
        let off = body.offset[mocap_solve::humanoid::idx::L_UPPER_ARM];
        let at = format!(
            "<parent link=\"ana/LeftShoulder\"/>\n    <child link=\"ana/LeftUpperArm_rz\"/>\n    <origin xyz=\"{}\"",
            v3(off)
        );
        assert!(u.contains(&at), "{at}");
    }
}
