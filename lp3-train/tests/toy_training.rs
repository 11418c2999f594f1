//! End-to-end training on the toy domains (CI-sized): the constrained optimum is reached, the
//! same seed gives the same bytes, and the CLI refuses bad input with exit status 2.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::env::toy::Function;
use std::path::PathBuf;
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn mo_mpo_reaches_the_constrained_optimum_on_fonseca_fleming() {
    let beta = -0.5;
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpo);
    cfg.constraints = vec![format!("r2>={beta}")];
    cfg.steps = 1500;
    cfg.seed = 1;
    let dir = tmp("ff-mo-mpo");
    let summary = lp3_train::run::train(&cfg, &dir, true).unwrap();
    let (_, optimum) = Function::FonsecaFleming.constrained_optimum(beta);
    let policy = &summary.evaluation.policies[0];
    let (r1, r2) = (policy.returns["r1"], policy.returns["r2"]);
    assert!(
        (r1 - optimum[0]).abs() <= 0.05,
        "r1 {r1} vs optimum {}",
        optimum[0]
    );
    assert!(
        r2 >= beta - 0.02,
        "r2 {r2} violates r2 >= {beta} beyond the 0.02 tolerance"
    );
    for file in ["config.toml", "metrics.csv", "policy.lp3", "summary.json"] {
        assert!(dir.join(file).exists(), "{file} missing");
    }
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 1500 / cfg.log_every);
    assert!(metrics
        .lines()
        .next()
        .unwrap()
        .starts_with("steps,env_steps,return/r1,return/r2,q_bar/r2"));
}

#[test]
fn the_same_seed_gives_the_same_policy_file() {
    let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-2".into()];
    cfg.steps = 40;
    cfg.log_every = 20;
    cfg.seed = 7;
    let a = tmp("det-a");
    let b = tmp("det-b");
    lp3_train::run::train(&cfg, &a, true).unwrap();
    lp3_train::run::train(&cfg, &b, true).unwrap();
    let (fa, fb) = (
        std::fs::read(a.join("policy.lp3")).unwrap(),
        std::fs::read(b.join("policy.lp3")).unwrap(),
    );
    assert_eq!(fa, fb, "same seed and config must give byte-identical policy.lp3");
    cfg.seed = 8;
    let c = tmp("det-c");
    lp3_train::run::train(&cfg, &c, true).unwrap();
    assert_ne!(std::fs::read(c.join("policy.lp3")).unwrap(), fa);
}

/// The learner's thread count splits work, never a float reduction: one, two and three
/// threads give the same policy file (MO-MPO-D, so Module 2's Q̄ is split too).
#[test]
fn the_learner_thread_count_does_not_change_the_policy_file() {
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec!["r2>=-0.5".into()];
    cfg.steps = 60;
    cfg.log_every = 30;
    cfg.seed = 3;
    let mut files = Vec::new();
    for threads in [1, 2, 3] {
        cfg.learner_threads = threads;
        let dir = tmp(&format!("threads-{threads}"));
        lp3_train::run::train(&cfg, &dir, true).unwrap();
        files.push(std::fs::read(dir.join("policy.lp3")).unwrap());
    }
    assert!(files[0] == files[1], "2 learner threads gave other bytes than 1");
    assert!(files[0] == files[2], "3 learner threads gave other bytes than 1");
}

fn lp3(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_cli_trains_exports_inspects_evaluates_and_refuses_bad_input() {
    let dir = tmp("cli-run");
    let d = dir.to_str().unwrap();
    let (code, out, err) = lp3(&[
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
        d,
        "--quiet",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let file = dir.join("copy.lp3");
    let (code, _, err) = lp3(&["export", d, "-o", file.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let (code, out, _) = lp3(&["inspect", file.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["task"], "toy-schaffer");
    assert_eq!(j["algorithm"], "ls");
    assert_eq!(j["self_test"], "16 golden cases bit-exact");
    let (code, out, _) = lp3(&["eval", d, "--episodes", "2", "--json"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let p = &j["policies"][0];
    assert!(p["returns"]["r1"].is_number() && p["preference"]["r2"].is_number());
    assert_eq!(p["episodes"], 2);
    for name in ["r1", "r2"] {
        let sd = p["std_devs"][name].as_f64().unwrap();
        assert!(sd.is_finite() && sd >= 0.0, "{name}: {sd}");
    }
    let (code, text, _) = lp3(&["eval", d, "--episodes", "2"]);
    assert_eq!(code, 0);
    let f32_of = |v: &serde_json::Value| v.as_f64().unwrap() as f32;
    let r1 = format!(
        "r1 {:.3} ± {:.3}",
        f32_of(&p["returns"]["r1"]),
        f32_of(&p["std_devs"]["r1"])
    );
    assert!(
        text.contains("over 2 episodes") && text.contains(&r1),
        "{r1} not in {text}"
    );
    assert_eq!(p["constraints"][0]["objective"], "r2");
    assert_eq!(p["constraints"][0]["threshold"], -1.0);
    assert_eq!(p["constraints"][0]["rule"], ">=-1");
    // Bad input: a corrupted file, a missing file, an unknown task, a bad constraint.
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    let bad = dir.join("bad.lp3");
    std::fs::write(&bad, &bytes).unwrap();
    for args in [
        vec!["inspect", bad.to_str().unwrap()],
        vec!["eval", bad.to_str().unwrap()],
        vec!["inspect", "/nonexistent.lp3"],
    ] {
        let (code, out, err) = lp3(&args);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert_eq!(err.lines().count(), 1, "one-line error: {err}");
        assert!(err.starts_with("error: "), "{err}");
        assert!(!err.contains("panicked"));
    }
    let (code, _, err) = lp3(&["train", "--task", "no-such-task", "--steps", "1", "--out", d]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown task"), "{err}");
    let (code, _, err) = lp3(&[
        "train",
        "--task",
        "toy-schaffer",
        "--constraint",
        "r3>=1",
        "--out",
        d,
    ]);
    assert_eq!(code, 2, "{err}");
    // The objectives a constraint can name: r1 is the task reward.
    assert!(
        err.contains("r3") && err.contains("can constrain [\"r2\"]"),
        "{err}"
    );
    let (code, _, err) = lp3(&[
        "train",
        "--task",
        "toy-schaffer",
        "--constraint",
        "r2>=abc",
        "--out",
        d,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not a number"), "{err}");
}

/// A certification constraint on an objective the run does not constrain is refused before
/// training, with exit status 2.
#[test]
fn the_cli_refuses_a_certification_constraint_on_an_unconstrained_objective() {
    let dir = tmp("cli-certify");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    let config = dir.join("certify.toml");
    std::fs::write(&config, "certify_constraints = [\"r1>=-1\"]\n").unwrap();
    let (code, _, err) = lp3(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--task",
        "toy-schaffer",
        "--algo",
        "mo-mpo-d",
        "--constraint",
        "r2>=-1",
        "--out",
        d,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("certify_constraints") && err.contains("r2"), "{err}");
}

/// Learners built at the same moment on several threads (`lp3 repro --jobs`) get the same
/// initial weights as one built alone: the backend's generator, seeded from the run's seed, is
/// not shared between two initializations.
#[test]
fn learners_built_concurrently_start_from_their_own_seeds_weights() {
    use lp3_train::learner::{Learner, LearnerConfig};
    use lp3_train::problem::Problem;
    let cfg = TrainConfig::for_task("toy-schaffer", Algorithm::Ls);
    let spec = lp3_train::env::make("toy-schaffer").unwrap().spec().clone();
    let problem = Problem::new(&spec, &["r2>=-1".parse().unwrap()], cfg.gamma).unwrap();
    let build = |seed: u64| {
        let mut c = cfg.clone();
        c.seed = seed;
        let mut learner = Learner::new(&LearnerConfig::of(&c), spec.clone(), problem.clone());
        // The weights, through what they compute: the policy's mean action and the critic's Q
        // of sampled actions (the learner's own generator is seeded alike).
        let obs = vec![0.25f32; spec.obs_dim];
        let pref = learner.draw_preference();
        let mut out = learner.act_mean(&[obs.as_slice()], &[pref]);
        let t = lp3_train::replay::Transition {
            obs: obs.clone(),
            action: vec![0.5; spec.action_dim],
            rewards: vec![0.0; spec.objectives.len()],
            discount: 1.0,
            next_obs: obs,
        };
        out.extend(learner.e_step_q(&[&t]));
        out.iter().map(|x| x.to_bits()).collect::<Vec<u32>>()
    };
    let alone: Vec<Vec<u32>> = (0..8).map(build).collect();
    for _ in 0..5 {
        let barrier = std::sync::Barrier::new(8);
        let together: Vec<Vec<u32>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..8u64)
                .map(|seed| {
                    let barrier = &barrier;
                    let build = &build;
                    s.spawn(move || {
                        barrier.wait();
                        build(seed)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (seed, (a, t)) in alone.iter().zip(&together).enumerate() {
            assert!(
                a == t,
                "seed {seed}: weights differ when built beside other learners"
            );
        }
    }
}
