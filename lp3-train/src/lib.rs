//! # lp3-train
//!
//! Trains preference-conditioned Gaussian policies with the LP3 framework (Huang et al.):
//! Module 1 improves the policy for a preference (linear scalarization or MO-MPO), Module 2
//! learns the preference (one ε, or a distribution p(ε)) that meets the constraints. The result
//! is exported to an `lp3-model-format` file that `lp3-runtime` evaluates bit-exactly.
//!
//! Data flows one way: [`env`] → [`actor`] (or [`actors`], threads) → [`replay`] → [`learner`]
//! → [`export`] → model file.
//!
//! The mathematics is in modules testable on fixed inputs: [`learner::loss`] (Module 1's
//! policy improvement and its duals), [`preference`] (Module 2), [`learner::distributional`]
//! (the categorical critic's projection), [`objective`] (constraints; their fitness is
//! `lp3_model_format::ConstraintKind`'s). [`learner`] wires its networks
//! ([`learner::networks`], forward and backward), targets and Adam to them; [`run`] is the
//! training loop, with [`collector`], [`metrics`], [`progress`] and [`checkpoint`] as its
//! plumbing; the actor threads and the broker feed meet in [`shared`]. `docs/algorithms.md`
//! states every equation.

pub mod actor;
pub mod actors;
pub mod certify;
pub mod checkpoint;
pub mod collector;
pub mod config;
pub use lp3_env as env;
pub mod eval;
pub mod export;
pub mod feed_report;
pub mod fitness_episodes;
pub mod front;
pub mod learner;
pub mod metrics;
pub mod objective;
pub mod pareto;
pub mod pil;
pub mod plot;
pub mod preference;
pub mod problem;
pub mod progress;
pub mod remote_actor;
pub mod remote_feed;
pub mod replay;
pub mod repro;
pub mod run;
pub mod shared;
pub mod snapshot_actor;
