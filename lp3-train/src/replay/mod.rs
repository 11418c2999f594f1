//! n-step transitions and a uniform replay buffer.

pub mod shared;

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

const REPLAY_MAGIC: &[u8; 8] = b"LP3RPLY1";

/// A checkpoint's replay part that cannot be restored.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("replay buffer in the checkpoint: {0}")]
pub struct ReplayDecodeError(pub &'static str);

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

    /// The transitions, oldest first.
    pub fn into_items(mut self) -> Vec<Transition> {
        if self.items.len() == self.capacity {
            self.items.rotate_left(self.next);
        }
        self.items
    }

    /// Number held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The buffer as bytes, for a checkpoint: `LP3RPLY1`, capacity, length and ring position
    /// (u64 LE), the widths of obs, action and rewards (u32 LE), then each transition in slot
    /// order as f32 LE: obs, action, rewards, discount, next obs.
    pub fn encode(&self) -> Vec<u8> {
        let (o, a, k) = self
            .items
            .first()
            .map_or((0, 0, 0), |t| (t.obs.len(), t.action.len(), t.rewards.len()));
        let per = 2 * o + a + k + 1;
        let mut out = Vec::with_capacity(48 + self.items.len() * per * 4);
        out.extend_from_slice(REPLAY_MAGIC);
        for v in [self.capacity, self.items.len(), self.next] {
            out.extend_from_slice(&(v as u64).to_le_bytes());
        }
        for v in [o, a, k] {
            out.extend_from_slice(&(v as u32).to_le_bytes());
        }
        for t in &self.items {
            for x in t
                .obs
                .iter()
                .chain(&t.action)
                .chain(&t.rewards)
                .chain([&t.discount])
                .chain(&t.next_obs)
            {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out
    }

    /// The buffer [`Replay::encode`] wrote, refused with the reason when the bytes are not one
    /// or do not fit `capacity` (the run's `replay_max`).
    pub fn decode(bytes: &[u8], capacity: usize) -> Result<Replay, ReplayDecodeError> {
        let bad = |why: &'static str| ReplayDecodeError(why);
        if bytes.len() < 44 || &bytes[..8] != REPLAY_MAGIC {
            return Err(bad("not an encoded replay buffer"));
        }
        let word =
            |i: usize| u64::from_le_bytes(bytes[8 + 8 * i..16 + 8 * i].try_into().expect("8 bytes")) as usize;
        let (saved_capacity, len, next) = (word(0), word(1), word(2));
        let width = |i: usize| {
            u32::from_le_bytes(bytes[32 + 4 * i..36 + 4 * i].try_into().expect("4 bytes")) as usize
        };
        let (o, a, k) = (width(0), width(1), width(2));
        if saved_capacity != capacity {
            return Err(bad("its capacity differs from the run's replay_max"));
        }
        if len > capacity
            || (len > 0 && next >= capacity)
            || (len < capacity && next != len % capacity.max(1))
        {
            return Err(bad("inconsistent length and ring position"));
        }
        let per = 2 * o + a + k + 1;
        if len.checked_mul(per * 4).and_then(|n| n.checked_add(44)) != Some(bytes.len()) {
            return Err(bad("its length does not match the transitions it declares"));
        }
        let mut floats = bytes[44..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")));
        let mut take = |n: usize| -> Vec<f32> { floats.by_ref().take(n).collect() };
        let mut items = Vec::with_capacity(len);
        for _ in 0..len {
            let obs = take(o);
            let action = take(a);
            let rewards = take(k);
            let discount = take(1)[0];
            let next_obs = take(o);
            items.push(Transition {
                obs,
                action,
                rewards,
                discount,
                next_obs,
            });
        }
        Ok(Replay {
            items,
            capacity,
            next,
        })
    }

    /// `n` transitions drawn uniformly with replacement from the `window` most recently
    /// inserted (all of them when `window` is 0 or exceeds the length).
    pub fn sample_recent<'a>(&'a self, n: usize, window: usize, rng: &mut impl Rng) -> Vec<&'a Transition> {
        let len = self.items.len();
        if window == 0 || window >= len {
            return self.sample(n, rng);
        }
        (0..n)
            .map(|_| {
                let back = rng.random_range(0..window);
                // The newest item sits just before `next` (the ring wraps once full).
                &self.items[(self.next + len - 1 - back) % len]
            })
            .collect()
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
    fn the_buffer_round_trips_through_bytes_and_bad_bytes_are_refused() {
        let mut replay = Replay::new(3);
        assert_eq!(Replay::decode(&replay.encode(), 3).unwrap().len(), 0);
        for i in 0..5 {
            let x = i as f32;
            replay.insert(Transition {
                obs: vec![x, -x],
                action: vec![0.5 * x],
                rewards: vec![1.0, x, -x],
                discount: 0.25,
                next_obs: vec![x + 1.0, f32::MIN_POSITIVE],
            });
        }
        let bytes = replay.encode();
        let back = Replay::decode(&bytes, 3).unwrap();
        assert_eq!(back.items, replay.items);
        assert_eq!((back.next, back.capacity), (replay.next, 3));
        assert_eq!(back.encode(), bytes);
        assert_eq!(
            Replay::decode(&bytes, 4).unwrap_err().0,
            "its capacity differs from the run's replay_max"
        );
        assert_eq!(
            Replay::decode(&bytes[..bytes.len() - 1], 3).unwrap_err().0,
            "its length does not match the transitions it declares"
        );
        assert_eq!(
            Replay::decode(b"LP3CKPT1", 3).unwrap_err().0,
            "not an encoded replay buffer"
        );
    }

    #[test]
    fn recent_samples_come_from_the_newest_transitions() {
        let mut replay = Replay::new(10);
        let t = |x: f32| Transition {
            obs: vec![x],
            action: vec![],
            rewards: vec![],
            discount: 1.0,
            next_obs: vec![],
        };
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for i in 0..6 {
            replay.insert(t(i as f32));
        }
        let seen = |r: &Replay, rng: &mut rand::rngs::StdRng, w| {
            let mut v: Vec<i32> = r
                .sample_recent(400, w, rng)
                .iter()
                .map(|t| t.obs[0] as i32)
                .collect();
            v.sort();
            v.dedup();
            v
        };
        assert_eq!(seen(&replay, &mut rng, 3), vec![3, 4, 5]);
        // Wrapped ring: 0..=13 inserted into 10 slots; the newest three are 11, 12, 13.
        for i in 6..14 {
            replay.insert(t(i as f32));
        }
        assert_eq!(seen(&replay, &mut rng, 3), vec![11, 12, 13]);
        assert_eq!(seen(&replay, &mut rng, 0), (4..14).collect::<Vec<_>>());
    }

    use rand::SeedableRng;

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
