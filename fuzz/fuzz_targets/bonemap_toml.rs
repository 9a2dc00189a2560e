//! `--map` bone mapping files: `MappingFile::parse` of any text never panics, and an accepted
//! file applies to a character (the humanoid's own skeleton) without panicking.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mocapd::retarget::bonemap::{BoneMap, MappingFile};
use mocapd::formats::character::Character;

fn character() -> &'static Character {
    static C: OnceLock<Character> = OnceLock::new();
    C.get_or_init(|| {
        let p = mocap_solve::humanoid::Proportions::for_height(1.75);
        Character::from_skeleton(&mocap_solve::humanoid::skeleton(&p))
    })
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(file) = MappingFile::parse(&text) else {
        return;
    };
    if let Ok(map) = BoneMap::new(character(), Some(&file)) {
        let _ = map.report(character()).to_text();
    }
});
