//! The actor: steps a set of environments with the online policy, one preference per episode
//! drawn from p(ε), and feeds n-step transitions into the replay buffer.

use crate::env::batch::{Envs, Reset, Stepped};
use crate::env::{EnvError, Step, TaskSpec};
use crate::learner::preference::DrawnPreference;
use crate::learner::Learner;
use crate::replay::{NStep, Replay, Transition};

/// One environment's episode in progress: its latest observation, the pending n-step window
/// and the undiscounted return so far. The inline [`Actor`] and the actor threads
/// ([`crate::acting::actors`]) both keep one per environment.
pub struct EpisodeState {
    /// The observation the next action is taken from.
    pub obs: Vec<f32>,
    nstep: NStep,
    returns: Vec<f32>,
}

impl EpisodeState {
    /// A fresh episode from its first observation, for `objectives` rewards.
    pub fn new(obs: Vec<f32>, n_step: usize, gamma: f32, objectives: usize) -> Self {
        EpisodeState {
            obs,
            nstep: NStep::new(n_step, gamma),
            returns: vec![0.0; objectives],
        }
    }

    /// Records the step `action` took from [`EpisodeState::obs`]: returns the transitions now
    /// complete, and the episode's return when it ended (then call [`EpisodeState::begin`]).
    pub fn record(&mut self, action: Vec<f32>, step: Step) -> (Vec<Transition>, Option<Vec<f32>>) {
        for (acc, r) in self.returns.iter_mut().zip(&step.rewards) {
            *acc += r;
        }
        let prev = std::mem::replace(&mut self.obs, step.obs.clone());
        let done = step.terminated || step.truncated;
        let transitions = self.nstep.push(
            prev,
            action,
            step.rewards,
            &step.obs,
            step.terminated,
            step.truncated,
        );
        let ended = done.then(|| {
            let k = self.returns.len();
            std::mem::replace(&mut self.returns, vec![0.0; k])
        });
        (transitions, ended)
    }

    /// Starts a new episode at `obs`, dropping whatever was pending.
    pub fn begin(&mut self, obs: Vec<f32>) {
        self.obs = obs;
        self.nstep.clear();
        self.returns.iter_mut().for_each(|r| *r = 0.0);
    }
}

/// The counter an actor's episode seeds follow (each reset takes the next value): actor 0 is
/// the inline actor or the first thread; thread `a` starts a billion seeds further, so no two
/// actors of a run share an episode seed.
pub fn episode_seed_base(seed: u64, actor: usize) -> u64 {
    seed.wrapping_mul(1_000_003)
        .wrapping_add(1_000_000_000 * actor as u64)
}

/// Environments stepped together (one batched policy forward per step).
pub struct Actor {
    envs: Envs,
    episodes: Vec<EpisodeState>,
    prefs: Vec<DrawnPreference>,
    next_seed: u64,
    /// Undiscounted returns of episodes finished since the last [`Actor::take_finished`].
    finished: Vec<Vec<f32>>,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Episodes dropped when a `gym:` worker failed and was restarted.
    pub dropped_episodes: u64,
}

impl Actor {
    /// `count` copies of `task`, seeded from `seed`.
    pub fn new(
        task: &TaskSpec,
        count: usize,
        (seed, n_step, gamma): (u64, usize, f32),
        learner: &mut Learner,
    ) -> Result<Self, EnvError> {
        let envs = Envs::make(task, count)?;
        let k = learner.spec().objectives.len();
        let mut actor = Actor {
            episodes: Vec::with_capacity(count),
            prefs: Vec::new(),
            next_seed: episode_seed_base(seed, 0),
            finished: Vec::new(),
            env_steps: 0,
            dropped_episodes: 0,
            envs,
        };
        for o in actor.reset_all()? {
            actor.episodes.push(EpisodeState::new(o, n_step, gamma, k));
            actor.prefs.push(learner.draw_preference());
        }
        Ok(actor)
    }

    /// Resets environment `i` with the next seed: `None` if the worker failed and was
    /// replaced (every episode in progress dropped).
    fn reset(&mut self, i: usize) -> Result<Option<Vec<f32>>, EnvError> {
        self.next_seed += 1;
        Ok(match self.envs.reset(i, self.next_seed)? {
            Reset::Obs(obs) => Some(obs),
            Reset::Dropped(_) => None,
        })
    }

    /// Every environment's first observation, all of them reset again after a worker fault
    /// in a reset (the worker's limit of faults in a row ends it).
    fn reset_all(&mut self) -> Result<Vec<Vec<f32>>, EnvError> {
        'all: loop {
            let mut first = Vec::with_capacity(self.envs.len());
            for i in 0..self.envs.len() {
                match self.reset(i)? {
                    Some(o) => first.push(o),
                    None => continue 'all,
                }
            }
            return Ok(first);
        }
    }

    /// One step of every environment; completed transitions go into `replay`. When a `gym:`
    /// worker fails, its episodes are dropped and started again (nothing of the step is kept).
    pub fn step(&mut self, learner: &mut Learner, replay: &mut Replay) -> Result<(), EnvError> {
        let obs: Vec<&[f32]> = self.episodes.iter().map(|e| e.obs.as_slice()).collect();
        let actions = learner.act_sample(&obs, &self.prefs);
        let a = learner.spec().action_dim;
        let actions: Vec<Vec<f32>> = actions.chunks(a).map(<[f32]>::to_vec).collect();
        let steps = match self.envs.step(&actions)? {
            Stepped::Steps(steps) => steps,
            Stepped::Dropped(_) => {
                self.dropped_episodes += self.envs.len() as u64;
                return self.restart(self.next_seed, learner);
            }
        };
        let mut ended = Vec::new();
        for (i, (action, step)) in actions.into_iter().zip(steps).enumerate() {
            self.env_steps += 1;
            let (transitions, done) = self.episodes[i].record(action, step);
            for t in transitions {
                replay.insert(t);
            }
            if let Some(r) = done {
                self.finished.push(r);
                ended.push(i);
            }
        }
        for &i in &ended {
            let Some(o) = self.reset(i)? else {
                // The worker was replaced: the episodes in progress went with it.
                self.dropped_episodes += (self.envs.len() - ended.len()) as u64;
                return self.restart(self.next_seed, learner);
            };
            self.episodes[i].begin(o);
            self.prefs[i] = learner.draw_preference();
        }
        Ok(())
    }

    /// The seed the next episode's seed follows (saved in checkpoints).
    pub fn seed_counter(&self) -> u64 {
        self.next_seed
    }

    /// Abandons the episodes in progress and starts fresh ones from `seed_counter` (resuming
    /// from a checkpoint).
    pub fn restart(&mut self, seed_counter: u64, learner: &mut Learner) -> Result<(), EnvError> {
        self.next_seed = seed_counter;
        for (i, o) in self.reset_all()?.into_iter().enumerate() {
            self.episodes[i].begin(o);
            self.prefs[i] = learner.draw_preference();
        }
        Ok(())
    }

    /// Returns of the episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<Vec<f32>> {
        std::mem::take(&mut self.finished)
    }
}
