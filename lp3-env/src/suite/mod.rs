//! DeepMind Control Suite tasks on real MuJoCo, ported from `dm_control.suite` 1.0.50, with the
//! Real-World-RL suite's safety constraints as cost objectives and the paper's multi-objective
//! variants (§5.3).
//!
//! The models are dm_control's own MJCF files, loaded from where `cargo xtask setup` installed
//! the `dm-control` wheel ([`physics::suite_dir`]); nothing of them is copied here. Each domain
//! module ports its task's initialization, observation (in dm_control's key order, flattened),
//! reward, control timestep and substeps; `tests/suite_parity.rs` checks them against
//! dm_control itself, step by step. Where the Real-World-RL suite's task starts its episodes
//! differently from dm_control's, the start is Real-World-RL's (the paper's tasks): only
//! `quadruped-walk`, which starts upright at a random heading ([`quadruped`]);
//! `tests/reset_distribution.rs` checks every start against its reference.
//!
//! Objectives: `task` is the suite's reward (in `[0, 1]` per step). A constraint objective is
//! −1 in each step whose post-step state violates it and 0 otherwise (the Real-World-RL suite
//! evaluates its constraints after the physics step, in `after_step`). `energy` is `−‖a‖₂` of
//! the applied (clipped) action.

//!
//! Everything that runs MuJoCo is behind the crate's `mujoco` feature (on by default). Without
//! it the crate does not link MuJoCo's library (built with AVX: a CPU without AVX cannot load
//! it), and a Control Suite task is refused by name ([`SuiteError::NotBuilt`]).

#[cfg(feature = "mujoco")]
pub mod cartpole;
#[cfg(feature = "mujoco")]
mod control;
#[cfg(feature = "mujoco")]
pub mod humanoid;
#[cfg(feature = "mujoco")]
pub mod physics;
#[cfg(feature = "mujoco")]
pub mod point_mass;
#[cfg(feature = "mujoco")]
pub mod quadruped;
#[cfg(feature = "mujoco")]
mod randomize;
#[cfg(feature = "mujoco")]
pub mod rewards;
#[cfg(feature = "mujoco")]
pub mod walker;
#[cfg(feature = "mujoco")]
mod xml;

#[cfg(feature = "mujoco")]
pub(crate) use control::{cost, energy, max_abs, Domain, Loaded, Objective, RewardRange};
#[cfg(feature = "mujoco")]
pub use control::{ControlEnv, StepF64};
use std::path::PathBuf;

/// Why a Control Suite task could not be built or stepped.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SuiteError {
    /// The dm_control model files are not where setup puts them.
    #[error(
        "dm_control's suite models are missing at {path:?}: run `cargo xtask setup` \
         (or set LP3_SUITE_DIR to a dm_control/suite folder)"
    )]
    MissingModels {
        /// Where they were looked for.
        path: PathBuf,
    },
    /// MuJoCo refused a model.
    #[error("MuJoCo could not load {path:?}: {reason}")]
    Load {
        /// The file.
        path: PathBuf,
        /// MuJoCo's message.
        reason: String,
    },
    /// The model lacks a named element a task reads.
    #[error("the model has no {kind} named {name:?} (is the dm_control version 1.0.50?)")]
    MissingElement {
        /// Object kind.
        kind: String,
        /// Its name.
        name: String,
    },
    /// The control timestep is not a whole number of physics steps.
    #[error("control timestep {control} s is not a multiple of the physics timestep {physics} s")]
    ControlTimestep {
        /// Control timestep.
        control: f64,
        /// Physics timestep.
        physics: f64,
    },
    /// A task option is out of range.
    #[error("task option {option} = {value} is invalid: {rule}")]
    Option {
        /// The option.
        option: &'static str,
        /// Its value.
        value: String,
        /// The rule.
        rule: &'static str,
    },
    /// The initial-state search gave up.
    #[error("{0}")]
    Initialization(String),
    /// This build of lp3 has no MuJoCo (lp3-env's `mujoco` feature is off).
    #[error("{0} is a Control Suite task, and this build has no MuJoCo (it was built without lp3-env's `mujoco` feature)")]
    NotBuilt(String),
}

/// Options of a Control Suite task.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskOptions {
    /// Real-World-RL `safety_coeff` in `[0, 1]`: scales every constraint's limit; 1 gives the
    /// suite's base limits, smaller is stricter.
    pub safety_coeff: f64,
}

impl Default for TaskOptions {
    fn default() -> Self {
        TaskOptions { safety_coeff: 1.0 }
    }
}

impl TaskOptions {
    #[cfg_attr(not(feature = "mujoco"), allow(dead_code))]
    fn validate(&self) -> Result<(), SuiteError> {
        if !(0.0..=1.0).contains(&self.safety_coeff) {
            return Err(SuiteError::Option {
                option: "safety_coeff",
                value: self.safety_coeff.to_string(),
                rule: "must be in [0, 1] (the Real-World-RL suite's range)",
            });
        }
        Ok(())
    }
}

/// Every task's name, in listing order.
pub const TASKS: [&str; 10] = [
    "cartpole-swingup",
    "cartpole-balance",
    "walker-walk",
    "walker-run",
    "walker-run-mo",
    "quadruped-walk",
    "humanoid-walk",
    "humanoid-run",
    "humanoid-walk-mo",
    "point-mass-easy",
];
