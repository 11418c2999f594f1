//! Bad input to `lp3 train` is refused before any work starts, with exit status 2 and a message
//! that names what is wrong: config files (syntax, unknown key, wrong type, out-of-range value,
//! missing file), the algorithm, the constraint, the task spec, and `--resume` on a directory
//! that is not a run, has no checkpoint, or is resumed with another `--broker` choice. Nothing
//! is written for a refused run.

use std::path::{Path, PathBuf};
use std::process::Command;

fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("cli-errors")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `lp3 train ARGS` in `cwd` and returns (exit status, stderr).
fn train(cwd: &Path, args: &[&str]) -> (i32, String) {
    let all: Vec<&str> = std::iter::once("train").chain(args.iter().copied()).collect();
    let (code, _, err) = lp3(cwd, &all);
    (code, err)
}

/// `lp3 train` refuses `args` with status 2, a message containing each of `names`, and no
/// run directory written.
fn refused(name: &str, config: Option<&str>, args: &[&str], names: &[&str]) -> String {
    let cwd = dir(name);
    if let Some(text) = config {
        std::fs::write(cwd.join("run.toml"), text).unwrap();
    }
    let mut all = args.to_vec();
    all.extend(["--out", "run"]);
    let (code, err) = train(&cwd, &all);
    assert_eq!(code, 2, "{name}: exit status {code}, stderr: {err}");
    for n in names {
        assert!(err.contains(n), "{name}: the message does not name {n:?}: {err}");
    }
    assert!(
        !cwd.join("run").exists(),
        "{name}: a refused run wrote its directory"
    );
    err
}

#[test]
fn bad_config_files_are_refused_naming_the_problem() {
    let c = ["--config", "run.toml"];
    refused("syntax", Some("steps = \n"), &c, &["run.toml", "line 1"]);
    refused(
        "unknown-key",
        Some("stepz = 10\n"),
        &c,
        &["run.toml", "unknown field `stepz`"],
    );
    refused(
        "wrong-type",
        Some("steps = \"ten\"\n"),
        &c,
        &["run.toml", "steps"],
    );
    refused(
        "out-of-range",
        Some("task = \"cartpole-swingup\"\ngamma = 1.5\n"),
        &c,
        &["gamma = 1.5", "(0, 1]"],
    );
    refused("missing-file", None, &c, &["run.toml", "No such file"]);
    refused(
        "removed-field",
        Some("task = \"cartpole-swingup\"\naction_penalty = true\n"),
        &c,
        &["action_penalty", "removed"],
    );
}

#[test]
fn bad_flags_are_refused_naming_the_problem() {
    let task = ["--task", "cartpole-swingup"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        task.iter().copied().chain(extra.iter().copied()).collect()
    };
    refused(
        "algo",
        None,
        &with(&["--algo", "mpo"]),
        &["unknown algorithm \"mpo\"", "mo-mpo-d"],
    );
    refused(
        "operator",
        None,
        &with(&["--constraint", "balance_velocity>>-100"]),
        &["balance_velocity>>-100", "no relation"],
    );
    refused(
        "threshold",
        None,
        &with(&["--constraint", "balance_velocity>=fast"]),
        &["threshold is not a number"],
    );
    // In the user's words (MO-MPO-D trains `>=` as `==`), listing only what can be constrained.
    let err = refused(
        "objective",
        None,
        &with(&["--constraint", "spin>=-100"]),
        &["\"spin>=-100\"", "balance_velocity", "slider_pos"],
    );
    assert!(!err.contains("\"task\""), "the task reward is listed: {err}");
    // Costs are -1 per violating step: a return of at most 0, at least -1000 over 1000 steps.
    for (name, constraint) in [
        ("above-range", "balance_velocity>=5"),
        ("below-range", "slider_pos<=-1001"),
        ("interval-out-of-range", "slider_pos in [1,2]"),
        ("union-out-of-range", "energy in [-3000,-2000]|[1,2]"),
    ] {
        let objective = constraint.split(['>', '<', ' ']).next().unwrap();
        refused(
            name,
            None,
            &with(&["--algo", "mo-mpo-d", "--constraint", constraint]),
            &[
                constraint,
                "cannot be met",
                &format!("{objective}'s episode return lies in [-1000, 0]"),
            ],
        );
    }
    // LP3[MO-MPO-D] trains `>=` at its boundary: one below every return is refused in the
    // user's words, not as the equality it would train.
    refused(
        "boundary-out-of-range",
        None,
        &with(&["--algo", "mo-mpo-d", "--constraint", "balance_velocity>=-2000"]),
        &[
            "\"balance_velocity>=-2000\" always holds",
            "[-1000, 0]",
            "balance_velocity==-2000",
        ],
    );
    refused(
        "task",
        None,
        &["--task", "cartpole-swing"],
        &["unknown task \"cartpole-swing\"", "lp3 tasks"],
    );
    refused(
        "task-spec",
        None,
        &["--task", "cartpole-swingup,safety=0.3"],
        &["safety=0.3", "safety_coeff=C"],
    );
    refused("no-task", None, &[], &["--task is required"]);
}

#[test]
fn resume_refuses_a_directory_that_is_not_a_run() {
    let cwd = dir("resume");
    std::fs::create_dir_all(cwd.join("not-a-run")).unwrap();
    let (code, err) = train(&cwd, &["--resume", "not-a-run"]);
    assert_eq!(code, 2, "exit status {code}: {err}");
    assert!(
        err.contains("not-a-run") && err.contains("not a run directory"),
        "{err}"
    );
    let (code, err) = train(&cwd, &["--resume", "nowhere"]);
    assert_eq!(code, 2, "exit status {code}: {err}");
    assert!(err.contains("nowhere"), "{err}");

    // A finished toy run, trained without a broker.
    let (code, err) = train(
        &cwd,
        &[
            "--task",
            "toy-schaffer",
            "--steps",
            "20",
            "--out",
            "run",
            "--quiet",
        ],
    );
    assert_eq!(code, 0, "{err}");
    // Resumed with a broker: refused before any connection (nothing listens on port 9).
    let (code, err) = train(&cwd, &["--resume", "run", "--broker", "redis://127.0.0.1:9/0"]);
    assert_eq!(code, 2, "exit status {code}: {err}");
    assert!(
        err.contains("trained without a broker") && err.contains("without --broker"),
        "{err}"
    );
    // Its settings without its checkpoint: nothing to resume.
    std::fs::create_dir_all(cwd.join("no-checkpoint")).unwrap();
    std::fs::copy(cwd.join("run/config.toml"), cwd.join("no-checkpoint/config.toml")).unwrap();
    let (code, err) = train(&cwd, &["--resume", "no-checkpoint"]);
    assert_eq!(code, 2, "exit status {code}: {err}");
    assert!(err.contains("no checkpoint to resume from"), "{err}");
}

/// A run directory is one run's: a fresh run into it is refused (its files left as they were),
/// and while a process holds its lock no other can train it, resumed or not.
#[test]
fn a_run_directory_is_trained_by_one_process_once() {
    let cwd = dir("one-run");
    let toy = [
        "--task",
        "toy-schaffer",
        "--algo",
        "ls",
        "--constraint",
        "r2>=-0.5",
        "--steps",
        "20",
        "--out",
        "run",
    ];
    let (code, err) = train(&cwd, &toy);
    assert_eq!(code, 0, "{err}");
    let config = std::fs::read(cwd.join("run/config.toml")).unwrap();
    let metrics = std::fs::read(cwd.join("run/metrics.csv")).unwrap();
    let (code, err) = train(&cwd, &toy);
    assert_eq!(code, 2, "a second fresh run into the directory: {err}");
    assert!(
        err.contains("holds a run already") && err.contains("--resume"),
        "{err}"
    );
    assert_eq!(std::fs::read(cwd.join("run/config.toml")).unwrap(), config);
    assert_eq!(std::fs::read(cwd.join("run/metrics.csv")).unwrap(), metrics);

    // This process holds the lock, as a training process would.
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(cwd.join("run/lock"))
        .unwrap();
    lock.lock().unwrap();
    let (code, err) = train(&cwd, &["--resume", "run"]);
    assert_eq!(code, 2, "resumed while another process holds the run: {err}");
    assert!(err.contains("another lp3 process is training this run"), "{err}");
    lock.unlock().unwrap();
    let (code, err) = train(&cwd, &["--resume", "run"]);
    assert_eq!(code, 0, "resumed once the lock is free: {err}");

    // --overwrite waits for the lock too, then replaces the run: a file of the old run is gone
    // and metrics.csv has one header and the new run's rows only.
    lock.lock().unwrap();
    let overwrite = [&toy[..], &["--overwrite"]].concat();
    let (code, err) = train(&cwd, &overwrite);
    assert_eq!(code, 2, "overwritten while another process holds the run: {err}");
    assert!(err.contains("another lp3 process is training this run"), "{err}");
    assert!(
        cwd.join("run/checkpoint.bin").exists(),
        "a refused overwrite deleted the run"
    );
    lock.unlock().unwrap();
    std::fs::write(cwd.join("run/left-by-the-old-run"), "x").unwrap();
    let (code, err) = train(&cwd, &overwrite);
    assert_eq!(code, 0, "--overwrite: {err}");
    assert!(!cwd.join("run/left-by-the-old-run").exists());
    let csv = std::fs::read_to_string(cwd.join("run/metrics.csv")).unwrap();
    assert_eq!(
        csv.lines().filter(|l| l.starts_with("steps,")).count(),
        1,
        "{csv}"
    );
    let rows = String::from_utf8_lossy(&metrics).lines().count();
    assert_eq!(csv.lines().count(), rows, "not one fresh run's rows: {csv}");

    // A directory with files but no run is not emptied.
    std::fs::create_dir_all(cwd.join("notes")).unwrap();
    std::fs::write(cwd.join("notes/keep.txt"), "mine").unwrap();
    let mut into_notes = overwrite.clone();
    let out = into_notes.iter().position(|a| *a == "run").unwrap();
    into_notes[out] = "notes";
    let (code, err) = train(&cwd, &into_notes);
    assert_eq!(code, 2, "--overwrite of a directory that holds no run: {err}");
    assert!(err.contains("holds files but no run"), "{err}");
    assert_eq!(
        std::fs::read_to_string(cwd.join("notes/keep.txt")).unwrap(),
        "mine"
    );
}

/// Runs `lp3 ARGS` in `cwd` and returns (exit status, stdout, stderr).
fn lp3(cwd: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn committed_policy() -> String {
    format!(
        "{}/../policies/cartpole-swingup-mpo.lp3",
        env!("CARGO_MANIFEST_DIR")
    )
}

#[test]
fn other_commands_refuse_bad_arguments_with_status_2() {
    let cwd = dir("other-commands");
    let policy = committed_policy();
    for (args, names) in [
        (
            vec!["eval", policy.as_str(), "--episodes", "0"],
            vec!["--episodes must be at least 1"],
        ),
        (
            vec!["eval", policy.as_str(), "--percentiles", "1.5"],
            vec!["percentile 1.5 is outside [0, 1]"],
        ),
        (
            vec!["rollout", "--task", "nosuch", "--steps", "1"],
            vec!["rollout takes a Control Suite task", "\"nosuch\""],
        ),
        (
            vec!["rollout", "--task", "toy-schaffer", "--steps", "1"],
            vec!["rollout takes a Control Suite task", "\"toy-schaffer\""],
        ),
        (vec!["inspect", "no-such-dir"], vec!["cannot read no-such-dir"]),
        (
            vec!["export", policy.as_str(), "-o", "no-such-dir/x.lp3"],
            vec!["no-such-dir/x.lp3"],
        ),
        (vec!["train", "--resume", "r", "--steps", "5"], vec!["--steps"]),
        (vec!["train", "--resume", "r", "--seed", "5"], vec!["--seed"]),
        (vec!["train", "--resume", "r", "--actors", "2"], vec!["--actors"]),
        (vec!["train", "--resume", "r", "--algo", "ls"], vec!["--algo"]),
        (
            vec!["train", "--resume", "r", "--task", "toy-schaffer"],
            vec!["--task"],
        ),
        (
            vec!["train", "--resume", "r", "--constraint", "r2>=-1"],
            vec!["--constraint"],
        ),
        (
            vec!["train", "--resume", "r", "--config", "c.toml"],
            vec!["--config"],
        ),
        (vec!["train", "--resume", "r", "--out", "o"], vec!["--out"]),
        (
            vec!["train", "--resume", "r", "--print-config"],
            vec!["--print-config"],
        ),
        (
            vec!["train", "--task", "toy-schaffer", "--seed", "-1"],
            vec!["invalid value '-1' for '--seed"],
        ),
        (
            vec!["train", "--task", "toy-schaffer", "--actors", "-1"],
            vec!["invalid value '-1' for '--actors"],
        ),
        (
            vec!["train", "--task", "toy-schaffer", "--steps", "-5"],
            vec!["invalid value '-5' for '--steps"],
        ),
    ] {
        let (code, _, err) = lp3(&cwd, &args);
        assert_eq!(code, 2, "{args:?}: exit status {code}, stderr: {err}");
        for n in names {
            assert!(
                err.contains(n),
                "{args:?}: the message does not name {n:?}: {err}"
            );
        }
    }
}

#[test]
fn inspect_takes_a_run_directory() {
    let cwd = dir("inspect-dir");
    std::fs::create_dir_all(cwd.join("run")).unwrap();
    std::fs::copy(committed_policy(), cwd.join("run/policy.lp3")).unwrap();
    let (code, out, err) = lp3(&cwd, &["inspect", "run"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("cartpole-swingup"), "{out}");
}

/// A closed pipe ends `lp3` quietly with status 141, as a shell reports `cat` there, not by a
/// panic (exit 101): `lp3 tasks` and `lp3 front --json` each write into a pipe whose reading end
/// was closed before they started.
#[test]
fn a_closed_pipe_ends_the_program_quietly() {
    for args in [
        vec!["tasks".to_string()],
        vec![
            "front".to_string(),
            format!(
                "{}/tests/fixtures/daa7e22-toy-run/policy.lp3",
                env!("CARGO_MANIFEST_DIR")
            ),
            "--json".to_string(),
        ],
    ] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
            .args(&args)
            .stdout(writer)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(out.status.code(), Some(141), "{args:?}: {:?}: {err}", out.status);
    }
}

/// A run that trains but whose certificate fails writes its file, marked uncertified, prints its
/// summary and exits with status 3 (Schaffer's r2 = -(a - 2)² reaches 0, the top of its range,
/// only at the action a = 2 exactly, which no support point's policy gives).
#[test]
fn a_run_whose_certificate_fails_exits_3() {
    let cwd = dir("uncertified-exit");
    let (code, out, err) = lp3(
        &cwd,
        &[
            "train",
            "--task",
            "toy-schaffer",
            "--algo",
            "mo-mpo-d",
            "--constraint",
            "r2>=0",
            "--steps",
            "60",
            "--out",
            "run",
            "--quiet",
        ],
    );
    assert_eq!(code, 3, "exit status {code}: {err}");
    assert!(
        err.contains("certification failed") && out.contains("UNCERTIFIED"),
        "{out}\n{err}"
    );
    assert!(cwd.join("run/policy.lp3").exists());
}
