//! A run whose losses stop being finite ends with an error naming the learner step and the
//! quantity, keeps the last checkpoint written before that step, and exports nothing.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::run::RunError;

#[test]
fn a_non_finite_loss_stops_the_run_naming_step_and_quantity() {
    let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpo);
    cfg.steps = 200;
    cfg.checkpoint_every = 1;
    // A learning rate no network survives: the weights overflow within a few steps.
    cfg.lr_critic = 1e30;
    cfg.lr_policy = 1e30;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("divergence");
    let _ = std::fs::remove_dir_all(&dir);
    let err = lp3_train::run::train(&cfg, &dir, true).unwrap_err();
    let RunError::Diverged { step, quantity } = &err else {
        panic!("expected divergence, got {err}");
    };
    assert!(*step > 1 && *step < 200, "diverged at step {step}");
    assert!(quantity.ends_with("loss"), "{quantity}");
    let message = err.to_string();
    assert!(
        message.contains(&format!("step {step}")) && message.contains(quantity),
        "{message}"
    );
    assert_eq!(err.exit_code(), 1);
    assert!(
        !dir.join("policy.lp3").exists(),
        "a diverged run exported a policy"
    );
    // The checkpoint is the last step before the divergence, and it resumes to the same stop.
    let err = lp3_train::run::resume(&dir, true).unwrap_err();
    assert!(
        matches!(err, RunError::Diverged { step: again, .. } if again == *step),
        "resumed from the last good checkpoint, the run should diverge at the same step: {err}"
    );
}
