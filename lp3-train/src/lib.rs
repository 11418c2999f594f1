//! # lp3-train
//!
//! Trains preference-conditioned Gaussian policies with the LP3 framework (Huang et al.):
//! Module 1 improves the policy for a preference (linear scalarization or MO-MPO), Module 2
//! learns the preference (one ε, or a distribution p(ε)) that meets the constraints. The result
//! is exported to an `lp3-model-format` file that `lp3-runtime` evaluates bit-exactly.
//!
//! Data flows one way: [`env`] → [`acting`] (the inline actor or actor threads;
//! [`distributed`] for actor processes) → [`replay`] → [`learner`] → [`export`] → model file;
//! [`judge`] evaluates, certifies and plots what was exported; [`run`] is the training loop
//! (with its checkpoints, metrics and progress line) and `lp3 repro`'s protocol.
//!
//! The mathematics is in modules testable on fixed inputs: [`learner::loss`] (Module 1's
//! policy improvement and its duals), [`learner::preference`] (Module 2),
//! [`learner::distributional`] (the categorical critic's projection), [`objective`]
//! (constraints; their fitness is `lp3_model_format::ConstraintKind`'s). [`learner`] wires its
//! networks ([`learner::networks`], forward and backward), targets and Adam to them.
//! `docs/algorithms.md` states every equation.

pub mod acting;
pub mod config;
pub mod distributed;
pub use lp3_env as env;
pub mod export;
pub mod judge;
pub mod learner;
pub mod objective;
pub mod problem;
pub mod replay;
pub mod run;
