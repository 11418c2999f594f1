//! A version-1 model file (written by lp3 before format version 2; kept in
//! `lp3-model-format/tests/data/`) is not only read but evaluated: lp3-runtime reproduces the 16
//! actions the old writer recorded in its golden cases, bit for bit, and acts at its own
//! preference.

use lp3_runtime::Policy;

const VERSION_1: &[u8] = include_bytes!("../../lp3-model-format/tests/data/version-1.lp3");

#[test]
fn a_version_1_file_reproduces_its_recorded_actions() {
    assert_eq!(u16::from_le_bytes([VERSION_1[4], VERSION_1[5]]), 1);
    let policy = Policy::from_bytes(VERSION_1).expect("version-1 files stay readable");
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    assert_eq!(
        policy
            .self_test(&mut scratch, &mut action)
            .expect("the recorded actions, bit for bit"),
        16
    );
    let selector = policy.selector();
    policy
        .act(&[0.25], selector.preference(), &mut scratch, &mut action)
        .unwrap();
    assert!(action.iter().all(|a| a.is_finite()), "{action:?}");
}
