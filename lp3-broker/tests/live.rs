//! The links against a real redis-server: the limit, sequence numbers, acknowledgement, and a
//! broker restarted without its data.

use lp3_broker::actor_link::append_raw;
use lp3_broker::{ActorLink, Batch, BrokerUrl, Dims, Header, LearnerLink, RunId, RunInfo, Send, Snapshot};
use lp3_tests::redis_server::RedisServer;

const DIMS: Dims = Dims {
    obs: 1,
    action: 1,
    objectives: 1,
};

fn info() -> RunInfo {
    RunInfo {
        config: "task = \"toy-schaffer\"\n".into(),
        session: 1,
        entry_transitions: 2,
        dims: DIMS,
        finished: false,
    }
}

fn batch(seq: u64) -> Vec<u8> {
    Batch {
        header: Header {
            run: "r".into(),
            actor: "a".into(),
            incarnation: 5,
            seq,
            snapshot_session: 0,
            snapshot_version: 0,
            env_steps: 2,
        },
        dims: DIMS,
        transitions: 2,
        obs: vec![0.0, 1.0],
        action: vec![0.0, 0.0],
        rewards: vec![1.0, 1.0],
        discount: vec![0.9, 0.9],
        next_obs: vec![1.0, 2.0],
        episodes: vec![],
    }
    .encode()
}

#[test]
fn the_limit_sequence_numbers_and_acks_hold_across_a_broker_restart() {
    let mut server = RedisServer::start(&[]);
    let url = BrokerUrl::parse(&server.url(), None).unwrap();
    let run = RunId::new("r").unwrap();
    let mut actor = ActorLink::open(&url, &run, "actor", true).unwrap();
    assert_eq!(actor.info().unwrap(), None, "nothing published yet");
    assert_eq!(actor.send(&batch(0), 2, "a/5", 0).unwrap(), Send::NoRun);

    let mut learner = LearnerLink::open(&url, &run, info(), true, true).unwrap();
    assert_eq!(actor.info().unwrap(), Some(Ok(info())));
    assert_eq!(actor.send(&batch(0), 2, "a/5", 0).unwrap(), Send::Wait, "limit 0");
    learner.open_room(3).unwrap();
    assert_eq!(actor.send(&batch(0), 2, "a/5", 0).unwrap(), Send::Sent);
    assert_eq!(actor.send(&batch(0), 2, "a/5", 0).unwrap(), Send::Duplicate);
    assert_eq!(actor.send(&batch(1), 2, "a/5", 1).unwrap(), Send::Sent, "2 < 3");
    assert_eq!(actor.send(&batch(2), 2, "a/5", 2).unwrap(), Send::Wait, "4 ≥ 3");

    let entries = learner.read(10, 10).unwrap();
    assert!(
        entries.is_empty(),
        "the first read returns this consumer's pending entries: none"
    );
    let entries = learner.read(10, 10).unwrap();
    assert_eq!(entries.len(), 2);
    assert_eq!(entries[0].payload.as_deref(), Some(batch(0).as_slice()));
    let done: Vec<(String, u64)> = entries.iter().map(|e| (e.id.clone(), 2)).collect();
    learner.ack(&done).unwrap();
    learner.ack(&done).unwrap();
    learner.open_room(3).unwrap();
    assert_eq!(
        actor.send(&batch(2), 2, "a/5", 2).unwrap(),
        Send::Sent,
        "limit 4 + 3 = 7"
    );

    learner
        .publish_snapshot(Snapshot {
            session: 1,
            version: 10,
            model: b"model".to_vec(),
        })
        .unwrap();
    assert_eq!(actor.snapshot_stamp().unwrap(), Some((1, 10)));

    // A foreign entry is delivered like any other: the learner decides what it is.
    append_raw(&url, &run, &[("x", b"junk")]).unwrap();

    // The broker restarts empty: both sides reconnect; the learner publishes again.
    server.stop();
    server.restart();
    assert_eq!(actor.send(&batch(3), 2, "a/5", 3).unwrap(), Send::NoRun);
    learner.open_room(3).unwrap();
    assert!(learner.reconnects() >= 1 && actor.reconnects() >= 1);
    assert_eq!(
        actor.snapshot_stamp().unwrap(),
        Some((1, 10)),
        "snapshot published again"
    );
    assert_eq!(actor.send(&batch(3), 2, "a/5", 3).unwrap(), Send::Sent);
    let entries = learner.read(10, 10).unwrap();
    assert_eq!(
        entries.len(),
        1,
        "only the entry sent after the restart: {entries:?}"
    );
    learner.finish().unwrap();
    assert!(actor.info().unwrap().unwrap().unwrap().finished);
}
