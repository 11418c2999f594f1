//! A constrained Control Suite task, trained with `lp3 train`'s defaults for 15,000 learner
//! steps (a few minutes): the exported dial is certified (the margin held) and every percentile
//! from 5 % to 95 % of it reaches the target and meets the constraint over episodes it was not
//! certified on. point-mass-easy with `energy >= -300`: the exploring policy spends about −940
//! per episode, the trained deterministic one about −140 (`docs/runs/issue30/`, P3).

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::judge::eval::evaluate;

#[test]
fn a_constrained_control_task_exports_a_certified_dial_that_meets_it() {
    let mut cfg = TrainConfig::for_run("point-mass-easy", Algorithm::MoMpoD, &["energy>=-300".into()]);
    cfg.set_steps(15_000);
    cfg.seed = 0;
    cfg.checkpoint_every = 0;
    // Inline acting: the same bytes on every run of the test.
    cfg.actors = 0;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("constrained-control");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    assert_eq!(summary.certified, "held", "{:?}", summary.certification);
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let percentiles: Vec<f32> = (1..=19).map(|i| i as f32 * 0.05).collect();
    let report = evaluate(&bytes, 3, &percentiles).unwrap();
    assert_eq!(report.certification, "held");
    for p in &report.policies {
        assert!(
            p.constraints.iter().all(|c| c.satisfied),
            "percentile {:?} selects a policy that breaks the constraint: {:?}",
            p.percentiles,
            p.constraints
        );
        assert!(
            p.returns["task"] >= 500.0,
            "percentile {:?}: task return {} (the target is not reached)",
            p.percentiles,
            p.returns["task"]
        );
    }
}
