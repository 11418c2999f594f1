//! The environments one actor steps together: copies of a compiled task stepped one after the
//! other, or the environments of a `gym:` task's worker process stepped in one message.

use crate::gym::{BatchReset, BatchStep, GymBatch};
use crate::{Env, EnvError, EnvSpec, Selected, Step, TaskSpec};

/// What stepping every environment gave.
#[derive(Debug)]
pub enum Stepped {
    /// One step per environment, in order.
    Steps(Vec<Step>),
    /// The worker failed and was replaced: every episode in progress is dropped (nothing of the
    /// failed step is returned); reset each environment before stepping again. The string says
    /// what failed.
    Dropped(String),
}

/// What resetting one environment gave.
#[derive(Debug)]
pub enum Reset {
    /// Its first observation.
    Obs(Vec<f32>),
    /// The worker failed in the reset and was replaced: every episode in progress is dropped;
    /// reset each environment before stepping again. The string says what failed.
    Dropped(String),
}

enum Inner {
    Local(Vec<Box<dyn Env>>),
    Gym(Box<GymEnvs>),
}

/// A `gym:` task's worker and the objectives kept.
struct GymEnvs {
    batch: GymBatch,
    /// Objectives kept (the task spec's `objectives=`), as indices into the worker's.
    keep: Option<Vec<usize>>,
    spec: EnvSpec,
}

/// `count` environments of one task.
pub struct Envs {
    inner: Inner,
}

impl Envs {
    /// `count` (at least one) environments of `task`; a `gym:` task's run in one worker.
    pub fn make(task: &TaskSpec, count: usize) -> Result<Self, EnvError> {
        let count = count.max(1);
        let Some(id) = task.gym_id() else {
            return Ok(Envs::local(
                (0..count).map(|_| task.make()).collect::<Result<_, _>>()?,
            ));
        };
        let batch =
            GymBatch::new(id, &task.gym, count, task.objectives.as_deref()).map_err(|e| task.gym_error(e))?;
        let full = batch.spec().clone();
        let (keep, spec) = match &task.objectives {
            None => (None, full),
            Some(names) => {
                let keep = full.objective_indices(names)?;
                let spec = Selected::spec_of(&full, &keep);
                (Some(keep), spec)
            }
        };
        Ok(Envs {
            inner: Inner::Gym(Box::new(GymEnvs { batch, keep, spec })),
        })
    }

    /// Environments already built (at least one), stepped one after the other.
    pub fn local(envs: Vec<Box<dyn Env>>) -> Self {
        assert!(!envs.is_empty(), "an actor steps at least one environment");
        Envs {
            inner: Inner::Local(envs),
        }
    }

    /// The task's spec.
    pub fn spec(&self) -> &EnvSpec {
        match &self.inner {
            Inner::Local(envs) => envs[0].spec(),
            Inner::Gym(g) => &g.spec,
        }
    }

    /// How many environments.
    pub fn len(&self) -> usize {
        match &self.inner {
            Inner::Local(envs) => envs.len(),
            Inner::Gym(g) => g.batch.len(),
        }
    }

    /// Always false: there is at least one environment.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Resets environment `i` with `seed`.
    pub fn reset(&mut self, i: usize, seed: u64) -> Result<Reset, EnvError> {
        match &mut self.inner {
            Inner::Local(envs) => envs[i].reset(seed).map(Reset::Obs),
            Inner::Gym(g) => Ok(match g.batch.reset(i, seed)? {
                BatchReset::Reset(obs) => Reset::Obs(obs),
                BatchReset::Restarted(fault) => Reset::Dropped(fault.to_string()),
            }),
        }
    }

    /// Steps environment `i` with `actions[i]`, for every `i`.
    pub fn step(&mut self, actions: &[Vec<f32>]) -> Result<Stepped, EnvError> {
        match &mut self.inner {
            Inner::Local(envs) => Ok(Stepped::Steps(
                envs.iter_mut()
                    .zip(actions)
                    .map(|(env, a)| env.step(a))
                    .collect::<Result<_, _>>()?,
            )),
            Inner::Gym(g) => match g.batch.step(actions)? {
                BatchStep::Stepped(mut steps) => {
                    if let Some(keep) = &g.keep {
                        for s in &mut steps {
                            s.rewards = keep.iter().map(|k| s.rewards[*k]).collect();
                        }
                    }
                    Ok(Stepped::Steps(steps))
                }
                BatchStep::Restarted(fault) => Ok(Stepped::Dropped(fault.to_string())),
            },
        }
    }

    /// The process id of a `gym:` task's worker.
    pub fn worker_pid(&self) -> Option<u32> {
        match &self.inner {
            Inner::Local(_) => None,
            Inner::Gym(g) => Some(g.batch.worker_pid()),
        }
    }

    /// A `gym:` task's worker's time inside `env.step` ([`crate::gym::GymBatch::env_time`]).
    pub fn worker_env_time(&mut self) -> Option<Result<crate::gym::EnvTime, EnvError>> {
        match &mut self.inner {
            Inner::Local(_) => None,
            Inner::Gym(g) => Some(g.batch.env_time()),
        }
    }
}
