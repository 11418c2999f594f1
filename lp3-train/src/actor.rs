//! The actor: steps a set of environments with the online policy, one preference per episode
//! drawn from p(ε), and feeds n-step transitions into the replay buffer.

use crate::env::{Env, EnvError, TaskSpec};
use crate::learner::{DrawnPreference, Learner};
use crate::replay::{NStep, Replay};

/// Environments stepped together (one batched policy forward per step).
pub struct Actor {
    envs: Vec<Box<dyn Env>>,
    obs: Vec<Vec<f32>>,
    nstep: Vec<NStep>,
    prefs: Vec<DrawnPreference>,
    returns: Vec<Vec<f32>>,
    next_seed: u64,
    /// Undiscounted returns of episodes finished since the last [`Actor::take_finished`].
    finished: Vec<Vec<f32>>,
    /// Environment steps taken.
    pub env_steps: u64,
}

impl Actor {
    /// `count` copies of `task`, seeded from `seed`.
    pub fn new(task: &TaskSpec, count: usize, seed: u64, learner: &mut Learner) -> Result<Self, EnvError> {
        let mut envs = Vec::with_capacity(count);
        for _ in 0..count {
            envs.push(task.make()?);
        }
        let k = learner.spec.objectives.len();
        let mut actor = Actor {
            obs: Vec::new(),
            nstep: (0..count)
                .map(|_| NStep::new(learner.cfg.n_step, learner.cfg.gamma))
                .collect(),
            prefs: Vec::new(),
            returns: vec![vec![0.0; k]; count],
            next_seed: seed.wrapping_mul(1_000_003),
            finished: Vec::new(),
            env_steps: 0,
            envs,
        };
        for i in 0..count {
            let o = actor.reset(i)?;
            actor.obs.push(o);
            actor.prefs.push(learner.draw_preference());
        }
        Ok(actor)
    }

    fn reset(&mut self, i: usize) -> Result<Vec<f32>, EnvError> {
        self.next_seed += 1;
        self.envs[i].reset(self.next_seed)
    }

    /// One step of every environment; completed transitions go into `replay`.
    pub fn step(&mut self, learner: &mut Learner, replay: &mut Replay) -> Result<(), EnvError> {
        let obs: Vec<&[f32]> = self.obs.iter().map(|o| o.as_slice()).collect();
        let actions = learner.act_sample(&obs, &self.prefs);
        let a = learner.spec.action_dim;
        for i in 0..self.envs.len() {
            let action = actions[i * a..(i + 1) * a].to_vec();
            let step = self.envs[i].step(&action)?;
            self.env_steps += 1;
            for (acc, r) in self.returns[i].iter_mut().zip(&step.rewards) {
                *acc += r;
            }
            let done = step.terminated || step.truncated;
            let prev = std::mem::replace(&mut self.obs[i], step.obs.clone());
            for t in self.nstep[i].push(
                prev,
                action,
                step.rewards,
                &step.obs,
                step.terminated,
                step.truncated,
            ) {
                replay.insert(t);
            }
            if done {
                let k = self.returns[i].len();
                self.finished
                    .push(std::mem::replace(&mut self.returns[i], vec![0.0; k]));
                self.obs[i] = self.reset(i)?;
                self.prefs[i] = learner.draw_preference();
            }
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
        for i in 0..self.envs.len() {
            self.obs[i] = self.reset(i)?;
            self.nstep[i] = NStep::new(learner.cfg.n_step, learner.cfg.gamma);
            self.prefs[i] = learner.draw_preference();
            self.returns[i].iter_mut().for_each(|r| *r = 0.0);
        }
        Ok(())
    }

    /// Returns of the episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<Vec<f32>> {
        std::mem::take(&mut self.finished)
    }
}
