//! # lp3-train
//!
//! Trains preference-conditioned Gaussian policies with the LP3 framework (Huang et al.):
//! Module 1 improves the policy for a preference (linear scalarization or MO-MPO), Module 2
//! learns the preference (one ε, or a distribution p(ε)) that meets the constraints. The result
//! is exported to an `lp3-model-format` file that `lp3-runtime` evaluates bit-exactly.
//!
//! Data flows one way: [`env`] → [`actor`] → [`replay`] → [`learner`] → [`export`] → model file.

pub mod actor;
pub mod actors;
pub mod checkpoint;
pub mod collector;
pub mod config;
pub mod distributional;
pub use lp3_env as env;
pub mod eval;
pub mod export;
pub mod learner;
pub mod metrics;
pub mod mompo;
pub mod networks;
pub mod objective;
pub mod plot;
pub mod preference;
pub mod problem;
pub mod progress;
pub mod replay;
pub mod repro;
pub mod run;
