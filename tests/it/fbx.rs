//! FBX exports opened by the tools that will open them: Blender's own importer (PyPI `bpy`) and ufbx (PyPI
//! `ufbx`), for every command that writes FBX. Each must see our joints, hierarchy, frame count and rate, and the
//! joints' world positions at sampled frames must match our BVH export of the same take within 1 mm.

use mocapd::formats::bvh::Bvh;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::support::checkers as support_checkers;
use crate::support::temp_dir;

fn checkers() -> Option<PathBuf> {
    support_checkers::checkers("FBX readers (bpy, ufbx)", &["fbx-py/bpy", "fbx-py/ufbx"])
}

fn repo(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .to_string_lossy()
        .into_owned()
}

fn mocapd(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mocapd"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) {
    let o = mocapd(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Runs a checker script over one file, sampling `frames`; its one report.
fn check(dir: &Path, script: &str, frames: &[usize], file: &Path) -> Value {
    let python = std::env::var("MOCAPD_PYTHON").unwrap_or_else(|_| "python3".into());
    let list: Vec<String> = frames.iter().map(|f| f.to_string()).collect();
    let out = Command::new(python)
        .env("PYTHONPATH", dir.join("fbx-py"))
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/checkers")
                .join(script),
        )
        .arg(list.join(","))
        .arg(file)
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
    let r = v[0].clone();
    assert!(
        r.get("error").is_none(),
        "{script}: {}: {}",
        file.display(),
        r["error"]
    );
    r
}

/// The reference BVH's joints as (name, parent name), in file order.
fn hierarchy(bvh: &Bvh) -> Vec<(String, Option<String>)> {
    bvh.joints
        .iter()
        .map(|j| (j.name.clone(), j.parent.map(|p| bvh.joints[p].name.clone())))
        .collect()
}

fn reported_hierarchy(r: &Value) -> Vec<(String, Option<String>)> {
    r["bones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            (
                b["name"].as_str().unwrap().to_owned(),
                b["parent"].as_str().map(str::to_owned),
            )
        })
        .collect()
}

/// The largest distance (m) between the reader's joint positions and the BVH's at the sampled frames, with
/// `to_ours` mapping the reader's world frame onto ours.
fn max_error(
    r: &Value,
    bvh: &Bvh,
    frames: &[usize],
    to_ours: impl Fn([f64; 3]) -> [f64; 3],
) -> f64 {
    let mut worst = 0.0f64;
    let mut pose = Vec::new();
    for &f in frames {
        bvh.world_pose(f, &mut pose);
        let at = &r["positions"][f.to_string()];
        for (j, (_, p)) in bvh.joints.iter().zip(&pose) {
            let v = at[&j.name]
                .as_array()
                .unwrap_or_else(|| panic!("frame {f}: no {}", j.name));
            let q = to_ours([
                v[0].as_f64().unwrap(),
                v[1].as_f64().unwrap(),
                v[2].as_f64().unwrap(),
            ]);
            let d = ((q[0] - p.x as f64).powi(2)
                + (q[1] - p.y as f64).powi(2)
                + (q[2] - p.z as f64).powi(2))
            .sqrt();
            worst = worst.max(d);
        }
    }
    worst
}

/// Checks one FBX against the BVH exported from the same take with both readers.
fn check_fbx(dir: &Path, fbx: &Path, bvh: &Path) {
    let reference = Bvh::from_path(bvh).unwrap();
    let n = reference.num_frames();
    assert!(n > 10, "{}", bvh.display());
    let frames = [0, n / 3, 2 * n / 3, n - 1];
    let rate = 1.0 / reference.frame_time;

    let b = check(dir, "fbx_blender.py", &frames, fbx);
    assert_eq!(b["armatures"], 1, "{}", fbx.display());
    assert_eq!(
        reported_hierarchy(&b),
        hierarchy(&reference),
        "{}: Blender's bones",
        fbx.display()
    );
    assert!(
        (b["fps"].as_f64().unwrap() - rate).abs() < 1e-3,
        "{}: fps {}",
        fbx.display(),
        b["fps"]
    );
    assert_eq!(
        b["key_counts"],
        serde_json::json!([n]),
        "{}: keys per curve",
        fbx.display()
    );
    let last = b["last_key"].as_f64().unwrap() - b["first_key"].as_f64().unwrap();
    // Blender keeps the rate as an integer fps and a float32 fps_base: a span off by float32 precision.
    let span_tol = 1e-3 + 1e-5 * (n - 1) as f64;
    assert!(
        (last - (n - 1) as f64).abs() < span_tol,
        "{}: key span {last}",
        fbx.display()
    );
    // Blender is Z up: the importer turns the file's Y-up frame by +90° about X, (x, y, z) -> (x, -z, y).
    let e = max_error(&b, &reference, &frames, |[x, y, z]| [x, z, -y]);
    eprintln!(
        "{}: Blender {}: {} bones, {n} frames at {} fps, max joint position error {:.4} mm",
        fbx.display(),
        b["blender"],
        reference.joints.len(),
        b["fps"],
        e * 1e3
    );
    assert!(
        e < 1e-3,
        "{}: Blender's joints {:.3} mm from the BVH's",
        fbx.display(),
        e * 1e3
    );

    let u = check(dir, "fbx_ufbx.py", &frames, fbx);
    // ufbx lists nodes breadth-first: the same (name, parent) pairs in another order.
    let (mut got, mut want) = (reported_hierarchy(&u), hierarchy(&reference));
    got.sort();
    want.sort();
    assert_eq!(got, want, "{}: ufbx's skeleton", fbx.display());
    assert!(
        (u["fps"].as_f64().unwrap() - rate).abs() < 1e-3,
        "{}",
        fbx.display()
    );
    assert_eq!(u["unit_meters"].as_f64().unwrap(), 1.0, "{}", fbx.display());
    assert_eq!(
        u["axes"],
        serde_json::json!(["POSITIVE_X", "POSITIVE_Y", "POSITIVE_Z"]),
        "{}",
        fbx.display()
    );
    assert_eq!(
        u["stacks"].as_array().unwrap().len(),
        1,
        "{}",
        fbx.display()
    );
    let end = u["stacks"][0]["end"].as_f64().unwrap();
    assert!(
        (end - (n - 1) as f64 / rate).abs() < 1e-6,
        "{}: stack end {end}",
        fbx.display()
    );
    assert_eq!(u["keys"], serde_json::json!([n]), "{}", fbx.display());
    let e = max_error(&u, &reference, &frames, |p| p);
    eprintln!(
        "{}: ufbx {}: max joint position error {:.4} mm",
        fbx.display(),
        u["ufbx"],
        e * 1e3
    );
    assert!(
        e < 1e-3,
        "{}: ufbx's joints {:.3} mm from the BVH's",
        fbx.display(),
        e * 1e3
    );
}

#[test]
fn export_and_replay_fbx_open_in_blender_and_ufbx() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = temp_dir("fbx", "take");
    let p = |f: &str| d.join(f).to_string_lossy().into_owned();
    let walk = repo("recordings/exo1-walk.mcap");
    ok(&["export", &walk, "--out", &p("walk.fbx")]);
    ok(&["export", &walk, "--out", &p("walk.bvh")]);
    check_fbx(&dir, &d.join("walk.fbx"), &d.join("walk.bvh"));
    let wave = repo("recordings/exo1-wave.mcap");
    ok(&["replay", &wave, "--export", &p("wave.fbx")]);
    ok(&["replay", &wave, "--export", &p("wave.bvh")]);
    check_fbx(&dir, &d.join("wave.fbx"), &d.join("wave.bvh"));
    let _ = std::fs::remove_dir_all(d);
}

/// A take long enough that its key arrays are compressed as they are written (40 s: over 32 KiB a curve)
/// opens as the short ones do.
#[test]
fn a_long_take_fbx_opens_in_blender_and_ufbx() {
    use mocapd::offline::synth::{write_long_take, LongTake, SynthOptions};
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = temp_dir("fbx", "long");
    let p = |f: &str| d.join(f).to_string_lossy().into_owned();
    let clip = Bvh::from_path(Path::new(&repo(
        "tests/data/motion/cmu_max_131_01_mj_walk.bvh",
    )))
    .unwrap();
    let take = d.join("long.mcap");
    let solved = LongTake {
        solved: true,
        truth: false,
    };
    write_long_take(&clip, "walk", &SynthOptions::default(), 40.0, solved, &take).unwrap();
    let take = take.to_string_lossy().into_owned();
    ok(&["export", &take, "--out", &p("long.fbx")]);
    ok(&["export", &take, "--out", &p("long.bvh")]);
    let n = Bvh::from_path(&d.join("long.bvh")).unwrap().num_frames();
    assert!(n * 4 > 32 * 1024, "{n} frames: not a long take");
    check_fbx(&dir, &d.join("long.fbx"), &d.join("long.bvh"));
    let _ = std::fs::remove_dir_all(d);
}

/// The character's skinned mesh in Blender: its vertices and faces, a vertex group per weighted joint, an
/// armature modifier, and every 25th vertex as Blender's armature deforms it at the sampled frames against glTF
/// skinning of the original GLB (its vertices, joints, weights and inverse bind matrices, read here with the
/// `gltf` crate) driven by the joints' world transforms in our BVH export of the same take.
fn check_skin(dir: &Path, fbx: &Path, bvh: &Path, glb: &Path) {
    use glam::{Mat4, Vec3};
    let reference = Bvh::from_path(bvh).unwrap();
    let n = reference.num_frames();
    let frames = [0, n / 2, n - 1];
    let b = check(dir, "fbx_blender.py", &frames, fbx);
    let meshes = b["meshes"].as_array().unwrap();
    let g = gltf::Gltf::from_slice(&std::fs::read(glb).unwrap()).unwrap();
    let blob = g.blob.clone().unwrap();
    let character = mocapd::formats::character::Character::load(glb).unwrap();
    let skinned: Vec<gltf::Node<'_>> = g
        .nodes()
        .filter(|n| n.mesh().is_some() && n.skin().is_some())
        .collect();
    assert_eq!(
        meshes.len(),
        skinned.len(),
        "{}: one mesh per skinned node",
        fbx.display()
    );
    // ufbx reads the same meshes and a skin deformer per mesh with a cluster per vertex group.
    let u = check(dir, "fbx_ufbx.py", &frames, fbx);
    assert_eq!(
        u["meshes"].as_array().unwrap().len(),
        meshes.len(),
        "{}",
        fbx.display()
    );
    for (um, bm) in u["meshes"].as_array().unwrap().iter().zip(meshes) {
        assert_eq!(um["vertices"], bm["vertices"], "{}", fbx.display());
        assert_eq!(um["faces"], bm["polygons"], "{}", fbx.display());
    }
    let clusters: Vec<usize> = meshes
        .iter()
        .map(|m| m["groups"].as_array().unwrap().len())
        .collect();
    assert_eq!(
        u["skin_clusters"],
        serde_json::json!(clusters),
        "{}",
        fbx.display()
    );
    let mut pose = Vec::new();
    let mut worst = 0.0f32;
    for (node, m) in skinned.iter().zip(meshes) {
        let skin = node.skin().unwrap();
        let names: Vec<String> = skin
            .joints()
            .map(|j| {
                let cj = character
                    .joints
                    .iter()
                    .find(|c| c.node == Some(j.index()))
                    .expect("joint");
                cj.name.clone()
            })
            .collect();
        let scale: Vec<f32> = skin
            .joints()
            .map(|j| {
                let cj = character
                    .joints
                    .iter()
                    .find(|c| c.node == Some(j.index()))
                    .unwrap();
                let (s, _, _) = cj.bind_world.to_scale_rotation_translation();
                (s.x + s.y + s.z) / 3.0
            })
            .collect();
        let get = |_: gltf::Buffer<'_>| Some(blob.as_slice());
        let ibm: Vec<Mat4> = skin
            .reader(get)
            .read_inverse_bind_matrices()
            .unwrap()
            .map(|m| Mat4::from_cols_array_2d(&m))
            .collect();
        let (mut verts, mut tris) = (Vec::new(), 0usize);
        for prim in node.mesh().unwrap().primitives() {
            let r = prim.reader(get);
            let pos: Vec<Vec3> = r.read_positions().unwrap().map(Vec3::from).collect();
            let js: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
            let ws: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
            tris += r
                .read_indices()
                .map(|i| i.into_u32().count())
                .unwrap_or(pos.len())
                / 3;
            for i in 0..pos.len() {
                verts.push((pos[i], js[i], ws[i]));
            }
        }
        assert_eq!(
            m["vertices"].as_u64().unwrap() as usize,
            verts.len(),
            "{}",
            fbx.display()
        );
        assert_eq!(
            m["polygons"].as_u64().unwrap() as usize,
            tris,
            "{}",
            fbx.display()
        );
        assert_eq!(
            m["armature"],
            serde_json::json!(["Armature"]),
            "{}",
            fbx.display()
        );
        let mut groups: Vec<String> = names.clone();
        groups.sort();
        groups.dedup();
        let got: Vec<String> = m["groups"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_owned())
            .collect();
        assert!(
            got.iter().all(|g| groups.contains(g)),
            "{}: groups {got:?}",
            fbx.display()
        );
        for &f in &frames {
            reference.world_pose(f, &mut pose);
            let world = |name: &str| {
                let k = reference
                    .joints
                    .iter()
                    .position(|j| j.name == name)
                    .unwrap();
                Mat4::from_rotation_translation(pose[k].0, pose[k].1)
            };
            let deformed = m["deformed"][f.to_string()].as_array().unwrap();
            for (k, v) in deformed.iter().enumerate() {
                let (p, js, ws) = verts[k * 25];
                let mut want = Vec3::ZERO;
                for i in 0..4 {
                    if ws[i] > 0.0 {
                        let j = js[i] as usize;
                        want +=
                            (world(&names[j]) * Mat4::from_scale(Vec3::splat(scale[j])) * ibm[j])
                                .transform_point3(p)
                                * ws[i];
                    }
                }
                let a: Vec<f32> = v
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                // Blender's Z-up world back to ours: (x, y, z) -> (x, z, -y).
                let got = Vec3::new(a[0], a[2], -a[1]);
                worst = worst.max((got - want).length());
            }
        }
    }
    eprintln!(
        "{}: Blender's skinned mesh, max vertex error {:.4} mm",
        fbx.display(),
        worst * 1e3
    );
    assert!(
        worst < 1e-3,
        "{}: deformed vertices {:.3} mm from glTF skinning",
        fbx.display(),
        worst * 1e3
    );
}

#[test]
fn character_fbx_opens_in_blender_and_ufbx() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let Some(dir) = checkers() else { return };
    let d = temp_dir("fbx", "character");
    let p = |f: &str| d.join(f).to_string_lossy().into_owned();
    let clip = repo("tests/data/motion/cmu_max_131_03_mj_hop.bvh");
    let figure = repo("tests/data/characters/RiggedFigure.glb");
    for out in ["fig.fbx", "fig.bvh"] {
        ok(&["retarget", &clip, "--character", &figure, "--out", &p(out)]);
    }
    check_fbx(&dir, &d.join("fig.fbx"), &d.join("fig.bvh"));
    let hop = repo("recordings/exo1-hop.mcap");
    let cesium = repo("tests/data/characters/CesiumMan.glb");
    for out in ["cesium.fbx", "cesium.bvh"] {
        ok(&["replay", &hop, "--character", &cesium, "--export", &p(out)]);
    }
    check_fbx(&dir, &d.join("cesium.fbx"), &d.join("cesium.bvh"));
    check_skin(
        &dir,
        &d.join("cesium.fbx"),
        &d.join("cesium.bvh"),
        Path::new(&cesium),
    );
    check_skin(
        &dir,
        &d.join("fig.fbx"),
        &d.join("fig.bvh"),
        Path::new(&figure),
    );
    let _ = std::fs::remove_dir_all(d);
}

/// Every command that writes a file refuses an extension naming a format it does not write: one line, exit 1,
/// nothing written.
#[test]
fn outputs_with_a_foreign_extension_are_refused() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let d = temp_dir("fbx", "ext");
    let p = |f: &str| d.join(f).to_string_lossy().into_owned();
    let walk = repo("recordings/exo1-walk.mcap");
    let clip = repo("tests/data/motion/cmu_max_131_03_mj_hop.bvh");
    let figure = repo("tests/data/characters/RiggedFigure.glb");
    let cases: Vec<(Vec<String>, &str, &str)> = vec![
        (
            vec!["export".into(), walk.clone(), "--out".into(), p("a.glb")],
            "a.glb",
            ".bvh or .fbx",
        ),
        (
            vec!["export".into(), walk.clone(), "--out".into(), p("a.txt")],
            "a.txt",
            ".bvh or .fbx",
        ),
        (
            vec!["replay".into(), walk.clone(), "--export".into(), p("b.obj")],
            "b.obj",
            ".bvh or .fbx",
        ),
        (
            vec!["replay".into(), walk.clone(), "--out".into(), p("c.bvh")],
            "c.bvh",
            ".mcap",
        ),
        (
            vec![
                "replay".into(),
                walk.clone(),
                "--character".into(),
                figure.clone(),
                "--export".into(),
                p("d.usd"),
            ],
            "d.usd",
            ".glb, .gltf, .bvh, .fbx or .vrm",
        ),
        (
            vec![
                "retarget".into(),
                clip.clone(),
                "--character".into(),
                figure.clone(),
                "--out".into(),
                p("e.dae"),
            ],
            "e.dae",
            ".glb, .gltf, .bvh, .fbx or .vrm",
        ),
        (
            vec!["synth".into(), clip.clone(), "--out".into(), p("f.bvh")],
            "f.bvh",
            ".mcap",
        ),
        (
            vec![
                "calibrate".into(),
                "--glove".into(),
                "5dt14:/nonexistent".into(),
                "--out".into(),
                p("g.toml"),
            ],
            "g.toml",
            ".json",
        ),
        (
            vec![
                "run".into(),
                "--exo".into(),
                "/nonexistent".into(),
                "--record".into(),
                p("h.bvh"),
            ],
            "h.bvh",
            ".mcap",
        ),
        (
            vec![
                "demo".into(),
                "--no-sinks".into(),
                "--record".into(),
                p("i.json"),
            ],
            "i.json",
            ".mcap",
        ),
        (
            vec![
                "demo".into(),
                "--no-sinks".into(),
                "--character".into(),
                figure.clone(),
                "--export".into(),
                p("j.abc"),
            ],
            "j.abc",
            ".glb, .gltf, .bvh, .fbx or .vrm",
        ),
    ];
    for (args, file, formats) in cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = mocapd(&a);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{a:?}: one line: {e}");
        assert!(e.contains(file) && e.contains(formats), "{a:?}: {e}");
        assert!(!d.join(file).exists(), "{a:?} wrote {file}");
    }
    let _ = std::fs::remove_dir_all(d);
}
