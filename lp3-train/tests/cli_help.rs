//! What `lp3 --help` and `lp3 train --print-config` promise: the settings printed are the ones
//! `lp3 train` trains with (every default filled in, taken back by `--config`), and the help
//! texts name the defaults the code has.

use lp3_train::config::{Algorithm, TrainConfig};
use std::process::Command;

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

#[test]
fn print_config_shows_what_train_runs_and_config_takes_it_back() {
    let constraint = "balance_velocity>=-100";
    let (code, printed, err) = lp3(&[
        "train",
        "--task",
        "cartpole-swingup",
        "--algo",
        "mo-mpo-d",
        "--constraint",
        constraint,
        "--print-config",
    ]);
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

    // Nothing was trained: no run directory under the default runs/.
    let (code, _, err) = lp3(&["train", "--resume", "x", "--print-config"]);
    assert_eq!(code, 2, "--print-config with --resume is refused: {err}");
}

#[test]
fn help_texts_state_the_defaults_the_code_has() {
    let (code, repro, _) = lp3(&["repro", "--help"]);
    assert_eq!(code, 0);
    for (task, name) in [("cartpole-swingup", "cartpole"), ("walker-walk", "walker")] {
        let steps = TrainConfig::for_task(task, Algorithm::MoMpoD).steps;
        assert!(
            repro.contains(&format!("{name} {steps}")),
            "repro --help does not say {name} {steps}: {repro}"
        );
    }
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
    let train = |constraint: &str| {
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
    };
    let (code, _, err) = train(example);
    assert_eq!(code, 0, "the example is refused: {err}");
    let (code, _, err) = train("slider_pos>=5");
    assert_eq!(code, 2, "an unreachable constraint passes --print-config: {err}");
    let (code, _, err) = lp3(&["tasks", "cartpole-swingup,nosuch=1"]);
    assert_eq!(code, 2, "{err}");
}
