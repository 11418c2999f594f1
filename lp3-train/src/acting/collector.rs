//! Where a run's transitions come from: the learner thread stepping the environments itself
//! (`actors = 0`, bit-reproducible for a seed), or actor threads behind a samples-per-insert
//! rate limiter ([`crate::acting::actors`]).

use crate::acting::actor::Actor;
use crate::acting::actors::{ActorPool, PoolError, PoolSettings};
use crate::config::TrainConfig;
use crate::distributed::remote_feed::{FeedReport, FeedSettings};
use crate::env::{EnvError, TaskSpec};
use crate::export::{export, ExportError};
use crate::learner::Learner;
use crate::replay::{Replay, Transition};
use rand_chacha::ChaCha12Rng;

/// Why transitions could not be collected.
#[derive(Debug, thiserror::Error)]
pub enum CollectorError {
    /// An environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The actor threads failed.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// The policy snapshot for the actor threads could not be exported.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// The broker of a distributed run refused or could not be reached.
    #[error(transparent)]
    Broker(#[from] lp3_broker::BrokerError),
}

/// What stopping the collector reports.
#[derive(Debug, Default)]
pub struct Stopped {
    /// The rate limiter's (inserts, samples), when there was one.
    pub limiter: Option<(u64, u64)>,
    /// The broker feed's counts, in a distributed run.
    pub broker: Option<FeedReport>,
    /// Environment steps over the whole run.
    pub env_steps: u64,
    /// Episodes dropped when a `gym:` worker failed and was restarted (this session's).
    pub dropped_episodes: u64,
}

/// What collecting takes of a run's config: who steps the environments, how many steps per
/// learner step, and the replay they fill.
#[derive(Debug, Clone, PartialEq)]
pub struct DataConfig {
    /// Actor threads (0: the learner thread steps the environments) (`actors`).
    pub actors: usize,
    /// Environment steps per learner step (`env_steps_per_update`).
    pub env_steps_per_update: usize,
    /// The run's seed, from which episode seeds derive (`seed`).
    pub seed: u64,
    /// Transitions per learner step (`batch`).
    pub batch: usize,
    /// Transitions in the replay before the learner starts (`replay_min`).
    pub replay_min: usize,
    /// The replay's capacity (`replay_max`).
    pub replay_max: usize,
    /// Steps per n-step transition (`n_step`).
    pub n_step: usize,
    /// The discount (`gamma`).
    pub gamma: f32,
    /// The chance of acting at a uniform draw over p(ε)'s support (`preference_explore`).
    pub explore: f32,
}

impl DataConfig {
    /// Collecting's part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        DataConfig {
            actors: cfg.actors,
            env_steps_per_update: cfg.env_steps_per_update,
            seed: cfg.seed,
            batch: cfg.batch,
            replay_min: cfg.replay_min,
            replay_max: cfg.replay_max,
            n_step: cfg.n_step,
            gamma: cfg.gamma,
            explore: cfg.preference_explore,
        }
    }
}

/// Where a resumed run's actors continue from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumePoint {
    /// The next episode seed's counter.
    pub actor_seed: u64,
    /// Environment steps taken before the checkpoint.
    pub env_steps: u64,
}

/// The inline actor and its replay, or the actor threads.
pub enum Collector {
    /// `actors = 0`: one step of every environment before each learner step.
    Inline {
        /// The environments and their episodes.
        actor: Actor,
        /// The replay buffer.
        replay: Replay,
    },
    /// `actors ≥ 1`, or a broker: threads and remote actors acting with policy snapshots.
    Pool {
        /// The threads and their shared replay.
        pool: ActorPool,
        /// Environment steps taken before a resume.
        env_steps_before: u64,
        /// The seed the threads' episode seeds derive from.
        seed: u64,
    },
}

impl Collector {
    /// Starts collecting for `learner` on `task`: from scratch, or from a checkpoint's
    /// `resume` point and (when it saved one) `replay`; with a broker's `feed` (the run
    /// published there), actor processes feed the replay too. The inline actor fills the
    /// replay to `max(replay_min, batch)` before returning.
    pub fn start(
        cfg: &DataConfig,
        task: &TaskSpec,
        learner: &mut Learner,
        resume: Option<ResumePoint>,
        replay: Option<Replay>,
        feed: Option<FeedSettings>,
    ) -> Result<Self, CollectorError> {
        if cfg.actors == 0 && feed.is_none() {
            let run = (cfg.seed, cfg.n_step, cfg.gamma);
            let mut actor = Actor::new(task, cfg.env_steps_per_update, run, learner)?;
            let mut replay = replay.unwrap_or_else(|| Replay::new(cfg.replay_max));
            if let Some(at) = resume {
                actor.restart(at.actor_seed, learner)?;
                actor.env_steps = at.env_steps;
            }
            while replay.len() < cfg.replay_min.max(cfg.batch) {
                actor.step(learner, &mut replay)?;
            }
            actor.take_finished();
            return Ok(Collector::Inline { actor, replay });
        }
        let (seed, env_steps_before) = resume.map_or((cfg.seed, 0), |at| (at.actor_seed, at.env_steps));
        let envs_per_actor = cfg.env_steps_per_update.div_ceil(cfg.actors.max(1));
        // Threads step envs_per_actor × actors environments per learner step; without threads
        // the remote actors are held to env_steps_per_update.
        let steps_per_update = match cfg.actors {
            0 => cfg.env_steps_per_update,
            k => envs_per_actor * k,
        };
        let settings = PoolSettings {
            actors: cfg.actors,
            envs_per_actor,
            n_step: cfg.n_step,
            gamma: cfg.gamma,
            replay_min: cfg.replay_min.max(cfg.batch),
            replay_max: cfg.replay_max,
            samples_per_insert: cfg.batch as f64 / steps_per_update as f64,
            tolerance: 2.0 * cfg.batch as f64,
            seed,
            explore: cfg.explore,
        };
        let snapshot = export(learner, &task.to_string(), env_steps_before, 1)?;
        let pool = ActorPool::start(task, &settings, snapshot, feed)?;
        if let Some(replay) = replay {
            pool.preload(replay);
        }
        Ok(Collector::Pool {
            pool,
            env_steps_before,
            seed,
        })
    }

    /// Environment steps so far, over the whole run.
    pub fn env_steps(&self) -> u64 {
        match self {
            Collector::Inline { actor, .. } => actor.env_steps,
            Collector::Pool {
                pool,
                env_steps_before,
                ..
            } => env_steps_before + pool.env_steps(),
        }
    }

    /// The counter the next episode seeds follow (saved in checkpoints).
    pub fn seed_counter(&self) -> u64 {
        match self {
            Collector::Inline { actor, .. } => actor.seed_counter(),
            // Threads number their own episodes; a resume starts them from a fresh base.
            Collector::Pool { seed, pool, .. } => seed.wrapping_add(pool.env_steps()),
        }
    }

    /// Observations of `n` transitions among the `window` newest (Module 2's states).
    pub fn recent_states(&self, n: usize, window: usize, rng: &mut ChaCha12Rng) -> Vec<Vec<f32>> {
        match self {
            Collector::Inline { replay, .. } => replay
                .sample_recent(n, window, rng)
                .into_iter()
                .map(|t| t.obs.clone())
                .collect(),
            Collector::Pool { pool, .. } => pool.recent_states(n, window, rng),
        }
    }

    /// The replay buffer encoded for a checkpoint.
    pub fn encode_replay(&self) -> Vec<u8> {
        match self {
            Collector::Inline { replay, .. } => replay.encode(),
            Collector::Pool { pool, .. } => pool.encode_replay(),
        }
    }

    /// Undiscounted returns of the episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<Vec<f32>> {
        match self {
            Collector::Inline { actor, .. } => actor.take_finished(),
            Collector::Pool { pool, .. } => pool.take_finished(),
        }
    }

    /// The data for one learner step: inline, one step of every environment; with threads,
    /// nothing (they run on their own).
    pub fn collect(&mut self, learner: &mut Learner) -> Result<(), CollectorError> {
        if let Collector::Inline { actor, replay } = self {
            actor.step(learner, replay)?;
        }
        Ok(())
    }

    /// A batch of `n` transitions (with threads, after the rate limiter allows it).
    pub fn sample(&mut self, n: usize, rng: &mut ChaCha12Rng) -> Result<Vec<Transition>, CollectorError> {
        match self {
            Collector::Inline { replay, .. } => Ok(replay.sample(n, rng).into_iter().cloned().collect()),
            Collector::Pool { pool, .. } => Ok(pool.sample(n, rng)?),
        }
    }

    /// Sends the learner's current policy to the actor threads every `every` learner steps
    /// (nothing to do inline: the actor uses the learner's own networks).
    pub fn refresh(
        &self,
        learner: &Learner,
        task: &TaskSpec,
        step: usize,
        every: usize,
    ) -> Result<(), CollectorError> {
        if let Collector::Pool { pool, .. } = self {
            if step.is_multiple_of(every) {
                let snapshot = export(learner, &task.to_string(), self.env_steps(), 1)?;
                pool.publish(step as u64, snapshot);
            }
        }
        Ok(())
    }

    /// The broker feed's counts so far, in a distributed run.
    pub fn broker_report(&self) -> Option<FeedReport> {
        match self {
            Collector::Pool { pool, .. } => pool.broker_report(),
            Collector::Inline { .. } => None,
        }
    }

    /// Ends the run: stops the threads (and tells remote actors it is finished); returns the
    /// limiter's (inserts, samples) and the broker's counts when there were any.
    pub fn stop(self) -> Stopped {
        match self {
            Collector::Pool {
                pool,
                env_steps_before,
                ..
            } => {
                let dropped_episodes = pool.dropped_episodes();
                let (broker, limiter, env_steps) = pool.stop();
                Stopped {
                    limiter: Some(limiter),
                    broker,
                    env_steps: env_steps_before + env_steps,
                    dropped_episodes,
                }
            }
            Collector::Inline { actor, .. } => Stopped {
                env_steps: actor.env_steps,
                dropped_episodes: actor.dropped_episodes,
                ..Stopped::default()
            },
        }
    }
}
