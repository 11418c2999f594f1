//! Training on a Gymnasium environment of the test's own, written into a temporary module and
//! named `gym:lp3_test_envs:Point-v0` (a constrained problem with a known optimum): inline, with
//! an actor thread while the env fails, and fed by a remote `lp3 actor` over a real Redis.

use lp3_tests::redis_server::RedisServer;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lp3-gym-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The test's own Gymnasium module, written into `dir`.
fn write_module(dir: &Path) {
    std::fs::write(
        dir.join("lp3_test_envs.py"),
        include_str!("../../lp3-env/tests/gym/lp3_test_envs.py"),
    )
    .unwrap();
}

/// `lp3` with the module's folder on the workers' PYTHONPATH.
fn lp3(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lp3"));
    c.env("PYTHONPATH", dir);
    c
}

/// A config for Point-v0 (LP3[MO-MPO] unless `extra` says otherwise).
fn config(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(
        &path,
        format!(
            "task = \"gym:lp3_test_envs:Point-v0\"\n\
             replay_min = 400\neval_every = 0\neval_episodes = 4\nbatch = 128\n\
             policy_hidden = [32, 32]\ncritic_hidden = [64, 64]\n\
             preference_fitness = \"episodes\"\nfitness_every = 100\nfitness_episodes = 4\n{extra}"
        ),
    )
    .unwrap();
    path
}

/// `lp3 train --quiet [EXTRA…] --config CFG --out RUN` with the module's folder on the
/// workers' PYTHONPATH.
fn train(dir: &Path, cfg: &Path, run: &Path, extra: &[&str]) -> Command {
    let mut c = lp3(dir);
    c.args(["train", "--quiet"])
        .args(extra)
        .arg("--config")
        .arg(cfg)
        .arg("--out")
        .arg(run);
    c
}

fn finish(out: Output, what: &str) -> (String, String) {
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(
        out.status.success(),
        "{what} failed: {}\n{stdout}\n{stderr}",
        out.status
    );
    (stdout, stderr)
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

/// The evaluated policy's (task, cost) returns.
fn returns(s: &serde_json::Value) -> (f64, f64) {
    let r = &s["evaluation"]["policies"][0]["returns"];
    (
        r["task"].as_f64().unwrap(),
        r["-info:speed_cost"].as_f64().unwrap(),
    )
}

/// LP3[MO-MPO] trained at the constraint's boundary (`== -2.5`) reaches the known optimum:
/// the cost within 0.5 of -2.5, the task on the front `sqrt(10 |cost|)` within 5 % and within
/// 20 % of the optimum's 5.
#[test]
fn mo_mpo_reaches_the_known_constrained_optimum_of_a_users_gym_env() {
    let dir = tmp("optimum");
    write_module(&dir);
    let cfg = config(
        &dir,
        "algo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost==-2.5\"]\nsteps = 9000\nactors = 0\nenv_steps_per_update = 4\nseed = 1\n",
    );
    let run = dir.join("run");
    let out = train(&dir, &cfg, &run, &[]).output().unwrap();
    finish(out, "lp3 train");
    let s = summary(&run);
    assert_eq!(s["task"], "gym:lp3_test_envs:Point-v0");
    let (task, cost) = returns(&s);
    assert!(
        (cost + 2.5).abs() <= 0.5,
        "cost {cost} is not within 0.5 of -2.5 (task {task})"
    );
    let front = (10.0 * cost.abs()).sqrt();
    assert!(
        task >= 0.95 * front,
        "task {task} is below the front's {front} at cost {cost}"
    );
    assert!(task >= 4.0, "task {task} is more than 20 % below the optimum's 5");
    // The exported file names the task and its objectives; `lp3 eval` steps the Python env.
    let out = lp3(&dir)
        .args(["eval"])
        .arg(&run)
        .args(["--episodes", "2"])
        .output()
        .unwrap();
    let (stdout, _) = finish(out, "lp3 eval");
    assert!(stdout.contains("-info:speed_cost"), "{stdout}");
}

/// A constraint on a negated `info` objective starts with a hyphen, and the flag takes it.
#[test]
fn a_constraint_flag_takes_a_negated_info_objective() {
    let dir = tmp("hyphen");
    write_module(&dir);
    let out = lp3(&dir)
        .args([
            "train",
            "--task",
            "gym:lp3_test_envs:Point-v0",
            "--algo",
            "mo-mpo",
        ])
        .args(["--constraint", "-info:speed_cost>=-2.5", "--print-config"])
        .output()
        .unwrap();
    let (stdout, _) = finish(out, "lp3 train --print-config");
    assert!(
        stdout.contains(r#"constraints = ["-info:speed_cost>=-2.5"]"#),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Ctrl-C in a terminal signals the whole foreground process group: lp3 stops after writing a
/// checkpoint, its workers (in their own group) are not killed under it, and the resume
/// finishes the run.
#[test]
fn ctrl_c_to_the_process_group_stops_a_gym_run_at_a_checkpoint() {
    use std::os::unix::process::CommandExt;
    let dir = tmp("ctrl-c");
    write_module(&dir);
    let cfg = config(
        &dir,
        "algo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\nsteps = 3000\nactors = 0\n\
         env_steps_per_update = 4\ncheckpoint_every = 200\nlog_every = 100\nseed = 1\n",
    );
    let run = dir.join("run");
    let mut child = train(&dir, &cfg, &run, &[])
        .process_group(0) // as a shell puts a foreground job in a group of its own
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    // Past a checkpoint and a fitness measurement (every 100 steps), so that both the training
    // env's worker and the measuring one are running.
    while !(run.join("checkpoint.bin").exists()
        && std::fs::read_to_string(run.join("metrics.csv")).is_ok_and(|m| m.lines().count() > 3))
    {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(std::time::Instant::now() < deadline, "no checkpoint in 300 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let group = format!("-{}", child.id());
    let sent = Command::new("kill").args(["-INT", "--", &group]).status();
    assert!(sent.unwrap().success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("interrupted at learner step"), "{stderr}");
    for bad in ["KeyboardInterrupt", "fault", "died"] {
        assert!(!stderr.contains(bad), "{bad} in:\n{stderr}");
    }
    let stopped: usize = stderr
        .split("interrupted at learner step ")
        .nth(1)
        .and_then(|s| s.split(';').next()?.trim().parse().ok())
        .unwrap();
    let out = lp3(&dir).arg("train").arg("--resume").arg(&run).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // 0, or 3 where the run's certificate failed (this short run is not trained to certify).
    assert!(matches!(out.status.code(), Some(0 | 3)), "{stderr}");
    assert!(
        stderr.contains(&format!("at learner step {}", stopped + 1)),
        "{stderr}"
    );
    assert_eq!(summary(&run)["learner_steps"], 3000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A second signal ends a run at once, where the first cannot reach the loop: here the env's
/// step sleeps 30 s (within its timeout), so the stop flag would be read only after it.
#[test]
fn a_second_ctrl_c_ends_a_run_stuck_in_a_slow_step_at_once() {
    let dir = tmp("second-signal");
    write_module(&dir);
    let path = dir.join("slow.toml");
    std::fs::write(
        &path,
        "task = \"gym:lp3_test_envs:Walk-v0\"\nalgo = \"mo-mpo\"\n\
         constraints = [\"-info:speed_cost>=-2.5\"]\nsteps = 1000\nactors = 0\nreplay_min = 400\n\
         [gym]\nstep_timeout_s = 120.0\n[gym.make]\nfault = \"sleep\"\nat = 5\n",
    )
    .unwrap();
    let mut child = train(&dir, &path, &dir.join("run"), &[])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The probe (no seed, so no fault) and start-up take a few seconds; the first training
    // episode (seeded) then sleeps in its fifth step.
    std::thread::sleep(std::time::Duration::from_secs(10));
    assert!(child.try_wait().unwrap().is_none(), "the run ended early");
    for _ in 0..2 {
        let sent = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        assert!(sent.unwrap().success());
        std::thread::sleep(std::time::Duration::from_millis(300));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    // Ended by the second signal, not by the loop after the step returned.
    assert!(!stderr.contains("interrupted at learner step"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// An actor thread steps the env while it fails once with NaN: the fault is reported by name,
/// the worker restarted, no broken transition reaches the replay (the losses stay finite, or the
/// run would stop), and the run finishes.
#[test]
fn an_actor_thread_trains_through_a_failing_worker() {
    let dir = tmp("thread");
    write_module(&dir);
    // Actor thread 1 of seed 5 resets with seeds from 5 * 1_000_003 + 1e9 + 1: the second
    // episode breaks at its 4th step.
    let cfg = config(
        &dir,
        "algo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\nsteps = 600\nactors = 1\nenv_steps_per_update = 2\nseed = 5\n\
         [gym.make]\nfault = \"nan\"\nat = 4\nfault_seed = 1005000017\n",
    );
    let run = dir.join("run");
    let out = train(&dir, &cfg, &run, &[]).output().unwrap();
    let (_, stderr) = finish(out, "lp3 train");
    assert!(
        stderr.contains("worker fault 1 of 3 in a row, restarting the worker; its 2 episodes in progress are dropped: non-finite value (env"),
        "{stderr}"
    );
    let s = summary(&run);
    assert_eq!(s["learner_steps"], 600);
    assert_eq!(s["dropped_episodes"], 2, "the worker's two episodes in progress");
    let (task, cost) = returns(&s);
    assert!(task.is_finite() && cost.is_finite());
}

/// A config whose Module 2 measures 4 episodes every 100 learner steps on `Walk-v0` with
/// episodes that end at different steps (1 + seed % 4) and raise if stepped past their end,
/// and that fails at the second step of the last episode of the measurement at learner step 200
/// (its episodes reset with seeds 3e9 + 200 + e; the last runs 4 steps): only once with `once`
/// (the file the fault creates), else on every attempt.
fn measuring_config(dir: &Path, once: Option<&Path>) -> PathBuf {
    let cfg = dir.join("measuring.toml");
    let once = once.map_or(String::new(), |p| format!("once = {:?}\n", p.to_str().unwrap()));
    std::fs::write(
        &cfg,
        format!(
            "task = \"gym:lp3_test_envs:Walk-v0\"\nalgo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\n\
             steps = 300\nactors = 0\nseed = 2\nreplay_min = 200\neval_every = 0\neval_episodes = 2\n\
             batch = 64\npolicy_hidden = [16]\ncritic_hidden = [16]\n\
             preference_fitness = \"episodes\"\nfitness_every = 100\nfitness_episodes = 4\n\
             [gym.make]\nshort = true\nstrict = true\nfault = \"raise\"\nat = 2\nfault_seed = 3000000203\n{once}"
        ),
    )
    .unwrap();
    cfg
}

/// Module 2's measuring episodes run together in one worker: episodes that end at different
/// steps are not stepped past their end, and a worker fault in a measurement restarts the
/// worker and the measurement, and the run goes on.
#[test]
fn measuring_episodes_of_different_lengths_run_together_through_a_worker_fault() {
    let dir = tmp("measuring");
    write_module(&dir);
    let once = dir.join("fault-fired");
    let run = dir.join("run");
    let out = train(&dir, &measuring_config(&dir, Some(&once)), &run, &[])
        .output()
        .unwrap();
    let (_, stderr) = finish(out, "lp3 train");
    assert!(once.exists(), "the fault did not fire: {stderr}");
    assert!(
        stderr.contains(
            "worker fault 1 of 3 in a row, restarting the worker; its 4 episodes in progress are dropped"
        ),
        "{stderr}"
    );
    assert_eq!(stderr.matches("worker fault").count(), 1, "{stderr}");
    assert_eq!(summary(&run)["learner_steps"], 300);
}

/// A measurement that a fault drops on every attempt ends the run after the task's
/// `max_faults` attempts (3), naming it, where it would otherwise start over for ever: each
/// attempt steps successfully before it fails, so the worker's own count in a row restarts.
#[test]
fn a_measurement_dropped_on_every_attempt_ends_the_run() {
    let dir = tmp("measuring-fails");
    write_module(&dir);
    let out = train(&dir, &measuring_config(&dir, None), &dir.join("run"), &[])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(
            "the deterministic policy's episodes were dropped by a worker fault 3 times in a row; the last:"
        ),
        "{stderr}"
    );
    let last = stderr.split("the last:").nth(1).unwrap_or_default();
    assert!(last.contains("the test env failed on purpose"), "{stderr}");
}

/// A worker fault inside `reset` (here the 3rd reset of an env, mid-run, once) restarts the
/// worker as a fault in a step does, with the episodes in progress dropped, and the run goes
/// on: on the learner's thread (`actors = 0`) and on an actor thread.
#[test]
fn a_run_trains_through_a_worker_that_fails_in_a_reset() {
    for actors in [0, 1] {
        let dir = tmp(&format!("reset-fault-{actors}"));
        write_module(&dir);
        let once = dir.join("fault-fired");
        let cfg = dir.join("reset-fault.toml");
        std::fs::write(
            &cfg,
            format!(
                "task = \"gym:lp3_test_envs:Walk-v0\"\nalgo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\n\
                 steps = 600\nactors = {actors}\nenv_steps_per_update = 2\nseed = 5\nreplay_min = 200\neval_every = 0\n\
                 eval_episodes = 2\nbatch = 64\npolicy_hidden = [16]\ncritic_hidden = [16]\n\
                 [gym.make]\nfault = \"reset\"\nat = 3\nonce = {:?}\n",
                once.to_str().unwrap()
            ),
        )
        .unwrap();
        let run = dir.join("run");
        let out = train(&dir, &cfg, &run, &[]).output().unwrap();
        let (_, stderr) = finish(out, &format!("lp3 train (actors = {actors})"));
        assert!(
            once.exists(),
            "actors = {actors}: the fault did not fire: {stderr}"
        );
        assert!(
            stderr.contains("worker fault 1 of 3 in a row, restarting the worker"),
            "{stderr}"
        );
        assert!(
            stderr.contains("the test env's reset failed on purpose"),
            "{stderr}"
        );
        assert_eq!(stderr.matches("worker fault").count(), 1, "{stderr}");
        assert_eq!(summary(&run)["learner_steps"], 600);
    }
}

/// A remote `lp3 actor` builds the same env from the run's config (the `[gym.make]` keywords
/// travel with it) and feeds the learner through the broker.
#[test]
fn a_remote_actor_trains_a_gym_task() {
    let dir = tmp("remote");
    write_module(&dir);
    let server = RedisServer::start(&[]);
    let url = format!("redis://127.0.0.1:{}/0", server.port);
    let cfg = config(
        &dir,
        "algo = \"mo-mpo\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\nsteps = 300\nactors = 0\nenv_steps_per_update = 2\nseed = 2\n\
         log_every = 50\ncheckpoint_every = 100\n[gym.make]\nfault = \"none\"\n",
    );
    let run = dir.join("run");
    let learner = train(&dir, &cfg, &run, &["--broker", &url])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let actor = lp3(&dir)
        .args([
            "actor", "--broker", &url, "--run", "run", "--id", "a1", "--envs", "2",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    finish(learner.wait_with_output().unwrap(), "the learner");
    finish(actor.wait_with_output().unwrap(), "the actor");
    let s = summary(&run);
    assert_eq!(s["learner_steps"], 300);
    let feed = &s["broker"];
    assert!(
        feed["accepted"].as_u64().unwrap_or(0) > 0,
        "no entry accepted: {feed}"
    );
}

/// LP3[MO-MPO-D] on the user's env: `lp3 front` evaluates every support point of p(ε) through
/// the Python env, and `lp3 pil` flies the policy on the emulated Cortex-M4F while the Python
/// env steps here, one frame each way per step.
#[test]
fn front_and_pil_run_a_gym_policy() {
    let dir = tmp("front-pil");
    write_module(&dir);
    let cfg = config(
        &dir,
        "algo = \"mo-mpo-d\"\nconstraints = [\"-info:speed_cost>=-2.5\"]\nsteps = 1000\nactors = 0\nenv_steps_per_update = 4\nseed = 3\n",
    );
    let run = dir.join("run");
    let out = train(&dir, &cfg, &run, &[]).output().unwrap();
    // Certified or not (exit 3), the run exports its policy.
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = lp3(&dir)
        .args(["front"])
        .arg(&run)
        .args(["--episodes", "2", "--json"])
        .output()
        .unwrap();
    let (stdout, _) = finish(out, "lp3 front");
    let front: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let points = front["points"].as_array().unwrap();
    assert_eq!(points.len(), 7, "one point per support point: {stdout}");
    assert_eq!(
        front["objectives"],
        serde_json::json!(["task", "-info:speed_cost"])
    );
    std::env::set_var("PYTHONPATH", &dir);
    let pil = lp3_train::judge::pil::PilConfig {
        policy: run.join("policy.lp3"),
        firmware: lp3_tests::pil_firmware::image().clone(),
        task: None,
        percentile: None,
        switches: Vec::new(),
        steps: None,
        seed: 1,
        faults: Vec::new(),
        deadline_ms: Some(200),
    };
    let (summary, records) = lp3_train::judge::pil::run(&pil).unwrap();
    assert_eq!(records.len(), 10, "one whole episode of the Python env");
    assert!(summary.returns["task"].is_finite() && summary.returns["-info:speed_cost"] <= 0.0);
}
