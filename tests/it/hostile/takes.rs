//! Hostile and truncated MCAP takes: built record by record, failing with one line or recovered.

use super::*;

fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

fn mcap_str(s: &[u8]) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend_from_slice(s);
    v
}

fn header() -> Vec<u8> {
    let mut v = b"\x89MCAP0\r\n".to_vec();
    v.extend(record(
        0x01,
        &[mcap_str(b""), mcap_str(b"hostile")].concat(),
    ));
    v
}

fn hostile_mcap() -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        (
            "wrong magic".into(),
            b"\x89MCAX0\r\n\x01\0\0\0\0\0\0\0\0".to_vec(),
        ),
        ("magic only".into(), b"\x89MCAP0\r\n".to_vec()),
        ("record length 2^60".into(), {
            let mut b = header();
            b.push(0x05);
            b.extend_from_slice(&(1u64 << 60).to_le_bytes());
            b.extend_from_slice(&[0; 32]);
            b
        }),
        ("record length 2^64-1".into(), {
            let mut b = header();
            b.push(0x04);
            b.extend_from_slice(&u64::MAX.to_le_bytes());
            b
        }),
        ("chunk uncompressed size 2^62".into(), {
            let mut body = Vec::new();
            body.extend_from_slice(&0u64.to_le_bytes());
            body.extend_from_slice(&0u64.to_le_bytes());
            body.extend_from_slice(&(1u64 << 62).to_le_bytes());
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend(mcap_str(b"zstd"));
            body.extend_from_slice(&64u64.to_le_bytes());
            body.extend_from_slice(&[0x28, 0xb5, 0x2f, 0xfd]);
            body.extend_from_slice(&[0; 60]);
            let mut b = header();
            b.extend(record(0x06, &body));
            b
        }),
        ("chunk records length 2^63".into(), {
            let mut body = Vec::new();
            body.extend_from_slice(&[0; 16]);
            body.extend_from_slice(&100u64.to_le_bytes());
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend(mcap_str(b""));
            body.extend_from_slice(&(1u64 << 63).to_le_bytes());
            body.extend_from_slice(&[0; 100]);
            let mut b = header();
            b.extend(record(0x06, &body));
            b
        }),
        ("string length 2^32-1".into(), {
            let mut b = header();
            let mut body = vec![1, 0, 0, 0];
            body.extend_from_slice(&u32::MAX.to_le_bytes());
            body.extend_from_slice(b"/device/exo/raw");
            b.extend(record(0x04, &body));
            b
        }),
        ("non-UTF-8 topic".into(), {
            let mut b = header();
            let body = [
                vec![1, 0, 0, 0],
                mcap_str(b"/device/\xff\xfe/raw"),
                mcap_str(b"mocapd.raw"),
                0u32.to_le_bytes().to_vec(),
            ]
            .concat();
            b.extend(record(0x04, &body));
            b
        }),
        ("message on an unknown channel".into(), {
            let mut b = header();
            let body = [vec![9, 0], vec![0; 20], b"hi".to_vec()].concat();
            b.extend(record(0x05, &body));
            b
        }),
        ("NaN and huge pose".into(), {
            // A /pose/truth channel whose message claims 65535 rotations and holds NaN.
            let mut b = header();
            let ch = [
                vec![1, 0, 0, 0],
                mcap_str(b"/pose/truth"),
                mcap_str(b"mocapd.pose.v1"),
                0u32.to_le_bytes().to_vec(),
            ]
            .concat();
            b.extend(record(0x04, &ch));
            let mut pose = vec![0u8; 8 + 8 + 4];
            pose.extend(f32::NAN.to_le_bytes().repeat(3));
            pose.extend_from_slice(&u16::MAX.to_le_bytes());
            pose.extend(f32::NAN.to_le_bytes().repeat(8));
            let msg = [vec![1, 0], vec![0; 20], pose].concat();
            b.extend(record(0x05, &msg));
            b
        }),
        ("no device, only a header".into(), header()),
    ];
    let good = std::fs::read(small_take()).unwrap();
    let n = good.len();
    // Cut inside the header, in the middle and just before the end magic: a take without its
    // footer is a killed recording and is recovered (see `truncated_takes_are_recovered_or_fail`),
    // so only cuts that leave nothing usable belong here.
    for c in [3usize, 8, 12, 20] {
        v.push((format!("cut at {c} of {n}"), good[..c].to_vec()));
    }
    v.push(("NUL bytes the size of a take".into(), vec![0; n]));
    v
}

#[test]
fn hostile_takes_fail_with_one_line() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let mut problems = Vec::new();
    for (i, (label, bytes)) in hostile_mcap().into_iter().enumerate() {
        let f = write(&format!("bad{i}.mcap"), &bytes);
        problems.extend(expect_error(
            &format!("MCAP {label}"),
            &f,
            &take_commands(&f),
        ));
    }
    report(problems);
}

/// A take cut anywhere is either recovered (a killed writer: exit 0, one warning naming the file)
/// or refused with one line; never a panic, a hang or a multi-line message.
#[test]
fn truncated_takes_are_recovered_or_fail() {
    let _forks = crate::support::forks(); // it spawns processes: not while a pty test runs
    let good = std::fs::read(small_take()).unwrap();
    let mut problems = Vec::new();
    for (i, (label, bytes)) in cuts(&good).into_iter().enumerate() {
        let f = write(&format!("cut{i}.mcap"), &bytes);
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        for args in take_commands(&f) {
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            let r = mocapd(&a);
            let lines: Vec<&str> = r
                .stderr
                .trim()
                .lines()
                .filter(|l| l.contains("WARN") || l.starts_with("error"))
                .collect();
            eprintln!(
                "| MCAP {label} [{}] | exit {:?}: `{}` |",
                a[0],
                r.code,
                lines.join(" / ").replace(dir().to_str().unwrap(), "…")
            );
            if r.took >= TIMEOUT || r.code.is_none() || r.code == Some(101) {
                problems.push(format!(
                    "{label} {a:?}: {:?} after {:?}: {}",
                    r.code, r.took, r.stderr
                ));
                continue;
            }
            let errors: Vec<&&str> = lines.iter().filter(|l| l.starts_with("error")).collect();
            if r.code != Some(0) && (errors.len() != 1 || !errors[0].contains(&name)) {
                problems.push(format!(
                    "{label} {a:?}: failed without one `error: {name}` line: {}",
                    r.stderr
                ));
            }
            if r.code == Some(0) && !r.stderr.contains("recovered") {
                problems.push(format!(
                    "{label} {a:?}: succeeded without saying it recovered: {}",
                    r.stderr
                ));
            }
        }
    }
    report(problems);
}
