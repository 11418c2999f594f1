//! Runs survive: a `kill -9` at any moment loses at most the work since the last checkpoint,
//! SIGTERM stops cleanly after writing one, and `lp3 train --resume` finishes the run with
//! valid files.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "oracle/golden.rs"]
mod golden;
#[path = "oracle/venv.rs"]
mod venv;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lp3-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const STEPS: usize = 300;

/// Starts a toy run of STEPS learner steps that checkpoints every 40 steps.
fn start(root: &Path) -> (Child, PathBuf) {
    let config = root.join("run.toml");
    std::fs::write(
        &config,
        format!(
            "task = \"toy-fonseca-fleming\"\nalgo = \"mo-mpo\"\nconstraints = [\"r2>=-0.5\"]\n\
             steps = {STEPS}\ncheckpoint_every = 40\nlog_every = 10\neval_episodes = 1\nn_step = 1\n"
        ),
    )
    .unwrap();
    let dir = root.join("run");
    let child = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(["train", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (child, dir)
}

/// Waits until the run has written its `n`-th checkpoint (by the metrics rows behind it).
fn wait_for_checkpoint(dir: &Path, at_least_step: usize, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it was stopped"
        );
        let rows = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
        let last = rows
            .lines()
            .last()
            .and_then(|l| l.split(',').next()?.parse::<usize>().ok());
        if dir.join("checkpoint.bin").exists() && last.is_some_and(|s| s >= at_least_step) {
            return;
        }
        assert!(Instant::now() < deadline, "no checkpoint after 300 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A run that trained to its end: exit 0, or 3 when its certificate failed (these short toy
/// runs are not trained to certify; the file is written either way).
fn finished(status: &std::process::ExitStatus) -> bool {
    matches!(status.code(), Some(0 | 3))
}

/// Resumes and checks the finished run: every file valid, metrics rows once per step.
fn resume_and_check(dir: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .arg("train")
        .arg("--resume")
        .arg(dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(finished(&out.status), "resume failed: {stderr}");
    assert!(stderr.contains("resuming"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["learner_steps"], STEPS);
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    assert_eq!(policy.self_test(&mut scratch, &mut action).unwrap(), 16);
    golden::assert_golden_independent(&[("the resumed run's policy.lp3", &bytes)], 1e-4);
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let steps: Vec<usize> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let expected: Vec<usize> = (1..=STEPS / 10).map(|i| i * 10).collect();
    assert_eq!(steps, expected, "metrics.csv has each logged step exactly once");
    assert!(!dir.join("checkpoint.bin.tmp").exists());
    events_mirror_metrics(dir, &metrics);
    stderr
}

/// TensorBoard's own reader finds one event file in `dir` holding every numeric column of
/// `metrics` under its name, at each row's step, with the row's value: after a resume too, no
/// step twice.
fn events_mirror_metrics(dir: &Path, metrics: &str) {
    let answer = venv::run_oracle(
        "tensorboard_events.py",
        &serde_json::json!({ "dir": dir.to_str().unwrap() }),
    );
    assert_eq!(answer["files"], 1, "{answer}");
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for (c, name) in header.iter().enumerate().skip(1) {
        let expected: Vec<(i64, f32)> = rows
            .iter()
            .filter_map(|r| Some((r[0].parse().unwrap(), r[c].parse::<f32>().ok()?)))
            .collect();
        // A column with no number in any row has no scalar at all.
        let none = Vec::new();
        let got: Vec<(i64, f32)> = answer["scalars"][name]
            .as_array()
            .unwrap_or(&none)
            .iter()
            .map(|e| (e[0].as_i64().unwrap(), e[1].as_f64().unwrap() as f32))
            .collect();
        assert_eq!(got, expected, "{name}");
    }
    let critic = answer["scalars"]["losses/critic"].as_array().map_or(0, Vec::len);
    assert_eq!(critic, rows.len(), "a loss at every row");
}

/// Sends `signal` (TERM or INT) to a run and returns the learner step it reports stopping at,
/// after checking that it exits with status 1 and says so.
fn terminate(child: Child, signal: &str) -> usize {
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("interrupted at learner step"), "{stderr}");
    stderr
        .split("interrupted at learner step ")
        .nth(1)
        .and_then(|s| s.split(';').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap()
}

/// The learner step a resume started from.
fn resumed_at(stderr: &str) -> usize {
    let line = stderr.lines().find(|l| l.contains("resuming")).unwrap();
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn a_kill_9_loses_at_most_the_work_since_the_last_checkpoint() {
    let root = tmp("kill");
    let (mut child, dir) = start(&root);
    wait_for_checkpoint(&dir, 100, &mut child);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // The kill came after step 100 and checkpoints are 40 steps apart: resuming restarts
    // after the last whole one, at least step 81.
    let stderr = resume_and_check(&dir);
    let from = resumed_at(&stderr);
    assert!(from > 80 && (from - 1).is_multiple_of(40), "resumed at {from}");
    let _ = std::fs::remove_dir_all(&root);
}

/// Two processes on one run: while one trains, `lp3 train --resume` of its directory is refused
/// (status 2) naming the trainer's pid; once the trainer has stopped, the resume goes ahead.
#[test]
fn a_resume_while_another_process_trains_is_refused_naming_it() {
    let root = tmp("two-processes");
    let (mut child, dir) = start(&root);
    wait_for_checkpoint(&dir, 50, &mut child);
    let second = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .arg("train")
        .arg("--resume")
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("pid {} on ", child.id())),
        "the refusal does not name the trainer (pid {}): {stderr}",
        child.id()
    );
    terminate(child, "TERM");
    resume_and_check(&dir);
    let _ = std::fs::remove_dir_all(&root);
}

/// SIGTERM (a service manager's stop) and SIGINT (Ctrl-C) each stop the run after writing a
/// checkpoint, and the resume loses no work.
#[test]
fn sigterm_and_sigint_stop_after_writing_a_checkpoint() {
    for signal in ["TERM", "INT"] {
        let root = tmp(&format!("signal-{signal}"));
        let (mut child, dir) = start(&root);
        wait_for_checkpoint(&dir, 50, &mut child);
        let stopped = terminate(child, signal);
        let stderr = resume_and_check(&dir);
        // The checkpoint written at the signal is the one resumed from: no work lost.
        assert_eq!(resumed_at(&stderr), stopped + 1, "SIG{signal}");
        let _ = std::fs::remove_dir_all(&root);
    }
}

/// A run with its replay buffer in the checkpoints: stopped by SIGTERM and resumed, it restores
/// every transition it had collected and learns on without refilling, so it ends with exactly
/// the environment steps of the same run left alone. (Not the same bytes: the episodes in
/// progress and their preferences are drawn afresh at the resume.)
#[test]
fn with_the_replay_in_the_checkpoint_a_resume_restores_it_and_does_not_refill() {
    let root = tmp("replay");
    let config = root.join("run.toml");
    std::fs::write(
        &config,
        format!(
            "task = \"toy-fonseca-fleming\"\nalgo = \"mo-mpo-d\"\nconstraints = [\"r2>=-0.5\"]\n\
             steps = {STEPS}\ncheckpoint_every = 40\nlog_every = 10\neval_episodes = 1\nn_step = 1\n\
             checkpoint_replay = true\nactors = 0\n"
        ),
    )
    .unwrap();
    let run = |out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_lp3"))
            .args(["train", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let whole = root.join("whole");
    let out = run(&whole).wait_with_output().unwrap();
    assert!(finished(&out.status), "{}", String::from_utf8_lossy(&out.stderr));

    let dir = root.join("run");
    let mut child = run(&dir);
    wait_for_checkpoint(&dir, 50, &mut child);
    let stopped = terminate(child, "TERM");
    let stderr = resume_and_check(&dir);
    let restored: usize = stderr
        .split("restored ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no replay restored: {stderr}"));
    // n = 1: one transition per environment step; the initial fill of replay_min (256), then
    // 16 environment steps per learner step.
    assert_eq!(restored, 256 + 16 * stopped, "{stderr}");
    let summary = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    assert_eq!(
        summary(&dir)["env_steps"],
        summary(&whole)["env_steps"],
        "no refill after the resume"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_damaged_checkpoint_is_refused_by_name() {
    let root = tmp("damaged");
    let (mut child, dir) = start(&root);
    wait_for_checkpoint(&dir, 40, &mut child);
    child.kill().unwrap();
    child.wait().unwrap();
    let path = dir.join("checkpoint.bin");
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&path, bytes).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .arg("train")
        .arg("--resume")
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("not a valid checkpoint (CRC mismatch)"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A checkpoint's named parts (layout in `lp3-train/src/run/checkpoint.rs`).
fn checkpoint_parts(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut at = 12;
    let count = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    (0..count)
        .map(|_| {
            let n = u16::from_le_bytes(bytes[at..at + 2].try_into().unwrap()) as usize;
            let name = String::from_utf8(bytes[at + 2..at + 2 + n].to_vec()).unwrap();
            at += 2 + n;
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let data = bytes[at + 8..at + 8 + len].to_vec();
            at += 8 + len;
            (name, data)
        })
        .collect()
}

#[test]
fn a_learner_state_round_trips_exactly_after_learning() {
    use lp3_train::config::{Algorithm, TrainConfig};
    use lp3_train::learner::{Learner, LearnerConfig};
    use lp3_train::problem::Problem;
    use lp3_train::replay::Transition;
    use lp3_train::run::checkpoint::{self, RunState};
    use rand::SeedableRng;
    let cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
    let spec = lp3_train::env::make("toy-schaffer").unwrap().spec().clone();
    let problem = Problem::new(&spec, &["r2>=-1".parse().unwrap()], cfg.gamma).unwrap();
    let batch: Vec<Transition> = (0..32)
        .map(|i| {
            let a = -4.0 + 0.25 * i as f32;
            Transition {
                obs: vec![0.0; spec.obs_dim],
                action: vec![a],
                rewards: vec![-a * a, -(a - 2.0) * (a - 2.0)],
                discount: 0.0,
                next_obs: vec![0.0; spec.obs_dim],
            }
        })
        .collect();
    let batch: Vec<&Transition> = batch.iter().collect();
    let mut a = Learner::new(&LearnerConfig::of(&cfg), spec.clone(), problem.clone());
    // Learning steps first: Adam moments, duals, p(ε), the RNG and the step counter all move.
    for _ in 0..5 {
        a.step(&batch);
    }
    let run = RunState {
        learner_steps: 5,
        env_steps: 160,
        actor_seed: 11,
        sample_rng: rand_chacha::ChaCha12Rng::seed_from_u64(3),
        wall_seconds: 1.5,
    };
    let root = tmp("round-trip");
    let (dir_a, dir_b) = (root.join("a"), root.join("b"));
    std::fs::create_dir_all(&dir_a).unwrap();
    std::fs::create_dir_all(&dir_b).unwrap();
    checkpoint::write(&dir_a, &a, &run, None).unwrap();
    let mut cfg_b = cfg.clone();
    cfg_b.seed = 99; // different initial weights and RNG: everything must come from the file
    let mut b = Learner::new(&LearnerConfig::of(&cfg_b), spec, problem);
    let restored = checkpoint::read(&dir_a, &mut b).unwrap().expect("a checkpoint");
    assert_eq!(restored.run.learner_steps, 5);
    checkpoint::write(&dir_b, &b, &restored.run, None).unwrap();
    let file = |d: &Path| checkpoint_parts(&std::fs::read(d.join(checkpoint::FILE)).unwrap());
    let same_parts = |what: &str| {
        let (pa, pb) = (file(&dir_a), file(&dir_b));
        assert_eq!(pa.len(), pb.len());
        for ((name, x), (_, y)) in pa.iter().zip(&pb) {
            assert!(*x == *y, "part {name} differs {what}");
        }
    };
    same_parts("after a round trip");
    // The restored learner continues exactly: a fresh Adam state, lost duals or a reset RNG
    // would make these steps and the weights they leave differ.
    for _ in 0..3 {
        let (sa, sb) = (a.step(&batch), b.step(&batch));
        assert_eq!(sa.critic_loss, sb.critic_loss);
        assert_eq!(sa.improvement, sb.improvement);
        assert_eq!(sa.q_bar, sb.q_bar);
    }
    checkpoint::write(&dir_a, &a, &run, None).unwrap();
    checkpoint::write(&dir_b, &b, &run, None).unwrap();
    same_parts("after three more steps");
    let _ = std::fs::remove_dir_all(&root);
}

/// `train_or_continue` (what `lp3 repro` runs): a finished run in the directory is re-exported
/// to the same bytes without training, a stopped one resumes and finishes, and a directory
/// holding other settings is refused with the keys that differ.
#[test]
fn a_reproduction_continues_the_runs_already_in_its_directory() {
    use lp3_train::config::{Algorithm, TrainConfig};
    use lp3_train::run::{train, train_or_continue, RunError};
    let root = tmp("continue");
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.5".into()];
    (
        cfg.steps,
        cfg.checkpoint_every,
        cfg.log_every,
        cfg.eval_episodes,
        cfg.actors,
    ) = (200, 40, 10, 1, 0);

    let finished = root.join("finished");
    let first = train_or_continue(&cfg, &finished, true).unwrap();
    let bytes = std::fs::read(finished.join("policy.lp3")).unwrap();
    let metrics = std::fs::read(finished.join("metrics.csv")).unwrap();
    let again = train_or_continue(&cfg, &finished, true).unwrap();
    let same = |file: &str, bytes: &[u8]| std::fs::read(finished.join(file)).unwrap() == bytes;
    assert!(
        same("policy.lp3", &bytes),
        "a finished run exports the same file again"
    );
    assert!(
        same("metrics.csv", &metrics),
        "and leaves its metrics as they were"
    );
    assert_eq!(
        (again.learner_steps, again.env_steps),
        (first.learner_steps, first.env_steps)
    );

    // A run stopped at its checkpoint of step 120, as a reproduction killed there leaves it.
    let stopped = root.join("stopped");
    let mut short = cfg.clone();
    short.steps = 120;
    train(&short, &stopped, true).unwrap();
    std::fs::write(stopped.join("config.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    let done = train_or_continue(&cfg, &stopped, true).unwrap();
    assert_eq!(done.learner_steps, 200);
    let rows = std::fs::read_to_string(stopped.join("metrics.csv")).unwrap();
    let steps: Vec<&str> = rows
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    let expected: Vec<String> = (1..=20).map(|i| (10 * i).to_string()).collect();
    assert_eq!(steps, expected, "one metrics row per 10 steps, none repeated");

    let mut other = cfg.clone();
    (other.seed, other.batch) = (cfg.seed + 1, cfg.batch * 2);
    match train_or_continue(&other, &finished, true) {
        Err(e @ RunError::OtherRun { .. }) => {
            assert!(e.to_string().contains("other settings (batch, seed)"), "{e}")
        }
        other => panic!("expected OtherRun, got {other:?}"),
    }
    assert_eq!(
        std::fs::read(finished.join("policy.lp3")).unwrap(),
        bytes,
        "left as it was"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A run written by the version before the burn learner left (commit daa7e22, `lp3 train
/// --config train.toml` in `tests/fixtures/daa7e22-toy-run/`): its `config.toml` names the
/// removed fields at their old defaults and its checkpoint is that version's. It resumes: the
/// restored learner, certified and exported again, writes the very `policy.lp3` that version
/// wrote, plus the certification record that version's format did not have; and the run
/// trains on from its checkpoint when given more steps.
#[test]
fn a_run_of_the_version_before_issue_29_resumes() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/daa7e22-toy-run");
    let dir = tmp("daa7e22-run");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for file in ["config.toml", "checkpoint.bin", "metrics.csv"] {
        std::fs::copy(fixture.join(file), dir.join(file)).unwrap();
    }
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(
        config.contains("host_learner = true"),
        "the fixture predates the removal"
    );
    let first = lp3_train::run::resume(&dir, true).unwrap();
    let old = std::fs::read(fixture.join("policy.lp3")).unwrap();
    let new = std::fs::read(dir.join("policy.lp3")).unwrap();
    let mut model = lp3_model_format::decode(&new).unwrap();
    assert_eq!(
        model.certification.name(),
        first.certified,
        "the file records the summary's verdict"
    );
    assert!(model.certification.check().is_some());
    model.certification = lp3_model_format::Certification::NotChecked;
    assert!(
        lp3_model_format::encode(&model).unwrap() == old,
        "another policy.lp3 (beyond the certification record)"
    );
    std::fs::write(
        dir.join("config.toml"),
        config.replace("steps = 40", "steps = 60"),
    )
    .unwrap();
    let summary = lp3_train::run::resume(&dir, true).unwrap();
    assert_eq!(summary.learner_steps, 60);
    assert!(
        std::fs::read(dir.join("policy.lp3")).unwrap() != old,
        "it trained on"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
