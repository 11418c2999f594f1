//! Environments stepped with a policy snapshot (an exported lp3 model on lp3-runtime): one ε per
//! episode drawn from the model's p(ε), actions sampled from its Gaussian head. The actor
//! threads ([`crate::acting::actors`]) and the actor processes of a distributed run
//! ([`crate::run::remote_actor`]) both act through it.

use crate::acting::actor::EpisodeState;
use crate::env::batch::{Envs, Reset, Stepped};
use crate::env::{EnvError, EnvSpec};
use crate::learner::preference::draw_index;
use crate::replay::Transition;
use lp3_runtime::Policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;

/// Why a step failed.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotActorError {
    /// An environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The snapshot refused an observation or a preference.
    #[error("policy snapshot: {0}")]
    Policy(String),
}

/// The environments, their episodes and the ε each episode acts with.
pub struct SnapshotActor {
    envs: Envs,
    episodes: Vec<EpisodeState>,
    prefs: Vec<Vec<f32>>,
    rng: ChaCha12Rng,
    next_seed: u64,
    explore: f32,
    spec: EnvSpec,
    scratch: Vec<f32>,
    mean: Vec<f32>,
    std: Vec<f32>,
    /// Episodes dropped when a `gym:` worker failed and was restarted.
    pub dropped_episodes: u64,
}

/// One ε draw from the model's preference: each learned p(ε_k) sampled (uniformly with
/// probability `explore`, as the learner draws), the rest at base.
fn draw_preference(policy: &Policy<'_>, explore: f32, rng: &mut ChaCha12Rng) -> Vec<f32> {
    let spec = &policy.model().preference;
    let mut eps: Vec<f32> = spec.base.iter().collect();
    for d in spec.distributions.iter() {
        let probabilities: Vec<f32> = d.probabilities.iter().collect();
        let pick = draw_index(&probabilities, explore, rng);
        eps[d.objective as usize] = d.support.get(pick).unwrap_or(eps[d.objective as usize]);
    }
    eps
}

impl SnapshotActor {
    /// Resets `envs` (at least one) with episode seeds following `seed`; n-step transitions
    /// of `n_step` steps discounted by `gamma`; ε drawn uniformly with probability `explore`.
    pub fn new(mut envs: Envs, n_step: usize, gamma: f32, seed: u64, explore: f32) -> Result<Self, EnvError> {
        let spec = envs.spec().clone();
        let mut next_seed = seed;
        let mut episodes = Vec::with_capacity(envs.len());
        while episodes.len() < envs.len() {
            next_seed += 1;
            match envs.reset(episodes.len(), next_seed)? {
                Reset::Obs(obs) => {
                    episodes.push(EpisodeState::new(obs, n_step, gamma, spec.objectives.len()))
                }
                // The worker was replaced: every environment is reset again.
                Reset::Dropped(_) => episodes.clear(),
            }
        }
        Ok(SnapshotActor {
            envs,
            episodes,
            prefs: Vec::new(),
            rng: ChaCha12Rng::seed_from_u64(seed),
            next_seed,
            explore,
            scratch: Vec::new(),
            mean: vec![0.0; spec.action_dim],
            std: vec![0.0; spec.action_dim],
            dropped_episodes: 0,
            spec,
        })
    }

    /// The environments' spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Environments stepped per [`SnapshotActor::step`].
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: an actor has at least one environment.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Starts acting with a new snapshot: every environment's ε is drawn again from its p(ε).
    pub fn adopt(&mut self, policy: &Policy<'_>) {
        self.scratch.resize(policy.scratch_len(), 0.0);
        self.prefs = (0..self.envs.len())
            .map(|_| draw_preference(policy, self.explore, &mut self.rng))
            .collect();
    }

    /// One step of every environment with `policy` (the one last [`SnapshotActor::adopt`]ed):
    /// completed transitions go to `out`, returns of ended episodes to `finished`. Returns the
    /// environment steps taken: none when a `gym:` worker failed (its episodes are dropped and
    /// started again).
    pub fn step(
        &mut self,
        policy: &Policy<'_>,
        out: &mut Vec<Transition>,
        finished: &mut Vec<Vec<f32>>,
    ) -> Result<u64, SnapshotActorError> {
        let mut actions = Vec::with_capacity(self.envs.len());
        for i in 0..self.envs.len() {
            actions.push(self.sample_action(policy, i)?);
        }
        let steps = match self.envs.step(&actions)? {
            Stepped::Steps(steps) => steps,
            Stepped::Dropped(_) => {
                self.dropped_episodes += self.envs.len() as u64;
                self.begin_all(policy)?;
                return Ok(0);
            }
        };
        let mut ended = Vec::new();
        for (i, (action, step)) in actions.into_iter().zip(steps).enumerate() {
            let (transitions, done) = self.episodes[i].record(action, step);
            out.extend(transitions);
            if let Some(r) = done {
                finished.push(r);
                ended.push(i);
            }
        }
        for &i in &ended {
            if !self.begin_episode(policy, i)? {
                // The worker was replaced: the episodes in progress went with it.
                self.dropped_episodes += (self.envs.len() - ended.len()) as u64;
                self.begin_all(policy)?;
                break;
            }
        }
        Ok(self.envs.len() as u64)
    }

    /// Starts every environment's next episode, all of them again after a worker fault in a
    /// reset (the worker's limit of faults in a row ends it).
    fn begin_all(&mut self, policy: &Policy<'_>) -> Result<(), SnapshotActorError> {
        'all: loop {
            for i in 0..self.envs.len() {
                if !self.begin_episode(policy, i)? {
                    continue 'all;
                }
            }
            return Ok(());
        }
    }

    /// An action for environment `i`, sampled from the policy's Gaussian and clipped.
    fn sample_action(&mut self, policy: &Policy<'_>, i: usize) -> Result<Vec<f32>, SnapshotActorError> {
        let policy_error = |e: &dyn std::fmt::Display| SnapshotActorError::Policy(e.to_string());
        let pref = policy.preference(&self.prefs[i]).map_err(|e| policy_error(&e))?;
        policy
            .gaussian(
                &self.episodes[i].obs,
                &pref,
                &mut self.scratch,
                &mut self.mean,
                &mut self.std,
            )
            .map_err(|e| policy_error(&e))?;
        let spec = &self.spec;
        Ok((0..spec.action_dim)
            .map(|d| {
                let xi: f32 = self.rng.sample(StandardNormal);
                (self.mean[d] + self.std[d] * xi).clamp(spec.action_low[d], spec.action_high[d])
            })
            .collect())
    }

    /// Starts environment `i`'s next episode, with its next seed and a new ε; false if the
    /// worker failed in the reset and was replaced (every episode in progress dropped).
    fn begin_episode(&mut self, policy: &Policy<'_>, i: usize) -> Result<bool, SnapshotActorError> {
        self.next_seed += 1;
        let Reset::Obs(obs) = self.envs.reset(i, self.next_seed)? else {
            return Ok(false);
        };
        self.episodes[i].begin(obs);
        self.prefs[i] = draw_preference(policy, self.explore, &mut self.rng);
        Ok(true)
    }
}
