//! Evaluation of an exported policy through `lp3-runtime`, the code the robot runs: for a
//! single-preference policy its ε; for p(ε), one policy per requested percentile of each
//! constrained objective, the others at their medians (paper Fig. 5).

use crate::env::{Env, EnvError, Step, TaskSpec};
use lp3_model_format::Role;
use lp3_runtime::{Policy, Preference, PreferenceError};
use serde::Serialize;
use std::collections::BTreeMap;

/// One evaluated policy.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PolicyResult {
    /// ε per objective.
    pub preference: BTreeMap<String, f32>,
    /// Percentile per objective with a learned distribution.
    pub percentiles: BTreeMap<String, f32>,
    /// Mean undiscounted return per objective.
    pub returns: BTreeMap<String, f32>,
    /// The episodes' sample standard deviation of the return per objective (0 for one episode).
    pub std_devs: BTreeMap<String, f32>,
    /// How many episodes the means and standard deviations are over.
    pub episodes: usize,
    /// Each constraint, judged on the mean per-episode return.
    pub constraints: Vec<ConstraintResult>,
}

/// One constraint's outcome.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ConstraintResult {
    /// Objective name.
    pub objective: String,
    /// Whether it holds (equality within 2 % of the threshold's magnitude, at least 0.02).
    pub satisfied: bool,
    /// Mean per-episode return.
    pub value: f32,
    /// Threshold (for an interval, its lower end).
    pub threshold: f32,
    /// The whole rule, as a constraint is written (`>=-100`, `in [-5,-4]`, `in [a,b]|[c,d]`),
    /// an equality with the tolerance it is judged by (`==-3 (±0.06)`).
    pub rule: String,
}

/// A constraint's rule as [`ConstraintResult::rule`] writes it.
pub fn rule_text(kind: &lp3_model_format::ConstraintKind) -> String {
    let tolerance = kind.equality_tolerance();
    let text = kind.to_string();
    let text = text.trim_start();
    if tolerance > 0.0 {
        format!("{text} (±{tolerance})")
    } else {
        text.to_string()
    }
}

/// The evaluation report (`lp3 eval --json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EvalReport {
    /// One entry per evaluated policy.
    pub policies: Vec<PolicyResult>,
    /// The file's certification record: `held`, `failed` (the dial is uncertified) or
    /// `not_checked`.
    pub certification: &'static str,
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The model file is invalid.
    #[error("{0}")]
    Format(#[from] lp3_model_format::FormatError),
    /// The task in the file is unknown, or refused an action.
    #[error("{0}")]
    Env(#[from] EnvError),
    /// A percentile was refused.
    #[error("{0}")]
    Preference(#[from] PreferenceError),
    /// The policy refused an observation.
    #[error("policy: {0}")]
    Act(lp3_runtime::ActError),
    /// The model does not fit the task.
    #[error("model has observation {0} / action {1} values, the task {2} needs {3} / {4}")]
    Shape(usize, usize, String, usize, usize),
}

/// Evaluates `bytes` on its task for `episodes` episodes per policy: the file's preference, or
/// for each learned p(ε) the given percentiles (the other distributions at their medians).
pub fn evaluate(bytes: &[u8], episodes: usize, percentiles: &[f32]) -> Result<EvalReport, EvalError> {
    let policy = Policy::from_bytes(bytes)?;
    let model = policy.model();
    let mut env = task_env(&policy)?;
    let names: Vec<String> = model.objectives.iter().map(|o| o.name.to_owned()).collect();
    let mut policies = Vec::new();
    for (eps, pct) in preferences(&policy, &names, percentiles)? {
        let each = episode_returns(&policy, env.as_mut(), &eps, episodes, 1)?;
        let named = |values: Vec<f32>| names.iter().cloned().zip(values).collect();
        policies.push(PolicyResult {
            preference: named(eps.clone()),
            percentiles: pct,
            constraints: verdicts(&policy, &each.mean),
            returns: named(each.mean.clone()),
            std_devs: named(each.std_devs()),
            episodes,
        });
    }
    Ok(EvalReport {
        policies,
        certification: model.certification.name(),
    })
}

/// The environment of the task `policy` was trained on, checked against its shapes.
pub fn task_env(policy: &Policy<'_>) -> Result<Box<dyn Env>, EvalError> {
    env_for(policy, policy.model().provenance.task)
}

/// The environment of `task` (any task name, e.g. another variant of the policy's own),
/// checked against `policy`'s observation and action shapes.
pub fn env_for(policy: &Policy<'_>, task: &str) -> Result<Box<dyn Env>, EvalError> {
    let env = task.parse::<TaskSpec>()?.make()?;
    let spec = env.spec();
    if spec.obs_dim != policy.observation_dim() || spec.action_dim != policy.action_dim() {
        return Err(EvalError::Shape(
            policy.observation_dim(),
            policy.action_dim(),
            task.to_owned(),
            spec.obs_dim,
            spec.action_dim,
        ));
    }
    Ok(env)
}

/// The mean return per objective of `policy` at `eps` over `episodes` episodes (seeds
/// `first_seed`, `first_seed + 1`, …) and each constraint's verdict on it.
pub fn judge(
    policy: &Policy<'_>,
    env: &mut dyn Env,
    eps: &[f32],
    episodes: usize,
    first_seed: u64,
) -> Result<(Vec<f32>, Vec<ConstraintResult>), EvalError> {
    let returns = mean_returns(policy, env, eps, episodes, first_seed)?;
    let constraints = verdicts(policy, &returns);
    Ok((returns, constraints))
}

/// Each of `policy`'s constraints judged on `returns` (one per objective, per-episode units).
pub fn verdicts(policy: &Policy<'_>, returns: &[f32]) -> Vec<ConstraintResult> {
    policy
        .model()
        .objectives
        .iter()
        .enumerate()
        .filter_map(|(k, o)| match &o.role {
            Role::Task => None,
            Role::Constrained(c) => Some(ConstraintResult {
                objective: o.name.to_owned(),
                satisfied: c.kind.meets(returns[k]),
                value: returns[k],
                threshold: c.kind.threshold(),
                rule: rule_text(&c.kind),
            }),
        })
        .collect()
}

/// A preference to evaluate (ε per objective) and the percentile chosen per distribution.
type Setting = (Vec<f32>, BTreeMap<String, f32>);

/// The preferences to evaluate, each with the percentile chosen per distribution.
fn preferences(
    policy: &Policy<'_>,
    names: &[String],
    percentiles: &[f32],
) -> Result<Vec<Setting>, EvalError> {
    let dists: Vec<usize> = policy
        .model()
        .preference
        .distributions
        .iter()
        .map(|d| d.objective as usize)
        .collect();
    if dists.is_empty() {
        return Ok(vec![(
            policy.selector().preference().values().to_vec(),
            BTreeMap::new(),
        )]);
    }
    let mut settings = Vec::new();
    for &k in &dists {
        for &q in percentiles {
            let mut selector = policy.selector();
            selector.set_percentile(k, q)?;
            let chosen = dists
                .iter()
                .map(|&other| (names[other].clone(), if other == k { q } else { 0.5 }))
                .collect();
            settings.push((selector.preference().values().to_vec(), chosen));
        }
    }
    Ok(settings)
}

/// The undiscounted return per objective, averaged over `episodes` episodes (seeds
/// `first_seed`, `first_seed + 1`, …) of `policy`'s deterministic action at preference `eps`.
fn mean_returns(
    policy: &Policy<'_>,
    env: &mut dyn Env,
    eps: &[f32],
    episodes: usize,
    first_seed: u64,
) -> Result<Vec<f32>, EvalError> {
    Ok(episode_returns(policy, env, eps, episodes, first_seed)?.mean)
}

/// The returns of `episodes` episodes, per objective.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeReturns {
    /// The mean per-episode return (every step's reward summed in order, then divided).
    pub mean: Vec<f32>,
    /// Each episode's return, `[episode][objective]`.
    pub episodes: Vec<Vec<f64>>,
}

impl EpisodeReturns {
    /// The episodes' sample standard deviation of each objective's return (0 for fewer than
    /// two episodes).
    pub fn std_devs(&self) -> Vec<f32> {
        self.spread(1.0)
    }

    /// The standard error of each objective's mean: the standard deviation over √n.
    pub fn standard_errors(&self) -> Vec<f32> {
        self.spread((self.episodes.len() as f64).sqrt())
    }

    /// Each objective's sample standard deviation divided by `over`, in f64.
    fn spread(&self, over: f64) -> Vec<f32> {
        let n = self.episodes.len();
        (0..self.mean.len())
            .map(|k| {
                if n < 2 {
                    return 0.0;
                }
                let m = self.episodes.iter().map(|e| e[k]).sum::<f64>() / n as f64;
                let ss = self.episodes.iter().map(|e| (e[k] - m) * (e[k] - m)).sum::<f64>();
                ((ss / (n - 1) as f64).sqrt() / over) as f32
            })
            .collect()
    }
}

/// `episodes` episodes of `policy` at ε `eps` on seeds `first_seed…`: their mean returns and
/// each episode's.
pub fn episode_returns(
    policy: &Policy<'_>,
    env: &mut dyn Env,
    eps: &[f32],
    episodes: usize,
    first_seed: u64,
) -> Result<EpisodeReturns, EvalError> {
    let pref = policy.preference(eps)?;
    let mut totals = vec![0.0f64; policy.objective_count()];
    let mut each = Vec::with_capacity(episodes);
    for e in 0..episodes {
        let mut episode = vec![0.0f64; totals.len()];
        run_episode(policy, env, &pref, first_seed + e as u64, |step| {
            for ((t, r), own) in totals.iter_mut().zip(&step.rewards).zip(&mut episode) {
                *t += *r as f64;
                *own += *r as f64;
            }
        })?;
        each.push(episode);
    }
    let mean = totals
        .iter()
        .map(|t| (*t / episodes.max(1) as f64) as f32)
        .collect();
    Ok(EpisodeReturns { mean, episodes: each })
}

/// One episode of `policy` at `pref` from `env.reset(seed)`, acting deterministically through
/// lp3-runtime; `on_step` sees every step. Returns the first observation.
pub fn run_episode(
    policy: &Policy<'_>,
    env: &mut dyn Env,
    pref: &Preference,
    seed: u64,
    mut on_step: impl FnMut(&Step),
) -> Result<Vec<f32>, EvalError> {
    let first = env.reset(seed)?;
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    let mut obs = first.clone();
    loop {
        policy
            .act(&obs, pref, &mut scratch, &mut action)
            .map_err(EvalError::Act)?;
        let step = env.step(&action)?;
        on_step(&step);
        if step.terminated || step.truncated {
            return Ok(first);
        }
        obs = step.obs;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_rule_is_written_whole() {
        let rule = |text: &str| rule_text(&text.parse::<crate::objective::Constraint>().unwrap().kind);
        assert_eq!(rule("r2>=-1"), ">=-1");
        assert_eq!(rule("r2<=3"), "<=3");
        assert_eq!(rule("r2==-3"), "==-3 (±0.06)");
        assert_eq!(rule("r2 in [-5,-4]"), "in [-5,-4]");
        assert_eq!(rule("r2 in [-9,-6]|[-1,0]"), "in [-9,-6]|[-1,0]");
    }

    /// The standard deviation and the standard error of the mean from fixed episode returns,
    /// and none from one episode.
    #[test]
    fn the_standard_error_is_the_sample_deviation_over_root_n() {
        // Objective 0: 1, 2, 3, 6 (mean 3, sample variance 14/3); objective 1 constant.
        let r = EpisodeReturns {
            mean: vec![3.0, -5.0],
            episodes: vec![vec![1.0, -5.0], vec![2.0, -5.0], vec![3.0, -5.0], vec![6.0, -5.0]],
        };
        let se = r.standard_errors();
        assert!((se[0] - ((14.0f32 / 3.0).sqrt() / 2.0)).abs() < 1e-6, "{se:?}");
        assert_eq!(se[1], 0.0);
        let sd = r.std_devs();
        assert!((sd[0] - (14.0f32 / 3.0).sqrt()).abs() < 1e-6, "{sd:?}");
        assert_eq!(sd[1], 0.0);
        let one = EpisodeReturns {
            mean: vec![1.0],
            episodes: vec![vec![1.0]],
        };
        assert_eq!(one.standard_errors(), vec![0.0]);
        assert_eq!(one.std_devs(), vec![0.0]);
    }
}
