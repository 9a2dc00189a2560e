//! Truncated and corrupted takes never panic; errors are one line and name the file.

use super::*;
use crate::support::Rng;
use glam::{Quat, Vec3};
use mocapd::recording::{Take, TakeWriter};
use serde_json::json;

#[test]
fn truncated_and_corrupted_takes_never_panic() {
    let ops = fixture(4, 60);
    let path = temp_path("damaged");
    write_ops(&path, &ops, |w, done| {
        if done % 25 == 0 {
            w.flush().unwrap();
        }
    })
    .finish()
    .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let full = expected(&ops, false);
    assert_take(&Take::from_bytes(&bytes).unwrap(), &full);

    // Cuts (every byte of the head and tail, a spread in between): an error or a recovered
    // prefix of the take.
    let mut recovered = 0;
    let len = bytes.len();
    let cuts = (0..400)
        .chain((400..len - 200).step_by(len / 1500))
        .chain(len - 200..len);
    let mut tried = 0;
    for cut in cuts {
        tried += 1;
        if let Ok(take) = Take::from_bytes(&bytes[..cut]) {
            assert!(take.recovered, "cut at {cut} of {}", bytes.len());
            let n = message_count(&take);
            if n == 0 {
                // Cut before the first chunk: not even the channels are there.
                assert_eq!(message_count(&take), 0, "cut at {cut}");
                assert!(take.devices.is_empty(), "cut at {cut}");
            } else {
                assert_eq!(take, expected(&ops[..n], true), "cut at {cut}");
            }
            recovered += 1;
        }
    }
    assert!(
        recovered > tried / 2,
        "{recovered} of {tried} cuts recovered"
    );

    // Random byte flips: anything but a panic.
    let mut rng = Rng::new(99);
    for _ in 0..500 {
        let mut damaged = bytes.clone();
        for _ in 0..=rng.below(4) {
            let i = rng.below(damaged.len() as u64) as usize;
            damaged[i] ^= 1 << rng.below(8);
        }
        let _ = Take::from_bytes(&damaged);
    }

    // Absurd lengths are refused before anything is allocated.
    let mut file = b"\x89MCAP0\r\n".to_vec();
    let header = [0u32.to_le_bytes(), 0u32.to_le_bytes()].concat();
    file.push(0x01);
    file.extend_from_slice(&(header.len() as u64).to_le_bytes());
    file.extend_from_slice(&header);
    let mut channel = file.clone();
    channel.push(0x04);
    channel.extend_from_slice(&12u64.to_le_bytes());
    channel.extend_from_slice(&[1, 0, 0, 0]);
    channel.extend_from_slice(&u32::MAX.to_le_bytes()); // topic "length"
    channel.extend_from_slice(&[0; 4]);
    let take = Take::from_bytes(&channel).unwrap();
    assert!(take.recovered && take.devices.is_empty());
    let mut huge = file.clone();
    huge.push(0x06);
    huge.extend_from_slice(&u64::MAX.to_le_bytes());
    assert_eq!(message_count(&Take::from_bytes(&huge).unwrap()), 0);

    assert!(Take::from_bytes(b"").is_err());
    assert!(Take::from_bytes(b"not an mcap file").is_err());
    remove(&[&path]);
}

#[test]
fn errors_are_one_line_and_name_the_file() {
    let missing = temp_path("missing");
    let e = format!("{}", Take::open(&missing).unwrap_err());
    assert!(
        e.contains(&*missing.to_string_lossy()) && !e.contains('\n'),
        "{e}"
    );

    let path = temp_path("misuse");
    let mut w = TakeWriter::create(&path).unwrap();
    let e = TakeWriter::create(&path).err().unwrap().to_string();
    assert!(e.contains(&*path.to_string_lossy()), "{e}");

    let dev = w.add_device("exo", "exo1", "/dev/ttyUSB0").unwrap();
    assert!(w.add_device("exo", "exo1", "/dev/ttyUSB1").is_err());
    assert!(w.add_device("bad/name", "x", "y").is_err());
    assert!(w.write_json("/nope", 1, &json!({})).is_err());
    assert!(w
        .write_pose("/pose/other", 1, 0, 0, 0, Vec3::ZERO, &[])
        .is_err());
    let too_many = vec![Quat::IDENTITY; usize::from(u16::MAX) + 1];
    assert!(w
        .write_pose("/pose/solved", 1, 0, 0, 0, Vec3::ZERO, &too_many)
        .is_err());
    w.write_json("/skeleton", 1, &json!({"joints": []}))
        .unwrap();
    let e = w
        .write_json("/skeleton", 2, &json!({}))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&*path.to_string_lossy()) && e.contains("/skeleton"),
        "{e}"
    );
    w.write_pose("/pose/solved", 3, 0, 0, 0, Vec3::ZERO, &[])
        .unwrap();

    let other = temp_path("other");
    let mut w2 = TakeWriter::create(&other).unwrap();
    assert!(w2.write_raw(&dev, 1, b"x").is_err());
    w.write_raw(&dev, 4, b"x").unwrap();
    w2.finish().unwrap();
    w.finish().unwrap();

    let take = Take::open(&path).unwrap();
    assert_eq!(take.devices[0].raw, vec![(4, b"x".to_vec())]);
    assert_eq!(take.solved.len(), 1);
    assert!(!take.recovered);
    remove(&[&path, &other]);
}
