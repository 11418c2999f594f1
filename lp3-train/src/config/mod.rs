//! Every hyperparameter of a run, in one documented struct (CleanRL's `Args`, Acme's config).
//!
//! Defaults follow Acme's MO-MPO/DMPO where they apply to every task (`docs/algorithms.md`
//! states what each one means);
//! network sizes, learning rates and budgets are per task, since two cores cannot run Acme's
//! distributed sizes: [`TrainConfig::for_task`] picks them and says why.

use serde::{Deserialize, Serialize};

mod defaults;
pub use defaults::{ControlDefaults, CONTROL_DEFAULTS};

/// Which LP3 instantiation (paper Fig. 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// LP3[LS]: linear scalarization with one learned preference (Lagrangian relaxation).
    Ls,
    /// LP3[MO-MPO]: MO-MPO with one learned preference.
    MoMpo,
    /// LP3[MO-MPO-D]: preference-conditioned MO-MPO with a learned distribution p(ε).
    MoMpoD,
}

impl Algorithm {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Ls => "ls",
            Algorithm::MoMpo => "mo-mpo",
            Algorithm::MoMpoD => "mo-mpo-d",
        }
    }

    /// Parses [`Algorithm::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        [Algorithm::Ls, Algorithm::MoMpo, Algorithm::MoMpoD]
            .into_iter()
            .find(|a| a.name() == name)
    }
}

/// How a single learned preference (LP3[LS], LP3[MO-MPO]) takes its step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreferenceStep {
    /// Adam on `L = Σ ε_k f_k` (the paper's Module 2): the step's size is about
    /// `lr_preference` whatever the size of the gap.
    #[default]
    Adam,
    /// `θ_k −= lr_preference · f_k / s_k` on the unconstrained parameter (log ε, or λ's
    /// softplus argument): a step proportional to the gap relative to the threshold's magnitude
    /// `s_k`, so it shrinks as the constraint is approached.
    Proportional,
}

/// What Module 2 compares with a constraint's threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreferenceFitness {
    /// Q̄: the critic's value at the policy's mean action, averaged over recent states (the
    /// paper's Module 2).
    #[default]
    Critic,
    /// The measured undiscounted return of `fitness_episodes` episodes of the deterministic
    /// policy (the one deployed and judged), every `fitness_every` learner steps, converted to
    /// Q units like the threshold.
    Episodes,
}

/// A run's configuration. Saved as `config.toml` in the run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    // --- run ---
    /// Task name.
    pub task: String,
    /// LP3 variant: `ls`, `mo-mpo` or `mo-mpo-d`.
    pub algo: Algorithm,
    /// Constraints, as on the CLI (`"r2>=-0.5"`).
    pub constraints: Vec<String>,
    /// Objectives to train on, by name. Empty: the task's first objective plus the constrained
    /// ones when there are constraints, every objective when there are none.
    pub objectives: Vec<String>,
    /// Real-World-RL `safety_coeff` of Control Suite tasks (in `[0, 1]`; 1 = the suite's base
    /// limits).
    pub safety_coeff: f64,
    /// Learner steps.
    pub steps: usize,
    /// Seed of every random stream.
    pub seed: u64,
    /// Learner steps between two rows of `metrics.csv`.
    pub log_every: usize,
    /// Learner steps between checkpoints (one is also written at the end and on SIGINT or
    /// SIGTERM); 0 writes only those.
    pub checkpoint_every: usize,
    /// Also save the replay buffer in each checkpoint (off by default: about 230 MB per million
    /// walker transitions), so that a resumed run learns from the same data at once instead of
    /// refilling `replay_min` transitions with the restored policy.
    pub checkpoint_replay: bool,
    /// Episodes per policy in the final evaluation.
    pub eval_episodes: usize,
    /// Episodes per support point when each learned p(ε) is certified before export
    /// ([`crate::judge::certify`]: points whose policy breaks a constraint lose their mass, so every
    /// percentile of the exported distribution selects a policy that met them). 0: export p(ε)
    /// as learned.
    pub certify_episodes: usize,
    /// The constraints certification checks, if not `constraints` (same syntax, each on a
    /// constrained objective): e.g. train on `cost == -100` so that p(ε) converges to the
    /// boundary (the paper's Table 1 protocol) and certify `cost >= -100`. Empty: `constraints`.
    pub certify_constraints: Vec<String>,
    /// How many standard errors of its certification episodes a support point's constraints
    /// must hold by to keep its mass (`mean − z·SE ≥ threshold` for `>=`). 0: on the mean.
    pub certify_confidence: f32,

    // --- data ---
    /// Environment steps collected before each learner step (1 / samples-per-insert × batch).
    /// With actor threads this is the number of environments, and the rate limiter keeps
    /// `batch / env_steps_per_update` samples per inserted transition.
    pub env_steps_per_update: usize,
    /// Actor threads. 0: the learner thread steps the environments itself, in lock-step with
    /// the updates (bit-reproducible for a seed). K ≥ 1: K threads act with a policy snapshot,
    /// behind a samples-per-insert rate limiter (not bit-reproducible).
    pub actors: usize,
    /// Learner steps between two policy snapshots sent to the actor threads.
    pub actor_refresh: usize,
    /// Transitions collected before learning starts.
    pub replay_min: usize,
    /// Replay capacity.
    pub replay_max: usize,
    /// Batch size.
    pub batch: usize,
    /// Discount γ.
    pub gamma: f32,
    /// n of the n-step returns.
    pub n_step: usize,

    // --- networks ---
    /// Policy hidden widths (first layer: LayerNorm + tanh; then ELU).
    pub policy_hidden: Vec<usize>,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// Atoms of the categorical critic per objective.
    pub atoms: usize,
    /// Standard deviation of the initial policy (Acme `init_scale`).
    pub init_scale: f32,
    /// Learner steps between hard copies into the target networks.
    pub target_update_period: usize,

    // --- policy improvement (Module 1) ---
    /// Actions sampled per state in the E-step.
    pub action_samples: usize,
    /// Threads of the learner's batched forwards (the E-step's critic, Module 2's Q̄).
    /// 0: every core ([`TrainConfig::learner_thread_count`]). The count does not change results.
    pub learner_threads: usize,
    /// E-step KL bound of the task objective (MO-MPO), and of the scalarized Q (LS).
    pub epsilon_task: f32,
    /// M-step KL bound on the mean, summed over action dimensions: each dimension's own bound
    /// is `epsilon_mean / action_dim` (`docs/algorithms.md` §3.2).
    pub epsilon_mean: f32,
    /// M-step KL bound on the standard deviation, per action dimension.
    pub epsilon_stddev: f32,
    /// Initial log temperature.
    pub init_log_temperature: f32,
    /// Initial log α (mean).
    pub init_log_alpha_mean: f32,
    /// Initial log α (stddev).
    pub init_log_alpha_stddev: f32,
    /// Adam learning rate of the policy.
    pub lr_policy: f64,
    /// Adam learning rate of the critic.
    pub lr_critic: f64,
    /// Adam learning rate of the temperatures and α.
    pub lr_dual: f64,
    /// Adam epsilon (Acme's and optax's 1e-8).
    pub adam_epsilon: f32,
    /// Gradient-norm clip: each parameter tensor's gradient is scaled to at most this norm.
    pub grad_clip: f32,

    // --- preference learning (Module 2) ---
    /// Step size of Module 2 (slow: paper §6): Adam's learning rate for a single learned
    /// preference, the natural-gradient step of p(ε)'s logits for MO-MPO-D
    /// (`docs/algorithms.md` §4).
    pub lr_preference: f64,
    /// Initial learned preference: λ (LS) or ε (MO-MPO) of each constrained objective.
    pub preference_init: f32,
    /// Range the single learned ε (MO-MPO) is kept in.
    pub preference_range: (f32, f32),
    /// Support of p(ε_k) for each constrained objective (MO-MPO-D): KL bounds, increasing.
    pub preference_support: Vec<f32>,
    /// Temperature τ of p(ε) (MO-MPO-D), relative to the constraint's threshold: p(ε) settles at
    /// `p_i ∝ exp(f_i / (|β| τ))`, so a point violating by τ·|β| keeps e⁻¹ of a satisfying
    /// point's mass. `lr_preference · τ` is the rate at which it settles (must be < 1).
    pub preference_temperature: f32,
    /// Module 2 scores the preference on states drawn from the `fitness_window` transitions
    /// inserted last (0: the batch's states, drawn from the whole buffer). The buffer keeps the
    /// whole history, whose states over-represent what old policies did.
    pub fitness_window: usize,
    /// Probability that an ε drawn for relabelling or acting (MO-MPO-D) is uniform over the
    /// support instead of from p(ε): keeps the critic trained at every support point.
    pub preference_explore: f32,
    /// Learner steps during which Module 2 only scores the preference (Q̄ is still reported)
    /// without moving it: the policy first learns the task at `preference_init` (or p(ε)'s
    /// initial distribution) before the constraint's weight starts to follow its fitness.
    pub preference_warmup: usize,
    /// The step rule of a single learned preference: `adam` or `proportional`.
    pub preference_step: PreferenceStep,
    /// What Module 2 scores: `critic` (Q̄) or `episodes` (measured returns of the deterministic
    /// policy, at each support point for p(ε)).
    pub preference_fitness: PreferenceFitness,
    /// With `preference_fitness = "episodes"`: learner steps between measurements.
    pub fitness_every: usize,
    /// With `preference_fitness = "episodes"`: episodes per measurement.
    pub fitness_episodes: usize,

    // --- evaluation during training ---
    /// Learner steps between two evaluations of the deterministic policy (the mean action at
    /// the preference in force; for p(ε), every distribution at its median), written to
    /// `eval.csv`. 0: none.
    pub eval_every: usize,
    /// Episodes per evaluation of `eval_every`.
    pub eval_every_episodes: usize,

    // --- a gym: task's workers ---
    /// How a `gym:ID` task is built and run (`[gym]`; unused by the other tasks).
    #[serde(skip_serializing_if = "GymConfig::is_default")]
    pub gym: GymConfig,
}

/// How a `gym:ID` task's Python workers run: the `[gym]` table of a config file (the keyword
/// arguments of `gymnasium.make` in `[gym.make]`). A task spec's `key=value` parts and
/// `reward_bounds=` land here too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GymConfig {
    /// Keyword arguments of `gymnasium.make`.
    pub make: std::collections::BTreeMap<String, serde_json::Value>,
    /// The interpreter (default: `LP3_PYTHON`, else the project's venv).
    pub python: Option<std::path::PathBuf>,
    /// Seconds one step of a worker's environments may take before the worker counts as hung.
    pub step_timeout_s: f64,
    /// Worker faults in a row after which the run stops instead of restarting the worker.
    pub max_faults: usize,
    /// Per-step reward bounds per objective (`name = [low, high]`); the others are measured.
    pub reward_bounds: std::collections::BTreeMap<String, (f32, f32)>,
    /// Random-action steps that measure the reward bounds not given.
    pub probe_steps: usize,
}

impl Default for GymConfig {
    fn default() -> Self {
        let o = crate::env::gym::GymOptions::default();
        GymConfig {
            make: o.kwargs,
            python: o.python,
            step_timeout_s: o.step_timeout_s,
            max_faults: o.max_faults,
            reward_bounds: o.reward_bounds,
            probe_steps: o.probe_steps,
        }
    }
}

impl GymConfig {
    fn is_default(&self) -> bool {
        *self == GymConfig::default()
    }

    /// The options lp3-env runs the workers with (the probe seeded by the run's seed).
    pub fn options(&self, seed: u64) -> crate::env::gym::GymOptions {
        crate::env::gym::GymOptions {
            kwargs: self.make.clone(),
            python: self.python.clone(),
            step_timeout_s: self.step_timeout_s,
            max_faults: self.max_faults,
            reward_bounds: self.reward_bounds.clone(),
            probe_steps: self.probe_steps,
            probe_seed: seed,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            task: "toy-fonseca-fleming".into(),
            algo: Algorithm::MoMpo,
            constraints: Vec::new(),
            objectives: Vec::new(),
            safety_coeff: 1.0,
            steps: 2000,
            seed: 0,
            log_every: 100,
            checkpoint_every: 1000,
            checkpoint_replay: false,
            eval_episodes: 10,
            certify_episodes: 10,
            certify_confidence: 0.0,
            certify_constraints: Vec::new(),
            env_steps_per_update: 16,
            actors: 0,
            actor_refresh: 50,
            replay_min: 256,
            replay_max: 100_000,
            batch: 128,
            gamma: 0.99,
            n_step: 5,
            policy_hidden: vec![64, 64],
            critic_hidden: vec![128, 128],
            atoms: 51,
            init_scale: 0.7,
            target_update_period: 100,
            action_samples: 20,
            learner_threads: 0,
            epsilon_task: 0.1,
            epsilon_mean: 1e-3,
            epsilon_stddev: 1e-5,
            init_log_temperature: 1.0,
            init_log_alpha_mean: 1.0,
            init_log_alpha_stddev: 10.0,
            lr_policy: 1e-3,
            lr_critic: 1e-3,
            lr_dual: 1e-2,
            adam_epsilon: 1e-8,
            grad_clip: 40.0,
            lr_preference: 1e-2,
            preference_init: 0.1,
            preference_range: (1e-3, 1.0),
            preference_support: vec![0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
            preference_temperature: 0.1,
            fitness_window: 0,
            preference_explore: 0.1,
            preference_warmup: 0,
            preference_step: PreferenceStep::Adam,
            preference_fitness: PreferenceFitness::Critic,
            fitness_every: 1000,
            fitness_episodes: 2,
            eval_every: 0,
            eval_every_episodes: 2,
            gym: GymConfig::default(),
        }
    }
}

/// A configuration value out of range.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("config: {field} = {value} is invalid: {rule}")]
pub struct ConfigError {
    /// The field.
    pub field: &'static str,
    /// Its value, printed.
    pub value: String,
    /// The rule it breaks.
    pub rule: &'static str,
}

/// The commit that removed most of the fields of [`REMOVED_FIELDS`].
pub const REMOVED_IN: &str = "commit b21432f (\"One learner\", issue 29)";

/// The commit that removed `preference_gap_cap` (measured in `docs/journal.md`, run C; used by
/// no default).
pub const GAP_CAP_REMOVED_IN: &str = "the commit \"config: preference_gap_cap removed\" (issue 29)";

/// Fields that earlier versions had, with the value that kept their old behaviour and the
/// commit that removed them: the implementation switches of the burn learner, and the options
/// measured as not helping (`docs/algorithms.md`, "Removed options").
pub const REMOVED_FIELDS: [(&str, &str, &str); 13] = [
    ("device", "\"flex\"", REMOVED_IN),
    ("e_step_shared_state", "true", REMOVED_IN),
    ("plain_forward", "true", REMOVED_IN),
    ("host_target_forward", "true", REMOVED_IN),
    ("host_learner", "true", REMOVED_IN),
    ("constraint_target", "\"sampled\"", REMOVED_IN),
    ("target_action_samples", "1", REMOVED_IN),
    ("grad_clip_scope", "\"parameter\"", REMOVED_IN),
    ("action_penalty", "false", REMOVED_IN),
    ("epsilon_penalty", "0.001", REMOVED_IN),
    ("preference_feature_scale", "1.0", REMOVED_IN),
    ("constraint_warmup", "0", REMOVED_IN),
    ("preference_gap_cap", "0.0", GAP_CAP_REMOVED_IN),
];

/// Why a config file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// Not TOML, an unknown field, or a value of the wrong type.
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    /// A field that this version removed, set to a value that changed behaviour.
    #[error("{field} = {value}: this field was removed in {commit}; only its old default {default} (no effect) is still read")]
    Removed {
        /// The field.
        field: &'static str,
        /// Its value in the file.
        value: String,
        /// The value that is still read.
        default: &'static str,
        /// The commit that removed it.
        commit: &'static str,
    },
}

/// `table` without the [`REMOVED_FIELDS`] it holds at their old defaults, and a note for each.
fn without_removed_fields(mut table: toml::Table) -> Result<(toml::Table, Vec<String>), ConfigFileError> {
    let mut notes = Vec::new();
    for (field, default, commit) in REMOVED_FIELDS {
        let Some(value) = table.remove(field) else {
            continue;
        };
        let old: toml::Value = toml::from_str::<toml::Table>(&format!("v = {default}"))
            .expect("the defaults are TOML")
            .remove("v")
            .expect("one value");
        if value != old {
            return Err(ConfigFileError::Removed {
                field,
                value: value.to_string(),
                default,
                commit,
            });
        }
        notes.push(format!(
            "note: config field {field} = {default} ignored: removed in {commit}, this was its only behaviour"
        ));
    }
    Ok((table, notes))
}

impl TrainConfig {
    /// The learner's threads: `learner_threads`, or with 0 every core. The actor threads wait
    /// on the samples-per-insert limiter whenever the learner is behind, so they take little
    /// of a core at high replay ratios (measured at one update per environment step on
    /// cartpole-swingup with one actor thread: 98.9 s with two learner threads, 149.5 s with
    /// the one core the actor left).
    pub fn learner_thread_count(&self) -> usize {
        if self.learner_threads > 0 {
            return self.learner_threads;
        }
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }

    /// A config file's text, with the fields that earlier versions had and this one removed:
    /// at their old default such a field is dropped with a note (returned, one line each);
    /// set to anything else it is refused, named with the commit that removed it.
    pub fn from_toml(text: &str) -> Result<(Self, Vec<String>), ConfigFileError> {
        let (table, notes) = without_removed_fields(toml::from_str(text)?)?;
        Ok((table.try_into()?, notes))
    }

    /// A config file read over the defaults of its run ([`TrainConfig::for_run`]): fields the
    /// file leaves out take the task's values, not the generic defaults. `task`, `algo` and
    /// `constraints` override the file's own (the CLI flags); constraints given here get the
    /// defaults' treatment (an MO-MPO-D inequality trained as its equality), while a file's
    /// own `constraints` are trained as written. Removed fields are treated as
    /// [`TrainConfig::from_toml`] treats them; their notes are returned.
    pub fn from_toml_over_defaults(
        text: &str,
        task: Option<&str>,
        algo: Option<Algorithm>,
        constraints: Option<&[String]>,
    ) -> Result<(Self, Vec<String>), ConfigFileError> {
        let (mut file, notes) = without_removed_fields(toml::from_str(text)?)?;
        // Unknown fields and bad values are reported against the file alone.
        let plain: TrainConfig = file.clone().try_into()?;
        let task = task.unwrap_or(&plain.task);
        let algo = algo.unwrap_or(plain.algo);
        if constraints.is_some() {
            file.remove("constraints");
        }
        let defaults = TrainConfig::for_run(task, algo, constraints.unwrap_or(&plain.constraints));
        let mut merged = toml::Table::try_from(defaults).expect("configs serialize");
        merged.extend(file);
        merged.insert("task".into(), task.into());
        merged.insert("algo".into(), algo.name().into());
        Ok((merged.try_into()?, notes))
    }

    /// Checks every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_run()?;
        self.validate_data()?;
        self.validate_networks()?;
        self.validate_improvement()?;
        self.validate_preference()?;
        self.validate_gym()
    }

    fn validate_gym(&self) -> Result<(), ConfigError> {
        if self.task.contains(',') {
            return bad(
                "task",
                &self.task,
                "names the task alone in a config: a spec's options are fields of their own \
                 (safety_coeff, objectives; for a gym: task [gym.make], gymnasium.make's keyword \
                 arguments, and [gym] reward_bounds)",
            );
        }
        let g = &self.gym;
        if !(g.step_timeout_s.is_finite() && g.step_timeout_s > 0.0) {
            return bad(
                "gym.step_timeout_s",
                &g.step_timeout_s,
                "must be a positive number of seconds",
            );
        }
        if g.max_faults == 0 {
            return bad("gym.max_faults", &0, "must be at least 1");
        }
        if let Some((name, (lo, hi))) = g
            .reward_bounds
            .iter()
            .find(|(_, (lo, hi))| lo.partial_cmp(hi) != Some(std::cmp::Ordering::Less))
        {
            return bad(
                "gym.reward_bounds",
                &format!("{name} = [{lo}, {hi}]"),
                "each objective's low must be below its high",
            );
        }
        Ok(())
    }

    fn validate_run(&self) -> Result<(), ConfigError> {
        if self.steps == 0 {
            return bad("steps", &self.steps, "must be at least 1");
        }
        if self.log_every == 0 {
            return bad("log_every", &0, "must be at least 1");
        }
        if !(self.certify_confidence.is_finite() && self.certify_confidence >= 0.0) {
            return bad(
                "certify_confidence",
                &self.certify_confidence,
                "must be finite and at least 0",
            );
        }
        if self.certify_episodes > usize::from(u16::MAX) {
            return bad(
                "certify_episodes",
                &self.certify_episodes,
                "must be at most 65535 (the model file records the count in 16 bits)",
            );
        }
        if self.eval_every > 0 && self.eval_every_episodes == 0 {
            return bad(
                "eval_every_episodes",
                &0,
                "must be at least 1 when eval_every is set",
            );
        }
        if self.certify_confidence > 0.0 && self.certify_episodes == 1 {
            return bad(
                "certify_confidence",
                &self.certify_confidence,
                "needs certify_episodes of at least 2 (one episode has no standard error)",
            );
        }
        Ok(())
    }

    fn validate_data(&self) -> Result<(), ConfigError> {
        if self.batch == 0 {
            return bad("batch", &self.batch, "must be at least 1");
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("gamma", &self.gamma, "must be in (0, 1]");
        }
        if self.n_step == 0 {
            return bad("n_step", &self.n_step, "must be at least 1");
        }
        if self.replay_max < self.batch || self.replay_min > self.replay_max {
            return bad(
                "replay_max",
                &self.replay_max,
                "must hold at least a batch and replay_min",
            );
        }
        for (field, v) in [
            ("env_steps_per_update", self.env_steps_per_update),
            ("actor_refresh", self.actor_refresh),
        ] {
            if v == 0 {
                return bad(field, &v, "must be at least 1");
            }
        }
        Ok(())
    }

    fn validate_networks(&self) -> Result<(), ConfigError> {
        for (field, widths) in [
            ("policy_hidden", &self.policy_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if widths.is_empty() || widths.contains(&0) {
                return bad(field, &format!("{widths:?}"), "needs one or more non-zero widths");
            }
        }
        if self.atoms < 2 {
            return bad("atoms", &self.atoms, "must be at least 2");
        }
        if !(self.init_scale.is_finite() && self.init_scale > 0.0) {
            return bad("init_scale", &self.init_scale, "must be positive and finite");
        }
        if self.target_update_period == 0 {
            return bad("target_update_period", &0, "must be at least 1");
        }
        Ok(())
    }

    fn validate_improvement(&self) -> Result<(), ConfigError> {
        if self.action_samples < 2 {
            return bad("action_samples", &self.action_samples, "must be at least 2");
        }
        for (field, v) in [
            ("epsilon_task", self.epsilon_task),
            ("epsilon_mean", self.epsilon_mean),
            ("epsilon_stddev", self.epsilon_stddev),
            ("adam_epsilon", self.adam_epsilon),
            ("grad_clip", self.grad_clip),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, &v, "must be positive and finite");
            }
        }
        for (field, v) in [
            ("lr_policy", self.lr_policy),
            ("lr_critic", self.lr_critic),
            ("lr_dual", self.lr_dual),
            ("lr_preference", self.lr_preference),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, &v, "must be non-negative and finite");
            }
        }
        Ok(())
    }

    fn validate_preference(&self) -> Result<(), ConfigError> {
        let init = self.preference_init;
        if !(init.is_finite() && init > 0.0) {
            return bad("preference_init", &init, "must be positive and finite");
        }
        let t = self.preference_temperature;
        if !(t.is_finite() && t > 0.0 && self.lr_preference * t as f64 <= 1.0) {
            return bad(
                "preference_temperature",
                &t,
                "must be positive, with lr_preference × preference_temperature ≤ 1",
            );
        }
        let x = self.preference_explore;
        if !(0.0..=1.0).contains(&x) {
            return bad("preference_explore", &x, "must be in [0, 1]");
        }
        let (lo, hi) = self.preference_range;
        if !(lo > 0.0 && lo < hi && hi.is_finite()) {
            return bad(
                "preference_range",
                &format!("{:?}", self.preference_range),
                "needs 0 < lo < hi",
            );
        }
        let s = &self.preference_support;
        if s.is_empty()
            || s.iter().any(|v| !(*v > 0.0 && v.is_finite()))
            || s.windows(2).any(|w| w[0] >= w[1])
        {
            return bad(
                "preference_support",
                &format!("{s:?}"),
                "needs positive, strictly increasing values",
            );
        }
        if self.preference_fitness == PreferenceFitness::Episodes {
            if self.fitness_every == 0 {
                return bad("fitness_every", &self.fitness_every, "must be at least 1");
            }
            if self.fitness_episodes == 0 {
                return bad("fitness_episodes", &self.fitness_episodes, "must be at least 1");
            }
        }
        Ok(())
    }
}

fn bad(field: &'static str, value: &dyn std::fmt::Display, rule: &'static str) -> Result<(), ConfigError> {
    Err(ConfigError {
        field,
        value: value.to_string(),
        rule,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let c = TrainConfig::for_task("toy-schaffer", Algorithm::Ls);
        c.validate().unwrap();
        let text = toml::to_string(&c).unwrap();
        let back: TrainConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn a_config_file_overrides_only_what_it_names() {
        let (c, _) = TrainConfig::from_toml_over_defaults(
            "task = \"cartpole-swingup\"\nalgo = \"ls\"\nsteps = 7\n",
            None,
            None,
            None,
        )
        .unwrap();
        let defaults = TrainConfig::for_task("cartpole-swingup", Algorithm::Ls);
        assert_eq!(c.steps, 7);
        assert_eq!(
            c.batch, defaults.batch,
            "task defaults fill what the file leaves out"
        );
        assert_eq!(c.policy_hidden, defaults.policy_hidden);
        assert!(TrainConfig::from_toml_over_defaults("bad_field = 1", None, None, None).is_err());
        // Constraints from the CLI get the defaults' treatment; a file's are trained as written.
        let file =
            "task = \"cartpole-swingup\"\nalgo = \"mo-mpo-d\"\nconstraints = [\"balance_velocity>=-50\"]\n";
        let (own, _) = TrainConfig::from_toml_over_defaults(file, None, None, None).unwrap();
        assert_eq!(own.constraints, ["balance_velocity>=-50"]);
        let cli = ["balance_velocity>=-100".to_string()];
        let (c, _) = TrainConfig::from_toml_over_defaults(file, None, None, Some(&cli)).unwrap();
        assert_eq!(c.constraints, ["balance_velocity==-100"]);
        assert_eq!(c.certify_constraints, ["balance_velocity>=-100"]);
    }

    #[test]
    fn validation_names_the_field() {
        let c = TrainConfig {
            gamma: 1.5,
            ..TrainConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "gamma");
        let c = TrainConfig {
            preference_support: vec![0.1, 0.05],
            ..TrainConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "preference_support");
        assert!(toml::from_str::<TrainConfig>("no_such_field = 1").is_err());
    }

    #[test]
    fn a_gym_table_round_trips_and_its_bad_values_are_refused() {
        let text = "task = \"gym:my_env:Point-v0\"\n[gym]\nstep_timeout_s = 5.0\nreward_bounds = { task = [-1.0, 1.0] }\n\
                    [gym.make]\ngoal = 2.5\nname = \"x\"\n";
        let c: TrainConfig = toml::from_str(text).unwrap();
        c.validate().unwrap();
        assert_eq!(c.gym.make["goal"], serde_json::json!(2.5));
        assert_eq!(c.gym.reward_bounds["task"], (-1.0, 1.0));
        let back: TrainConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        // A config without a [gym] table writes none.
        assert!(!toml::to_string(&TrainConfig::default()).unwrap().contains("[gym"));
        for (bad, field) in [
            ("[gym]\nstep_timeout_s = 0.0\n", "gym.step_timeout_s"),
            ("[gym]\nmax_faults = 0\n", "gym.max_faults"),
            (
                "[gym]\nreward_bounds = { cost = [0.0, -1.0] }\n",
                "gym.reward_bounds",
            ),
        ] {
            let c: TrainConfig = toml::from_str(bad).unwrap();
            assert_eq!(c.validate().unwrap_err().field, field, "{bad}");
        }
        assert!(toml::from_str::<TrainConfig>("[gym]\nno_such_key = 1\n").is_err());
        // A spec's options in a config's task would reach gymnasium.make as part of the ID.
        let c: TrainConfig = toml::from_str("task = \"gym:my_env:Point-v0,goal=2.5\"\n").unwrap();
        assert_eq!(c.validate().unwrap_err().field, "task");
    }

    #[test]
    fn bad_measured_fitness_settings_and_the_mean_cost_target_without_host_targets_are_refused() {
        let episodes = |algo, every, count| TrainConfig {
            algo,
            preference_fitness: PreferenceFitness::Episodes,
            fitness_every: every,
            fitness_episodes: count,
            ..TrainConfig::default()
        };
        episodes(Algorithm::MoMpo, 1000, 2).validate().unwrap();
        episodes(Algorithm::Ls, 1, 1).validate().unwrap();
        episodes(Algorithm::MoMpoD, 1000, 2).validate().unwrap();
        for (c, field) in [
            (episodes(Algorithm::MoMpo, 0, 2), "fitness_every"),
            (episodes(Algorithm::MoMpo, 1000, 0), "fitness_episodes"),
        ] {
            assert_eq!(c.validate().unwrap_err().field, field);
        }
        for (z, episodes) in [(-1.0, 10), (f32::INFINITY, 10), (2.0, 1)] {
            let c = TrainConfig {
                certify_confidence: z,
                certify_episodes: episodes,
                ..TrainConfig::default()
            };
            assert_eq!(c.validate().unwrap_err().field, "certify_confidence");
        }
    }

    #[test]
    fn a_removed_field_at_its_old_default_loads_with_a_note_and_otherwise_is_refused() {
        let (c, notes) =
            TrainConfig::from_toml("steps = 9\nhost_learner = true\ndevice = \"flex\"\n").unwrap();
        assert_eq!(c.steps, 9);
        assert_eq!(notes.len(), 2, "{notes:?}");
        assert!(
            notes
                .iter()
                .any(|n| n.contains("host_learner") && n.contains(REMOVED_IN)),
            "{notes:?}"
        );
        for (text, field) in [
            ("constraint_warmup = 50000", "constraint_warmup"),
            ("action_penalty = true", "action_penalty"),
            ("preference_feature_scale = 3.0", "preference_feature_scale"),
            ("grad_clip_scope = \"global\"", "grad_clip_scope"),
            ("target_action_samples = 20", "target_action_samples"),
            ("constraint_target = \"mean\"", "constraint_target"),
            ("host_learner = false", "host_learner"),
            ("preference_gap_cap = 1.0", "preference_gap_cap"),
        ] {
            match TrainConfig::from_toml(text) {
                Err(ConfigFileError::Removed { field: f, value, .. }) => {
                    assert_eq!(f, field);
                    assert!(text.ends_with(&value), "{value} from {text}");
                }
                other => panic!("{text}: {other:?}"),
            }
        }
        let e = TrainConfig::from_toml("preference_feature_scale = 3.0")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("preference_feature_scale") && e.contains(REMOVED_IN),
            "{e}"
        );
        let (_, notes) = TrainConfig::from_toml("preference_gap_cap = 0.0").unwrap();
        assert!(notes[0].contains(GAP_CAP_REMOVED_IN), "{notes:?}");
        assert!(matches!(
            TrainConfig::from_toml("no_such_field = 1"),
            Err(ConfigFileError::Toml(_))
        ));
    }
}
