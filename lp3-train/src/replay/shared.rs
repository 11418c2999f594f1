//! What the actor threads, the broker feed and the learner share: the replay buffer behind
//! Acme's samples-per-insert rate limiter, the newest policy snapshot, finished episodes and
//! the stop flags. [`crate::acting::actors`] starts the threads and [`crate::distributed::remote_feed`] the feed on
//! it; both stand above this module.

use crate::replay::Replay;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, RwLock};
use std::time::Duration;

/// Acme's samples-per-insert limiter, counted in transitions.
#[derive(Debug)]
pub struct RateLimiter {
    samples_per_insert: f64,
    min_size: u64,
    tolerance: f64,
    counts: Mutex<(u64, u64)>,
    pub(crate) changed: Condvar,
}

impl RateLimiter {
    /// Sampling starts once `min_size` transitions are in; afterwards samples track
    /// `samples_per_insert` × inserts within `tolerance` samples.
    pub fn new(samples_per_insert: f64, min_size: u64, tolerance: f64) -> Self {
        RateLimiter {
            samples_per_insert,
            min_size,
            tolerance,
            counts: Mutex::new((0, 0)),
            changed: Condvar::new(),
        }
    }

    /// Samples the inserts so far entitle the learner to, minus those taken.
    fn credit(&self, inserts: u64, samples: u64) -> f64 {
        inserts.saturating_sub(self.min_size) as f64 * self.samples_per_insert - samples as f64
    }

    /// Waits (up to `timeout`) until an actor may insert `n` transitions.
    pub fn await_insert(&self, n: u64, timeout: Duration) -> bool {
        let guard = self.counts.lock().expect("limiter lock");
        let (guard, _) = self
            .changed
            .wait_timeout_while(guard, timeout, |(i, s)| {
                !(*i < self.min_size || self.credit(*i + n, *s) <= self.tolerance)
            })
            .expect("limiter lock");
        let (i, s) = *guard;
        i < self.min_size || self.credit(i + n, s) <= self.tolerance
    }

    /// Records `n` inserts.
    pub fn inserted(&self, n: u64) {
        self.counts.lock().expect("limiter lock").0 += n;
        self.changed.notify_all();
    }

    /// Waits (up to `timeout`) until the learner may sample `n` transitions; records them if so.
    pub fn await_sample(&self, n: u64, timeout: Duration) -> bool {
        let guard = self.counts.lock().expect("limiter lock");
        let ok = |i: u64, s: u64| i >= self.min_size && self.credit(i, s + n) >= -self.tolerance;
        let (mut guard, _) = self
            .changed
            .wait_timeout_while(guard, timeout, |(i, s)| !ok(*i, *s))
            .expect("limiter lock");
        let granted = ok(guard.0, guard.1);
        if granted {
            guard.1 += n;
        }
        drop(guard);
        self.changed.notify_all();
        granted
    }

    /// Sets the counts to `inserts` with the learner exactly at its allowance, as if a run had
    /// kept the ratio up to a buffer of that size (a checkpoint's restored replay).
    pub(crate) fn balance_at(&self, inserts: u64) {
        let samples = (inserts.saturating_sub(self.min_size) as f64 * self.samples_per_insert) as u64;
        *self.counts.lock().expect("limiter lock") = (inserts, samples);
        self.changed.notify_all();
    }

    /// Transitions that may still be inserted before the inserters are `extra` transitions
    /// beyond the tolerance ahead of the learner.
    pub fn insert_room(&self, extra: u64) -> u64 {
        let (i, s) = self.counts();
        let allowed = self.min_size as f64 + (s as f64 + self.tolerance) / self.samples_per_insert;
        (allowed.floor() as u64 + extra).saturating_sub(i)
    }

    /// (inserts, samples) so far.
    pub fn counts(&self) -> (u64, u64) {
        *self.counts.lock().expect("limiter lock")
    }
}

/// What the actors, the broker feed and the learner share.
pub(crate) struct Shared {
    pub(crate) replay: Mutex<Replay>,
    pub(crate) limiter: RateLimiter,
    /// The newest snapshot and its version (the learner step it was exported at).
    pub(crate) snapshot: RwLock<(u64, Arc<Vec<u8>>)>,
    pub(crate) finished: Mutex<Vec<Vec<f32>>>,
    pub(crate) env_steps: AtomicU64,
    /// Episodes dropped when a `gym:` worker failed and was restarted.
    pub(crate) dropped_episodes: AtomicU64,
    pub(crate) stop: AtomicBool,
    /// Raised by [`ActorPool::stop`]: the run ended normally (the feed tells the actors).
    pub(crate) finish: AtomicBool,
    pub(crate) error: Mutex<Option<String>>,
}

impl Shared {
    /// Records an actor's (or the feed's) failure and stops the pool.
    pub(crate) fn fail(&self, e: String) {
        *self.error.lock().expect("error lock") = Some(e);
        self.stop.store(true, Ordering::Relaxed);
        self.limiter.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limiter_holds_the_ratio_within_its_tolerance() {
        // 4 samples per insert, sampling from 10 inserts, 8 samples of slack.
        let l = RateLimiter::new(4.0, 10, 8.0);
        let t = Duration::from_millis(1);
        assert!(!l.await_sample(4, t), "nothing to sample before min_size");
        l.inserted(10);
        assert!(
            l.await_insert(2, Duration::ZERO),
            "within the slack: 2 inserts earn 8 samples"
        );
        assert!(
            !l.await_insert(3, Duration::ZERO),
            "3 inserts ahead would be 12 samples of credit"
        );
        l.inserted(2);
        assert!(l.await_sample(8, t));
        assert!(l.await_sample(8, t), "8 samples of debt are within the slack");
        assert!(!l.await_sample(4, t), "12 behind is not");
        assert_eq!(l.counts(), (12, 16));
    }

    #[test]
    fn the_room_published_to_remote_actors_follows_the_samples_taken() {
        let l = RateLimiter::new(4.0, 10, 8.0);
        assert_eq!(l.insert_room(0), 12, "min_size plus the tolerance's 2 inserts");
        assert_eq!(l.insert_room(5), 17);
        l.inserted(12);
        assert_eq!(l.insert_room(0), 0);
        assert!(l.await_sample(8, Duration::from_millis(1)));
        assert_eq!(l.insert_room(0), 2, "8 samples earn 2 inserts");
        l.inserted(20);
        assert_eq!(l.insert_room(5), 0, "never negative");
    }
}
