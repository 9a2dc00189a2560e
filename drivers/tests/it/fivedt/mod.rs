//! 5DT Data Glove Ultra: the captured DG05UR report, product ids, codec round trips, a recorded stream with garbage through the driver, live drain-to-newest, and HID enumeration.

mod stream;

use crate::util::Lcg;
use std::time::Duration;

use mocap_drivers::fivedt::*;
use mocap_drivers::{
    hid, GloveDriver, GloveError, GloveEvent, GloveInfo, GloveModel, GloveSample, Hand,
    ReplayChunk, ReplayTransport, TransportError,
};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/5dt");

/// The serial in the captured report.
const CAPTURED_SERIAL: &str = "DG05UR02953051005051005";
/// Thumb..little of the captured report.
const CAPTURED_VALUES: [u16; 5] = [860, 2074, 1324, 1830, 1465];

fn data_file(name: &str) -> Vec<u8> {
    let path = format!("{DATA}/{name}");
    std::fs::read(&path).unwrap_or_else(|e| panic!("read {path}: {e}"))
}

/// The real DG05UR report (`docs/5dt-data-glove-ultra.md`), 64 bytes. The
/// reference elides the serial after `DG05UR`; the bytes here, serial included, are the capture
/// as its source publishes it (`alpdik/arm-o7-digital-twin`, `test/test_mapping.py`), see
/// tests/data/5dt/README.md.
fn captured() -> Vec<u8> {
    data_file("dg5ur-captured.bin")
}

fn encode(model: GloveModel, values: &[u16], serial: &str) -> Vec<u8> {
    let mut out = [0u8; REPORT_LEN];
    encode_report(model, values, serial, &mut out);
    out.to_vec()
}

fn decode(report: &[u8], model: GloveModel) -> Result<GloveSample, ReportError> {
    let mut s = GloveSample::new(model, 0);
    decode_report(report, model, &mut s).map(|()| s)
}

#[test]
fn captured_dg5ur_report_decodes() {
    let r = captured();
    assert_eq!(r.len(), REPORT_LEN);
    let s = decode(&r, GloveModel::FiveDt5).unwrap();
    assert_eq!(s.values(), &CAPTURED_VALUES);
    assert_eq!(
        (s.model, s.n, s.present),
        (GloveModel::FiveDt5, 5, 0b1_1111)
    );
    assert_eq!((s.full_scale, s.seq, s.device_t_us), (4095, 0, None));
    assert_eq!(serial_of(&r), Some(CAPTURED_SERIAL));
    // The encoder reproduces the capture byte for byte.
    assert_eq!(
        encode(GloveModel::FiveDt5, &CAPTURED_VALUES, CAPTURED_SERIAL),
        r
    );
}

#[test]
fn product_ids_of_the_reference_list() {
    use GloveModel::{FiveDt14 as Dg14, FiveDt5 as Dg5};
    use Hand::{Left as L, Right as R};
    use Link::{Wired as W, WirelessA as A, WirelessB as B};
    let table = [
        (0x0000, Dg14, R, W),
        (0x0001, Dg14, L, W),
        (0x0002, Dg14, R, A),
        (0x0003, Dg14, L, A),
        (0x0006, Dg14, R, B),
        (0x0007, Dg14, L, B),
        (0x0010, Dg5, R, W),
        (0x0011, Dg5, L, W),
        (0x0012, Dg5, R, A),
        (0x0013, Dg5, L, A),
        (0x0016, Dg5, R, B),
        (0x0017, Dg5, L, B),
    ];
    for (pid, model, hand, link) in table {
        assert_eq!(identify(pid), (model, hand, link), "{pid:#06x}");
        assert_eq!(product_id(model, hand, link), pid);
        assert!(pid_matches(pid, model, Some(hand)) && pid_matches(pid, model, None));
    }
    // Every model/hand/link combination round-trips the other way too.
    for model in [Dg14, Dg5] {
        for hand in [L, R] {
            for link in [W, A, B] {
                assert_eq!(identify(product_id(model, hand, link)), (model, hand, link));
            }
        }
    }
    // Port bits 0x4 alone are not in the list: they read as wired.
    assert_eq!(identify(0x0014), (Dg5, R, W));
    assert_eq!(identify(0x0015), (Dg5, L, W));
    assert_eq!(VENDOR_ID, 0x5D70);
}

#[test]
fn encode_decode_round_trip_random() {
    let mut rng = Lcg(0x5D70);
    for model in [GloveModel::FiveDt5, GloveModel::FiveDt14] {
        for hand in [Hand::Left, Hand::Right] {
            let serial = format!(
                "DG{:02}U{}{:08}",
                model.sensors(),
                if hand == Hand::Left { 'L' } else { 'R' },
                rng.below(100_000_000)
            );
            for _ in 0..500 {
                let values: Vec<u16> = (0..model.sensors()).map(|_| rng.value(4095)).collect();
                let r = encode(model, &values, &serial);
                let s = decode(&r, model).unwrap();
                assert_eq!(s.values(), &values[..]);
                assert_eq!(s.n as usize, model.sensors());
                assert_eq!(serial_of(&r), Some(&serial[..]));
            }
            // The extremes of the 12-bit range.
            for v in [0, FULL_SCALE] {
                let values = vec![v; model.sensors()];
                assert_eq!(
                    decode(&encode(model, &values, &serial), model)
                        .unwrap()
                        .values(),
                    &values[..]
                );
            }
        }
    }
}
