//! What the broker feed of a distributed run counts (`summary.json`'s `broker`): kept apart
//! from [`crate::distributed::remote_feed`] so that the state the actors share ([`crate::replay::shared`]) can hold
//! the latest counts without depending on the feed.

use serde::Serialize;
use std::collections::BTreeMap;

/// One actor's counts, over all its incarnations.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ActorCounts {
    /// Processes seen under this name (a restarted actor is a new one).
    pub incarnations: usize,
    /// Batches put in replay.
    pub batches: u64,
    /// Transitions put in replay.
    pub transitions: u64,
    /// Environment steps behind them.
    pub env_steps: u64,
    /// Episodes that ended in them.
    pub episodes: u64,
    /// Batches missing from the sequences (lost with a broker that restarted).
    pub lost: u64,
    /// Mean learner steps between the snapshot a batch acted with and the newest one
    /// (batches of this learner session's snapshots).
    pub mean_policy_lag: f64,
    /// Batches that acted with a snapshot of an earlier learner session (before a resume).
    pub earlier_session: u64,
    /// Batches still in the stream when the run finished (not trained on).
    pub left_in_stream: u64,
    #[serde(skip)]
    pub(crate) lag_sum: f64,
    #[serde(skip)]
    pub(crate) lag_batches: u64,
}

/// Where the feed's time went, seconds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TransportTimes {
    /// Reading the stream (including the wait for new entries).
    pub read: f64,
    /// Decoding and validating.
    pub decode: f64,
    /// Inserting into replay.
    pub insert: f64,
    /// Acknowledging.
    pub ack: f64,
    /// Publishing snapshots and the send limit.
    pub publish: f64,
}

/// `summary.json`'s `broker`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FeedReport {
    /// The broker, password hidden.
    pub url: String,
    /// The run id.
    pub run: String,
    /// Stream entries read.
    pub entries: u64,
    /// Entries put in replay.
    pub accepted: u64,
    /// Entries whose (incarnation, sequence number) was already in.
    pub duplicates: u64,
    /// Entries refused: no payload, bad encoding or CRC, wrong dimensions or lengths, values
    /// not finite.
    pub malformed: u64,
    /// Entries of another run.
    pub foreign: u64,
    /// Transitions put in replay.
    pub transitions: u64,
    /// Environment steps behind them.
    pub env_steps: u64,
    /// Snapshots published.
    pub snapshots: u64,
    /// Connections replaced after failures.
    pub reconnects: u64,
    /// Per actor name.
    pub actors: BTreeMap<String, ActorCounts>,
    /// Where the time went.
    pub seconds: TransportTimes,
}
