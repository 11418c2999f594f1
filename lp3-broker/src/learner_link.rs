//! The learner's side: publish the run and its snapshots, open the send limit, read and
//! acknowledge transition batches. After a lost connection (or a broker restarted without its
//! data) the run, the consumer group and the newest snapshot are published again before
//! anything else.

use crate::info::RunInfo;
use crate::keys::{RunId, RunKeys, GROUP};
use crate::link::{BrokerError, BrokerUrl, Link};
use crate::snapshot::Snapshot;
use redis::streams::{StreamReadOptions, StreamReadReply};
use redis::Commands;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// One stream entry as read: its id and its payload (`None` when the entry has no `b` field
/// or it is not a byte string).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Stream id.
    pub id: String,
    /// The batch's bytes.
    pub payload: Option<Vec<u8>>,
}

/// `limit := consumed + room`.
const OPEN: &str = r"
local c = tonumber(redis.call('GET', KEYS[1]) or '0')
redis.call('SET', KEYS[2], c + tonumber(ARGV[1]))
return c
";

/// Acknowledges entries (id, transitions) pairs; deletes each and counts its transitions as
/// consumed once, however often the call is repeated.
const ACK: &str = r"
local acked = 0
for i = 1, #ARGV, 2 do
  if redis.call('XACK', KEYS[1], 'learner', ARGV[i]) == 1 then
    redis.call('XDEL', KEYS[1], ARGV[i])
    redis.call('INCRBY', KEYS[2], ARGV[i + 1])
    acked = acked + 1
  end
end
return acked
";

/// The learner's connection to its run on the broker.
pub struct LearnerLink {
    link: Link,
    keys: RunKeys,
    info: RunInfo,
    snapshot: Option<Snapshot>,
    /// Read this consumer's unacknowledged entries (left by a killed learner) before new ones.
    pending_first: bool,
    open: redis::Script,
    ack: redis::Script,
}

impl LearnerLink {
    /// Connects (the broker must answer now) and publishes `info` for `run`. A `fresh` run
    /// first deletes whatever an earlier run under the same id left; a resumed one keeps the
    /// stream, so the batches its actors sent meanwhile are read.
    pub fn open(
        url: &BrokerUrl,
        run: &RunId,
        info: RunInfo,
        fresh: bool,
        quiet: bool,
    ) -> Result<Self, BrokerError> {
        let link = Link::open(url, "learner", false, quiet)?;
        let mut l = LearnerLink {
            link,
            keys: RunKeys::new(run),
            info,
            snapshot: None,
            pending_first: true,
            open: redis::Script::new(OPEN),
            ack: redis::Script::new(ACK),
        };
        if fresh {
            let k = &l.keys;
            let all = [
                &k.info,
                &k.snapshot,
                &k.transitions,
                &k.produced,
                &k.consumed,
                &k.limit,
                &k.seqs,
            ];
            l.link.call(|con| con.del::<_, ()>(&all[..]))?;
        }
        l.restore()?;
        Ok(l)
    }

    /// Gives up retrying when `flag` is raised.
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.link.stop_on(flag);
    }

    /// The broker, password hidden.
    pub fn url(&self) -> &BrokerUrl {
        self.link.url()
    }

    /// Connections replaced after failures.
    pub fn reconnects(&self) -> u64 {
        self.link.reconnects
    }

    /// Publishes the run, its consumer group and the newest snapshot (idempotent).
    fn restore(&mut self) -> Result<(), BrokerError> {
        let (keys, info, snapshot) = (&self.keys, &self.info, &self.snapshot);
        self.link.call(|con| {
            let _: () = con.hset_multiple(&keys.info, &info.fields())?;
            let created: redis::RedisResult<()> = con.xgroup_create_mkstream(&keys.transitions, GROUP, "0");
            match created {
                Err(e) if e.code() == Some("BUSYGROUP") => {}
                other => other?,
            }
            if let Some(s) = snapshot {
                let _: () = con.hset_multiple(&keys.snapshot, &s.fields())?;
            }
            Ok(())
        })?;
        self.link.fresh = false;
        Ok(())
    }

    /// Runs `op`; restores the run first when the connection was replaced, and after an
    /// answer that says the broker lost it (no consumer group).
    fn call<T>(
        &mut self,
        mut op: impl FnMut(&mut redis::Connection, &RunKeys) -> redis::RedisResult<T>,
    ) -> Result<T, BrokerError> {
        for _ in 0..3 {
            let keys = self.keys.clone();
            match self.link.call(|con| op(con, &keys)) {
                Err(BrokerError::Redis { source, .. }) if source.code() == Some("NOGROUP") => {
                    self.restore()?;
                }
                result => {
                    if self.link.fresh {
                        self.restore()?;
                    }
                    return result;
                }
            }
        }
        self.restore()?;
        let keys = self.keys.clone();
        self.link.call(|con| op(con, &keys))
    }

    /// Publishes a new policy snapshot.
    pub fn publish_snapshot(&mut self, snapshot: Snapshot) -> Result<(), BrokerError> {
        let fields = snapshot.fields();
        self.snapshot = Some(snapshot);
        self.call(|con, keys| con.hset_multiple(&keys.snapshot, &fields))
    }

    /// Lets actors append `room` more transitions than the learner has consumed.
    pub fn open_room(&mut self, room: u64) -> Result<(), BrokerError> {
        let script = self.open.clone();
        self.call(|con, keys| {
            script
                .key(&keys.consumed)
                .key(&keys.limit)
                .arg(room)
                .invoke::<u64>(con)
                .map(|_| ())
        })
    }

    /// Up to `count` entries not yet acknowledged, waiting at most `block_ms` for new ones.
    pub fn read(&mut self, count: usize, block_ms: usize) -> Result<Vec<Entry>, BrokerError> {
        let pending = self.pending_first;
        let reply: StreamReadReply = self.call(|con, keys| {
            let mut opts = StreamReadOptions::default().group(GROUP, "learner").count(count);
            if !pending {
                opts = opts.block(block_ms);
            }
            let from = if pending { "0" } else { ">" };
            con.xread_options(&[&keys.transitions], &[from], &opts)
        })?;
        let entries: Vec<Entry> = reply
            .keys
            .into_iter()
            .flat_map(|k| k.ids)
            .map(|id| Entry {
                payload: match id.map.get("b") {
                    Some(redis::Value::BulkString(b)) => Some(b.clone()),
                    _ => None,
                },
                id: id.id,
            })
            .collect();
        if pending && entries.is_empty() {
            self.pending_first = false;
        }
        Ok(entries)
    }

    /// Acknowledges and deletes entries, each with the transitions it put in replay (0 for
    /// one that was dropped).
    pub fn ack(&mut self, done: &[(String, u64)]) -> Result<(), BrokerError> {
        if done.is_empty() {
            return Ok(());
        }
        let script = self.ack.clone();
        self.call(|con, keys| {
            let mut inv = script.key(&keys.transitions);
            inv.key(&keys.consumed);
            for (id, n) in done {
                inv.arg(id).arg(*n);
            }
            inv.invoke::<u64>(con).map(|_| ())
        })
    }

    /// Marks the run finished: actors stop.
    pub fn finish(&mut self) -> Result<(), BrokerError> {
        self.info.finished = true;
        self.call(|con, keys| con.hset(&keys.info, "state", "finished"))
    }
}
