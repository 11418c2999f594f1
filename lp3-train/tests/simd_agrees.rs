//! The learner's element-wise kernels and matrix products run compiled for AVX2 (and FMA,
//! AVX-512) where the CPU has it and for baseline x86-64 otherwise (`lp3_train::learner::simd`,
//! `lp3_train::learner::gemm`). Both must give the same bits: a training run at the control
//! defaults' shapes (cartpole-swingup, MO-MPO-D with a constraint, two learner threads, inline
//! actor) writes the same `policy.lp3` either way. On a CPU without AVX2 both runs take the
//! baseline path and the test says so.
//!
//! This file holds one test: the switch is process-wide.

use lp3_train::config::{Algorithm, TrainConfig};

#[test]
fn the_avx2_and_baseline_kernels_train_the_same_policy_file() {
    let mut cfg = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpoD);
    cfg.constraints = vec!["balance_velocity>=-100".into()];
    cfg.actors = 0;
    cfg.learner_threads = 2;
    cfg.steps = 40;
    cfg.replay_min = 512;
    cfg.log_every = 20;
    cfg.eval_episodes = 1;
    cfg.certify_episodes = 1;
    cfg.seed = 5;
    let root = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let mut files = Vec::new();
    for baseline in [true, false] {
        lp3_train::learner::simd::baseline_only(baseline);
        let dir = root.join(format!("simd-{}", lp3_train::learner::simd::active()));
        let _ = std::fs::remove_dir_all(&dir);
        lp3_train::run::train(&cfg, &dir, true).unwrap();
        files.push(std::fs::read(dir.join("policy.lp3")).unwrap());
    }
    lp3_train::learner::simd::baseline_only(false);
    assert_ne!(
        lp3_train::learner::simd::active(),
        "baseline",
        "this CPU has no AVX2: both runs took the baseline kernels, so nothing was compared"
    );
    assert!(
        files[0] == files[1],
        "the vector kernels gave another policy file than the baseline ones"
    );
}
