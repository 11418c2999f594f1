//! Module 2's measured fitness (`preference_fitness = "episodes"`): whole episodes of the
//! learner's deterministic policy (the mean action, as exported and judged) at its current
//! preference, on an environment of its own, so the actors' streams are not touched.

use crate::env::{Env, EnvError};
use crate::learner::preference::DrawnPreference;
use crate::learner::Learner;

/// Seeds of the measuring episodes: `FIRST_SEED + learner step + episode`, apart from the
/// actors' and the evaluation's seeds.
pub const FIRST_SEED: u64 = 3_000_000_000;

/// The undiscounted return per objective of the deterministic policy at `pref`, averaged over
/// `episodes` episodes with seeds `first_seed`, `first_seed + 1`, ….
pub fn deterministic_returns(
    learner: &Learner,
    pref: &DrawnPreference,
    env: &mut dyn Env,
    episodes: usize,
    first_seed: u64,
) -> Result<Vec<f32>, EnvError> {
    let mut totals = vec![0.0f64; learner.spec().objectives.len()];
    for e in 0..episodes {
        let mut obs = env.reset(first_seed + e as u64)?;
        loop {
            let action = learner.act_mean(&[obs.as_slice()], std::slice::from_ref(pref));
            let step = env.step(&action)?;
            for (t, r) in totals.iter_mut().zip(&step.rewards) {
                *t += *r as f64;
            }
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    Ok(totals
        .iter()
        .map(|t| (t / episodes.max(1) as f64) as f32)
        .collect())
}
