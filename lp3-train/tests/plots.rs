//! `lp3 plot` draws a run's figures as SVG and PNG with the embedded font.

use lp3_train::config::{Algorithm, TrainConfig};

#[test]
fn a_p_eps_run_gets_curves_preference_and_pareto_figures() {
    let dir = std::env::temp_dir().join(format!("lp3-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.7".into()];
    cfg.steps = 60;
    cfg.log_every = 10;
    cfg.eval_episodes = 1;
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let files = lp3_train::judge::plot::plot(&dir).unwrap();
    assert_eq!(files.len(), 6, "{files:?}");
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
    assert!(curves.contains("episode return of r2") && curves.contains("threshold -0.7"));
    let pareto = std::fs::read_to_string(dir.join("plots/pareto.svg")).unwrap();
    assert!(pareto.contains("meets the constraint") && pareto.contains("90 %"));
    assert!(lp3_train::judge::plot::plot(&dir.join("missing")).is_err());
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
