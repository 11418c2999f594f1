//! `lp3 plot` draws a run's figures as SVG and PNG with the embedded font.

use lp3_train::config::{Algorithm, TrainConfig};
use std::path::Path;

/// A short LP3[MO-MPO-D] run on the toy task that logs p(ε) and evaluates the deterministic
/// policy at every step.
fn logged_every_step() -> TrainConfig {
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.7".into()];
    cfg.steps = 60;
    cfg.log_every = 1;
    cfg.eval_every = 1;
    cfg.eval_episodes = 1;
    cfg
}

/// A CSV file of the run: its header and its rows, split at the commas.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(str::to_owned).collect::<Vec<_>>());
    (lines.next().unwrap(), lines.collect())
}

/// The first column of each row: the learner steps.
fn steps(rows: &[Vec<String>]) -> Vec<usize> {
    rows.iter().map(|r| r[0].parse().unwrap()).collect()
}

#[test]
fn a_p_eps_run_gets_curves_preference_and_pareto_figures() {
    let dir = std::env::temp_dir().join(format!("lp3-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = logged_every_step();
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let files = lp3_train::judge::plot::plot(&dir).unwrap();
    assert_eq!(files.len(), 8, "{files:?}");
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        if f.extension().unwrap() == "png" {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
            assert!(bytes.len() > 5_000, "{} is nearly empty", f.display());
        } else {
            let text = String::from_utf8(bytes).unwrap();
            assert!(text.contains("<svg"), "{}", f.display());
        }
    }
    let curves = std::fs::read_to_string(dir.join("plots/curves.svg")).unwrap();
    // The rule in its legend (SVG-escaped), as `lp3 eval` judges it.
    assert!(curves.contains("episode return of r2") && curves.contains("meets r2&gt;=-0.7"));
    assert!(
        curves.contains("exploring episodes") && curves.contains("deterministic policy (eval every 1 steps)")
    );
    let pareto = std::fs::read_to_string(dir.join("plots/pareto.svg")).unwrap();
    assert!(pareto.contains("meets the constraint") && pareto.contains("90 %"));
    let heat = std::fs::read_to_string(dir.join("plots/preference-distribution.svg")).unwrap();
    assert!(
        heat.contains("over learner steps (colour: probability)"),
        "{heat}"
    );
    assert!(dir.join("plots/preference-distribution.png").exists());
    assert!(lp3_train::judge::plot::plot(&dir.join("missing")).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `preference.csv` holds every support point's probability at each metrics row, and
/// `eval.csv` the deterministic policy's return per objective at each evaluation.
#[test]
fn a_p_eps_run_logs_its_distributions_and_the_deterministic_policy() {
    let dir = std::env::temp_dir().join(format!("lp3-plot-logs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = logged_every_step();
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let (header, rows) = csv(&dir.join("preference.csv"));
    assert!(header.join(",").starts_with("steps,p/r2/"), "{header:?}");
    assert_eq!(header.len(), 1 + cfg.preference_support.len());
    assert_eq!(header[1], format!("p/r2/{}", cfg.preference_support[0]));
    let (_, metrics) = csv(&dir.join("metrics.csv"));
    assert_eq!(steps(&rows), steps(&metrics), "one row per metrics row");
    for row in &rows {
        let total: f64 = row[1..].iter().map(|p| p.parse::<f64>().unwrap()).sum();
        assert!((total - 1.0).abs() < 1e-3, "p(ε) sums to {total}: {row:?}");
    }
    let (header, rows) = csv(&dir.join("eval.csv"));
    assert_eq!(header, ["steps", "env_steps", "r1", "r2"]);
    assert_eq!(steps(&rows), (1..=cfg.steps).collect::<Vec<_>>());
    for row in &rows {
        assert!(
            row[2..].iter().all(|r| r.parse::<f32>().unwrap().is_finite()),
            "{row:?}"
        );
    }
    let mut none = cfg.clone();
    none.eval_every_episodes = 0;
    match lp3_train::run::train(&none, &dir.join("refused"), true) {
        Err(lp3_train::run::RunError::Config(e)) => assert_eq!(e.field, "eval_every_episodes"),
        other => panic!("expected a config error, got {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A resumed run keeps `preference.csv`'s and `eval.csv`'s rows up to its checkpoint (a row
/// past it, as a killed run leaves, is dropped) and writes the rest once.
#[test]
fn a_resumed_run_continues_its_preference_and_eval_logs() {
    use lp3_train::run::{train, train_or_continue};
    let dir = std::env::temp_dir().join(format!("lp3-plot-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = logged_every_step();
    let mut short = cfg.clone();
    short.steps = 30;
    train(&short, &dir, true).unwrap();
    std::fs::write(dir.join("config.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    for file in ["preference.csv", "eval.csv"] {
        let path = dir.join(file);
        let (header, _) = csv(&path);
        let stale = format!("45{}\n", ",0.5".repeat(header.len() - 1));
        let text = std::fs::read_to_string(&path).unwrap() + &stale;
        std::fs::write(&path, text).unwrap();
    }
    train_or_continue(&cfg, &dir, true).unwrap();
    let every: Vec<usize> = (1..=cfg.steps).collect();
    for file in ["preference.csv", "eval.csv"] {
        let (header, rows) = csv(&dir.join(file));
        assert_eq!(steps(&rows), every, "{file}: each step once");
        assert!(rows.iter().all(|r| r.len() == header.len()), "{file}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_constraints_get_one_pareto_figure_each_with_the_varied_percentile_named() {
    let dir = std::env::temp_dir().join(format!("lp3-plot-two-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = TrainConfig::for_task("walker-run-mo", Algorithm::MoMpoD);
    cfg.constraints = vec!["forward>=100".into(), "energy>=-1500".into()];
    cfg.steps = 3;
    cfg.batch = 16;
    cfg.replay_min = 32;
    cfg.env_steps_per_update = 2;
    cfg.actors = 0;
    cfg.policy_hidden = vec![16];
    cfg.critic_hidden = vec![16];
    cfg.action_samples = 4;
    cfg.eval_episodes = 1;
    cfg.log_every = 1;
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let files = lp3_train::judge::plot::plot(&dir).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "pareto.svg",
        "pareto.png",
        "pareto-energy.svg",
        "pareto-energy.png",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing: {names:?}");
    }
    let forward = std::fs::read_to_string(dir.join("plots/pareto.svg")).unwrap();
    let energy = std::fs::read_to_string(dir.join("plots/pareto-energy.svg")).unwrap();
    assert!(forward.contains("height vs forward") && energy.contains("height vs energy"));
    // Labels say which constraint's percentile a policy varies.
    for svg in [&forward, &energy] {
        assert!(
            svg.contains("forward 10 %") || svg.contains("forward 90 %"),
            "{svg}"
        );
        assert!(svg.contains("energy 10 %") || svg.contains("energy 90 %"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
