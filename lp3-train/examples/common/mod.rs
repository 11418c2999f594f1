//! What the diagnostic examples share: the preference a command line names. (Their episodes
//! run through `lp3_train::judge::eval::run_episode`, the loop `lp3 eval` uses.)

use lp3_runtime::{Policy, Preference};
use std::error::Error;

/// The preference `text` names (`ε,…`, one per objective), or the policy's median without one.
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
