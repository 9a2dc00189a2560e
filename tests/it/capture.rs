//! The captured EXO-1 session in drivers/tests/data/captures replays into the rotations a correct host reconstructs.

use mocap_drivers::ReplayChunk;
use mocap_solve::humanoid;
use mocap_solve::pipeline::replay_chunks;
use mocap_solve::skeleton::rotation_angle;
use mocap_solve::solver::SolverConfig;

const CAPTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/drivers/tests/data/captures");

#[test]
fn captured_walk_replays_within_0_2_degrees_of_every_measurable_row() {
    let bytes = std::fs::read(format!("{CAPTURES}/exo1-walk.bin")).expect("capture");
    // Feed it as a host would read it: USB full-speed packets of 64 bytes.
    let chunks: Vec<ReplayChunk> = bytes
        .chunks(64)
        .enumerate()
        .map(|(i, c)| ReplayChunk {
            rx_time_ns: i as u64 * 250_000,
            data: c.to_vec(),
        })
        .collect();
    let r = replay_chunks(chunks, SolverConfig::default(), |_, _| {}).expect("replay");
    assert_eq!(r.driver.decode.errors, 0);
    let csv = std::fs::read_to_string(format!("{CAPTURES}/exo1-walk.measurable.csv")).expect("csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let bones: Vec<(usize, usize)> = header
        .iter()
        .enumerate()
        .filter_map(|(col, h)| {
            h.strip_suffix(".w").map(|b| {
                (
                    col,
                    humanoid::bone_index(b).unwrap_or_else(|| panic!("unknown bone {b}")),
                )
            })
        })
        .collect();
    assert_eq!(
        bones.len(),
        17,
        "Hips and the 16 bones with rotary channels"
    );
    let by_seq: std::collections::HashMap<u64, usize> = r
        .poses
        .iter()
        .enumerate()
        .map(|(i, p)| (p.seq, i))
        .collect();
    let mut rows = 0;
    let mut worst = (0.0f32, String::new());
    for line in lines {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.parse().expect("number"))
            .collect();
        let seq = v[0] as u64;
        let pose = &r.poses[*by_seq
            .get(&seq)
            .unwrap_or_else(|| panic!("no pose for seq {seq}"))];
        assert_eq!(pose.t_us, v[1] as u64, "suit clock of seq {seq}");
        for &(col, bone) in &bones {
            let q = glam::Quat::from_xyzw(
                v[col + 1] as f32,
                v[col + 2] as f32,
                v[col + 3] as f32,
                v[col] as f32,
            )
            .normalize();
            let e = rotation_angle(q, pose.world[bone]).to_degrees();
            if e > worst.0 {
                worst = (e, format!("{} at seq {seq}", humanoid::BONES[bone]));
            }
        }
        rows += 1;
    }
    assert_eq!(rows, 1800);
    assert!(
        worst.0 <= 0.2,
        "worst rotation error {:.4}° ({})",
        worst.0,
        worst.1
    );
    eprintln!(
        "captured session: {rows} rows, worst error {:.4}° ({})",
        worst.0, worst.1
    );
    // The zeros learned from the hold match the suit's true zeros (to the noise).
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{CAPTURES}/exo1-walk.json")).unwrap(),
    )
    .unwrap();
    let cal = r.calibration.expect("calibrated");
    for (i, z) in meta["zeros"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .take(36)
    {
        let got = cal.zeros[i].expect("rotary zero");
        let want = z.as_f64().unwrap() as f32;
        let d = ((got - want + 8192.0).rem_euclid(16384.0) - 8192.0).abs();
        assert!(d < 0.5, "channel {i}: zero {got} vs {want}");
    }
}
