//! The certification record (format version 4): written only when there is one, read back
//! as written, refused when it contradicts the model, and reported by the runtime.

use lp3_model_format::{decode, encode, Certification, CertificationCheck, FormatError};
use lp3_runtime::Policy;
use lp3_tests::reference::{reference_model, Shape, SUPPORT};

fn check(points_held: u16, points: u16) -> CertificationCheck {
    CertificationCheck {
        episodes: 5,
        confidence: 1.645,
        points_held,
        points,
    }
}

/// Support points of a reference model of `shape` (every distribution has [`SUPPORT`]).
fn points(shape: Shape) -> u16 {
    let owned = reference_model(shape, 1);
    (owned.distributions.len() * SUPPORT.len()) as u16
}

fn version(bytes: &[u8]) -> u16 {
    u16::from_le_bytes([bytes[4], bytes[5]])
}

#[test]
fn a_record_is_written_as_version_4_and_read_back() {
    let n = points(Shape::Cartpole);
    for record in [
        Certification::Held(check(3, n)),
        Certification::Failed(check(0, n)),
    ] {
        let mut owned = reference_model(Shape::Cartpole, 1);
        owned.certification = record;
        let bytes = owned.encode();
        assert_eq!(version(&bytes), 4);
        let model = decode(&bytes).expect("a consistent record decodes");
        assert_eq!(model.certification, record);
        let policy = Policy::from_bytes(&bytes).expect("the runtime reads it");
        assert_eq!(policy.certified(), matches!(record, Certification::Held(_)));
        assert_eq!(policy.certification(), record);
    }
}

#[test]
fn without_a_record_the_file_keeps_its_older_version_and_reads_as_not_checked() {
    let bytes = reference_model(Shape::Cartpole, 1).encode();
    assert_eq!(version(&bytes), 2);
    let policy = Policy::from_bytes(&bytes).expect("decodes");
    assert_eq!(policy.certification(), Certification::NotChecked);
    assert!(!policy.certified(), "a policy never checked is not certified");
}

#[test]
fn a_record_that_contradicts_the_model_is_refused() {
    let n = points(Shape::Cartpole);
    let bad = [
        Certification::Held(check(0, n)),     // held, but no point held the margin
        Certification::Held(check(3, n + 1)), // more points than the supports have
        Certification::Failed(check(n + 1, n)),
        Certification::Held(CertificationCheck {
            episodes: 0,
            ..check(3, n)
        }),
        Certification::Held(CertificationCheck {
            confidence: -1.0,
            ..check(3, n)
        }),
        Certification::Held(CertificationCheck {
            confidence: f32::NAN,
            ..check(3, n)
        }),
    ];
    for record in bad {
        let mut owned = reference_model(Shape::Cartpole, 1);
        owned.certification = record;
        assert_eq!(
            encode(&owned.model()).unwrap_err(),
            FormatError::BadCertification,
            "{record:?}"
        );
    }
    // A single-preference model has no distribution to certify.
    let mut owned = reference_model(Shape::Cartpole, 1);
    owned.distributions.clear();
    owned.certification = Certification::Failed(check(0, 0));
    assert_eq!(encode(&owned.model()).unwrap_err(), FormatError::BadCertification);
}

#[test]
fn a_version_4_file_without_its_record_is_refused() {
    let mut owned = reference_model(Shape::Cartpole, 1);
    owned.certification = Certification::Held(check(3, points(Shape::Cartpole)));
    let mut bytes = owned.encode();
    // Rewrite the header as version 2: the record is then bytes after the body.
    bytes[4..6].copy_from_slice(&2u16.to_le_bytes());
    let n = bytes.len() - lp3_model_format::CRC_LEN;
    let crc = lp3_model_format::CRC.checksum(&bytes[..n]);
    bytes[n..].copy_from_slice(&crc.to_le_bytes());
    assert!(matches!(
        decode(&bytes).unwrap_err(),
        FormatError::TrailingBytes { .. }
    ));
}
