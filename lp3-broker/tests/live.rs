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

/// A CA and a localhost certificate it signed, made with the openssl command.
fn certificates(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let openssl = |args: &[&str]| {
        let out = std::process::Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl is not installed: run `cargo xtask setup`");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let days = ["-days", "2"];
    openssl(
        &[
            &[
                "req",
                "-x509",
                "-newkey",
                "rsa:2048",
                "-nodes",
                "-keyout",
                "ca.key",
                "-out",
                "ca.pem",
                "-subj",
                "/CN=lp3 test CA",
            ][..],
            &days,
        ]
        .concat(),
    );
    openssl(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=localhost",
    ]);
    std::fs::write(dir.join("ext.cnf"), "subjectAltName=DNS:localhost,IP:127.0.0.1\n").unwrap();
    openssl(
        &[
            &[
                "x509",
                "-req",
                "-in",
                "server.csr",
                "-CA",
                "ca.pem",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-out",
                "server.pem",
                "-extfile",
                "ext.cnf",
            ][..],
            &days,
        ]
        .concat(),
    );
    (dir.join("ca.pem"), dir.join("server.pem"), dir.join("server.key"))
}

#[test]
fn tls_with_a_private_ca_and_a_password() {
    let dir = std::env::temp_dir().join(format!("lp3-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (ca, cert, key) = certificates(&dir);
    let server = RedisServer::start_tls(&cert, &key, &["--requirepass", "pw"]);
    let url = format!("rediss://:pw@localhost:{}/0", server.port);
    let run = RunId::new("r").unwrap();

    let system_roots = BrokerUrl::parse(&url, None).unwrap();
    let e = LearnerLink::open(&system_roots, &run, info(), true, true)
        .err()
        .expect("unknown CA accepted");
    assert!(!e.to_string().contains(":pw@"), "{e}");
    let plain = BrokerUrl::parse(&format!("redis://:pw@localhost:{}/0", server.port), None).unwrap();
    assert!(
        LearnerLink::open(&plain, &run, info(), true, true).is_err(),
        "plain TCP to a TLS port"
    );

    let url = BrokerUrl::parse(&url, Some(std::fs::read(&ca).unwrap())).unwrap();
    let mut learner = LearnerLink::open(&url, &run, info(), true, true).unwrap();
    learner.open_room(10).unwrap();
    let mut actor = ActorLink::open(&url, &run, "actor", true).unwrap();
    assert_eq!(actor.send(&batch(0), 2, "a/5", 0).unwrap(), Send::Sent);
    let _ = learner.read(10, 10).unwrap();
    let entries = learner.read(10, 10).unwrap();
    assert_eq!(entries.len(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}
