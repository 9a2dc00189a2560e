//! The captured session exo1-walk.bin: exact message counts, zero errors, chunking-independent output, default layout.

use mocap_drivers::exo1::*;

use crate::util::{capture, decode_chunked, Owned};

#[test]
fn capture_decodes_cleanly_and_completely() {
    let bytes = capture();
    let mut d = StreamDecoder::new();
    let (mut logs, mut idents, mut acks, mut statuses) = (0, 0, 0, 0);
    let mut channels = Vec::new();
    let mut seqs = Vec::new();
    let mut errors = 0;
    d.push(&bytes, |m| match m {
        Ok(Message::Log(t)) => {
            assert_eq!(t, "boot ok");
            logs += 1
        }
        Ok(Message::Ident(id)) => {
            assert_eq!(id.channels, 44);
            assert_eq!(id.serial_str(), "EXO1-000042");
            idents += 1
        }
        Ok(Message::Channel(c)) => channels.push(c),
        Ok(Message::Ack(a)) => {
            assert_eq!(
                a,
                Ack {
                    command: msg_type::START,
                    result: ACK_OK
                }
            );
            acks += 1
        }
        Ok(Message::Sample(s)) => {
            assert_eq!(s.n, 44);
            assert!(s.quat.is_some() && s.feet.is_some());
            seqs.push(s.seq)
        }
        Ok(Message::Status(_)) => statuses += 1,
        Ok(other) => panic!("unexpected {other:?}"),
        Err(_) => errors += 1,
    });
    assert_eq!(errors, 0);
    assert_eq!(d.stats().errors, 0);
    assert_eq!(d.stats().discarded_bytes, 0);
    assert_eq!(d.stats().bytes, bytes.len() as u64);
    assert_eq!(d.pending(), 0);
    assert_eq!((logs, idents, acks), (1, 2, 1));
    assert!(statuses >= 6, "{statuses} STATUS");
    assert_eq!(seqs.len(), 1800);
    for w in seqs.windows(2) {
        assert_eq!(w[1], w[0].wrapping_add(1));
    }
    assert_eq!(channels, default_layout().channels);
    assert_eq!(d.stats().frames, (1 + 2 + 44 + 1 + 1800 + statuses) as u64);
}

#[test]
fn capture_ident_matches_default_layout_but_serial() {
    let bytes = capture();
    let mut want = default_layout().ident;
    want.serial = nul_pad("EXO1-000042");
    let want = Owned::Msg(format!("{:?}", Message::Ident(want)));
    let (out, _) = decode_chunked(&bytes, bytes.len());
    assert_eq!(out.iter().filter(|o| **o == want).count(), 2);
}

#[test]
fn capture_chunking_does_not_matter() {
    let bytes = capture();
    let (whole, dw) = decode_chunked(&bytes, bytes.len());
    let (seven, d7) = decode_chunked(&bytes, 7);
    let (single, d1) = decode_chunked(&bytes, 1);
    assert_eq!(whole.len(), dw.stats().frames as usize);
    assert!(whole == seven && whole == single);
    assert!(dw.stats() == d7.stats() && dw.stats() == d1.stats());
}
