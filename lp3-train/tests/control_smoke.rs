//! Every Control Suite task trains end to end with `lp3_train::run::train` (a few learner
//! steps: this proves the plumbing, not learning): the run directory is complete, the policy
//! file decodes and passes its self-test, its golden cases agree with an independent numpy
//! evaluation of the file's network, and its provenance rebuilds the same environment.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::env::{suite::TASKS, TaskSpec};

#[path = "oracle/golden.rs"]
mod golden;
#[path = "oracle/venv.rs"]
mod venv;

/// A constraint per task, on one of its cost objectives (none for the MO variants).
fn constraint(task: &str) -> Option<&'static str> {
    Some(match task {
        "cartpole-swingup" | "cartpole-balance" => "balance_velocity>=-100",
        "walker-walk" | "walker-run" => "joint_velocity>=-50",
        "quadruped-walk" => "upright>=-10",
        "humanoid-walk" | "humanoid-run" => "joint_angle>=-100",
        "point-mass-easy" => "energy>=-300",
        _ => return None,
    })
}

#[test]
fn every_control_task_trains_exports_and_evaluates() {
    let root = std::env::temp_dir().join(format!("lp3-control-smoke-{}", std::process::id()));
    let mut files = Vec::new();
    for (i, task) in TASKS.iter().enumerate() {
        let algo = [Algorithm::Ls, Algorithm::MoMpo, Algorithm::MoMpoD][i % 3];
        let mut cfg = TrainConfig::for_task(task, algo);
        cfg.constraints = constraint(task).map(|c| vec![c.to_string()]).unwrap_or_default();
        cfg.steps = 3;
        cfg.batch = 16;
        cfg.replay_min = 32;
        cfg.env_steps_per_update = 2;
        cfg.policy_hidden = vec![16];
        cfg.critic_hidden = vec![16];
        cfg.action_samples = 4;
        cfg.eval_episodes = 1;
        cfg.log_every = 1;
        let dir = root.join(task);
        let summary =
            lp3_train::run::train(&cfg, &dir, true).unwrap_or_else(|e| panic!("{task} ({algo:?}): {e}"));
        for f in ["config.toml", "metrics.csv", "policy.lp3", "summary.json"] {
            assert!(dir.join(f).is_file(), "{task}: {f} missing");
        }
        assert!(summary.env_steps >= 32, "{task}: {} env steps", summary.env_steps);
        let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
        let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
        let mut scratch = vec![0.0; policy.scratch_len()];
        let mut out = vec![0.0; policy.action_dim()];
        assert!(
            policy.self_test(&mut scratch, &mut out).unwrap() > 0,
            "{task}: golden cases"
        );
        let spec: TaskSpec = policy.model().provenance.task.parse().unwrap();
        assert_eq!(spec.name, *task);
        let env = spec.make().unwrap();
        assert_eq!(env.spec().obs_dim, policy.observation_dim(), "{task}");
        assert_eq!(env.spec().action_dim, policy.action_dim(), "{task}");
        let names: Vec<&str> = policy.model().objectives.iter().map(|o| o.name).collect();
        assert_eq!(
            names,
            env.spec().objectives,
            "{task}: the file's objectives are the env's"
        );
        if constraint(task).is_some() {
            // Task objective + the constrained one, nothing else.
            assert_eq!(names.len(), 2, "{task}: {names:?}");
        }
        let half = lp3_train::export::with_f16_weights(&bytes).unwrap().bytes;
        files.push((format!("{task} (f16 weights)"), half));
        files.push((task.to_string(), bytes.clone()));
    }
    // lp3-runtime computed the golden cases at export (and again on the binary16 weights);
    // numpy in float64 recomputes them from each file's weights (a float32 evaluation lies
    // within 1e-5 of float64 at these widths).
    // The version-1 file an old lp3 wrote (lp3-model-format/tests/data) as well.
    let version_1 = include_bytes!("../../lp3-model-format/tests/data/version-1.lp3");
    files.push(("a version-1 file".to_owned(), version_1.to_vec()));
    let named: Vec<(&str, &[u8])> = files.iter().map(|(t, b)| (t.as_str(), b.as_slice())).collect();
    golden::assert_golden_independent(&named, 1e-4);
    let _ = std::fs::remove_dir_all(&root);
}
