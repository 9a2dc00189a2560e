//! Unit tests of the 5DT report decoder, encoder, product-id bit field and driver.

use super::*;

fn sample() -> GloveSample {
    GloveSample::new(GloveModel::FiveDt5, FULL_SCALE)
}

fn dg5(values: [u16; 5]) -> [u8; REPORT_LEN] {
    let mut r = [0; REPORT_LEN];
    encode_report(GloveModel::FiveDt5, &values, "DG05UR-TEST", &mut r);
    r
}

#[test]
fn encoded_dg5_has_the_reference_layout() {
    let r = dg5([1, 2, 3, 4, 0x0FFF]);
    assert_eq!(&r[..6], &[0, 1, 0, 1, 0, 0]);
    assert_eq!(&r[24..30], &[0x0F, 0xFF, 0x0F, 0xFF, 0, 0]);
    assert_eq!(&r[30..34], &[0x00, 0x02, 0, 0]);
    assert_eq!(&r[34..45], b"DG05UR-TEST");
    assert_eq!(&r[45..47], &[0xFF, 0xFF]);
    assert!(r[47..].iter().all(|&b| b == 0));
}

#[test]
fn encoded_dg14_has_status_at_word_14() {
    let mut r = [0; REPORT_LEN];
    let values: Vec<u16> = (100..114).collect();
    encode_report(GloveModel::FiveDt14, &values, "DG14UL", &mut r);
    assert_eq!(word(&r, 0), 100);
    assert_eq!(word(&r, 13), 113);
    assert_eq!(
        (word(&r, 14), word(&r, 15), word(&r, 16)),
        (STATUS_OK, 0, 0)
    );
    assert_eq!(serial_of(&r), Some("DG14UL"));
}

#[test]
fn wrong_lengths_are_rejected() {
    let r = dg5([1; 5]);
    let mut s = sample();
    for len in [0, 1, 63, 65, 128] {
        let mut long = r.to_vec();
        long.resize(len, 0);
        assert_eq!(
            decode_report(&long, GloveModel::FiveDt5, &mut s),
            Err(ReportError::WrongLength { len })
        );
    }
}

#[test]
fn twelve_bit_limits() {
    let mut s = sample();
    decode_report(&dg5([0, 4095, 0, 4095, 1]), GloveModel::FiveDt5, &mut s).unwrap();
    assert_eq!(s.values(), &[0, 4095, 0, 4095, 1]);
    // 4096 in both copies of the ring finger.
    let mut r = dg5([0; 5]);
    r[18..22].copy_from_slice(&[0x10, 0x00, 0x10, 0x00]);
    assert_eq!(
        decode_report(&r, GloveModel::FiveDt5, &mut s),
        Err(ReportError::OutOfRange {
            word: 9,
            value: 4096
        })
    );
    // A "negative" word as VRPN's signed read would see it.
    let mut r = [0u8; REPORT_LEN];
    r[26] = 0xFF;
    r[27] = 0xFE;
    let mut s14 = GloveSample::new(GloveModel::FiveDt14, FULL_SCALE);
    assert_eq!(
        decode_report(&r, GloveModel::FiveDt14, &mut s14),
        Err(ReportError::OutOfRange {
            word: 13,
            value: 0xFFFE
        })
    );
}

#[test]
fn dg5_group_checks() {
    let mut s = sample();
    let mut r = dg5([10, 20, 30, 40, 50]);
    r[9] = 21; // index, second copy
    assert_eq!(
        decode_report(&r, GloveModel::FiveDt5, &mut s),
        Err(ReportError::DuplicateMismatch {
            sensor: 1,
            first: 20,
            second: 21
        })
    );
    let mut r = dg5([10, 20, 30, 40, 50]);
    r[29] = 1; // little, zero word
    assert_eq!(
        decode_report(&r, GloveModel::FiveDt5, &mut s),
        Err(ReportError::NonZeroPad { word: 14, value: 1 })
    );
    // The status word, word 16 and the serial are not checked.
    let mut r = dg5([10, 20, 30, 40, 50]);
    r[30..34].copy_from_slice(&[0xAB, 0xCD, 0x12, 0x34]);
    r[34..].fill(0xEE);
    decode_report(&r, GloveModel::FiveDt5, &mut s).unwrap();
    assert_eq!(s.values(), &[10, 20, 30, 40, 50]);
    assert_eq!(serial_of(&r), None);
}

#[test]
fn error_leaves_the_sample_alone_and_seq_is_untouched() {
    let mut s = sample();
    s.seq = 77;
    decode_report(&dg5([1, 2, 3, 4, 5]), GloveModel::FiveDt5, &mut s).unwrap();
    let before = s;
    let mut r = dg5([9; 5]);
    r[7] = 8;
    assert!(decode_report(&r, GloveModel::FiveDt5, &mut s).is_err());
    assert_eq!(s, before);
    assert_eq!(s.seq, 77);
    assert_eq!(s.device_t_us, None);
    assert_eq!((s.n, s.present, s.full_scale), (5, 0x1F, 4095));
}

#[test]
fn a_dg5_report_read_as_dg14_and_other_models() {
    let r = dg5([1, 2, 3, 4, 5]);
    let mut s = GloveSample::new(GloveModel::OpenGloves, 4095);
    decode_report(&r, GloveModel::FiveDt14, &mut s).unwrap();
    assert_eq!(s.model, GloveModel::FiveDt14);
    assert_eq!(s.values(), &[1, 1, 0, 2, 2, 0, 3, 3, 0, 4, 4, 0, 5, 5]);
    assert_eq!(s.present, (1 << 14) - 1);
    assert_eq!(
        decode_report(&r, GloveModel::CyberGlove22, &mut s),
        Err(ReportError::UnsupportedModel(GloveModel::CyberGlove22))
    );
    let mut out = [0xAA; REPORT_LEN];
    encode_report(GloveModel::OpenGloves, &[1, 2], "x", &mut out);
    assert_eq!(out, [0; REPORT_LEN]);
}

#[test]
fn serial_edge_cases() {
    let mut r = [0u8; REPORT_LEN];
    assert_eq!(serial_of(&r), None);
    assert_eq!(serial_of(&r[..20]), None);
    encode_report(GloveModel::FiveDt5, &[], "", &mut r);
    assert_eq!(&r[34..36], &[0xFF, 0xFF]);
    assert_eq!(serial_of(&r), None);
    encode_report(GloveModel::FiveDt5, &[], "Ü1", &mut r);
    assert_eq!(serial_of(&r), Some("??1"));
    let long = "0123456789012345678901234567890123456789";
    encode_report(GloveModel::FiveDt5, &[], long, &mut r);
    assert_eq!(serial_of(&r), Some(&long[..MAX_SERIAL_LEN]));
    assert_eq!(&r[62..], &[0xFF, 0xFF]);
    // Unterminated up to the end of the report, and a control byte.
    r[34..].fill(b'A');
    assert_eq!(serial_of(&r).map(str::len), Some(30));
    r[40] = 0x07;
    assert_eq!(serial_of(&r), None);
}

#[test]
fn clamps_and_missing_values() {
    let mut r = [0; REPORT_LEN];
    encode_report(GloveModel::FiveDt5, &[5000, 7], "", &mut r);
    let mut s = sample();
    decode_report(&r, GloveModel::FiveDt5, &mut s).unwrap();
    assert_eq!(s.values(), &[4095, 7, 0, 0, 0]);
}

#[test]
fn pid_filter() {
    assert!(pid_matches(0x0010, GloveModel::FiveDt5, Some(Hand::Right)));
    assert!(pid_matches(0x0017, GloveModel::FiveDt5, None));
    assert!(!pid_matches(0x0017, GloveModel::FiveDt5, Some(Hand::Right)));
    assert!(!pid_matches(0x0001, GloveModel::FiveDt5, None));
    assert!(pid_matches(0x0007, GloveModel::FiveDt14, Some(Hand::Left)));
    assert_eq!(identify(0x0014).2, Link::Wired);
}
