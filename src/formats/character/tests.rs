//! Unit tests of the character reader.

use super::*;

#[test]
fn base64_round_trips() {
    for data in [&b""[..], b"a", b"ab", b"abc", b"abcd", &[0, 255, 128, 7, 9]] {
        let e = base64_encode(data);
        assert_eq!(base64_decode(&e).unwrap(), data, "{e}");
    }
    assert_eq!(base64_encode(b"Man"), "TWFu");
    assert_eq!(base64_encode(b"Ma"), "TWE=");
}

#[test]
fn skeleton_character_keeps_the_tree() {
    let s = mocap_solve::humanoid::skeleton(&mocap_solve::humanoid::Proportions::for_height(1.75));
    let c = Character::from_skeleton(&s);
    assert_eq!(c.len(), 55);
    let lh = c.index_of("LeftHand").unwrap();
    let want = s.joints()[12].offset + s.joints()[11].offset + s.joints()[10].offset;
    let p = c.joints[lh].bind_position()
        - c.joints[c.index_of("LeftShoulder").unwrap()].bind_position();
    assert!((p - want).length() < 1e-5, "{p} vs {want}");
}
