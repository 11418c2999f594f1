//! The learner's end of a distributed run: a thread beside the actor threads that publishes
//! each new policy snapshot to the broker, opens the send limit as far as the samples-per-insert
//! limiter allows, and moves the actors' batches from the stream into the shared replay —
//! each one validated ([`lp3_broker::wire`]), deduplicated by actor incarnation and sequence
//! number, counted, and acknowledged once it is in.

use crate::config::TrainConfig;
pub use crate::distributed::feed_report::{ActorCounts, FeedReport, TransportTimes};
use crate::env::EnvSpec;
use crate::replay::shared::Shared;
use crate::replay::Transition;
use lp3_broker::{Batch, BrokerError, BrokerUrl, Dims, Entry, LearnerLink, RunId, RunInfo, Snapshot};
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Entries taken from the stream per read.
const READ_COUNT: usize = 16;
/// How long a read waits for new entries, milliseconds.
const READ_BLOCK_MS: usize = 20;
/// Entries the actors may keep in flight together beyond the limiter's own tolerance, so that
/// they gather their next batches while the learner trains on the last (measured with
/// `cargo xtask bench broker`: at 2 the learner waited on each entry's round trip).
pub const ENTRIES_AHEAD: u64 = 4;

/// Transitions an actor gathers before it sends them as one entry.
pub const ENTRY_TRANSITIONS: u32 = 32;

/// A distributed run's broker, and the run's id on it.
#[derive(Debug, Clone)]
pub struct BrokerSettings {
    /// Where.
    pub url: BrokerUrl,
    /// Under which id (key prefix `lp3:{run}:`).
    pub run: RunId,
}

impl BrokerSettings {
    /// Connects (the broker must answer now) and publishes the run: `cfg`, the sizes of
    /// `spec`'s transitions and a new learner session; a `fresh` run clears what an earlier
    /// run under its id left.
    pub fn open_feed(
        &self,
        cfg: &TrainConfig,
        spec: &EnvSpec,
        fresh: bool,
    ) -> Result<FeedSettings, BrokerError> {
        let dims = Dims {
            obs: spec.obs_dim as u32,
            action: spec.action_dim as u32,
            objectives: spec.objectives.len() as u32,
        };
        let session = rand::random::<u64>();
        let info = RunInfo {
            config: toml::to_string(cfg).expect("configs serialize"),
            session,
            entry_transitions: ENTRY_TRANSITIONS,
            dims,
            finished: false,
        };
        let link = LearnerLink::open(&self.url, &self.run, info, fresh, false)?;
        Ok(FeedSettings {
            link,
            run: self.run.to_string(),
            dims,
            session,
            entry_transitions: ENTRY_TRANSITIONS,
        })
    }
}

/// What the learner's end of the broker is told.
pub struct FeedSettings {
    /// The connection, with the run already published.
    pub link: LearnerLink,
    /// The run id batches must carry.
    pub run: String,
    /// Their sizes.
    pub dims: Dims,
    /// This learner process.
    pub session: u64,
    /// Transitions per entry the actors were told to send.
    pub entry_transitions: u32,
}

/// What [`Sequences::admit`] decides about a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Put it in: `first` when it is its incarnation's first batch seen, `lost` batches of the
    /// sequence were skipped before it.
    New {
        /// The incarnation's first accepted batch.
        first: bool,
        /// Sequence numbers missing before this one.
        lost: u64,
    },
    /// Its sequence number was already taken in: drop it.
    Duplicate,
}

/// The next sequence number expected of each actor incarnation.
#[derive(Debug, Default)]
pub struct Sequences {
    next: HashMap<(String, u64), u64>,
}

impl Sequences {
    /// Admits batch `seq` of (`actor`, `incarnation`) once; numbers below the next expected
    /// one are duplicates, numbers above it skip lost batches.
    pub fn admit(&mut self, actor: &str, incarnation: u64, seq: u64) -> Admit {
        let key = (actor.to_owned(), incarnation);
        let first = !self.next.contains_key(&key);
        let next = self.next.entry(key).or_insert(0);
        if seq < *next {
            return Admit::Duplicate;
        }
        let lost = seq - *next;
        *next = seq + 1;
        Admit::New { first, lost }
    }
}

/// The feed's state between reads.
struct Feed {
    settings: FeedSettings,
    report: FeedReport,
    /// Next expected sequence number per (actor, incarnation).
    sequences: Sequences,
    published: Option<u64>,
    warnings: u64,
}

/// Runs the feed until the pool stops, its counts after every read in `latest`; marks the run
/// finished when the pool finishes it.
pub(crate) fn run_feed(
    shared: &Shared,
    settings: FeedSettings,
    latest: &std::sync::Mutex<Option<FeedReport>>,
) -> Result<FeedReport, BrokerError> {
    let mut feed = Feed {
        report: FeedReport {
            url: settings.link.url().to_string(),
            run: settings.run.clone(),
            ..FeedReport::default()
        },
        settings,
        sequences: Sequences::default(),
        published: None,
        warnings: 0,
    };
    while !shared.stop.load(Ordering::Relaxed) {
        feed.publish(shared)?;
        let t = Instant::now();
        let entries = feed.settings.link.read(READ_COUNT, READ_BLOCK_MS)?;
        feed.report.seconds.read += t.elapsed().as_secs_f64();
        let done: Vec<(String, u64)> = entries.into_iter().map(|e| feed.take(shared, e)).collect();
        let t = Instant::now();
        feed.settings.link.ack(&done)?;
        feed.report.seconds.ack += t.elapsed().as_secs_f64();
        feed.report.reconnects = feed.settings.link.reconnects();
        *latest.lock().expect("broker lock") = Some(feed.report.clone());
    }
    if shared.finish.load(Ordering::Relaxed) {
        feed.settings.link.finish()?;
        feed.count_leftovers()?;
    }
    feed.report.reconnects = feed.settings.link.reconnects();
    Ok(feed.report)
}

impl Feed {
    /// Publishes a snapshot the actors have not seen, and the send limit.
    fn publish(&mut self, shared: &Shared) -> Result<(), BrokerError> {
        let t = Instant::now();
        let (version, bytes) = shared.snapshot.read().expect("snapshot lock").clone();
        if self.published != Some(version) {
            self.settings.link.publish_snapshot(Snapshot {
                session: self.settings.session,
                version,
                model: bytes.to_vec(),
            })?;
            self.published = Some(version);
            self.report.snapshots += 1;
        }
        let ahead = ENTRIES_AHEAD * u64::from(self.settings.entry_transitions);
        self.settings.link.open_room(shared.limiter.insert_room(ahead))?;
        self.report.seconds.publish += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Validates one entry and puts it in replay; returns its id and the transitions it added.
    fn take(&mut self, shared: &Shared, entry: Entry) -> (String, u64) {
        self.report.entries += 1;
        let t = Instant::now();
        let decoded = match &entry.payload {
            Some(bytes) => Batch::decode(bytes, &self.settings.run, self.settings.dims),
            None => Err(lp3_broker::WireError::Encoding("no `b` field".into())),
        };
        self.report.seconds.decode += t.elapsed().as_secs_f64();
        let batch = match decoded {
            Ok(b) => b,
            Err(e) => {
                if matches!(e, lp3_broker::WireError::ForeignRun { .. }) {
                    self.report.foreign += 1;
                } else {
                    self.report.malformed += 1;
                }
                self.warn(format!("dropped stream entry {}: {e}", entry.id));
                return (entry.id, 0);
            }
        };
        let h = &batch.header;
        let counts = self.report.actors.entry(h.actor.clone()).or_default();
        match self.sequences.admit(&h.actor, h.incarnation, h.seq) {
            Admit::Duplicate => {
                self.report.duplicates += 1;
                return (entry.id, 0);
            }
            Admit::New { first, lost } => {
                counts.incarnations += usize::from(first);
                counts.lost += lost;
            }
        }
        let t = Instant::now();
        let n = insert(shared, &batch);
        self.report.seconds.insert += t.elapsed().as_secs_f64();
        if h.snapshot_session == self.settings.session {
            counts.lag_sum += self.published.unwrap_or(0).saturating_sub(h.snapshot_version) as f64;
            counts.lag_batches += 1;
            counts.mean_policy_lag = counts.lag_sum / counts.lag_batches as f64;
        } else {
            counts.earlier_session += 1;
        }
        counts.batches += 1;
        counts.transitions += n;
        counts.env_steps += u64::from(h.env_steps);
        counts.episodes += (batch.episodes.len() / batch.dims.objectives as usize) as u64;
        self.report.accepted += 1;
        self.report.transitions += n;
        self.report.env_steps += u64::from(h.env_steps);
        (entry.id, n)
    }

    /// Counts (per actor) and acknowledges the batches sent before the actors saw the run
    /// finish, so that every actor's sent batches add up to accepted + lost + left.
    fn count_leftovers(&mut self) -> Result<(), BrokerError> {
        loop {
            let entries = self.settings.link.read(READ_COUNT, 1)?;
            if entries.is_empty() {
                return Ok(());
            }
            let mut done = Vec::with_capacity(entries.len());
            for e in entries {
                let batch = e
                    .payload
                    .as_deref()
                    .and_then(|b| Batch::decode(b, &self.settings.run, self.settings.dims).ok());
                if let Some(b) = batch {
                    let counts = self.report.actors.entry(b.header.actor.clone()).or_default();
                    counts.left_in_stream += 1;
                }
                done.push((e.id, 0));
            }
            self.settings.link.ack(&done)?;
        }
    }

    /// The first 10 warnings, then every 1000th.
    fn warn(&mut self, line: String) {
        self.warnings += 1;
        if self.warnings <= 10 || self.warnings.is_multiple_of(1000) {
            eprintln!("learner: {line} ({} dropped so far)", self.warnings);
        }
    }
}

/// Puts a validated batch's transitions and finished episodes where the actor threads put
/// theirs; returns the transitions added.
fn insert(shared: &Shared, batch: &Batch) -> u64 {
    let k = batch.dims.objectives as usize;
    let transitions = from_batch(batch);
    let n = transitions.len();
    {
        let mut replay = shared.replay.lock().expect("replay lock");
        for t in transitions {
            replay.insert(t);
        }
    }
    let episodes: Vec<Vec<f32>> = batch.episodes.chunks(k).map(<[f32]>::to_vec).collect();
    if !episodes.is_empty() {
        shared.finished.lock().expect("finished lock").extend(episodes);
    }
    shared
        .env_steps
        .fetch_add(u64::from(batch.header.env_steps), Ordering::Relaxed);
    shared.limiter.inserted(n as u64);
    n as u64
}

/// The transitions of a validated batch (the inverse of [`to_batch`]).
pub fn from_batch(batch: &Batch) -> Vec<Transition> {
    let Dims {
        obs,
        action,
        objectives,
    } = batch.dims;
    let (o, a, k) = (obs as usize, action as usize, objectives as usize);
    (0..batch.transitions as usize)
        .map(|i| Transition {
            obs: batch.obs[i * o..(i + 1) * o].to_vec(),
            action: batch.action[i * a..(i + 1) * a].to_vec(),
            rewards: batch.rewards[i * k..(i + 1) * k].to_vec(),
            discount: batch.discount[i],
            next_obs: batch.next_obs[i * o..(i + 1) * o].to_vec(),
        })
        .collect()
}

/// A batch of `transitions` in the wire layout.
pub fn to_batch(
    header: lp3_broker::Header,
    dims: Dims,
    transitions: &[Transition],
    episodes: &[Vec<f32>],
) -> Batch {
    let flat = |f: fn(&Transition) -> &[f32]| transitions.iter().flat_map(f).copied().collect::<Vec<f32>>();
    Batch {
        header,
        dims,
        transitions: transitions.len() as u32,
        obs: flat(|t| &t.obs),
        action: flat(|t| &t.action),
        rewards: flat(|t| &t.rewards),
        discount: transitions.iter().map(|t| t.discount).collect(),
        next_obs: flat(|t| &t.next_obs),
        episodes: episodes.iter().flatten().copied().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_survive_the_wire_layout() {
        let t = |x: f32| Transition {
            obs: vec![x, x + 1.0],
            action: vec![-x],
            rewards: vec![x, 2.0 * x],
            discount: 0.9,
            next_obs: vec![x + 2.0, x + 3.0],
        };
        let made = vec![t(0.0), t(10.0)];
        let dims = Dims {
            obs: 2,
            action: 1,
            objectives: 2,
        };
        let header = lp3_broker::Header {
            run: "r".into(),
            actor: "a".into(),
            incarnation: 1,
            seq: 0,
            snapshot_session: 1,
            snapshot_version: 0,
            env_steps: 2,
        };
        let batch = to_batch(header, dims, &made, &[vec![1.0, -1.0]]);
        assert_eq!(batch.episodes, vec![1.0, -1.0]);
        assert_eq!(from_batch(&batch), made);
    }

    #[test]
    fn each_batch_is_admitted_once_and_gaps_count_as_lost() {
        let mut s = Sequences::default();
        assert_eq!(s.admit("a", 1, 0), Admit::New { first: true, lost: 0 });
        assert_eq!(
            s.admit("a", 1, 1),
            Admit::New {
                first: false,
                lost: 0
            }
        );
        assert_eq!(s.admit("a", 1, 1), Admit::Duplicate);
        assert_eq!(s.admit("a", 1, 0), Admit::Duplicate);
        assert_eq!(
            s.admit("a", 1, 4),
            Admit::New {
                first: false,
                lost: 2
            }
        );
        // A restarted process is a new incarnation: its sequence starts again.
        assert_eq!(s.admit("a", 2, 0), Admit::New { first: true, lost: 0 });
        // Its first batch may have been lost with the broker.
        assert_eq!(s.admit("b", 9, 3), Admit::New { first: true, lost: 3 });
        assert_eq!(
            s.admit("a", 1, 5),
            Admit::New {
                first: false,
                lost: 0
            }
        );
    }
}
