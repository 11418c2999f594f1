//! The Redis transport of a distributed lp3 run.
//!
//! Actor processes (`lp3 actor`) on any host step environments with the newest policy snapshot
//! and append batches of n-step transitions to a Redis stream; the learner (`lp3 train
//! --broker`) reads them through a consumer group, puts them in its replay buffer, and
//! publishes snapshots and a send limit back. Everything a run keeps on the broker lives under
//! `lp3:{run}:` ([`keys::RunKeys`]):
//!
//! | key | type | written by | holds |
//! |---|---|---|---|
//! | `info` | hash | learner | the run's config (TOML), the learner's session, the entry size, `running`/`finished` |
//! | `snapshot` | hash | learner | the newest exported `.lp3` model, its version and CRC-32 |
//! | `transitions` | stream | actors | one [`wire::Batch`] per entry (field `b`) |
//! | `produced` / `consumed` | integers | actors / learner | transitions appended / taken into replay |
//! | `limit` | integer | learner | actors append while `produced < limit` (the samples-per-insert limiter) |
//! | `seqs` | hash | actors | the last sequence number accepted per actor incarnation |
//!
//! Nothing read from the broker is trusted before it is validated: batches are checked for
//! their run, dimensions, lengths, finiteness and CRC ([`wire`]), snapshots for their CRC
//! ([`snapshot`]). Connections retry with backoff and say so in one line ([`link`]).

pub mod actor_link;
pub mod info;
pub mod keys;
pub mod learner_link;
pub mod link;
pub mod snapshot;
pub mod wire;

pub use actor_link::{ActorLink, Send};
pub use info::RunInfo;
pub use keys::{RunId, RunKeys};
pub use learner_link::{Entry, LearnerLink};
pub use link::{BrokerError, BrokerUrl};
pub use snapshot::{Snapshot, SnapshotError};
pub use wire::{Batch, Dims, Header, WireError};
