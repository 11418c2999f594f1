//! Environments with vector rewards (Gymnasium semantics): one reward per named objective.

pub mod toy;

/// What an environment is: dimensions, bounds, objectives, episode length.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Task name (the CLI contract).
    pub name: &'static str,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Action lower bounds (actions are clipped to these, as dm_control does).
    pub action_low: Vec<f32>,
    /// Action upper bounds.
    pub action_high: Vec<f32>,
    /// Objective names; objective 0 is the task reward.
    pub objectives: Vec<&'static str>,
    /// Per-step reward bounds `(min, max)` per objective (they size the critic's atoms).
    pub reward_bounds: Vec<(f32, f32)>,
    /// Steps per episode (time limit); the last one is `truncated` unless the task terminated.
    pub episode_len: usize,
    /// Seconds of simulated time per step (0 for non-physical tasks).
    pub control_timestep: f32,
}

impl EnvSpec {
    /// Index of a named objective.
    pub fn objective_index(&self, name: &str) -> Option<usize> {
        self.objectives.iter().position(|o| *o == name)
    }
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// One reward per objective.
    pub rewards: Vec<f32>,
    /// The episode ended in a terminal state (no bootstrapping).
    pub terminated: bool,
    /// The episode hit its time limit (bootstrap from `obs`).
    pub truncated: bool,
}

/// Why an environment refused a call.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    /// The action has the wrong length.
    #[error("action has {found} values, the task takes {expected}")]
    ActionLength {
        /// Task's action dimension.
        expected: usize,
        /// Given.
        found: usize,
    },
    /// An action value is NaN or infinite.
    #[error("action[{index}] is not finite")]
    NonFiniteAction {
        /// Index.
        index: usize,
    },
    /// `step` before `reset`, or after the episode ended.
    #[error("step called outside an episode (call reset first)")]
    NotRunning,
    /// No task has this name.
    #[error("unknown task {0:?}; `lp3 tasks` lists them")]
    UnknownTask(String),
}

/// An environment.
pub trait Env: Send {
    /// Its description.
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode; returns the first observation.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Applies an action (clipped to the bounds; non-finite is an error).
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
}

/// Checks an action and returns it clipped to the bounds.
pub fn checked_clip(spec: &EnvSpec, action: &[f32]) -> Result<Vec<f32>, EnvError> {
    if action.len() != spec.action_dim {
        return Err(EnvError::ActionLength {
            expected: spec.action_dim,
            found: action.len(),
        });
    }
    if let Some(index) = action.iter().position(|a| !a.is_finite()) {
        return Err(EnvError::NonFiniteAction { index });
    }
    Ok(action
        .iter()
        .zip(spec.action_low.iter().zip(&spec.action_high))
        .map(|(a, (lo, hi))| a.clamp(*lo, *hi))
        .collect())
}

/// Every task's spec, in listing order.
pub fn all_specs() -> Vec<EnvSpec> {
    vec![
        toy::Toy::schaffer().spec().clone(),
        toy::Toy::fonseca_fleming().spec().clone(),
    ]
}

/// Makes the task called `name`.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "toy-schaffer" => Ok(Box::new(toy::Toy::schaffer())),
        "toy-fonseca-fleming" => Ok(Box::new(toy::Toy::fonseca_fleming())),
        _ => Err(EnvError::UnknownTask(name.to_owned())),
    }
}
