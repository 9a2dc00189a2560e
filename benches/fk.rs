//! Side-by-side forward kinematics: ours ([`mocapd::retarget::ik::JointTree`]) against Pinocchio 4.1's C++
//! `forwardKinematics` and the `k` crate's `update_transforms`, on the models of Pinocchio's harness
//! (`benches/peers/pinbench/bench.cpp`): `human.urdf` (36 revolute joints) and the Panda (7 revolute, 2 prismatic
//! fingers), f64, every joint's world placement per call, in one process.
//!
//! Run with `cargo bench --bench fk`. Pinocchio runs as a subprocess, the `bench_pin_lib` binary built by
//! `sh benches/peers/setup_and_run.sh` (looked for in `$PEERS/pinbench/bench_pin_lib`, `$PEERS` defaulting to
//! `/tmp/mocap-peers`); without it the bench runs ours and k's only.
//!
//! Models: the joint trees in `fk/models.rs`, generated from example-robot-data 6.0.0's
//! `human_description/robots/human.urdf` (BSD-2-Clause, Gepetto team) and `panda_description/urdf/panda.urdf`
//! (Apache-2.0, Franka Emika): per movable joint, depth-first in file order like Pinocchio's parser, its parent, its
//! origin (fixed joints folded in), axis and limits. With the peer installed they are checked against the URDF files
//! through `k`'s URDF loader (every joint's world placement on 16 configurations), and k's own model is built from the
//! same constants, so the three libraries compute the same placements.
//!
//! Workload, as `bench.cpp`'s: 64 configurations from Pinocchio's `randomConfiguration` with limits clipped to
//! ±3 (glibc `rand()` from its default seed, replicated; the stream runs through human36, human36 with a free
//! flyer (42 draws each: 3 for its translation, 3 for its quaternion) and then the Panda, so the Panda's are the
//! harness's too; checked against Pinocchio's own draws); call i
//! takes configuration `i & 63`; 200 000 calls, best of 5 repetitions; ns per call.
//!
//! The machine's speed drifts, so each pass runs ours, then Pinocchio, then k, and ratios are taken within a
//! pass; three passes (`FK_PASSES=n`), then the median ratios.

#![forbid(unsafe_code)]

use glam::{DAffine3, DQuat, DVec3};
use k::nalgebra as na;
use mocapd::retarget::ik::{log6_distance, JointTree, Motion, TreeJoint};
use std::hint::black_box;
use std::process::Command;
use std::time::Instant;

#[path = "common/glibc_rand.rs"]
mod glibc_rand;
use glibc_rand::GlibcRand;

#[path = "fk/models.rs"]
mod models;
use models::*;

const PASSES: usize = 3;
const CALLS: usize = 200_000;
const CONFIGS: usize = 64;

fn origin(j: &UrdfJoint) -> DAffine3 {
    let [w, x, y, z] = j.quat_wxyz;
    DAffine3::from_rotation_translation(DQuat::from_xyzw(x, y, z, w), DVec3::from(j.xyz))
}

fn our_tree(joints: &[UrdfJoint]) -> JointTree {
    JointTree::new(
        DAffine3::IDENTITY,
        joints
            .iter()
            .map(|j| TreeJoint {
                parent: j.parent,
                origin: origin(j),
                axis: DVec3::from(j.axis),
                motion: if j.prismatic {
                    Motion::Prismatic
                } else {
                    Motion::Revolute
                },
            })
            .collect(),
    )
}

/// k's model of the same tree: a fixed base node, then one node per joint.
fn k_tree(joints: &[UrdfJoint]) -> k::Chain<f64> {
    let base = k::NodeBuilder::new()
        .name("base")
        .joint_type(k::JointType::Fixed)
        .into_node();
    let nodes: Vec<k::Node<f64>> = joints
        .iter()
        .map(|j| {
            let [w, x, y, z] = j.quat_wxyz;
            let axis = na::Unit::new_normalize(na::Vector3::new(j.axis[0], j.axis[1], j.axis[2]));
            k::NodeBuilder::new()
                .name(j.name)
                .translation(na::Translation3::new(j.xyz[0], j.xyz[1], j.xyz[2]))
                .rotation(na::UnitQuaternion::from_quaternion(na::Quaternion::new(
                    w, x, y, z,
                )))
                .joint_type(if j.prismatic {
                    k::JointType::Linear { axis }
                } else {
                    k::JointType::Rotational { axis }
                })
                .limits(Some(k::joint::Range::new(j.lower, j.upper)))
                .into_node()
        })
        .collect();
    for (j, n) in joints.iter().zip(&nodes) {
        n.set_parent(j.parent.map_or(&base, |p| &nodes[p]));
    }
    k::Chain::from_root(base)
}

fn iso_to_affine(t: &na::Isometry3<f64>) -> DAffine3 {
    let q = t.rotation.quaternion();
    DAffine3::from_rotation_translation(
        DQuat::from_xyzw(q.i, q.j, q.k, q.w),
        DVec3::new(t.translation.x, t.translation.y, t.translation.z),
    )
}

/// The worst placement difference (log6) between ours and `chain`'s nodes of the same names over `qs`.
fn worst_against(
    tree: &JointTree,
    joints: &[UrdfJoint],
    chain: &k::Chain<f64>,
    qs: &[Vec<f64>],
) -> f64 {
    let nodes: Vec<k::Node<f64>> = joints
        .iter()
        .map(|j| {
            chain
                .find(j.name)
                .unwrap_or_else(|| panic!("no joint {}", j.name))
                .clone()
        })
        .collect();
    let mut out = vec![DAffine3::IDENTITY; tree.dof()];
    let mut worst = 0.0f64;
    for q in qs {
        for (n, v) in nodes.iter().zip(q) {
            n.set_joint_position_unchecked(*v);
        }
        chain.update_transforms();
        tree.forward(q, &mut out);
        for (n, o) in nodes.iter().zip(&out) {
            worst = worst.max(log6_distance(
                &iso_to_affine(&n.world_transform().unwrap()),
                o,
            ));
        }
    }
    worst
}

/// `bench.cpp`'s timing: `n` calls on configuration `i & 63`, best of 5 repetitions, ns per call.
fn bench(mut f: impl FnMut(usize)) -> f64 {
    (0..5)
        .map(|_| {
            let t = Instant::now();
            for i in 0..CALLS {
                f(i);
            }
            t.elapsed().as_secs_f64() * 1e9 / CALLS as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// Runs `bench_pin_lib` and reads its FK column: model name → ns per call.
fn run_pinocchio(bin: &str) -> Result<Vec<(String, f64)>, String> {
    let out = Command::new(bin)
        .output()
        .map_err(|e| format!("{bin}: {e}"))?;
    if !out.status.success() {
        return Err(format!("{bin} exited with {}", out.status));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // "human36     nq=36 nv=36 njoints=37 | FK  2486.9 ns | FK+frames ..."
    let rows: Vec<(String, f64)> = text
        .lines()
        .filter_map(|l| {
            let name = l.split_whitespace().next()?;
            let fk = l
                .split("| FK ")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()?;
            Some((name.to_string(), fk))
        })
        .collect();
    if rows.is_empty() {
        return Err(format!("{bin}: no FK lines in:\n{text}"));
    }
    Ok(rows)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() {
    let peers = std::env::var("PEERS").unwrap_or_else(|_| "/tmp/mocap-peers".into());
    let pin_bin = format!("{peers}/pinbench/bench_pin_lib");
    let have_pin = std::path::Path::new(&pin_bin).exists();
    if !have_pin {
        println!("Pinocchio peer not installed ({pin_bin} missing): install it with `sh benches/peers/setup_and_run.sh` (about 5 minutes; PEERS={peers}); running ours and k's only");
    }
    // bench.cpp's stream: human36, human36 with a free flyer (6 draws first), then the panda.
    let mut rand = GlibcRand::new();
    let mut draw = |joints: &[UrdfJoint], extra: usize| -> Vec<Vec<f64>> {
        (0..CONFIGS)
            .map(|_| {
                for _ in 0..extra {
                    rand.rand();
                }
                joints
                    .iter()
                    .map(|j| rand.uniform(j.lower.max(-3.0), j.upper.min(3.0)))
                    .collect()
            })
            .collect()
    };
    let human_qs = draw(&HUMAN36, 0);
    let _ = draw(&HUMAN36, 6);
    let panda_qs = draw(&PANDA9, 0);
    // Pinocchio's own randomConfiguration (pin 4.1 in Python, a fresh process) gives these first values.
    for (what, got, want) in [
        (
            "human36",
            &human_qs[0][..3],
            [
                2.3532082615228784,
                -0.014705450980543544,
                0.4793522422341985,
            ],
        ),
        (
            "panda",
            &panda_qs[0][..3],
            [-2.8061827572738207, -0.9157623562519264, 0.6721739681804899],
        ),
    ] {
        let d = got
            .iter()
            .zip(want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            d < 1e-12,
            "{what}: the replicated configurations differ from Pinocchio's ({got:?})"
        );
    }

    // (name in bench.cpp's output, joints, configurations, URDF under example-robot-data's robots/)
    type Model<'a> = (&'a str, &'a [UrdfJoint], &'a Vec<Vec<f64>>, &'a str);
    let models: [Model<'_>; 2] = [
        (
            "human36",
            &HUMAN36,
            &human_qs,
            "human_description/robots/human.urdf",
        ),
        (
            "panda",
            &PANDA9,
            &panda_qs,
            "panda_description/urdf/panda.urdf",
        ),
    ];
    let trees: Vec<JointTree> = models.iter().map(|m| our_tree(m.1)).collect();
    let ks: Vec<k::Chain<f64>> = models.iter().map(|m| k_tree(m.1)).collect();
    let robots = format!("{peers}/pin/cmeel.prefix/share/example-robot-data/robots");
    for ((name, joints, qs, file), (tree, kc)) in models.iter().zip(trees.iter().zip(&ks)) {
        let e = worst_against(tree, joints, kc, &qs[..16]);
        println!("{name}: ours vs k on the same constants: max placement log6 error {e:.1e}");
        assert!(e < 1e-9, "{name}: ours and k disagree");
        let urdf = format!("{robots}/{file}");
        if let Ok(c) = k::Chain::<f64>::from_urdf_file(&urdf) {
            let e = worst_against(tree, joints, &c, &qs[..16]);
            println!("{name}: ours vs {urdf} (k's URDF loader): max placement log6 error {e:.1e}");
            assert!(e < 1e-9, "{name}: the constants disagree with {urdf}");
        }
    }

    let passes = std::env::var("FK_PASSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(PASSES);
    println!(
        "{:<5} {:<8} {:>4} | {:>12} | {:>12} | {:>12} | {:>8} {:>8}",
        "pass", "model", "dof", "ours ns", "Pinocchio ns", "k ns", "ours/pin", "ours/k"
    );
    let mut ratios = vec![(Vec::new(), Vec::new()); models.len()];
    for pass in 1..=passes {
        let ours: Vec<f64> = models
            .iter()
            .zip(&trees)
            .map(|((_, _, qs, _), tree)| {
                let mut out = vec![DAffine3::IDENTITY; tree.dof()];
                bench(|i| {
                    tree.forward(black_box(&qs[i & (CONFIGS - 1)]), &mut out);
                    black_box(&out);
                })
            })
            .collect();
        let pin = if have_pin {
            run_pinocchio(&pin_bin)
                .map_err(|e| println!("Pinocchio peer failed: {e}"))
                .ok()
        } else {
            None
        };
        let kt: Vec<f64> = models
            .iter()
            .zip(&ks)
            .map(|((_, _, qs, _), kc)| {
                bench(|i| {
                    kc.set_joint_positions_unchecked(black_box(&qs[i & (CONFIGS - 1)]));
                    kc.update_transforms();
                })
            })
            .collect();
        for (m, ((name, joints, _, _), r)) in models.iter().zip(ratios.iter_mut()).enumerate() {
            let p = pin
                .as_ref()
                .and_then(|rows| rows.iter().find(|(n, _)| n == name).map(|r| r.1));
            if let Some(p) = p {
                r.0.push(ours[m] / p);
            }
            r.1.push(ours[m] / kt[m]);
            println!(
                "{:<5} {:<8} {:>4} | {:>12.1} | {:>12} | {:>12.1} | {:>8} {:>8.3}",
                pass,
                name,
                joints.len(),
                ours[m],
                p.map(|p| format!("{p:.1}")).unwrap_or_else(|| "-".into()),
                kt[m],
                p.map(|p| format!("{:.3}", ours[m] / p))
                    .unwrap_or_else(|| "-".into()),
                ours[m] / kt[m],
            );
        }
    }
    println!("\nsummary: median over passes of the same-pass time ratios");
    for ((name, ..), (pin, k)) in models.iter().zip(ratios) {
        let pin = if pin.is_empty() {
            "-".into()
        } else {
            format!("{:.3}", median(pin))
        };
        println!("{name:<8} ours/Pinocchio {pin:>6}  ours/k {:.3}", median(k));
    }
}
