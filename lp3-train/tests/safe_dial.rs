//! The preference dial is safe: after training, every percentile between 5 % and 95 % of the
//! exported p(ε) selects a policy that meets the constraint on the final evaluation's episodes
//! (other seeds than the certification's), and the learned mass on violating support points is
//! not in the file.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::eval::evaluate;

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
