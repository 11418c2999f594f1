//! Files of every supported version are read; others are refused by name.
//!
//! `data/version-1.lp3` was written by lp3 before format version 2 (an LP3[MO-MPO-D] policy
//! for `toy-fonseca-fleming` with the constraint `r2>=-0.7`, 120 learner steps, seed 5: the
//! behaviour-lock run of `lp3-train/tests/behaviour_lock.rs`). It is kept so that every later
//! reader proves it still reads version-1 files.

use lp3_model_format::{
    decode, Certification, ConstraintKind, FormatError, Role, CRC, CRC_LEN, FORMAT_VERSION, OLDEST_VERSION,
};
use proptest::prelude::*;

const VERSION_1: &[u8] = include_bytes!("data/version-1.lp3");

/// `bytes` with the header's version set to `version` and the CRC made right again.
fn with_version(bytes: &[u8], version: u16) -> Vec<u8> {
    let mut b = bytes.to_vec();
    b[4..6].copy_from_slice(&version.to_le_bytes());
    let n = b.len() - CRC_LEN;
    let crc = CRC.checksum(&b[..n]);
    b[n..].copy_from_slice(&crc.to_le_bytes());
    b
}

#[test]
fn a_version_1_file_is_read() {
    assert_eq!((OLDEST_VERSION, FORMAT_VERSION), (1, 4));
    assert_eq!(u16::from_le_bytes([VERSION_1[4], VERSION_1[5]]), 1);
    let model = decode(VERSION_1).expect("version-1 files stay readable");
    assert_eq!(model.provenance.task, "toy-fonseca-fleming");
    assert_eq!(model.provenance.algorithm, "mo-mpo-d");
    let names: Vec<&str> = model.objectives.iter().map(|o| o.name).collect();
    assert_eq!(names, ["r1", "r2"]);
    match &model.objectives[1].role {
        Role::Constrained(c) => assert_eq!(c.kind, ConstraintKind::AtLeast(-0.7)),
        Role::Task => panic!("r2 carries the constraint"),
    }
    assert_eq!(model.preference.distributions.len(), 1);
    assert_eq!(model.golden.count, 16);
    assert_eq!(model.certification, Certification::NotChecked);
}

#[test]
fn the_same_body_reads_as_versions_2_and_3_and_unknown_versions_are_refused() {
    assert!(decode(&with_version(VERSION_1, 2)).is_ok());
    assert!(decode(&with_version(VERSION_1, 3)).is_ok());
    // Version 4 bodies end with the certification record, which this body lacks.
    assert_eq!(
        decode(&with_version(VERSION_1, 4)).unwrap_err(),
        FormatError::BadBody
    );
    for bad in [0, 5, 0xffff] {
        assert_eq!(
            decode(&with_version(VERSION_1, bad)).unwrap_err(),
            FormatError::UnsupportedVersion {
                found: bad,
                supported: FORMAT_VERSION
            }
        );
    }
}

proptest! {
    #[test]
    fn a_damaged_file_is_refused_without_a_panic(at in 0usize..VERSION_1.len(), bit in 0u8..8, cut in 0usize..VERSION_1.len()) {
        let mut flipped = VERSION_1.to_vec();
        flipped[at] ^= 1 << bit;
        prop_assert!(decode(&flipped).is_err());
        prop_assert!(decode(&VERSION_1[..cut]).is_err());
    }
}
