//! Acting: where a run's transitions come from. The inline actor of the learner thread
//! ([`actor`]), or actor threads with policy snapshots ([`actors`], [`snapshot_actor`]) behind
//! the replay's rate limiter, both behind [`collector`]; and the deterministic episodes that
//! score Module 2's measured fitness ([`fitness_episodes`]).

pub mod actor;
pub mod actors;
pub mod collector;
pub mod fitness_episodes;
pub mod snapshot_actor;
