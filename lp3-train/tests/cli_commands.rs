//! Commands as a user runs them: `lp3 train --print-config` prints the settings `lp3 train`
//! trains with (every default filled in, taken back by `--config`); the help texts name the
//! defaults the code has; `lp3 tasks`, `lp3 rollout --actions FILE` and `lp3 export --onnx`.

use lp3_train::config::{Algorithm, TrainConfig};
use std::process::Command;

#[path = "oracle/venv.rs"]
#[allow(dead_code)] // run_oracle: this file runs a script outside tests/oracle only
mod venv;

/// Runs `lp3 ARGS`; returns (exit status, stdout, stderr).
fn lp3(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(args)
        .output()
        .expect("lp3 runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `lp3 train --task cartpole-swingup --algo mo-mpo-d --constraint C --print-config`.
fn cartpole_print_config(constraint: &str) -> (i32, String, String) {
    lp3(&[
        "train",
        "--task",
        "cartpole-swingup",
        "--algo",
        "mo-mpo-d",
        "--constraint",
        constraint,
        "--print-config",
    ])
}

#[test]
fn print_config_shows_what_train_runs_and_config_takes_it_back() {
    let constraint = "balance_velocity>=-100";
    let (code, printed, err) = cartpole_print_config(constraint);
    assert_eq!(code, 0, "{err}");
    let cfg: TrainConfig = toml::from_str(&printed).expect("the printed settings are a config file");
    let expected = TrainConfig::for_run("cartpole-swingup", Algorithm::MoMpoD, &[constraint.to_owned()]);
    assert_eq!(cfg, expected);

    // A flag overrides its default; the printed file, given back, prints itself.
    let (code, printed, err) = lp3(&[
        "train",
        "--task",
        "toy-schaffer",
        "--steps",
        "77",
        "--seed",
        "9",
        "--print-config",
    ]);
    assert_eq!(code, 0, "{err}");
    let cfg: TrainConfig = toml::from_str(&printed).unwrap();
    assert_eq!((cfg.task.as_str(), cfg.steps, cfg.seed), ("toy-schaffer", 77, 9));
    let file = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("printed-config.toml");
    std::fs::write(&file, &printed).unwrap();
    let (code, again, err) = lp3(&["train", "--config", file.to_str().unwrap(), "--print-config"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(again, printed);
    // The run the same flags train saves the settings printed.
    let run = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("printed-config-run");
    let _ = std::fs::remove_dir_all(&run);
    let (code, _, err) = lp3(&[
        "train",
        "--task",
        "toy-schaffer",
        "--steps",
        "77",
        "--seed",
        "9",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let saved: TrainConfig =
        toml::from_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(saved, cfg);

    // A config to print, not a run to resume.
    let (code, _, err) = lp3(&["train", "--resume", "x", "--print-config"]);
    assert_eq!(code, 2, "--print-config with --resume is refused: {err}");

    // What the same flags would be refused for is refused here too: an --out that holds a run
    // (unless --overwrite), a malformed broker URL.
    let toy = ["train", "--task", "toy-schaffer", "--print-config", "--out"];
    let (code, _, err) = lp3(&[&toy[..], &[run.to_str().unwrap()]].concat());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("holds a run already"), "{err}");
    let (code, _, err) = lp3(&[&toy[..], &[run.to_str().unwrap(), "--overwrite"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(run.join("config.toml").exists(), "--print-config emptied the run");
    let (code, _, err) = lp3(&[&toy[..], &["elsewhere", "--broker", "http://host:6379"]].concat());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("http://host:6379"), "{err}");
}

#[test]
fn repro_algo_is_refused_where_there_is_no_such_row() {
    let out = std::env::temp_dir().join(format!("lp3-repro-algo-{}", std::process::id()));
    let out = out.to_str().unwrap();
    let (code, _, err) = lp3(&["repro", "toy", "--algo", "ls", "--out", out]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("takes no --algo"), "{err}");
    let (code, _, err) = lp3(&["repro", "cartpole", "--algo", "mo-mpo", "--out", out]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("a control row is mo-mpo-d or ls"), "{err}");
    assert!(!std::path::Path::new(out).exists(), "refused before any work");
}

#[test]
fn help_texts_state_the_defaults_the_code_has() {
    let (code, repro, _) = lp3(&["repro", "--help"]);
    assert_eq!(code, 0);
    for (task, name) in [
        ("cartpole-swingup", "cartpole"),
        ("walker-walk", "walker"),
        ("quadruped-walk", "quadruped"),
    ] {
        let steps = TrainConfig::for_task(task, Algorithm::MoMpoD).steps;
        assert!(
            repro.contains(&format!("{name} {steps}")),
            "repro --help does not say {name} {steps}: {repro}"
        );
        let seeds = lp3_train::run::repro::control_experiment(name).unwrap().seeds;
        assert!(
            repro.contains(&format!("{name} {seeds})")) || repro.contains(&format!("{name} {seeds},")),
            "repro --help does not say {name} {seeds} seeds: {repro}"
        );
    }
    // The actor threads' defaults, as `TrainConfig::for_task` sets them.
    let (_, train, _) = lp3(&["train", "--help"]);
    let train = train.split_whitespace().collect::<Vec<_>>().join(" ");
    let toy = TrainConfig::for_task("toy-schaffer", Algorithm::Ls).actors;
    let other = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpoD).actors;
    let gym = TrainConfig::for_task("gym:Pendulum-v1", Algorithm::MoMpoD).actors;
    assert_eq!(other, gym);
    let said = format!("default: {toy} for the toy tasks, {other} for every other task");
    assert!(
        train.contains(&said),
        "train --help does not say {said:?}: {train}"
    );
    let (_, eval, _) = lp3(&["eval", "--help"]);
    assert!(
        eval.contains("[default: 10]") && eval.contains("[default: 0.1,0.5,0.9]"),
        "{eval}"
    );
    // `export` needs -o or --onnx: its usage line says so, not `[-o <OUTPUT>]`.
    let (_, export, _) = lp3(&["export", "--help"]);
    let usage = export.lines().find(|l| l.starts_with("Usage:")).unwrap();
    assert!(usage.contains("<--output <OUTPUT>|--onnx <ONNX>>"), "{usage}");
    assert!(export.contains("Example:\n  lp3 export"), "{export}");
}

/// `lp3 tasks` lists every compiled task with its objectives; `lp3 tasks NAME` gives each
/// objective's role and ranges and a constraint in the right form, which `lp3 train` accepts.
#[test]
fn tasks_lists_every_task_and_describes_one_with_a_working_constraint() {
    let (code, list, err) = lp3(&["tasks"]);
    assert_eq!(code, 0, "{err}");
    for spec in lp3_train::env::all_specs().unwrap() {
        let line = list
            .lines()
            .find(|l| l.split_whitespace().next() == Some(spec.name))
            .unwrap_or_else(|| panic!("{} is not listed: {list}", spec.name));
        assert!(line.ends_with(&spec.objectives.join(", ")), "{line}");
    }
    assert!(
        list.contains("`lp3 tasks NAME` gives each objective's range"),
        "{list}"
    );
    let (code, one, err) = lp3(&["tasks", "cartpole-swingup"]);
    assert_eq!(code, 0, "{err}");
    let objective = |name: &str| {
        one.lines()
            .find(|l| l.split_whitespace().nth(1) == Some(name))
            .unwrap_or_else(|| panic!("{name} missing: {one}"))
            .to_owned()
    };
    assert!(objective("task").contains("task reward"), "{one}");
    let cost = objective("balance_velocity");
    assert!(
        cost.contains("constrainable")
            && cost.contains("per-step reward in [-1, 0]")
            && cost.contains("episode return in [-1000, 0]"),
        "{cost}"
    );
    let example = one
        .lines()
        .find_map(|l| l.strip_prefix("constraint  ")?.split('"').nth(1))
        .unwrap_or_else(|| panic!("no example constraint: {one}"));
    assert_eq!(example, "slider_pos>=-100");
    let (code, _, err) = cartpole_print_config(example);
    assert_eq!(code, 0, "the example is refused: {err}");
    let (code, _, err) = cartpole_print_config("slider_pos>=5");
    assert_eq!(code, 2, "an unreachable constraint passes --print-config: {err}");
    for spec in [
        "cartpole-swingup,nosuch=1",
        "nosuch",
        "cartpole-swingup,objectives=task+nosuch",
    ] {
        let (code, _, err) = lp3(&["tasks", spec]);
        assert_eq!(code, 2, "lp3 tasks {spec}: {err}");
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-commands-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `lp3 rollout --actions FILE` applies the file's actions in order (clipped to the bounds, as
/// applied), and a file that is too short, has a line of the wrong length or a word that is no
/// number is refused with status 2 before any line is printed.
#[test]
fn rollout_applies_a_files_actions_and_refuses_a_bad_file() {
    let dir = tmp("rollout");
    let file = dir.join("actions.txt");
    std::fs::write(&file, "0.5\n[-0.25]\n\n2.0\n").unwrap();
    let rollout = |file: &std::path::Path, steps: &str| {
        lp3(&[
            "rollout",
            "--task",
            "cartpole-swingup",
            "--seed",
            "1",
            "--steps",
            steps,
            "--actions",
            file.to_str().unwrap(),
        ])
    };
    let (code, out, err) = rollout(&file, "3");
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4, "the reset line and 3 steps: {out}");
    let applied: Vec<serde_json::Value> = lines.iter().map(|l| l["action"].clone()).collect();
    assert_eq!(
        applied,
        [
            serde_json::json!([0.5]),
            serde_json::json!([-0.25]),
            serde_json::json!([1.0]),
            serde_json::json!([])
        ]
    );
    assert_ne!(lines[1]["qpos"], lines[0]["qpos"], "the actions moved the cart");
    for (text, steps, names) in [
        ("0.5\n0.5\n", "3", "bad.txt has 2 actions; 3 steps need 3"),
        (
            "0.5\n\n0.5 0.1\n0.5\n",
            "3",
            "bad.txt:3: 2 values; the task takes 1",
        ),
        ("0.5\nfast\n", "2", "bad.txt:2"),
        ("0.5\nNaN\n", "2", "bad.txt:2: NaN is not finite"),
    ] {
        let bad = dir.join("bad.txt");
        std::fs::write(&bad, text).unwrap();
        let (code, out, err) = rollout(&bad, steps);
        assert_eq!(code, 2, "{text:?}: {err}");
        assert!(err.contains(names), "{text:?}: {err}");
        assert!(out.is_empty(), "{text:?}: printed before refusing: {out}");
    }
}

/// `lp3 export RUN --onnx FILE` alone (no `-o`) writes a graph that onnx's full checker accepts
/// and onnxruntime runs to the actions lp3-runtime computes from the run's policy.
#[test]
fn export_writes_an_onnx_graph_onnxruntime_runs() {
    let dir = tmp("onnx");
    let run = dir.join("run");
    let (code, _, err) = lp3(&[
        "train",
        "--task",
        "toy-schaffer",
        "--algo",
        "ls",
        "--constraint",
        "r2>=-1",
        "--steps",
        "30",
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let onnx = dir.join("policy.onnx");
    let (code, _, err) = lp3(&["export", run.to_str().unwrap(), "--onnx", onnx.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::read(run.join("policy.lp3")).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let preference = policy.selector().preference().values().to_vec();
    let observations = [[0.3f32], [-1.0], [2.5]];
    let mut scratch = vec![0.0; policy.scratch_len()];
    let runtime: Vec<f32> = observations
        .iter()
        .map(|obs| {
            let mut action = [0.0f32];
            let pref = policy.preference(&preference).unwrap();
            policy.act(obs, &pref, &mut scratch, &mut action).unwrap();
            action[0]
        })
        .collect();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let request = serde_json::json!({
        "model": onnx,
        "obs": observations,
        "preference": vec![preference; observations.len()],
    });
    let answer = venv::run_script(&root.join("tests/onnx/run_onnx.py"), &request);
    for (i, expected) in runtime.iter().enumerate() {
        let got = answer["action"][i][0].as_f64().unwrap() as f32;
        assert!(
            (got - expected).abs() <= 1e-5,
            "obs {i}: onnxruntime {got}, lp3-runtime {expected}"
        );
    }
}
