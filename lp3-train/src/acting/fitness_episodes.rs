//! Whole episodes of the learner's deterministic policy (the mean action, as exported and
//! judged), on environments of their own, so the actors' streams are not touched: Module 2's
//! measured fitness (`preference_fitness = "episodes"`) and `eval.csv`'s curve.
//!
//! The episodes of one measurement (every preference × every episode) are stepped together, one
//! environment each: a `gym:` task's in one worker, one message per step for all of them, where
//! one environment at a time would pay the pipe's round trip per environment step.

use crate::env::batch::{Envs, Reset, Stepped};
use crate::env::{EnvError, TaskSpec};
use crate::learner::preference::DrawnPreference;
use crate::learner::Learner;

/// Seeds of the measuring episodes: `FIRST_SEED + learner step + episode`, apart from the
/// actors' and the evaluation's seeds.
pub const FIRST_SEED: u64 = 3_000_000_000;

/// Why a measurement failed.
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// An environment failed (a compiled task's error, or a `gym:` worker's faults past their
    /// limit within one attempt).
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Worker faults dropped the measurement's episodes on every attempt (the task's
    /// `max_faults` attempts in a row).
    #[error(
        "the deterministic policy's episodes were dropped by a worker fault {attempts} times in a row; \
         the last: {last}"
    )]
    Dropped {
        /// Attempts made.
        attempts: usize,
        /// What failed last.
        last: String,
    },
}

/// One episode's rewards per objective, step after step.
type EpisodeRewards = Vec<Vec<f32>>;

/// The environments of one kind of measurement: one per episode it runs.
pub struct EpisodeEnvs {
    task: TaskSpec,
    envs: Envs,
}

impl EpisodeEnvs {
    /// `count` environments of `task` (for a measurement of `count` episodes in all).
    pub fn new(task: &TaskSpec, count: usize) -> Result<Self, EnvError> {
        Ok(EpisodeEnvs {
            task: task.clone(),
            envs: Envs::make(task, count)?,
        })
    }

    /// The undiscounted return per objective of the deterministic policy at each of `prefs`,
    /// averaged over `episodes` episodes with seeds `first_seed`, `first_seed + 1`, … (the same
    /// seeds for every preference). A worker fault (in a step or a reset) drops the episodes
    /// in progress, and the measurement starts over on a fresh worker, so the result does not
    /// depend on a fault; after the task's `max_faults` attempts in a row it fails.
    pub fn deterministic_returns(
        &mut self,
        learner: &Learner,
        prefs: &[DrawnPreference],
        episodes: usize,
        first_seed: u64,
    ) -> Result<Vec<Vec<f32>>, MeasureError> {
        let count = (prefs.len() * episodes).max(1);
        if self.envs.len() != count {
            self.envs = Envs::make(&self.task, count)?;
        }
        let attempts = self.task.gym.max_faults.max(1);
        let mut last = String::new();
        for _ in 0..attempts {
            match self.episodes(learner, prefs, episodes, first_seed)? {
                Ok(rewards) => return Ok(mean_returns(&rewards, prefs.len(), episodes)),
                Err(fault) => last = fault,
            }
        }
        Err(MeasureError::Dropped { attempts, last })
    }

    /// Each episode's rewards, step by step (environment `p · episodes + e` runs episode `e`
    /// at `prefs[p]`), or what failed if a worker fault dropped the episodes.
    fn episodes(
        &mut self,
        learner: &Learner,
        prefs: &[DrawnPreference],
        episodes: usize,
        first_seed: u64,
    ) -> Result<Result<Vec<EpisodeRewards>, String>, EnvError> {
        let n = prefs.len() * episodes;
        let seed = |i: usize| first_seed + (i % episodes) as u64;
        let mut obs = Vec::with_capacity(n);
        for i in 0..n {
            match self.envs.reset(i, seed(i))? {
                Reset::Obs(o) => obs.push(o),
                Reset::Dropped(fault) => return Ok(Err(fault)),
            }
        }
        let spec = self.envs.spec();
        let idle: Vec<f32> = spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(l, h)| (l + h) / 2.0)
            .collect();
        let mut rewards = vec![Vec::new(); n];
        let mut running = vec![true; n];
        while running.contains(&true) {
            // The running episodes' actions in one forward pass of the policy.
            let live: Vec<usize> = (0..n).filter(|i| running[*i]).collect();
            let rows: Vec<&[f32]> = live.iter().map(|i| obs[*i].as_slice()).collect();
            let at: Vec<DrawnPreference> = live.iter().map(|i| prefs[i / episodes].clone()).collect();
            let means = learner.act_mean(&rows, &at);
            let mut actions = vec![idle.clone(); n];
            for (i, mean) in live.iter().zip(means.chunks_exact(idle.len())) {
                actions[*i] = mean.to_vec();
            }
            let steps = match self.envs.step(&actions)? {
                Stepped::Steps(steps) => steps,
                Stepped::Dropped(fault) => return Ok(Err(fault)),
            };
            let mut ended = Vec::new();
            for (i, step) in steps.into_iter().enumerate() {
                if step.terminated || step.truncated {
                    ended.push(i);
                }
                if running[i] {
                    rewards[i].push(step.rewards);
                    running[i] = !(step.terminated || step.truncated);
                    obs[i] = step.obs;
                }
            }
            // An environment whose episode is over is stepped on with the others, unread, after
            // a reset, while some episode still runs: none is stepped past an episode's end.
            if running.contains(&true) {
                for i in ended {
                    if let Reset::Dropped(fault) = self.envs.reset(i, seed(i))? {
                        return Ok(Err(fault));
                    }
                }
            }
        }
        Ok(Ok(rewards))
    }
}

/// The mean over each preference's `episodes` episodes of their summed rewards per objective,
/// summed in f64 episode after episode, step after step.
fn mean_returns(rewards: &[EpisodeRewards], prefs: usize, episodes: usize) -> Vec<Vec<f32>> {
    (0..prefs)
        .map(|p| {
            let mut totals: Vec<f64> = Vec::new();
            for step in rewards[p * episodes..(p + 1) * episodes].iter().flatten() {
                totals.resize(step.len(), 0.0);
                for (t, r) in totals.iter_mut().zip(step) {
                    *t += *r as f64;
                }
            }
            totals
                .iter()
                .map(|t| (t / episodes.max(1) as f64) as f32)
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Algorithm, TrainConfig};
    use crate::learner::LearnerConfig;
    use crate::problem::Problem;

    /// The episodes one after the other on one environment, as the measurement ran before it
    /// stepped them together: the reference.
    fn one_by_one(
        learner: &Learner,
        task: &TaskSpec,
        pref: &DrawnPreference,
        episodes: usize,
        seed: u64,
    ) -> Vec<f32> {
        let mut env = task.make().unwrap();
        let mut totals = vec![0.0f64; learner.spec().objectives.len()];
        for e in 0..episodes {
            let mut obs = env.reset(seed + e as u64).unwrap();
            loop {
                let step = env
                    .step(&learner.act_mean(&[obs.as_slice()], std::slice::from_ref(pref)))
                    .unwrap();
                for (t, r) in totals.iter_mut().zip(&step.rewards) {
                    *t += *r as f64;
                }
                obs = step.obs;
                if step.terminated || step.truncated {
                    break;
                }
            }
        }
        totals.iter().map(|t| (t / episodes as f64) as f32).collect()
    }

    /// Every support point's episodes stepped together give, bit for bit, what each point's
    /// episodes one after the other give (environment p · episodes + e runs episode e at point p).
    #[test]
    fn episodes_stepped_together_give_each_points_own_returns() {
        let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
        cfg.constraints = vec!["r2>=-0.7".into()];
        let task = TaskSpec::named(&cfg.task);
        let spec = task.make().unwrap().spec().clone();
        let problem = Problem::new(&spec, &["r2>=-0.7".parse().unwrap()], cfg.gamma).unwrap();
        let learner = Learner::new(&LearnerConfig::of(&cfg), spec, problem);
        let prefs = learner.fitness_preferences();
        assert!(prefs.len() > 1, "several points to tell apart");
        let mut envs = EpisodeEnvs::new(&task, prefs.len() * 3).unwrap();
        let together = envs.deterministic_returns(&learner, &prefs, 3, 17).unwrap();
        let reference: Vec<Vec<f32>> = prefs
            .iter()
            .map(|p| one_by_one(&learner, &task, p, 3, 17))
            .collect();
        assert_eq!(together, reference);
        assert_ne!(
            together[0],
            together[prefs.len() - 1],
            "the points' policies differ"
        );
    }

    /// Preference p's episodes are rows p·E … p·E + E − 1, summed in order and averaged.
    #[test]
    fn returns_are_each_preferences_mean_over_its_episodes() {
        let episode = |steps: &[[f32; 2]]| steps.iter().map(|s| s.to_vec()).collect::<Vec<_>>();
        let rewards = vec![
            episode(&[[1.0, -1.0], [2.0, 0.0]]),
            episode(&[[3.0, -2.0]]),
            episode(&[[10.0, 0.5], [0.0, 0.5], [0.0, 0.5]]),
            episode(&[[20.0, 0.0]]),
        ];
        let returns = mean_returns(&rewards, 2, 2);
        assert_eq!(returns, vec![vec![3.0, -1.5], vec![15.0, 0.75]]);
    }

    /// The sum runs in f64: 1e8 + 1 + … keeps the ones, which an f32 sum loses (1e8 + 1 is 1e8
    /// in f32); 100,000,010 is then rounded to the nearest f32, 100,000,008.
    #[test]
    fn returns_are_summed_in_f64() {
        let mut steps = vec![vec![1.0e8f32]];
        steps.extend((0..10).map(|_| vec![1.0f32]));
        assert_eq!(mean_returns(&[steps], 1, 1), vec![vec![100_000_008.0]]);
    }
}
