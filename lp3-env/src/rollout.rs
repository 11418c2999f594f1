//! `lp3 rollout`: a Control Suite episode printed as JSON lines, for checking against
//! references (dm_control) and for looking at what a task does.
//!
//! Line 0 is the state after reset; line `t` (t ≥ 1) the state after `t` steps with the rewards
//! of step `t`. The `action` of line `t` is the action applied to reach line `t + 1` (empty on
//! the last line). Values are f64 as MuJoCo computes them, printed to round-trip exactly.

use crate::suite::{ControlEnv, SuiteError};
use crate::{EnvError, TaskSpec};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{json, Map, Value};
use std::io::Write;

/// Where the actions come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Actions {
    /// All zeros.
    Zero,
    /// Uniform within the action bounds, from a generator seeded by the rollout seed.
    Random,
    /// Given, one action per step, read from a file.
    Given(GivenActions),
}

/// Actions read from a file: each with the line it came from, for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct GivenActions {
    /// The file.
    pub path: String,
    /// (line number, action), blank lines skipped.
    pub actions: Vec<(usize, Vec<f64>)>,
}

impl GivenActions {
    /// Refuses, before any step, a file with fewer actions than the `steps` the episode will
    /// take, a line of another length than `action_dim`, or a value that is not finite.
    fn check(&self, steps: usize, action_dim: usize) -> Result<(), RolloutError> {
        let path = &self.path;
        if self.actions.len() < steps {
            return Err(RolloutError::Actions(format!(
                "{path} has {} actions; {steps} steps need {steps}",
                self.actions.len()
            )));
        }
        for (line, a) in &self.actions {
            if a.len() != action_dim {
                return Err(RolloutError::Actions(format!(
                    "{path}:{line}: {} values; the task takes {action_dim}",
                    a.len()
                )));
            }
            if let Some(v) = a.iter().find(|v| !v.is_finite()) {
                return Err(RolloutError::Actions(format!("{path}:{line}: {v} is not finite")));
            }
        }
        Ok(())
    }
}

impl Actions {
    /// `zero`, `random`, or a file with one action per line: a JSON array, or numbers separated
    /// by spaces or commas.
    pub fn parse(text_or_kind: &str) -> Result<Self, RolloutError> {
        match text_or_kind {
            "zero" => Ok(Actions::Zero),
            "random" => Ok(Actions::Random),
            path => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| RolloutError::Actions(format!("{path}: {e}")))?;
                let mut actions = Vec::new();
                for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                    let cleaned = line.trim().trim_start_matches('[').trim_end_matches(']');
                    let values: Result<Vec<f64>, _> = cleaned
                        .split(|c: char| c == ',' || c.is_whitespace())
                        .filter(|s| !s.is_empty())
                        .map(str::parse)
                        .collect();
                    let values =
                        values.map_err(|e| RolloutError::Actions(format!("{path}:{}: {e}", n + 1)))?;
                    actions.push((n + 1, values));
                }
                Ok(Actions::Given(GivenActions {
                    path: path.to_owned(),
                    actions,
                }))
            }
        }
    }
}

/// Why a rollout failed.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// The task is not a Control Suite task.
    #[error("rollout needs a Control Suite task (toy tasks have no physics state); got {0:?}")]
    NotControl(String),
    /// The actions could not be read, are too few for the steps, or do not fit the task.
    #[error("actions: {0}")]
    Actions(String),
    /// The task spec was refused (an option or objective the task lacks), before any step.
    #[error(transparent)]
    Task(EnvError),
    /// The environment failed during the episode.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Writing failed.
    #[error("writing the rollout: {0}")]
    Io(#[from] std::io::Error),
}

impl From<SuiteError> for RolloutError {
    fn from(e: SuiteError) -> Self {
        RolloutError::Env(EnvError::Suite(e))
    }
}

fn line(
    env: &ControlEnv,
    t: usize,
    obs: &[f64],
    rewards: Map<String, Value>,
    action: &[f64],
    ends: (bool, bool),
) -> Value {
    let p = env.physics();
    json!({
        "t": t,
        "qpos": p.qpos(),
        "qvel": p.qvel(),
        "act": p.act(),
        "action": action,
        "obs": obs,
        "rewards": rewards,
        "terminated": ends.0,
        "truncated": ends.1,
    })
}

/// Runs `steps` steps of `task` from `seed` (stopping early at the episode's end) and writes the
/// JSON lines to `out`.
pub fn rollout(
    task: &TaskSpec,
    seed: u64,
    steps: usize,
    actions: &Actions,
    out: &mut impl Write,
) -> Result<(), RolloutError> {
    let mut env = ControlEnv::new(&task.name, &task.options)
        .map_err(|e| RolloutError::Task(EnvError::Suite(e)))?
        .ok_or_else(|| RolloutError::NotControl(task.name.clone()))?;
    let spec = crate::Env::spec(&env).clone();
    let keep: Vec<usize> = match &task.objectives {
        None => (0..spec.objectives.len()).collect(),
        Some(names) => spec.objective_indices(names).map_err(RolloutError::Task)?,
    };
    if let Actions::Given(given) = actions {
        given.check(steps.min(spec.episode_len), spec.action_dim)?;
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut next_action = |t: usize| -> Result<Vec<f64>, RolloutError> {
        Ok(match actions {
            Actions::Zero => vec![0.0; spec.action_dim],
            Actions::Random => (0..spec.action_dim)
                .map(|i| rng.random_range(spec.action_low[i] as f64..=spec.action_high[i] as f64))
                .collect(),
            // Checked above: as many as the episode's steps.
            Actions::Given(given) => given.actions.get(t).map(|(_, a)| a.clone()).unwrap_or_default(),
        })
    };
    let mut obs = env.reset_f64(seed)?.to_vec();
    let mut rewards = Map::new();
    let mut ends = (false, false);
    for t in 0..=steps {
        let last = t == steps || ends.0 || ends.1;
        // The action as applied: clipped to the bounds (the step refuses non-finite values).
        let action: Vec<f64> = if last {
            Vec::new()
        } else {
            next_action(t)?
                .iter()
                .enumerate()
                .map(|(i, a)| match i < spec.action_dim && a.is_finite() {
                    true => a.clamp(spec.action_low[i] as f64, spec.action_high[i] as f64),
                    false => *a,
                })
                .collect()
        };
        writeln!(out, "{}", line(&env, t, &obs, rewards, &action, ends))?;
        if last {
            break;
        }
        let step = env.step_f64(&action)?;
        rewards = keep
            .iter()
            .map(|k| (spec.objectives[*k].to_owned(), json!(step.rewards[*k])))
            .collect();
        obs = step.obs;
        ends = (step.terminated, step.truncated);
    }
    Ok(())
}
