//! The exported file computes the learner's policy: on sampled states and preferences,
//! lp3-runtime's action from `export`'s bytes equals the learner's own clipped mean action
//! (burn's matrix products add in another order than the runtime's documented one, hence a
//! tolerance rather than bit equality).

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::learner::Learner;
use lp3_train::problem::Problem;
use lp3_train::replay::Transition;
use rand::{Rng, SeedableRng};

fn check(task: &str, algo: Algorithm, constraint: &str) {
    let cfg = TrainConfig::for_task(task, algo);
    let spec = lp3_train::env::make(task).unwrap().spec().clone();
    let problem = Problem::new(&spec, &[constraint.parse().unwrap()], cfg.gamma).unwrap();
    let mut learner = Learner::new(cfg, spec.clone(), problem, lp3_train::run::learner_device("flex"));
    let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(5);
    let mut values = |n: usize, scale: f32| -> Vec<f32> {
        (0..n)
            .map(|_| scale * (rng.random::<f32>() * 2.0 - 1.0))
            .collect()
    };
    let k = spec.objectives.len();
    let batch: Vec<Transition> = (0..64)
        .map(|_| Transition {
            obs: values(spec.obs_dim, 1.5),
            action: values(spec.action_dim, 1.0),
            rewards: values(k, 0.5),
            discount: 0.9,
            next_obs: values(spec.obs_dim, 1.5),
        })
        .collect();
    let refs: Vec<&Transition> = batch.iter().collect();
    // A few learning steps, so the weights are no longer their initial draws.
    for _ in 0..5 {
        learner.step(&refs);
    }
    let bytes = lp3_train::export::export(&learner, task, 0, 16).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; spec.action_dim];
    let mut worst = 0.0f32;
    for t in &batch {
        let pref = learner.draw_preference();
        let expected = learner.act_mean(&[t.obs.as_slice()], std::slice::from_ref(&pref));
        let eps = policy.preference(&pref.eps).unwrap();
        policy.act(&t.obs, &eps, &mut scratch, &mut action).unwrap();
        for (a, e) in action.iter().zip(&expected) {
            worst = worst.max((a - e).abs() / e.abs().max(1.0));
        }
    }
    assert!(worst < 1e-5, "{task} {algo:?}: largest difference {worst}");
}

#[test]
fn the_runtime_acts_like_the_learner_on_the_toy_task() {
    check("toy-fonseca-fleming", Algorithm::Ls, "r2>=-0.7");
    check("toy-fonseca-fleming", Algorithm::MoMpoD, "r2>=-0.7");
}

#[test]
fn the_runtime_acts_like_the_learner_on_cartpole() {
    check("cartpole-swingup", Algorithm::MoMpoD, "balance_velocity>=-100");
}
