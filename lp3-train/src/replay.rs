//! n-step transitions and a uniform replay buffer.

use rand::Rng;

/// One n-step transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Observation at the start.
    pub obs: Vec<f32>,
    /// Action applied (already clipped to the bounds).
    pub action: Vec<f32>,
    /// Per objective: `Σ_{t<m} γ^t r_t` over the m ≤ n steps.
    pub rewards: Vec<f32>,
    /// `γ^m`, or 0 when the episode terminated within the m steps.
    pub discount: f32,
    /// Observation after the m steps (bootstrap state).
    pub next_obs: Vec<f32>,
}

/// Builds n-step transitions from a stream of steps.
#[derive(Debug, Clone)]
pub struct NStep {
    n: usize,
    gamma: f32,
    pending: std::collections::VecDeque<(Vec<f32>, Vec<f32>, Vec<f32>)>,
}

impl NStep {
    /// An accumulator for n-step returns with discount γ.
    pub fn new(n: usize, gamma: f32) -> Self {
        NStep {
            n,
            gamma,
            pending: Default::default(),
        }
    }

    /// Drops the pending steps (a new episode starts).
    pub fn clear(&mut self) {
        self.pending.clear();
    }

    /// Adds step (obs, action, rewards → next_obs); returns the transitions now complete: one
    /// once n steps are pending, all of them when the episode ends.
    pub fn push(
        &mut self,
        obs: Vec<f32>,
        action: Vec<f32>,
        rewards: Vec<f32>,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Vec<Transition> {
        self.pending.push_back((obs, action, rewards));
        let mut out = Vec::new();
        if terminated || truncated {
            while !self.pending.is_empty() {
                out.push(self.emit(next_obs, terminated));
            }
        } else if self.pending.len() == self.n {
            out.push(self.emit(next_obs, false));
        }
        out
    }

    fn emit(&mut self, next_obs: &[f32], terminated: bool) -> Transition {
        let k = self.pending[0].2.len();
        let mut rewards = vec![0.0; k];
        let mut discount = 1.0;
        for (_, _, r) in &self.pending {
            for (acc, r) in rewards.iter_mut().zip(r) {
                *acc += discount * r;
            }
            discount *= self.gamma;
        }
        let (obs, action, _) = self.pending.pop_front().expect("emit needs a pending step");
        Transition {
            obs,
            action,
            rewards,
            discount: if terminated { 0.0 } else { discount },
            next_obs: next_obs.to_vec(),
        }
    }
}

/// A ring buffer of transitions, sampled uniformly.
#[derive(Debug, Clone)]
pub struct Replay {
    items: Vec<Transition>,
    capacity: usize,
    next: usize,
}

impl Replay {
    /// An empty buffer of `capacity` transitions.
    pub fn new(capacity: usize) -> Self {
        Replay {
            items: Vec::with_capacity(capacity.min(1 << 16)),
            capacity,
            next: 0,
        }
    }

    /// Inserts, overwriting the oldest when full.
    pub fn insert(&mut self, t: Transition) {
        if self.items.len() < self.capacity {
            self.items.push(t);
        } else {
            self.items[self.next] = t;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Number held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample<'a>(&'a self, n: usize, rng: &mut impl Rng) -> Vec<&'a Transition> {
        (0..n)
            .map(|_| &self.items[rng.random_range(0..self.items.len())])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn n_step_returns_discount_and_stop_at_termination() {
        let mut acc = NStep::new(3, 0.5);
        let step = |acc: &mut NStep, i: f32, end: (bool, bool)| {
            acc.push(vec![i], vec![0.0], vec![1.0, i], &[i + 1.0], end.0, end.1)
        };
        assert!(step(&mut acc, 0.0, (false, false)).is_empty());
        assert!(step(&mut acc, 1.0, (false, false)).is_empty());
        let t = step(&mut acc, 2.0, (false, false));
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].rewards, vec![1.75, 0.0 + 0.5 + 0.5]);
        assert_eq!(t[0].discount, 0.125);
        assert_eq!(t[0].next_obs, vec![3.0]);
        // Termination flushes the two pending steps without bootstrapping.
        let t = step(&mut acc, 3.0, (true, false));
        assert_eq!(t.len(), 3);
        assert!(t.iter().all(|x| x.discount == 0.0));
        assert_eq!(t[2].rewards, vec![1.0, 3.0]);
        // Truncation bootstraps.
        let t = step(&mut acc, 9.0, (false, true));
        assert_eq!(t[0].discount, 0.5);
    }
}
