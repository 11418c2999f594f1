//! # lp3-env
//!
//! Environments with vector rewards (Gymnasium semantics): one reward per named objective.
//!
//! * [`toy`]: the paper's one-step toy domains (Schaffer, Fonseca-Fleming).
//! * [`suite`]: DeepMind Control Suite tasks on MuJoCo 3.17.0, ported from dm_control 1.0.50,
//!   with Real-World-RL constraints as cost objectives.
//!
//! * [`gym`]: any Gymnasium environment (`gym:ID`), the user's own included, stepped in Python
//!   worker processes.
//!
//! [`make`] builds a task by its CLI name; [`Selected`] keeps a subset of its objectives;
//! [`TaskSpec`] is a task with its options; [`batch::Envs`] is the environments one actor steps.

pub mod batch;
pub mod gym;
#[cfg(feature = "mujoco")]
pub mod rollout;
pub mod suite;
pub mod toy;

pub use suite::TaskOptions;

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

    /// Indices of the named objectives, in the given order; an unknown name is an error
    /// listing the task's objectives.
    pub fn objective_indices<S: AsRef<str>>(&self, names: &[S]) -> Result<Vec<usize>, EnvError> {
        names
            .iter()
            .map(|n| {
                self.objective_index(n.as_ref())
                    .ok_or_else(|| EnvError::UnknownObjective {
                        task: self.name.to_owned(),
                        objective: n.as_ref().to_owned(),
                        available: self.objectives.iter().map(|s| s.to_string()).collect(),
                    })
            })
            .collect()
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
        /// Values in the action given.
        found: usize,
    },
    /// An action value is NaN or infinite.
    #[error("action[{index}] is not finite")]
    NonFiniteAction {
        /// Position of the first non-finite value.
        index: usize,
    },
    /// `step` before `reset`, or after the episode ended.
    #[error("step called outside an episode (call reset first)")]
    NotRunning,
    /// No task has this name.
    #[error("unknown task {0:?}; `lp3 tasks` lists them")]
    UnknownTask(String),
    /// A state of the wrong size was given to `reset_to_state`.
    #[error("state has (qpos, qvel, act) lengths {found:?}, the model has {expected:?}")]
    StateLength {
        /// The model's lengths.
        expected: (usize, usize, usize),
        /// The lengths of the state given.
        found: (usize, usize, usize),
    },
    /// An objective name the task lacks.
    #[error("task {task} has no objective {objective:?}; it has {available:?}")]
    UnknownObjective {
        /// The task's name.
        task: String,
        /// The name asked for.
        objective: String,
        /// The task's objectives.
        available: Vec<String>,
    },
    /// A task spec string that does not parse.
    #[error("task spec {spec:?}: cannot read {part:?} (expected safety_coeff=C or objectives=a+b; a gym: task also takes reward_bounds=NAME:LOW:HIGH+… and make's key=value)")]
    BadTaskSpec {
        /// The spec.
        spec: String,
        /// The part that failed.
        part: String,
    },
    /// A Control Suite task could not be built or reset.
    #[error(transparent)]
    Suite(#[from] suite::SuiteError),
    /// A Gymnasium task could not be built, or its worker failed.
    #[error("{task}: {error}")]
    Gym {
        /// The task.
        task: String,
        /// What failed.
        error: gym::GymError,
    },
}

impl PartialEq for gym::GymError {
    /// Errors compare by what they say (an I/O error has no equality of its own).
    fn eq(&self, other: &Self) -> bool {
        self.to_string() == other.to_string()
    }
}

/// An environment.
pub trait Env: Send {
    /// Its description.
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode; returns the first observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError>;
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

/// Every task's spec, in listing order (Control Suite tasks need `cargo xtask setup`).
pub fn all_specs() -> Result<Vec<EnvSpec>, EnvError> {
    task_names()
        .into_iter()
        .map(|name| Ok(make(name)?.spec().clone()))
        .collect()
}

/// Every task name, in listing order.
pub fn task_names() -> Vec<&'static str> {
    let mut names = vec!["toy-schaffer", "toy-fonseca-fleming"];
    let control: &[&str] = if cfg!(feature = "mujoco") {
        &suite::TASKS
    } else {
        &[]
    };
    names.extend(control);
    names
}

/// Makes the task called `name` with default options.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    make_with(name, &TaskOptions::default())
}

/// Makes the task called `name`.
pub fn make_with(name: &str, options: &TaskOptions) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "toy-schaffer" => Ok(Box::new(toy::Toy::schaffer())),
        "toy-fonseca-fleming" => Ok(Box::new(toy::Toy::fonseca_fleming())),
        _ => control_task(name, options)?.ok_or_else(|| EnvError::UnknownTask(name.to_owned())),
    }
}

/// The Control Suite task `name`, or `None` if none has that name.
#[cfg(feature = "mujoco")]
fn control_task(name: &str, options: &TaskOptions) -> Result<Option<Box<dyn Env>>, EnvError> {
    Ok(suite::ControlEnv::new(name, options)?.map(|env| Box::new(env) as Box<dyn Env>))
}

/// Without MuJoCo, a Control Suite task's name is refused as not built.
#[cfg(not(feature = "mujoco"))]
fn control_task(name: &str, _: &TaskOptions) -> Result<Option<Box<dyn Env>>, EnvError> {
    match suite::TASKS.contains(&name) {
        true => Err(suite::SuiteError::NotBuilt(name.to_owned()).into()),
        false => Ok(None),
    }
}

/// A task with its options and the objectives kept: what a run trains on and what a model
/// file's provenance names. Written `name[,safety_coeff=C][,objectives=a+b+c]`, e.g.
/// `cartpole-swingup,safety_coeff=0.3,objectives=task+balance_velocity`.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpec {
    /// Task name (`lp3 tasks` lists them).
    pub name: String,
    /// Task options.
    pub options: TaskOptions,
    /// Objectives kept, in this order; `None` keeps all of them.
    pub objectives: Option<Vec<String>>,
    /// How a `gym:` task is built and run (unused by the other tasks).
    pub gym: gym::GymOptions,
}

impl TaskSpec {
    /// The task `name` with default options and every objective.
    pub fn named(name: &str) -> Self {
        TaskSpec {
            name: name.to_owned(),
            options: TaskOptions::default(),
            objectives: None,
            gym: gym::GymOptions::default(),
        }
    }

    /// The Gymnasium ID of a `gym:` task.
    pub fn gym_id(&self) -> Option<&str> {
        self.name.strip_prefix(gym::PREFIX)
    }

    /// Wraps a Gymnasium error with this task's name.
    pub fn gym_error(&self, error: gym::GymError) -> EnvError {
        EnvError::Gym {
            task: self.to_string(),
            error,
        }
    }

    /// Builds the environment.
    pub fn make(&self) -> Result<Box<dyn Env>, EnvError> {
        let env: Box<dyn Env> = match self.gym_id() {
            Some(id) => Box::new(
                gym::GymEnv::new(id, &self.gym, self.objectives.as_deref()).map_err(|e| self.gym_error(e))?,
            ),
            None => make_with(&self.name, &self.options)?,
        };
        match &self.objectives {
            None => Ok(env),
            Some(keep) => Ok(Box::new(Selected::new(env, keep)?)),
        }
    }
}

impl std::fmt::Display for TaskSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name)?;
        if self.options.safety_coeff != TaskOptions::default().safety_coeff {
            write!(f, ",safety_coeff={}", self.options.safety_coeff)?;
        }
        for (k, v) in &self.gym.kwargs {
            write!(f, ",{k}={}", gym::written(v))?;
        }
        if let Some(o) = &self.objectives {
            write!(f, ",objectives={}", o.join("+"))?;
        }
        if !self.gym.reward_bounds.is_empty() {
            let b: Vec<String> = self
                .gym
                .reward_bounds
                .iter()
                .map(|(n, (lo, hi))| format!("{n}:{lo}:{hi}"))
                .collect();
            write!(f, ",reward_bounds={}", b.join("+"))?;
        }
        Ok(())
    }
}

impl std::str::FromStr for TaskSpec {
    type Err = EnvError;

    fn from_str(s: &str) -> Result<Self, EnvError> {
        let mut parts = s.split(',');
        let mut spec = TaskSpec::named(parts.next().unwrap_or_default().trim());
        for part in parts {
            let bad = || EnvError::BadTaskSpec {
                spec: s.to_owned(),
                part: part.to_owned(),
            };
            let (key, value) = part.split_once('=').ok_or_else(bad)?;
            let is_gym = spec.gym_id().is_some();
            match key.trim() {
                "safety_coeff" if !is_gym => {
                    spec.options.safety_coeff = value.trim().parse().map_err(|_| bad())?
                }
                "objectives" => {
                    spec.objectives = Some(value.split('+').map(|o| o.trim().to_owned()).collect())
                }
                "reward_bounds" if is_gym => {
                    spec.gym.reward_bounds = gym::GymOptions::parse_bounds(value).ok_or_else(bad)?
                }
                k if is_gym && !k.is_empty() => {
                    spec.gym.kwargs.insert(k.to_owned(), gym::literal(value));
                }
                _ => return Err(bad()),
            }
        }
        Ok(spec)
    }
}

/// A task reduced to some of its objectives (in the given order).
pub struct Selected {
    inner: Box<dyn Env>,
    keep: Vec<usize>,
    spec: EnvSpec,
}

impl Selected {
    /// Keeps `objectives` of `inner`, by name.
    pub fn new<S: AsRef<str>>(inner: Box<dyn Env>, objectives: &[S]) -> Result<Self, EnvError> {
        let full = inner.spec().clone();
        let keep = full.objective_indices(objectives)?;
        let spec = Selected::spec_of(&full, &keep);
        Ok(Selected { inner, keep, spec })
    }

    /// `full` with only the objectives at `keep`, in that order.
    pub fn spec_of(full: &EnvSpec, keep: &[usize]) -> EnvSpec {
        EnvSpec {
            objectives: keep.iter().map(|k| full.objectives[*k]).collect(),
            reward_bounds: keep.iter().map(|k| full.reward_bounds[*k]).collect(),
            ..full.clone()
        }
    }
}

impl Env for Selected {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError> {
        self.inner.reset(seed)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let mut s = self.inner.step(action)?;
        s.rewards = self.keep.iter().map(|k| s.rewards[*k]).collect();
        Ok(s)
    }
}
