//! Distributed runs on a real redis-server (started by each test on a free localhost port):
//! actors killed and restarted, the broker stopped and restarted, foreign and damaged entries,
//! a damaged snapshot, and the learner killed and resumed. Toy tasks keep each run to seconds.

use lp3_broker::actor_link::{append_raw, damage_snapshot};
use lp3_broker::{Batch, BrokerUrl, Dims, Header, LearnerLink, RunId, RunInfo, Snapshot};
use lp3_tests::redis_server::RedisServer;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lp3-broker-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A toy run of `steps` learner steps fed only by actor processes.
fn config(root: &Path, steps: usize) -> PathBuf {
    let path = root.join("run.toml");
    std::fs::write(
        &path,
        format!(
            "task = \"toy-fonseca-fleming\"\nalgo = \"mo-mpo\"\nconstraints = [\"r2>=-0.5\"]\n\
             steps = {steps}\ncheckpoint_every = 100\nlog_every = 50\neval_episodes = 1\n\
             certify_episodes = 1\nn_step = 1\nactors = 0\nenv_steps_per_update = 4\n"
        ),
    )
    .unwrap();
    path
}

fn lp3() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lp3"))
}

fn learner(url: &str, cfg: &Path, dir: &Path) -> Child {
    lp3()
        .args(["train", "--broker", url, "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn actor(url: &str, run: &str, id: &str) -> Child {
    lp3()
        .args(["actor", "--broker", url, "--run", run, "--id", id, "--envs", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until the run's metrics reach learner step `step`.
fn wait_for_step(dir: &Path, step: usize, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        assert!(child.try_wait().unwrap().is_none(), "the learner ended early");
        let rows = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
        let last = rows
            .lines()
            .last()
            .and_then(|l| l.split(',').next()?.parse::<usize>().ok());
        if last.is_some_and(|s| s >= step) {
            return;
        }
        assert!(Instant::now() < deadline, "step {step} not reached in 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child whose stderr is read as it comes, so that a test can wait for a line instead of a
/// fixed time.
struct Watched {
    child: Child,
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
    reader: std::thread::JoinHandle<()>,
}

fn watch(mut child: Child) -> Watched {
    let pipe = child.stderr.take().expect("stderr piped");
    let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let sink = stderr.clone();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
            let mut text = sink.lock().unwrap();
            text.push_str(&line);
            text.push('\n');
        }
    });
    Watched {
        child,
        stderr,
        reader,
    }
}

impl Watched {
    /// Waits (up to 60 s) until stderr holds `needle`; fails if the process ends first.
    fn wait_for(&mut self, needle: &str) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while !self.stderr.lock().unwrap().contains(needle) {
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "exited ({status}) before printing {needle:?}:\n{}",
                    self.stderr.lock().unwrap()
                );
            }
            assert!(
                Instant::now() < deadline,
                "no {needle:?} in 60 s:\n{}",
                self.stderr.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// As [`finish`]: waits for the exit, requires success, returns (stdout, stderr).
    fn finish(self, what: &str) -> (String, String) {
        let out = self.child.wait_with_output().unwrap();
        self.reader.join().unwrap();
        let err = self.stderr.lock().unwrap().clone();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{what} failed: {}\n{stdout}\n{err}",
            out.status
        );
        (stdout, err)
    }
}

fn finish(child: Child, what: &str) -> (String, String) {
    let Output {
        status,
        stdout,
        stderr,
    } = child.wait_with_output().unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&stdout).into_owned(),
        String::from_utf8_lossy(&stderr).into_owned(),
    );
    assert!(status.success(), "{what} failed: {status}\n{out}\n{err}");
    (out, err)
}

fn broker_summary(dir: &Path) -> (Value, Value) {
    let s: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (s["broker"].clone(), s)
}

/// "sent N batches" from an actor's last line.
fn sent(stderr: &str) -> u64 {
    let tail = stderr.rsplit("sent ").next().unwrap();
    tail.split_whitespace().next().unwrap().parse().unwrap()
}

/// Every actor's sent batches are accepted, lost with the broker, or left in the stream;
/// every count adds up to the totals.
fn assert_counts_add_up(broker: &Value, summary: &Value, sent_by: &[(&str, u64)]) {
    let actors = broker["actors"].as_object().unwrap();
    let field = |a: &Value, f: &str| a[f].as_u64().unwrap();
    let total = |f: &str| actors.values().map(|a| field(a, f)).sum::<u64>();
    assert_eq!(total("batches"), field(broker, "accepted"));
    assert_eq!(total("transitions"), field(broker, "transitions"));
    assert_eq!(field(broker, "env_steps"), summary["env_steps"].as_u64().unwrap());
    assert_eq!(
        field(broker, "entries"),
        field(broker, "accepted")
            + field(broker, "duplicates")
            + field(broker, "malformed")
            + field(broker, "foreign")
    );
    for (name, n) in sent_by {
        let a = &actors[*name];
        assert_eq!(
            field(a, "batches") + field(a, "lost") + field(a, "left_in_stream"),
            *n,
            "actor {name}: {a}"
        );
    }
    let inserts = summary["timing"]["limiter_inserts_samples"][0].as_u64().unwrap();
    assert_eq!(
        inserts,
        field(broker, "transitions"),
        "the replay got what the broker delivered"
    );
}

#[test]
fn an_actor_killed_mid_run_leaves_the_others_going_and_rejoins() {
    let server = RedisServer::start(&[]);
    let root = tmp("kill-actor");
    let (cfg, dir) = (config(&root, 900), root.join("run"));
    let url = server.url();
    let mut l = learner(&url, &cfg, &dir);
    let a = actor(&url, "run", "a");
    let mut b = actor(&url, "run", "b");
    wait_for_step(&dir, 200, &mut l);
    b.kill().unwrap(); // SIGKILL
    let _ = b.wait();
    wait_for_step(&dir, 400, &mut l);
    let b2 = actor(&url, "run", "b");
    finish(l, "learner");
    let (_, a_err) = finish(a, "actor a");
    let (_, b_err) = finish(b2, "restarted actor b");
    let (broker, summary) = broker_summary(&dir);
    let actor_b = &broker["actors"]["b"];
    assert_eq!(actor_b["incarnations"], 2, "{broker}");
    // The restarted process's batches were accepted: more than the first one's could be.
    assert!(
        actor_b["batches"].as_u64().unwrap() > sent(&b_err) / 2,
        "{broker}"
    );
    assert!(broker["actors"]["a"]["batches"].as_u64().unwrap() > 0);
    assert_eq!(broker["duplicates"], 0);
    assert_counts_add_up(&broker, &summary, &[("a", sent(&a_err))]);
}

#[test]
fn the_broker_stopped_and_restarted_loses_nothing_twice_and_everyone_resumes() {
    let mut server = RedisServer::start(&[]);
    let root = tmp("restart-broker");
    let (cfg, dir) = (config(&root, 900), root.join("run"));
    let url = server.url();
    let mut l = learner(&url, &cfg, &dir);
    let a = actor(&url, "run", "a");
    wait_for_step(&dir, 200, &mut l);
    let (mut l, mut a) = (watch(l), watch(a));
    server.stop();
    // Restarted only once both have seen it gone (however long that takes under load).
    l.wait_for("unreachable");
    a.wait_for("unreachable");
    server.restart();
    let (_, l_err) = l.finish("learner");
    let (_, a_err) = a.finish("actor");
    for (who, err) in [("learner", &l_err), ("actor a", &a_err)] {
        assert_eq!(err.matches("unreachable").count(), 1, "{who}:\n{err}");
        assert_eq!(err.matches("is back after").count(), 1, "{who}:\n{err}");
    }
    let (broker, summary) = broker_summary(&dir);
    assert!(broker["reconnects"].as_u64().unwrap() >= 1);
    assert_eq!(broker["duplicates"], 0, "{broker}");
    assert_counts_add_up(&broker, &summary, &[("a", sent(&a_err))]);
}

/// A valid-looking batch for `run` with `dims`.
fn batch(run: &str, dims: Dims) -> Vec<u8> {
    let n = 1;
    let (o, a, k) = (dims.obs as usize, dims.action as usize, dims.objectives as usize);
    Batch {
        header: Header {
            run: run.into(),
            actor: "intruder".into(),
            incarnation: 1,
            seq: 0,
            snapshot_session: 0,
            snapshot_version: 0,
            env_steps: 1,
        },
        dims,
        transitions: n,
        obs: vec![0.0; o],
        action: vec![0.0; a],
        rewards: vec![0.0; k],
        discount: vec![0.0],
        next_obs: vec![0.0; o],
        episodes: vec![],
    }
    .encode()
}

#[test]
fn foreign_and_malformed_entries_are_counted_and_dropped_behind_a_password() {
    let server = RedisServer::start(&["--requirepass", "s3cret"]);
    let root = tmp("malformed");
    let (cfg, dir) = (config(&root, 400), root.join("run"));
    let url = format!("redis://:s3cret@127.0.0.1:{}/0", server.port);
    let wrong = format!("redis://:wrong@127.0.0.1:{}/0", server.port);
    let refused = learner(&wrong, &cfg, &root.join("refused"))
        .wait_with_output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && err.contains("broker") && !err.contains("wrong@"),
        "{err}"
    );

    let mut l = learner(&url, &cfg, &dir);
    let a = actor(&url, "run", "a");
    wait_for_step(&dir, 100, &mut l);
    let broker_url = BrokerUrl::parse(&url, None).unwrap();
    let run = RunId::new("run").unwrap();
    let dims = Dims {
        obs: 1,
        action: 1,
        objectives: 2,
    };
    let wide = Dims { obs: 3, ..dims };
    let mut junk = batch("run", dims);
    junk[8] ^= 0xff;
    for fields in [
        vec![("x", b"no b field".as_slice())],
        vec![("b", junk.as_slice())],
        vec![("b", batch("run", wide).as_slice())],
        vec![("b", batch("another-run", dims).as_slice())],
    ] {
        append_raw(&broker_url, &run, &fields).unwrap();
    }
    let (_, l_err) = finish(l, "learner");
    let (_, a_err) = finish(a, "actor");
    let (broker, summary) = broker_summary(&dir);
    assert_eq!(broker["malformed"], 3, "{broker}");
    assert_eq!(broker["foreign"], 1, "{broker}");
    assert_eq!(l_err.matches("dropped stream entry").count(), 4, "{l_err}");
    assert!(!broker.to_string().contains("s3cret"));
    assert_counts_add_up(&broker, &summary, &[("a", sent(&a_err))]);
}

#[test]
fn an_actor_refuses_a_snapshot_whose_crc_fails_and_takes_the_next_good_one() {
    let server = RedisServer::start(&[]);
    let root = tmp("snapshot");
    // A policy of the toy task to publish.
    let cfg = config(&root, 30);
    let out = lp3()
        .args(["train", "--quiet", "--actors", "0", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(root.join("seed"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let model = std::fs::read(root.join("seed/policy.lp3")).unwrap();
    let config = std::fs::read_to_string(root.join("seed/config.toml")).unwrap();

    let url = BrokerUrl::parse(&server.url(), None).unwrap();
    let run = RunId::new("hand-made").unwrap();
    let dims = Dims {
        obs: 1,
        action: 1,
        objectives: 2,
    };
    let info = RunInfo {
        config,
        session: 7,
        entry_transitions: 8,
        dims,
        finished: false,
    };
    let mut learner = LearnerLink::open(&url, &run, info, true, true).unwrap();
    let snapshot = |version| Snapshot {
        session: 7,
        version,
        model: model.clone(),
    };
    learner.publish_snapshot(snapshot(1)).unwrap();
    damage_snapshot(&url, &run).unwrap();
    learner.open_room(1000).unwrap();
    let mut a = watch(actor(&server.url(), "hand-made", "a"));
    // Once the actor has read and refused the damaged snapshot, it must have sent nothing.
    a.wait_for("refused snapshot 1");
    assert!(learner.read(10, 10).unwrap().is_empty(), "no pending entries");
    assert!(
        learner.read(10, 10).unwrap().is_empty(),
        "nothing sent with a damaged snapshot"
    );
    learner.publish_snapshot(snapshot(2)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let entries = loop {
        let e = learner.read(10, 100).unwrap();
        if !e.is_empty() {
            break e;
        }
        assert!(Instant::now() < deadline, "nothing sent with the good snapshot");
    };
    let b = Batch::decode(entries[0].payload.as_deref().unwrap(), "hand-made", dims).unwrap();
    assert_eq!(b.header.snapshot_version, 2);
    learner.finish().unwrap();
    let (_, err) = a.finish("actor");
    assert_eq!(err.matches("refused snapshot 1").count(), 1, "{err}");
    assert!(err.contains("CRC"), "{err}");
}

#[test]
fn a_learner_killed_and_resumed_finds_its_actors_still_acting() {
    let server = RedisServer::start(&[]);
    let root = tmp("resume");
    let (cfg, dir) = (config(&root, 700), root.join("run"));
    let url = server.url();
    let mut l = learner(&url, &cfg, &dir);
    let mut a = actor(&url, "run", "a");
    wait_for_step(&dir, 300, &mut l);
    l.kill().unwrap();
    let _ = l.wait();
    std::thread::sleep(Duration::from_millis(500));
    assert!(a.try_wait().unwrap().is_none(), "the actor kept running");
    let resumed = lp3()
        .args(["train", "--broker", &url, "--resume"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (out, _) = finish(resumed, "resumed learner");
    assert!(out.contains("trained 700 learner steps"), "{out}");
    let (_, a_err) = finish(a, "actor");
    assert_eq!(
        a_err.matches("incarnation").count(),
        1,
        "one process throughout:\n{a_err}"
    );
    let (broker, _) = broker_summary(&dir);
    let counts = &broker["actors"]["a"];
    let batches = counts["batches"].as_u64().unwrap();
    let earlier = counts["earlier_session"].as_u64().unwrap();
    assert!(
        batches > earlier,
        "the actor took the resumed learner's snapshots: {counts}"
    );
}
