//! The preference dial is safe: after training, every percentile between 5 % and 95 % of the
//! exported p(ε) selects a policy that meets the constraint on the final evaluation's episodes
//! (other seeds than the certification's), and the learned mass on violating support points is
//! not in the file.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::judge::eval::evaluate;

#[test]
fn every_percentile_of_the_exported_distribution_meets_the_constraint() {
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.7".into()];
    cfg.steps = 1500;
    cfg.seed = 0;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("safe-dial");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    let cert = &summary.certification[0];
    assert!(cert.certified, "no support point satisfied: {cert:?}");
    for ((p, ok), v) in cert.exported.iter().zip(&cert.satisfied).zip(&cert.values) {
        assert!(*ok || *p == 0.0, "exported mass {p} on a violating point ({v:?})");
    }
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let percentiles: Vec<f32> = (1..=19).map(|i| i as f32 * 0.05).collect();
    let report = evaluate(&bytes, cfg.eval_episodes, &percentiles).unwrap();
    assert_eq!(report.policies.len(), percentiles.len());
    for p in &report.policies {
        assert!(
            p.constraints.iter().all(|c| c.satisfied),
            "percentile {:?} selects a violating policy: {:?}",
            p.percentiles,
            p.constraints
        );
    }
}

/// Trained on an equality (so that p(ε) converges to the boundary), certified for the
/// inequality: the file records the inequality, and every percentile meets it.
#[test]
fn a_dial_certified_for_another_constraint_records_and_meets_it() {
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2==-0.5".into()];
    cfg.certify_constraints = vec!["r2>=-0.5".into()];
    cfg.steps = 1000;
    cfg.seed = 1;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("safe-dial-inequality");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    assert!(summary.certification[0].certified, "{:?}", summary.certification);
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    match &policy.model().objectives[1].role {
        lp3_model_format::Role::Constrained(c) => {
            assert_eq!(c.kind, lp3_model_format::ConstraintKind::AtLeast(-0.5))
        }
        other => panic!("r2's role is {other:?}"),
    }
    let percentiles: Vec<f32> = (1..=19).map(|i| i as f32 * 0.05).collect();
    for p in evaluate(&bytes, cfg.eval_episodes, &percentiles)
        .unwrap()
        .policies
    {
        assert!(
            p.constraints.iter().all(|c| c.satisfied),
            "{:?}: {:?}",
            p.percentiles,
            p.constraints
        );
    }
}
