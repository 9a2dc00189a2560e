//! Transports: replay chunking, prefixes, pacing and exhaustion; serial hang-up maps to Disconnected.

use std::time::{Duration, Instant};

use mocap_drivers::{ReplayChunk, ReplayTransport, SerialTransport, Transport, TransportError};

#[test]
fn replay_returns_chunks_prefixes_and_then_disconnects() {
    let mut r = ReplayTransport::new(vec![
        ReplayChunk {
            rx_time_ns: 10,
            data: vec![1, 2, 3, 4, 5],
        },
        ReplayChunk {
            rx_time_ns: 20,
            data: vec![6],
        },
    ]);
    let mut buf = [0u8; 3];
    assert_eq!(r.read(&mut buf, Duration::ZERO).unwrap(), 3);
    assert_eq!((buf, r.rx_time_ns()), ([1, 2, 3], Some(10)));
    assert_eq!(r.read(&mut buf, Duration::ZERO).unwrap(), 2);
    assert_eq!(&buf[..2], &[4, 5]);
    assert_eq!(r.read(&mut buf, Duration::ZERO).unwrap(), 1);
    assert_eq!((buf[0], r.rx_time_ns()), (6, Some(20)));
    assert!(r.is_exhausted());
    assert!(matches!(
        r.read(&mut buf, Duration::ZERO),
        Err(TransportError::Disconnected)
    ));
    r.write(&[9, 8]).unwrap();
    r.write(&[7]).unwrap();
    assert_eq!(r.writes(), &[9, 8, 7]);
}

#[test]
fn replay_from_bytes_has_no_rx_time() {
    let mut r = ReplayTransport::from_bytes(&[1, 2, 3, 4, 5], 2);
    let mut buf = [0u8; 8];
    let mut got = Vec::new();
    while let Ok(n) = r.read(&mut buf, Duration::ZERO) {
        assert_eq!(r.rx_time_ns(), None);
        got.push(buf[..n].to_vec());
    }
    assert_eq!(got, vec![vec![1, 2], vec![3, 4], vec![5]]);
}

#[test]
fn replay_realtime_paces_by_rx_time() {
    let ms = 1_000_000;
    let chunks = (0..3)
        .map(|i| ReplayChunk {
            rx_time_ns: 1_000 * ms + i * 30 * ms,
            data: vec![i as u8],
        })
        .collect();
    let mut r = ReplayTransport::new(chunks).realtime();
    let mut buf = [0u8; 4];
    let start = Instant::now();
    let mut got = Vec::new();
    let mut empty = 0;
    loop {
        match r.read(&mut buf, Duration::from_millis(5)) {
            Ok(0) => empty += 1,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(_) => break,
        }
    }
    assert_eq!(got, vec![0, 1, 2]);
    assert!(
        empty > 0,
        "short timeouts return Ok(0) before a chunk is due"
    );
    assert!(start.elapsed() >= Duration::from_millis(60));
}

#[test]
fn serial_hangup_is_disconnected() {
    let (master, slave) = serialport::TTYPort::pair().expect("pty pair");
    let mut m = SerialTransport::from_tty(master);
    let mut s = SerialTransport::from_tty(slave);
    s.write(&[1, 2, 3]).unwrap();
    let mut buf = [0u8; 8];
    let mut got = Vec::new();
    while got.len() < 3 {
        let n = m.read(&mut buf, Duration::from_secs(5)).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, vec![1, 2, 3]);
    assert_eq!(
        m.read(&mut buf, Duration::from_millis(10)).unwrap(),
        0,
        "timeout is Ok(0)"
    );
    drop(s);
    let mut result = Ok(0);
    for _ in 0..10 {
        result = m.read(&mut buf, Duration::from_millis(100));
        if result.is_err() {
            break;
        }
    }
    assert!(
        matches!(result, Err(TransportError::Disconnected)),
        "{result:?}"
    );
}
