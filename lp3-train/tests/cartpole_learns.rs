//! Learning quality in CI: MPO at one learner update per environment step (Acme's replay ratio)
//! trains cartpole-swingup for 20,000 learner steps with the inline actor (so the run is
//! reproducible; about two minutes on two cores), and the exported deterministic policy, run
//! through lp3-runtime, swings the pole up and holds it upright. A regression in the learner's
//! quality fails here. The threshold is what this budget reaches: over seeds 0–4 the same
//! configuration ends at 529.2, 503.7, 490.6, 768.4 and 306.9 (`docs/runs/cartpole-learns/`),
//! so it is not raised above 500, and the test keeps seed 0, whose run is bit-reproducible.

use lp3_runtime::Policy;
use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::judge::eval::task_env;

/// Steps at the end of each episode that must keep the pole upright.
const HOLD: usize = 300;

/// Mean return of `episodes` episodes (seeds 101, 102, …) and the share of the last [`HOLD`]
/// steps of each in which the pole's cosine (observation 1) exceeds 0.95 (within 18°).
fn upright_share(bytes: &[u8], episodes: usize) -> (f32, f32) {
    let policy = Policy::from_bytes(bytes).unwrap();
    let mut env = task_env(&policy).unwrap();
    let eps = policy.selector().preference().values().to_vec();
    let pref = policy.preference(&eps).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    let (mut total, mut upright, mut counted) = (0.0f64, 0usize, 0usize);
    for e in 0..episodes {
        let mut obs = env.reset(101 + e as u64).unwrap();
        let mut cosines = Vec::new();
        loop {
            policy.act(&obs, &pref, &mut scratch, &mut action).unwrap();
            let step = env.step(&action).unwrap();
            total += step.rewards[0] as f64;
            cosines.push(step.obs[1]);
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        let tail = &cosines[cosines.len().saturating_sub(HOLD)..];
        upright += tail.iter().filter(|c| **c > 0.95).count();
        counted += tail.len();
    }
    ((total / episodes as f64) as f32, upright as f32 / counted as f32)
}

#[test]
fn mpo_balances_cartpole_swingup_within_20000_updates() {
    let mut cfg = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpo);
    cfg.objectives = vec!["task".into()];
    cfg.actors = 0;
    cfg.steps = 20_000;
    cfg.seed = 0;
    cfg.log_every = 1000;
    cfg.checkpoint_every = 0;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cartpole-learns");
    let _ = std::fs::remove_dir_all(&dir);
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let (ret, share) = upright_share(&std::fs::read(dir.join("policy.lp3")).unwrap(), 5);
    assert!(
        share >= 0.8 && ret >= 500.0,
        "after 20,000 updates the pole is upright in {:.0} % of the last {HOLD} steps (need 80 %), return {ret:.1} (need 500)",
        share * 100.0
    );
}
