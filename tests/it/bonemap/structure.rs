//! The structure alone maps every shared humanoid as the names do.

use super::*;
use mocap_solve::humanoid::BONES;
use mocapd::retarget::bonemap::{BoneMap, MappedBy, CORE};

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
