//! What the diagnostic examples share: the preference a command line names, and one
//! deterministic episode of a policy with a look at every step.

use lp3_env::{Env, Step};
use lp3_runtime::{Policy, Preference};
use std::error::Error;

/// The preference `text` names (`ε,…`, one per objective), or the policy's median without one.
#[allow(dead_code)] // not every example takes an ε argument
pub fn preference(policy: &Policy<'_>, text: Option<&String>) -> Result<Preference, Box<dyn Error>> {
    match text {
        Some(text) => {
            let eps = text
                .split(',')
                .map(|v| v.trim().parse::<f32>().map_err(|e| format!("EPS {v:?}: {e}")))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(policy.preference(&eps)?)
        }
        None => Ok(*policy.selector().preference()),
    }
}

/// One episode of `policy` at `pref` from `env.reset(seed)`, acting deterministically; `on_step`
/// sees every step. Returns the first observation.
pub fn episode(
    policy: &Policy<'_>,
    env: &mut dyn Env,
    pref: &Preference,
    seed: u64,
    mut on_step: impl FnMut(&Step),
) -> Result<Vec<f32>, Box<dyn Error>> {
    let first = env.reset(seed)?;
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    let mut obs = first.clone();
    loop {
        policy
            .act(&obs, pref, &mut scratch, &mut action)
            .map_err(|e| format!("{e:?}"))?;
        let step = env.step(&action)?;
        on_step(&step);
        if step.terminated || step.truncated {
            return Ok(first);
        }
        obs = step.obs;
    }
}
