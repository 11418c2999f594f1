//! The actor's side: read the run and its snapshots, append batches within the learner's
//! limit. A batch's sequence number is recorded with it atomically, so a batch sent again after
//! a lost answer is recognised and not appended twice.

use crate::info::{InfoError, RunInfo};
use crate::keys::{RunId, RunKeys};
use crate::link::{BrokerError, BrokerUrl, Link};
use crate::snapshot::{Snapshot, SnapshotError};
use redis::Commands;
use std::collections::HashMap;

/// What became of a batch sent with [`ActorLink::send`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Send {
    /// Appended.
    Sent,
    /// The learner's limit is reached: send it again later.
    Wait,
    /// This incarnation already sent this sequence number (an earlier try got through).
    Duplicate,
    /// No running run under this id (not started, finished, or the broker lost it).
    NoRun,
}

/// Appends a batch if the run runs, the sequence number is new and the limit allows.
const SEND: &str = r"
if redis.call('HGET', KEYS[5], 'state') ~= 'running' then return 3 end
local last = redis.call('HGET', KEYS[3], ARGV[2])
if last and tonumber(ARGV[3]) <= tonumber(last) then return 2 end
local p = tonumber(redis.call('GET', KEYS[1]) or '0')
local l = tonumber(redis.call('GET', KEYS[2]) or '0')
if p >= l then return 0 end
redis.call('INCRBY', KEYS[1], ARGV[1])
redis.call('HSET', KEYS[3], ARGV[2], ARGV[3])
redis.call('XADD', KEYS[4], '*', 'b', ARGV[4])
return 1
";

/// An actor's connection to a run.
pub struct ActorLink {
    link: Link,
    keys: RunKeys,
    send: redis::Script,
}

impl ActorLink {
    /// A link for actor `who` to `run`; waits for the broker if it cannot be reached yet.
    pub fn open(url: &BrokerUrl, run: &RunId, who: &str, quiet: bool) -> Result<Self, BrokerError> {
        Ok(ActorLink {
            link: Link::open(url, who, true, quiet)?,
            keys: RunKeys::new(run),
            send: redis::Script::new(SEND),
        })
    }

    /// The broker, password hidden.
    pub fn url(&self) -> &BrokerUrl {
        self.link.url()
    }

    /// Connections replaced after failures.
    pub fn reconnects(&self) -> u64 {
        self.link.reconnects
    }

    /// The run's description; `None` while no learner has published it.
    pub fn info(&mut self) -> Result<Option<Result<RunInfo, InfoError>>, BrokerError> {
        let key = self.keys.info.clone();
        let fields: HashMap<String, String> = self.link.call(|con| con.hgetall(&key))?;
        if fields.is_empty() {
            return Ok(None);
        }
        Ok(Some(RunInfo::from_fields(|k| fields.get(k).cloned())))
    }

    /// (session, version) of the published snapshot, if there is one.
    pub fn snapshot_stamp(&mut self) -> Result<Option<(u64, u64)>, BrokerError> {
        let key = self.keys.snapshot.clone();
        let (s, v): (Option<u64>, Option<u64>) = self.link.call(|con| {
            redis::cmd("HMGET")
                .arg(&key)
                .arg("session")
                .arg("version")
                .query(con)
        })?;
        Ok(s.zip(v))
    }

    /// The published snapshot, checked; `None` when there is none.
    pub fn snapshot(&mut self) -> Result<Option<Result<Snapshot, SnapshotError>>, BrokerError> {
        let key = self.keys.snapshot.clone();
        let fields: HashMap<String, Vec<u8>> = self.link.call(|con| con.hgetall(&key))?;
        if fields.is_empty() {
            return Ok(None);
        }
        Ok(Some(Snapshot::from_fields(|k| fields.get(k).cloned())))
    }

    /// Sends an encoded batch of `transitions`, number `seq` of `incarnation` (a name unique
    /// to this actor process).
    pub fn send(
        &mut self,
        payload: &[u8],
        transitions: u64,
        incarnation: &str,
        seq: u64,
    ) -> Result<Send, BrokerError> {
        let (script, keys) = (&self.send, &self.keys);
        let code: i64 = self.link.call(|con| {
            script
                .key(&keys.produced)
                .key(&keys.limit)
                .key(&keys.seqs)
                .key(&keys.transitions)
                .key(&keys.info)
                .arg(transitions)
                .arg(incarnation)
                .arg(seq)
                .arg(payload)
                .invoke(con)
        })?;
        Ok(match code {
            1 => Send::Sent,
            2 => Send::Duplicate,
            3 => Send::NoRun,
            _ => Send::Wait,
        })
    }
}

/// Lets tests of the broker's failure handling append an arbitrary entry (a foreign or damaged
/// one) to a run's stream, as a misbehaving client could.
pub fn append_raw(url: &BrokerUrl, run: &RunId, fields: &[(&str, &[u8])]) -> Result<String, BrokerError> {
    let mut link = Link::open(url, "raw", false, true)?;
    let key = RunKeys::new(run).transitions;
    link.call(|con| con.xadd(&key, "*", fields))
}

/// Overwrites a run's snapshot bytes without fixing its CRC (a damaged snapshot, for tests of
/// the actor's check).
pub fn damage_snapshot(url: &BrokerUrl, run: &RunId) -> Result<(), BrokerError> {
    let mut link = Link::open(url, "raw", false, true)?;
    let key = RunKeys::new(run).snapshot;
    link.call(|con| {
        let mut model: Vec<u8> = con.hget(&key, "model")?;
        if let Some(b) = model.get_mut(40) {
            *b ^= 0x5a;
        }
        con.hset(&key, "model", model)
    })
}
