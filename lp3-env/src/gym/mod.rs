//! Gymnasium environments (`gym:ID` tasks): the user's own, Safety-Gymnasium's, MO-Gymnasium's,
//! stepped in Python worker processes.
//!
//! A worker runs `python/lp3_gym_worker.py` with the configured interpreter and builds its
//! environments with `gymnasium.make(ID, **kwargs)` (`module:Name-v0` imports `module` first;
//! a module with its own registry and `make`, as Safety-Gymnasium, is asked through it). It
//! steps several environments per message, so the pipe's cost is paid once per batch.
//!
//! What lp3 reads (`docs/your-own-env.md` has the user's side):
//! * **Objectives**, higher is better: a scalar reward is `task`; a vector reward (MO-Gymnasium)
//!   gives one objective per component, named from the env's `reward_names` where it has them,
//!   else `r0, r1, …`; Safety-Gymnasium's six-value `step` gives `task` and `cost` (the cost
//!   negated, as lp3's Real-World-RL costs are). A numeric `info` key becomes an objective when
//!   named `info:KEY` (as given) or `-info:KEY` (negated: for a cost that counts upward).
//! * **Spaces**: observations `Box`, or `Dict`/`Tuple` of `Box`, flattened by
//!   `gymnasium.spaces.flatten` (a `Dict`'s keys in its own, sorted, order; a `Tuple` in order;
//!   each `Box` in C order); actions a one-dimensional `Box` with finite bounds. Anything else is
//!   refused before training, the space printed.
//! * **Episodes**: `terminated` ends without bootstrapping, `truncated` (the time limit) with;
//!   each reset gets lp3's seed (`reset(seed=…)`), so a run is as reproducible as its env.
//! * **Reward bounds** (they size the distributional critic's support): given per objective
//!   (`reward_bounds=task:-1:1+cost:-1:0`), else measured over `probe_steps` random-action steps
//!   at start-up and widened by half their range on each side (one unit, or the value's own
//!   size, either side of one that stayed constant: a sparse cost the probe never met).
//!
//! Faults (a worker that raises, returns a non-finite value or a wrong shape, hangs past
//! `step_timeout_s`, or dies) are reported with the env's own traceback. A [`GymBatch`] restarts
//! its worker, in a step or a reset, and drops the episodes in progress (no transition of the
//! broken step is returned); after `max_faults` faults in a row (a successful step ends a row)
//! it stops with [`GymError::TooManyFaults`].

mod worker;

use crate::{EnvError, EnvSpec, Step};
use std::collections::BTreeMap;
use std::path::PathBuf;
use worker::Worker;

/// The prefix of a Gymnasium task's name.
pub const PREFIX: &str = "gym:";

/// How a `gym:` task is built and run.
#[derive(Debug, Clone, PartialEq)]
pub struct GymOptions {
    /// Keyword arguments for `gymnasium.make` (in a task spec `key=value`: a number, `True`,
    /// `False` or `None` is read as such, anything else as a string).
    pub kwargs: BTreeMap<String, serde_json::Value>,
    /// The Python interpreter (default: `LP3_PYTHON`, else the project's venv, else `python3`).
    pub python: Option<PathBuf>,
    /// Seconds a step or reset may take before the worker counts as hung.
    pub step_timeout_s: f64,
    /// Faults in a row after which a batch stops instead of restarting its worker.
    pub max_faults: usize,
    /// Per-step reward bounds given by the user, per objective.
    pub reward_bounds: BTreeMap<String, (f32, f32)>,
    /// Random-action steps that measure the bounds not given.
    pub probe_steps: usize,
    /// Seed of the probe.
    pub probe_seed: u64,
}

impl Default for GymOptions {
    fn default() -> Self {
        GymOptions {
            kwargs: BTreeMap::new(),
            python: None,
            step_timeout_s: 30.0,
            max_faults: 3,
            reward_bounds: BTreeMap::new(),
            probe_steps: 1000,
            probe_seed: 0,
        }
    }
}

impl GymOptions {
    /// The interpreter a worker runs.
    pub fn python(&self) -> PathBuf {
        self.python
            .clone()
            .or_else(|| std::env::var_os("LP3_PYTHON").map(PathBuf::from))
            .or_else(|| {
                option_env!("LP3_PYTHON")
                    .map(PathBuf::from)
                    .filter(|p| p.is_file())
            })
            .unwrap_or_else(|| PathBuf::from("python3"))
    }

    fn kwargs_json(&self) -> serde_json::Value {
        serde_json::Value::Object(self.kwargs.clone().into_iter().collect())
    }

    /// Reads `task:-1:1+cost:-1:0` (objective, low, high per `+`-separated part).
    pub fn parse_bounds(text: &str) -> Option<BTreeMap<String, (f32, f32)>> {
        text.split('+')
            .map(|part| {
                let mut it = part.rsplitn(3, ':');
                let hi: f32 = it.next()?.trim().parse().ok()?;
                let lo: f32 = it.next()?.trim().parse().ok()?;
                let name = it.next()?.trim().to_owned();
                (lo < hi && !name.is_empty()).then_some((name, (lo, hi)))
            })
            .collect()
    }
}

/// A `make` keyword argument's value as written in a task spec: a number, a boolean or `None`
/// as such, else a string.
pub fn literal(v: &str) -> serde_json::Value {
    let t = v.trim();
    match t {
        "True" | "true" => return serde_json::Value::Bool(true),
        "False" | "false" => return serde_json::Value::Bool(false),
        "None" => return serde_json::Value::Null,
        _ => {}
    }
    if let Ok(i) = t.parse::<i64>() {
        return i.into();
    }
    if let Ok(f) = t.parse::<f64>() {
        if f.is_finite() {
            return f.into();
        }
    }
    serde_json::Value::String(t.to_owned())
}

/// A keyword argument's value as a task spec writes it (read back by [`literal`]).
pub fn written(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Bool(true) => "True".into(),
        serde_json::Value::Bool(false) => "False".into(),
        serde_json::Value::Null => "None".into(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// What a worker says its task is.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct WorkerSpec {
    obs_dim: usize,
    action_dim: usize,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    objectives: Vec<String>,
    /// `scalar`, `vector` or `safety`.
    pub convention: String,
    /// The numeric `info` keys of the first step (what `info:KEY` can name).
    pub info_keys: Vec<String>,
    reward_bounds: Vec<(f32, f32)>,
    /// Per objective: the bounds were given (else measured).
    pub bounds_given: Vec<bool>,
    episode_len: usize,
    control_timestep: f32,
    /// The spaces, as Python prints them.
    pub observation_space: String,
    /// The action space, as Python prints it.
    pub action_space: String,
}

/// Why a worker's step or reset failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// The env raised.
    Raised,
    /// The env returned NaN or an infinity.
    NonFinite,
    /// The env returned an observation or reward of the wrong size.
    Shape,
    /// No reply within the step timeout.
    Hung,
    /// The process ended.
    Died,
    /// A reply lp3 cannot read.
    Protocol,
    /// The task cannot be trained (a space, a time limit, an objective).
    Refused,
    /// The env could not be built.
    Make,
}

impl FaultKind {
    fn from_worker(kind: &str) -> Self {
        match kind {
            "non-finite" => FaultKind::NonFinite,
            "shape" => FaultKind::Shape,
            "refused" => FaultKind::Refused,
            "make" => FaultKind::Make,
            _ => FaultKind::Raised,
        }
    }

    /// The fault's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Raised => "raised",
            FaultKind::NonFinite => "non-finite value",
            FaultKind::Shape => "wrong shape",
            FaultKind::Hung => "hung",
            FaultKind::Died => "died",
            FaultKind::Protocol => "protocol",
            FaultKind::Refused => "refused",
            FaultKind::Make => "could not make the env",
        }
    }
}

/// One failed step or reset, with the env's own traceback where Python gave one.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Which environment of the worker (when known).
    pub env: Option<usize>,
    /// What went wrong.
    pub kind: FaultKind,
    /// The message.
    pub message: String,
    /// Python's traceback (empty for a hung or dead worker).
    pub traceback: String,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.kind.name())?;
        if let Some(e) = self.env {
            write!(f, " (env {e} of its worker)")?;
        }
        write!(f, ": {}", self.message)?;
        if !self.traceback.is_empty() {
            write!(f, "\n{}", self.traceback.trim_end())?;
        }
        Ok(())
    }
}

/// Why a Gymnasium task failed.
#[derive(Debug, thiserror::Error)]
pub enum GymError {
    /// The interpreter could not be started.
    #[error("cannot start the Python worker {python:?}: {source} (set --python, `python` in the config, or LP3_PYTHON)")]
    Spawn {
        /// The interpreter.
        python: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The task cannot be trained as it is.
    #[error("refused: {reason}")]
    Refused {
        /// What is wrong, with the space or objective printed.
        reason: String,
    },
    /// `gymnasium.make` (or the module's import) failed.
    #[error("cannot make the env: {fault}")]
    Make {
        /// The exception and its traceback.
        fault: Fault,
    },
    /// A step or reset failed.
    #[error("worker fault: {0}")]
    Fault(Fault),
    /// Faults in a row past the limit.
    #[error("{count} worker faults in a row (the limit); the last: {last}")]
    TooManyFaults {
        /// Faults in a row.
        count: usize,
        /// The last one.
        last: Fault,
    },
    /// A reply lp3 cannot read.
    #[error("worker protocol: {detail}")]
    Protocol {
        /// What was wrong.
        detail: String,
    },
}

/// Names live as long as the process: an `EnvSpec`'s names are `&'static str`. Each distinct
/// name is stored once, however many workers start.
fn intern(name: &str) -> &'static str {
    use std::collections::HashSet;
    use std::sync::{Mutex, OnceLock};
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut names = NAMES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(n) = names.get(name) {
        return n;
    }
    let leaked: &'static str = Box::leak(name.to_owned().into_boxed_str());
    names.insert(leaked);
    leaked
}

/// A task's Display name: `gym:ID[,key=value…]`.
fn task_name(id: &str, options: &GymOptions) -> String {
    let mut name = format!("{PREFIX}{id}");
    for (k, v) in &options.kwargs {
        name.push_str(&format!(",{k}={}", written(v)));
    }
    name
}

/// The lp3 spec of a worker's task.
fn env_spec(name: &str, w: &WorkerSpec) -> EnvSpec {
    EnvSpec {
        name: intern(name),
        obs_dim: w.obs_dim,
        action_dim: w.action_dim,
        action_low: w.action_low.clone(),
        action_high: w.action_high.clone(),
        objectives: w.objectives.iter().map(|o| intern(o)).collect(),
        reward_bounds: w.reward_bounds.clone(),
        episode_len: w.episode_len,
        control_timestep: w.control_timestep,
    }
}

/// The result of stepping a batch.
#[derive(Debug)]
pub enum BatchStep {
    /// Every environment stepped.
    Stepped(Vec<Step>),
    /// The worker failed and was restarted: every episode in progress is dropped (reset each
    /// environment before stepping again). Nothing of the failed step is returned.
    Restarted(Fault),
}

/// The result of resetting one environment of a batch.
#[derive(Debug)]
pub enum BatchReset {
    /// The environment's first observation.
    Reset(Vec<f32>),
    /// The worker failed in the reset and was restarted: every episode in progress is dropped
    /// (reset each environment before stepping again).
    Restarted(Fault),
}

/// Time a worker spent inside `env.step` ([`GymBatch::env_time`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvTime {
    /// Wall-clock seconds inside `env.step`.
    pub seconds: f64,
    /// The steps they took.
    pub steps: u64,
}

/// Environments of one `gym:` task in one worker process.
pub struct GymBatch {
    id: String,
    options: GymOptions,
    objectives: Option<Vec<String>>,
    worker: Worker,
    spec: EnvSpec,
    worker_spec: WorkerSpec,
    count: usize,
    faults_in_a_row: usize,
    /// Faults seen (each restarted the worker).
    pub faults: Vec<Fault>,
}

impl GymBatch {
    /// Starts a worker with `count` environments of `id` (`objectives`: the `info:` ones to
    /// compute besides the env's own).
    pub fn new(
        id: &str,
        options: &GymOptions,
        count: usize,
        objectives: Option<&[String]>,
    ) -> Result<Self, GymError> {
        let (worker, worker_spec) = Worker::spawn(id, options, count.max(1), objectives)?;
        Ok(GymBatch {
            id: id.to_owned(),
            spec: env_spec(&task_name(id, options), &worker_spec),
            options: options.clone(),
            objectives: objectives.map(|o| o.to_vec()),
            worker,
            worker_spec,
            count: count.max(1),
            faults_in_a_row: 0,
            faults: Vec::new(),
        })
    }

    /// The task's spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// What the worker reported (convention, info keys, spaces, whether bounds were measured).
    pub fn worker_spec(&self) -> &WorkerSpec {
        &self.worker_spec
    }

    /// Environments in the batch.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Always false: a batch has at least one environment.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The worker's process id.
    pub fn worker_pid(&self) -> u32 {
        self.worker.pid()
    }

    /// The worker's own measure of the env's step time: wall-clock seconds inside `env.step`
    /// and the steps they took, since the worker (re)started.
    pub fn env_time(&mut self) -> Result<EnvTime, EnvError> {
        let body = self
            .worker
            .request(b"C", b'C', 16)
            .map_err(|f| self.error(GymError::Fault(f)))?;
        let word = |i: usize| <[u8; 8]>::try_from(&body[8 * i..8 * i + 8]).expect("16 bytes");
        Ok(EnvTime {
            seconds: f64::from_le_bytes(word(0)),
            steps: u64::from_le_bytes(word(1)),
        })
    }

    /// Resets environment `i` with `seed`. A worker fault restarts the worker
    /// ([`BatchReset::Restarted`]) until `max_faults` come in a row, as in [`GymBatch::step`].
    pub fn reset(&mut self, i: usize, seed: u64) -> Result<BatchReset, EnvError> {
        let mut message = vec![b'R'];
        message.extend((i as u32).to_le_bytes());
        message.extend(seed.to_le_bytes());
        let d = self.spec.obs_dim;
        match self.worker.request(&message, b'O', 4 * d) {
            Ok(body) => Ok(BatchReset::Reset(floats(&body))),
            Err(fault) => self.restart(fault).map(BatchReset::Restarted),
        }
    }

    /// Steps every environment (`actions`, one per environment, are checked and clipped to the
    /// bounds). A worker fault restarts the worker ([`BatchStep::Restarted`]) until `max_faults`
    /// come in a row.
    pub fn step(&mut self, actions: &[Vec<f32>]) -> Result<BatchStep, EnvError> {
        let mut message = Vec::with_capacity(1 + 4 * self.count * self.spec.action_dim);
        message.push(b'S');
        for a in actions {
            for x in crate::checked_clip(&self.spec, a)? {
                message.extend(x.to_le_bytes());
            }
        }
        let (n, d, k) = (self.count, self.spec.obs_dim, self.spec.objectives.len());
        match self.worker.request(&message, b'T', 4 * n * (d + k) + 2 * n) {
            Ok(body) => {
                self.faults_in_a_row = 0;
                let obs = floats(&body[..4 * n * d]);
                let rewards = floats(&body[4 * n * d..4 * n * (d + k)]);
                let flags = &body[4 * n * (d + k)..];
                Ok(BatchStep::Stepped(
                    (0..n)
                        .map(|i| Step {
                            obs: obs[i * d..(i + 1) * d].to_vec(),
                            rewards: rewards[i * k..(i + 1) * k].to_vec(),
                            terminated: flags[2 * i] != 0,
                            truncated: flags[2 * i + 1] != 0,
                        })
                        .collect(),
                ))
            }
            Err(fault) => self.restart(fault).map(BatchStep::Restarted),
        }
    }

    fn error(&self, error: GymError) -> EnvError {
        EnvError::Gym {
            task: self.spec.name.to_owned(),
            error,
        }
    }

    /// Replaces the worker after `fault`, or stops after too many in a row.
    fn restart(&mut self, fault: Fault) -> Result<Fault, EnvError> {
        self.faults_in_a_row += 1;
        self.faults.push(fault.clone());
        if self.faults_in_a_row >= self.options.max_faults {
            return Err(self.error(GymError::TooManyFaults {
                count: self.faults_in_a_row,
                last: fault,
            }));
        }
        eprintln!(
            "lp3: {}: worker fault {} of {} in a row, restarting the worker; its {} episodes in progress are dropped: {fault}",
            self.spec.name, self.faults_in_a_row, self.options.max_faults, self.count
        );
        self.worker.kill();
        let (worker, _) = Worker::spawn(&self.id, &self.options, self.count, self.objectives.as_deref())
            .map_err(|e| self.error(e))?;
        self.worker = worker;
        Ok(fault)
    }
}

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// One `gym:` environment as an [`crate::Env`] (evaluation, the front, the PIL loop): a fault
/// is an error, not a restart.
pub struct GymEnv {
    batch: GymBatch,
}

impl GymEnv {
    /// A worker with one environment of `id`.
    pub fn new(id: &str, options: &GymOptions, objectives: Option<&[String]>) -> Result<Self, GymError> {
        let options = GymOptions {
            max_faults: 1,
            ..options.clone()
        };
        Ok(GymEnv {
            batch: GymBatch::new(id, &options, 1, objectives)?,
        })
    }
}

impl crate::Env for GymEnv {
    fn spec(&self) -> &EnvSpec {
        self.batch.spec()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError> {
        match self.batch.reset(0, seed)? {
            BatchReset::Reset(obs) => Ok(obs),
            BatchReset::Restarted(fault) => Err(self.batch.error(GymError::Fault(fault))),
        }
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        match self.batch.step(&[action.to_vec()])? {
            BatchStep::Stepped(mut steps) => Ok(steps.remove(0)),
            BatchStep::Restarted(fault) => Err(self.batch.error(GymError::Fault(fault))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_parse_per_objective() {
        let b = GymOptions::parse_bounds("task:-1:1+-info:cost:-2.5:0").unwrap();
        assert_eq!(b["task"], (-1.0, 1.0));
        assert_eq!(b["-info:cost"], (-2.5, 0.0));
        assert!(GymOptions::parse_bounds("task:1:-1").is_none(), "low above high");
        assert!(GymOptions::parse_bounds("task:1").is_none(), "one number");
        assert!(GymOptions::parse_bounds("task:a:1").is_none(), "not a number");
    }

    #[test]
    fn kwargs_keep_python_literals() {
        assert_eq!(literal("3"), serde_json::json!(3));
        assert_eq!(literal("0.5"), serde_json::json!(0.5));
        assert_eq!(literal("True"), serde_json::json!(true));
        assert_eq!(literal("None"), serde_json::Value::Null);
        assert_eq!(literal("rgb_array"), serde_json::json!("rgb_array"));
    }

    #[test]
    fn names_are_stored_once() {
        let a = intern("info:cost_hazards");
        let b = intern(&String::from("info:cost_hazards"));
        assert!(std::ptr::eq(a, b));
    }
}
