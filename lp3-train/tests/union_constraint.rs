//! A union-of-intervals constraint is trained, stored in the file (format version 2) and read
//! back by lp3-runtime; the same file relabelled as version 1 is refused, since version 1 had no
//! unions.

use lp3_model_format::{Bounds, ConstraintKind, FormatError, Role, CRC, CRC_LEN};
use lp3_train::config::{Algorithm, TrainConfig};

#[test]
fn a_union_constraint_is_trained_stored_and_read_back() {
    let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2 in [-9,-6]|[-1,0]".into()];
    cfg.steps = 30;
    cfg.log_every = 10;
    cfg.eval_episodes = 1;
    // No certification record, so the file is version 2 and can be relabelled version 1.
    cfg.certify_episodes = 0;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("union");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    assert_eq!(summary.evaluation.policies[0].constraints[0].threshold, -9.0);
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let Role::Constrained(c) = &policy.model().objectives[1].role else {
        panic!("r2 is constrained")
    };
    let expected = [Bounds { lo: -9.0, hi: -6.0 }, Bounds { lo: -1.0, hi: 0.0 }];
    assert_eq!(c.kind, ConstraintKind::AnyOf(heapless::Vec::from_iter(expected)));
    let text = policy.summary().to_string();
    assert!(text.contains("constrained: J in [-9,-6]|[-1,0]"), "{text}");

    let mut v1 = bytes.clone();
    v1[4..6].copy_from_slice(&1u16.to_le_bytes());
    let n = v1.len() - CRC_LEN;
    let crc = CRC.checksum(&v1[..n]);
    v1[n..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(
        lp3_model_format::decode(&v1).unwrap_err(),
        FormatError::BadConstraint { objective: 1 }
    );
}

#[test]
fn a_union_with_too_many_intervals_is_refused_before_training() {
    let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2 in [-9,-8]|[-7,-6]|[-5,-4]|[-3,-2]|[-1,0]".into()];
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("union-too-many");
    let _ = std::fs::remove_dir_all(&dir);
    let err = lp3_train::run::train(&cfg, &dir, true).unwrap_err();
    assert!(err.to_string().contains("too many intervals"), "{err}");
    assert!(!dir.exists(), "refused before the run directory is made");
}
