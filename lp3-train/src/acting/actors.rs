//! Parallel actors: K threads, each stepping its own environments with a snapshot of the
//! policy (an exported lp3 model evaluated by lp3-runtime, refreshed every
//! `actor_refresh` learner steps), feeding n-step transitions into one shared replay buffer;
//! the learner runs on the calling thread.
//!
//! A samples-per-insert rate limiter (Acme's `SampleToInsertRatio`) keeps the replay ratio at
//! `batch / env_steps_per_update` sampled transitions per inserted one, whatever the relative
//! speed of actors and learner: an actor waits when it is more than `tolerance` samples ahead,
//! the learner waits when it is more than `tolerance` behind. Results therefore do not depend on
//! the machine's speed, but thread scheduling decides which policy snapshot produced which
//! transition: threaded runs are not bit-reproducible. `actors = 0` keeps the single-threaded,
//! bit-reproducible loop of [`crate::acting::actor::Actor`].

use crate::acting::snapshot_actor::SnapshotActor;
use crate::distributed::remote_feed::{run_feed, FeedReport, FeedSettings};
use crate::env::{EnvError, TaskSpec};
use crate::replay::shared::{RateLimiter, Shared};
use crate::replay::{Replay, Transition};
use lp3_runtime::Policy;
use rand::Rng;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::Duration;

/// How many actors run, what they feed and how fast the learner may sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoolSettings {
    /// Threads.
    pub actors: usize,
    /// Environments each thread steps together.
    pub envs_per_actor: usize,
    /// Steps per transition (n-step returns).
    pub n_step: usize,
    /// Discount of the n-step returns.
    pub gamma: f32,
    /// Transitions in the replay before the learner may sample.
    pub replay_min: usize,
    /// Replay capacity.
    pub replay_max: usize,
    /// Sampled transitions per inserted one, kept by the rate limiter.
    pub samples_per_insert: f64,
    /// How many samples either side may run ahead of that ratio.
    pub tolerance: f64,
    /// Seed of the threads' episode seeds.
    pub seed: u64,
    /// Probability that an episode's ε is drawn uniformly over the support instead of from p(ε).
    pub explore: f32,
}

/// K actor threads (and, in a distributed run, the broker feed) and the replay they fill.
pub struct ActorPool {
    shared: Arc<Shared>,
    /// The broker feed's counts, refreshed after every read.
    broker: Arc<Mutex<Option<FeedReport>>>,
    threads: Vec<JoinHandle<()>>,
    feed: Option<JoinHandle<Option<FeedReport>>>,
}

/// Why the pool failed.
#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    /// An actor's environment failed.
    #[error("actor: {0}")]
    Actor(String),
    /// The first policy snapshot is not a valid model.
    #[error("policy snapshot: {0}")]
    Snapshot(String),
    /// Building an environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
}

impl ActorPool {
    /// Starts the threads of `settings`, acting with the model `snapshot` (an exported `.lp3`
    /// file) until the first [`ActorPool::publish`], and the broker feed when `remote` is
    /// given.
    pub fn start(
        task: &TaskSpec,
        settings: &PoolSettings,
        snapshot: Vec<u8>,
        remote: Option<FeedSettings>,
    ) -> Result<Self, PoolError> {
        let PoolSettings {
            actors,
            envs_per_actor,
            n_step,
            gamma,
            replay_min,
            replay_max,
            samples_per_insert,
            tolerance,
            seed,
            explore,
        } = *settings;
        Policy::from_bytes(&snapshot).map_err(|e| PoolError::Snapshot(e.to_string()))?;
        let shared = Arc::new(Shared {
            replay: Mutex::new(Replay::new(replay_max)),
            limiter: RateLimiter::new(samples_per_insert, replay_min as u64, tolerance),
            snapshot: RwLock::new((0, Arc::new(snapshot))),
            finished: Mutex::new(Vec::new()),
            env_steps: AtomicU64::new(0),
            dropped_episodes: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            finish: AtomicBool::new(false),
            error: Mutex::new(None),
        });
        let mut threads = Vec::with_capacity(actors);
        for a in 0..actors {
            let envs = crate::env::batch::Envs::make(task, envs_per_actor)?;
            let shared = shared.clone();
            let seed = crate::acting::actor::episode_seed_base(seed, a + 1);
            threads.push(std::thread::spawn(move || {
                if let Err(e) = run_actor(&shared, envs, n_step, gamma, seed, explore) {
                    shared.fail(e);
                }
            }));
        }
        let broker = Arc::new(Mutex::new(None));
        let feed = remote.map(|settings| {
            let (shared, latest) = (shared.clone(), broker.clone());
            std::thread::spawn(move || match run_feed(&shared, settings, &latest) {
                Ok(report) => Some(report),
                Err(e) => {
                    shared.fail(format!("broker: {e}"));
                    None
                }
            })
        });
        Ok(ActorPool {
            shared,
            broker,
            threads,
            feed,
        })
    }

    /// Publishes the policy snapshot exported at learner step `version` (the actors pick it
    /// up before their next step).
    pub fn publish(&self, version: u64, snapshot: Vec<u8>) {
        *self.shared.snapshot.write().expect("snapshot lock") = (version, Arc::new(snapshot));
    }

    /// Waits for permission and returns a batch of `n` transitions (copied out of the replay);
    /// an actor's failure is returned instead.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Result<Vec<Transition>, PoolError> {
        let (since, mut said) = (std::time::Instant::now(), false);
        loop {
            if !said && self.feed.is_some() && since.elapsed() > Duration::from_secs(10) {
                let (inserted, _) = self.shared.limiter.counts();
                eprintln!(
                    "learner: waited 10 s for transitions ({inserted} inserted so far); actor processes join with `lp3 actor`"
                );
                said = true;
            }
            if let Some(e) = self.shared.error.lock().expect("error lock").clone() {
                return Err(PoolError::Actor(e));
            }
            if self
                .shared
                .limiter
                .await_sample(n as u64, Duration::from_millis(100))
            {
                let replay = self.shared.replay.lock().expect("replay lock");
                return Ok(replay.sample(n, rng).into_iter().cloned().collect());
            }
        }
    }

    /// Observations of `n` transitions among the `window` newest (Module 2's states); not
    /// counted by the rate limiter, since they are not trained on.
    pub fn recent_states(&self, n: usize, window: usize, rng: &mut impl Rng) -> Vec<Vec<f32>> {
        let replay = self.shared.replay.lock().expect("replay lock");
        replay
            .sample_recent(n, window, rng)
            .into_iter()
            .map(|t| t.obs.clone())
            .collect()
    }

    /// Puts a checkpoint's replay buffer in place, keeping what the actors inserted meanwhile,
    /// and sets the limiter as if the ratio had been kept up to the buffer's size: the learner
    /// samples at once, without a refill.
    pub fn preload(&self, mut restored: Replay) {
        let mut replay = self.shared.replay.lock().expect("replay lock");
        let fresh = std::mem::replace(&mut *replay, Replay::new(0));
        for t in fresh.into_items() {
            restored.insert(t);
        }
        let total = restored.len() as u64;
        *replay = restored;
        drop(replay);
        self.shared.limiter.balance_at(total);
    }

    /// The replay buffer encoded for a checkpoint ([`Replay::encode`]).
    pub fn encode_replay(&self) -> Vec<u8> {
        self.shared.replay.lock().expect("replay lock").encode()
    }

    /// Returns of the episodes finished since the last call.
    pub fn take_finished(&self) -> Vec<Vec<f32>> {
        std::mem::take(&mut *self.shared.finished.lock().expect("finished lock"))
    }

    /// Environment steps taken by all actors.
    pub fn env_steps(&self) -> u64 {
        self.shared.env_steps.load(Ordering::Relaxed)
    }

    /// The broker feed's counts so far (distributed runs; zeros before its first read).
    pub fn broker_report(&self) -> Option<FeedReport> {
        let report = self.broker.lock().expect("broker lock").clone();
        self.feed.as_ref().map(|_| report.unwrap_or_default())
    }

    /// (inserts, samples) counted by the limiter.
    pub fn limiter_counts(&self) -> (u64, u64) {
        self.shared.limiter.counts()
    }

    /// Ends the run: stops the actors and waits for them; the broker feed (if any) tells the
    /// remote actors the run is finished. Returns the broker's counts, the limiter's
    /// (inserts, samples) and the environment steps, all taken once nothing inserts any more.
    pub fn stop(mut self) -> (Option<FeedReport>, (u64, u64), u64) {
        self.shared.finish.store(true, Ordering::Relaxed);
        let report = self.halt();
        (report, self.limiter_counts(), self.env_steps())
    }

    /// Episodes the actor threads dropped when a `gym:` worker failed.
    pub fn dropped_episodes(&self) -> u64 {
        self.shared.dropped_episodes.load(Ordering::Relaxed)
    }

    fn halt(&mut self) -> Option<FeedReport> {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.limiter.changed.notify_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self.feed.take().and_then(|f| f.join().ok().flatten())
    }
}

impl Drop for ActorPool {
    fn drop(&mut self) {
        self.halt();
    }
}

fn run_actor(
    shared: &Shared,
    envs: crate::env::batch::Envs,
    n_step: usize,
    gamma: f32,
    seed: u64,
    explore: f32,
) -> Result<(), String> {
    let mut actor = SnapshotActor::new(envs, n_step, gamma, seed, explore).map_err(|e| e.to_string())?;
    let n = actor.len() as u64;
    let (mut batch, mut finished) = (Vec::new(), Vec::new());
    while !shared.stop.load(Ordering::Relaxed) {
        let (version, bytes) = shared.snapshot.read().expect("snapshot lock").clone();
        let policy = Policy::from_bytes(&bytes).map_err(|e| e.to_string())?;
        actor.adopt(&policy);
        while !shared.stop.load(Ordering::Relaxed)
            && shared.snapshot.read().expect("snapshot lock").0 == version
        {
            if !shared.limiter.await_insert(n, Duration::from_millis(100)) {
                continue;
            }
            let dropped_before = actor.dropped_episodes;
            let stepped = actor
                .step(&policy, &mut batch, &mut finished)
                .map_err(|e| e.to_string())?;
            if !finished.is_empty() {
                shared
                    .finished
                    .lock()
                    .expect("finished lock")
                    .append(&mut finished);
            }
            shared.env_steps.fetch_add(stepped, Ordering::Relaxed);
            // Episodes a worker fault dropped, in a step or in a reset.
            shared
                .dropped_episodes
                .fetch_add(actor.dropped_episodes - dropped_before, Ordering::Relaxed);
            let count = batch.len() as u64;
            {
                let mut replay = shared.replay.lock().expect("replay lock");
                for t in batch.drain(..) {
                    replay.insert(t);
                }
            }
            shared.limiter.inserted(count);
        }
    }
    Ok(())
}
