//! A Control Suite task on MuJoCo: the domain trait each task module implements, and
//! [`ControlEnv`], dm_control's `control.Environment` with vector rewards.

use super::physics::Physics;
use super::{cartpole, humanoid, point_mass, quadruped, walker, SuiteError, TaskOptions, TASKS};
use crate::{Env, EnvError, EnvSpec, Step};
use rand::rngs::StdRng;
use rand::SeedableRng;

/// What a domain ports from dm_control: episode start, observation, objectives.
/// The per-step range of an objective's reward, declared by the domain beside the objective's
/// name: the critic's atoms span it, so a new objective cannot start with a guessed range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RewardRange {
    /// A dm_control tolerance-shaped reward in [0, 1].
    Unit,
    /// A Real-World-RL cost: −1 on a step that violates the constraint, 0 otherwise.
    Cost,
    /// −‖a‖₂ of the applied control: from −(the largest norm in the action box) to 0.
    Energy,
}

/// An objective: its name and its reward's per-step range.
pub(crate) type Objective = (&'static str, RewardRange);

pub(crate) trait Domain: Send {
    /// The objectives, in order; the first is the task reward (or the first MO term).
    fn objectives(&self) -> &'static [Objective];
    /// dm_control's time limit of the task, in seconds (`_DEFAULT_TIME_LIMIT`).
    fn time_limit(&self) -> f64;
    /// Sets the episode's initial state (dm_control's `initialize_episode`), ending with
    /// [`Physics::after_reset`].
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut StdRng) -> Result<(), SuiteError>;
    /// The flattened observation, in dm_control's key order.
    fn observation(&self, physics: &Physics, out: &mut Vec<f64>);
    /// Every objective's reward for the step that reached `physics`'s state, with `action` the
    /// control applied.
    fn rewards(&self, physics: &Physics, action: &[f64], out: &mut Vec<f64>);
}

/// `−‖a‖₂`.
pub(crate) fn energy(action: &[f64]) -> f64 {
    -action.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// A constraint's cost: −1 when violated, 0 when satisfied.
pub(crate) fn cost(satisfied: bool) -> f64 {
    if satisfied {
        0.0
    } else {
        -1.0
    }
}

/// The largest absolute value (0 for none).
pub(crate) fn max_abs(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// A domain and the physics it reads.
pub(crate) type Loaded = (Box<dyn Domain>, Physics);

fn domain(name: &str, options: &TaskOptions) -> Result<Option<Loaded>, SuiteError> {
    let c = options.safety_coeff;
    Ok(Some(match name {
        "cartpole-swingup" => cartpole::Cartpole::load(true, c)?,
        "cartpole-balance" => cartpole::Cartpole::load(false, c)?,
        "walker-walk" => walker::Walker::load(walker::Variant::Walk, c)?,
        "walker-run" => walker::Walker::load(walker::Variant::Run, c)?,
        "walker-run-mo" => walker::Walker::load(walker::Variant::RunMultiObjective, c)?,
        "quadruped-walk" => quadruped::Quadruped::load(c)?,
        "humanoid-walk" => humanoid::Humanoid::load(humanoid::Variant::Walk, c)?,
        "humanoid-run" => humanoid::Humanoid::load(humanoid::Variant::Run, c)?,
        "humanoid-walk-mo" => humanoid::Humanoid::load(humanoid::Variant::WalkMultiObjective, c)?,
        "point-mass-easy" => point_mass::PointMass::load()?,
        _ => return Ok(None),
    }))
}

/// One step with everything the rollout contract prints, in f64 as MuJoCo computes it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepF64 {
    /// Observation after the step.
    pub obs: Vec<f64>,
    /// Every objective's reward.
    pub rewards: Vec<f64>,
    /// Always false: no ported task has a terminal state.
    pub terminated: bool,
    /// The time limit was reached, or MuJoCo reported an unstable state (it resets it).
    pub truncated: bool,
}

/// A Control Suite task: dm_control's `control.Environment` with vector rewards.
pub struct ControlEnv {
    physics: Physics,
    domain: Box<dyn Domain>,
    spec: EnvSpec,
    rng: StdRng,
    t: usize,
    running: bool,
    ctrl: Vec<f64>,
    obs: Vec<f64>,
    rewards: Vec<f64>,
}

impl std::fmt::Debug for ControlEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlEnv")
            .field("spec", &self.spec)
            .field("physics", &self.physics)
            .field("t", &self.t)
            .finish()
    }
}

impl ControlEnv {
    /// Builds task `name`; `Ok(None)` if no Control Suite task has that name.
    pub fn new(name: &str, options: &TaskOptions) -> Result<Option<Self>, SuiteError> {
        options.validate()?;
        let Some((domain, mut physics)) = domain(name, options)? else {
            return Ok(None);
        };
        let (low, high) = physics.ctrl_bounds();
        let action_dim = low.len();
        physics.after_reset();
        let mut obs = Vec::new();
        domain.observation(&physics, &mut obs);
        let objectives = domain.objectives();
        let energy_floor = -(low
            .iter()
            .zip(&high)
            .map(|(l, h)| l.abs().max(h.abs()).min(1e6).powi(2))
            .sum::<f64>()
            .sqrt()) as f32;
        let reward_bounds = objectives
            .iter()
            .map(|(_, range)| match range {
                RewardRange::Energy => (energy_floor, 0.0),
                RewardRange::Unit => (0.0, 1.0),
                RewardRange::Cost => (-1.0, 0.0),
            })
            .collect();
        let control_timestep = physics.control_timestep();
        let episode_len = (domain.time_limit() / control_timestep).round() as usize;
        let spec = EnvSpec {
            name: TASKS.iter().find(|t| **t == name).copied().unwrap_or("unknown"),
            obs_dim: obs.len(),
            action_dim,
            action_low: low.iter().map(|v| *v as f32).collect(),
            action_high: high.iter().map(|v| *v as f32).collect(),
            objectives: objectives.iter().map(|(name, _)| *name).collect(),
            reward_bounds,
            episode_len,
            control_timestep: control_timestep as f32,
        };
        Ok(Some(ControlEnv {
            physics,
            domain,
            spec,
            rng: StdRng::seed_from_u64(0),
            t: 0,
            running: false,
            ctrl: vec![0.0; action_dim],
            obs,
            rewards: Vec::new(),
        }))
    }

    /// The simulation.
    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// Starts an episode from the seed; returns the first observation (f64).
    pub fn reset_f64(&mut self, seed: u64) -> Result<&[f64], SuiteError> {
        self.rng = StdRng::seed_from_u64(seed);
        self.physics.reset();
        self.domain.initialize_episode(&mut self.physics, &mut self.rng)?;
        self.t = 0;
        self.running = true;
        self.domain.observation(&self.physics, &mut self.obs);
        Ok(&self.obs)
    }

    /// Starts an episode from a given state (`qpos`, `qvel`, `act`), as dm_control's
    /// `reset_context` does: reset, write the state, `after_reset`.
    pub fn reset_to_state(&mut self, qpos: &[f64], qvel: &[f64], act: &[f64]) -> Result<&[f64], EnvError> {
        let want = (
            self.physics.qpos().len(),
            self.physics.qvel().len(),
            self.physics.act().len(),
        );
        if (qpos.len(), qvel.len(), act.len()) != want {
            return Err(EnvError::StateLength {
                expected: want,
                found: (qpos.len(), qvel.len(), act.len()),
            });
        }
        self.physics.reset();
        self.physics.qpos_mut().copy_from_slice(qpos);
        self.physics.qvel_mut().copy_from_slice(qvel);
        self.physics.act_mut().copy_from_slice(act);
        self.physics.after_reset();
        self.t = 0;
        self.running = true;
        self.domain.observation(&self.physics, &mut self.obs);
        Ok(&self.obs)
    }

    /// The benchmark's limit: for each action, write `ctrl` and call `mj_step` `n` times; no
    /// observation, reward or check.
    pub fn raw_control_steps(&mut self, actions: &[Vec<f64>], n: usize) {
        for a in actions {
            self.physics.write_ctrl(a);
            self.physics.raw_steps(n);
        }
    }

    /// One control step with an f64 action (checked and clipped like [`Env::step`]).
    pub fn step_f64(&mut self, action: &[f64]) -> Result<StepF64, EnvError> {
        let truncated = self.advance(action.len(), |i| action[i])?;
        Ok(StepF64 {
            obs: self.obs.clone(),
            rewards: self.rewards.clone(),
            terminated: false,
            truncated,
        })
    }

    /// Checks and clips the action into `ctrl` (no allocation), steps, and computes the
    /// observation and rewards into the env's buffers. Returns `truncated`.
    fn advance(&mut self, len: usize, action: impl Fn(usize) -> f64) -> Result<bool, EnvError> {
        if !self.running {
            return Err(EnvError::NotRunning);
        }
        if len != self.spec.action_dim {
            return Err(EnvError::ActionLength {
                expected: self.spec.action_dim,
                found: len,
            });
        }
        for i in 0..len {
            let a = action(i);
            if !a.is_finite() {
                return Err(EnvError::NonFiniteAction { index: i });
            }
            self.ctrl[i] = a.clamp(self.spec.action_low[i] as f64, self.spec.action_high[i] as f64);
        }
        let stable = self.physics.step(&self.ctrl);
        self.t += 1;
        self.domain.rewards(&self.physics, &self.ctrl, &mut self.rewards);
        self.domain.observation(&self.physics, &mut self.obs);
        let truncated = self.t >= self.spec.episode_len || !stable;
        if truncated {
            self.running = false;
        }
        Ok(truncated)
    }
}

impl Env for ControlEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, EnvError> {
        Ok(self.reset_f64(seed)?.iter().map(|v| *v as f32).collect())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let truncated = self.advance(action.len(), |i| action[i] as f64)?;
        Ok(Step {
            obs: self.obs.iter().map(|v| *v as f32).collect(),
            rewards: self.rewards.iter().map(|v| *v as f32).collect(),
            terminated: false,
            truncated,
        })
    }
}
