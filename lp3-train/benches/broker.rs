//! `cargo xtask bench broker`: the Redis transport of distributed runs on localhost, against
//! what the learner consumes.
//! 1. Transitions per second through a redis-server started here, for cartpole-swingup and
//!    humanoid-walk: 1 and 2 sender threads (encode, atomic send within the limit) and one
//!    receiver (read, decode and validate, insert into a replay buffer, acknowledge), with
//!    transitions made by real environments; beside them, what one in-process actor thread
//!    produces (environment steps and policy inference through lp3-runtime).
//! 2. The learner's updates per second on cartpole-swingup at the task defaults with 0 remote
//!    actor processes (one in-process actor thread, the default on this machine), 1 and 2
//!    (`lp3 actor`), and the transitions per second it consumes; the transport's margin is
//!    the ratio of (1) to that.
//!
//! Run after `cargo build --release -p lp3-train` (the `lp3` binary is spawned).

use lp3_broker::{ActorLink, Batch, BrokerUrl, Dims, Header, LearnerLink, RunId, RunInfo, Send};
use lp3_tests::redis_server::RedisServer;
use lp3_train::acting::snapshot_actor::SnapshotActor;
use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::distributed::remote_feed::{from_batch, to_batch};
use lp3_train::env::{EnvSpec, TaskSpec};
use lp3_train::export::export;
use lp3_train::learner::{Learner, LearnerConfig};
use lp3_train::problem::Problem;
use lp3_train::replay::{Replay, Transition};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ENTRY: usize = lp3_train::distributed::remote_feed::ENTRY_TRANSITIONS as usize;

fn main() {
    let server = RedisServer::start(&[]);
    let url = BrokerUrl::parse(&server.url(), None).unwrap();
    println!(
        "transport on localhost (redis-server {}), {ENTRY} transitions per entry",
        server.url()
    );
    println!(
        "{:<18} {:>22} {:>18} {:>18}",
        "task", "in-process thread", "broker, 1 sender", "broker, 2 senders"
    );
    let mut capacity = f64::INFINITY;
    for task in ["cartpole-swingup", "humanoid-walk"] {
        let (spec, policy) = untrained_policy(task);
        let (made, per_second) = produce(task, &policy, Duration::from_secs(2));
        let one = transport(&url, task, &spec, &made, 1);
        let two = transport(&url, task, &spec, &made, 2);
        if task == "cartpole-swingup" {
            capacity = one.min(two);
        }
        println!(
            "{task:<18} {:>14.0} trans/s {:>10.0} trans/s {:>10.0} trans/s",
            per_second, one, two
        );
    }
    println!();
    learner_rates(&server.url(), capacity);
}

/// An untrained policy of `task` exported as the learner would send it.
fn untrained_policy(task: &str) -> (EnvSpec, Vec<u8>) {
    let cfg = TrainConfig::for_task(task, Algorithm::MoMpo);
    let spec = TaskSpec::named(task).make().unwrap().spec().clone();
    let problem = Problem::new(&spec, &[], cfg.gamma).unwrap();
    let learner = Learner::new(&LearnerConfig::of(&cfg), spec.clone(), problem);
    (spec, export(&learner, task, 0, 1).unwrap())
}

/// What one in-process actor thread produces in `time`: the transitions, and their rate.
fn produce(task: &str, model: &[u8], time: Duration) -> (Vec<Transition>, f64) {
    let policy = lp3_runtime::Policy::from_bytes(model).unwrap();
    let envs = lp3_train::env::batch::Envs::make(&TaskSpec::named(task), 1).unwrap();
    let mut actor = SnapshotActor::new(envs, 5, 0.99, 1, 0.0).unwrap();
    actor.adopt(&policy);
    let (mut out, mut finished) = (Vec::new(), Vec::new());
    let start = Instant::now();
    while start.elapsed() < time {
        actor.step(&policy, &mut out, &mut finished).unwrap();
    }
    let rate = out.len() as f64 / start.elapsed().as_secs_f64();
    (out, rate)
}

fn dims(spec: &EnvSpec) -> Dims {
    Dims {
        obs: spec.obs_dim as u32,
        action: spec.action_dim as u32,
        objectives: spec.objectives.len() as u32,
    }
}

/// Transitions per second received, decoded, inserted and acknowledged in 3 s with `senders`
/// threads sending `made` over and over.
fn transport(url: &BrokerUrl, task: &str, spec: &EnvSpec, made: &[Transition], senders: usize) -> f64 {
    let run = RunId::new(&format!("bench-{task}-{senders}")).unwrap();
    let info = RunInfo {
        config: String::new(),
        session: 1,
        entry_transitions: ENTRY as u32,
        dims: dims(spec),
        finished: false,
    };
    let mut learner = LearnerLink::open(url, &run, info, true, true).unwrap();
    learner.open_room(u64::MAX / 4).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let threads: Vec<_> = (0..senders)
        .map(|s| {
            let (url, run, stop) = (url.clone(), run.clone(), stop.clone());
            let (made, d) = (made.to_vec(), dims(spec));
            std::thread::spawn(move || {
                let mut link = ActorLink::open(&url, &run, "bench", true).unwrap();
                let key = format!("bench/{s}");
                for (seq, chunk) in (0u64..).zip(made.chunks_exact(ENTRY).cycle()) {
                    if stop.load(std::sync::atomic::Ordering::Relaxed) {
                        break;
                    }
                    let header = Header {
                        run: run.to_string(),
                        actor: format!("bench-{s}"),
                        incarnation: s as u64,
                        seq,
                        snapshot_session: 1,
                        snapshot_version: 0,
                        env_steps: ENTRY as u32,
                    };
                    let bytes = to_batch(header, d, chunk, &[]).encode();
                    while link.send(&bytes, ENTRY as u64, &key, seq).unwrap() == Send::Wait {}
                }
            })
        })
        .collect();
    let mut replay = Replay::new(1_000_000);
    let (mut received, start) = (0u64, Instant::now());
    while start.elapsed() < Duration::from_secs(3) {
        let entries = learner.read(16, 20).unwrap();
        let mut done = Vec::with_capacity(entries.len());
        for e in entries {
            let b = Batch::decode(e.payload.as_deref().unwrap(), run.as_str(), dims(spec)).unwrap();
            for t in from_batch(&b) {
                replay.insert(t);
            }
            received += u64::from(b.transitions);
            done.push((e.id, u64::from(b.transitions)));
        }
        learner.ack(&done).unwrap();
    }
    let rate = received as f64 / start.elapsed().as_secs_f64();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    learner.finish().unwrap();
    for t in threads {
        t.join().unwrap();
    }
    rate
}

fn lp3_bin() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/release/lp3")
}

/// Learner updates/s on cartpole-swingup at the task defaults with 0, 1 and 2 actor processes.
fn learner_rates(url: &str, capacity: f64) {
    let root = std::env::temp_dir().join(format!("lp3-bench-broker-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let defaults = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpo);
    println!(
        "learner on cartpole-swingup at the task defaults (batch {}, {} env steps per update), 1,000 learner steps",
        defaults.batch, defaults.env_steps_per_update
    );
    println!(
        "{:<34} {:>12} {:>22} {:>22}",
        "actors", "updates/s", "consumes (trans/s)", "broker margin (×)"
    );
    for remote in [0usize, 1, 2] {
        let dir = root.join(format!("remote{remote}"));
        let _ = std::fs::remove_dir_all(&dir);
        let run = format!("bench-learner-{remote}");
        let mut cmd = Command::new(lp3_bin());
        cmd.args([
            "train",
            "--quiet",
            "--task",
            "cartpole-swingup",
            "--steps",
            "1000",
        ])
        .args(["--out", dir.to_str().unwrap()]);
        if remote > 0 {
            cmd.args(["--actors", "0", "--broker", url, "--run-id", &run]);
        }
        let mut actors: Vec<_> = (0..remote)
            .map(|i| {
                Command::new(lp3_bin())
                    .args([
                        "actor",
                        "--quiet",
                        "--broker",
                        url,
                        "--run",
                        &run,
                        "--id",
                        &format!("a{i}"),
                    ])
                    .stdout(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let status = cmd.stdout(Stdio::null()).status().unwrap();
        assert!(status.success(), "lp3 train failed");
        for a in actors.iter_mut() {
            let _ = a.wait();
        }
        let rate = updates_per_second(&dir);
        let consumes = rate * defaults.env_steps_per_update as f64;
        let label = match remote {
            0 => "0 remote (1 in-process thread)".to_owned(),
            k => format!("{k} remote process(es), no thread"),
        };
        println!(
            "{label:<34} {rate:>12.1} {consumes:>22.0} {:>22.1}",
            capacity / consumes
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// Mean `charts/SPS` of a run's metrics rows after the first (which includes the replay fill).
fn updates_per_second(dir: &Path) -> f64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "charts/SPS").unwrap();
    let rows: Vec<f64> = lines
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    rows.iter().sum::<f64>() / rows.len() as f64
}
