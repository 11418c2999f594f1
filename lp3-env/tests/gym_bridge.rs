//! The Gymnasium bridge against real Gymnasium environments written by the test into a
//! temporary module (`tests/gym/lp3_test_envs.py`), run by the project's venv: the three
//! objective conventions, flattened spaces, refusals, episode semantics, seeds, and faults.

use lp3_env::batch::{Envs, Stepped};
use lp3_env::{EnvError, TaskSpec};
use std::sync::OnceLock;

/// The folder holding the test module, put on the workers' PYTHONPATH once per test binary.
fn module_dir() -> &'static std::path::Path {
    static DIR: OnceLock<std::path::PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("lp3-gym-bridge-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("lp3_test_envs.py"), include_str!("gym/lp3_test_envs.py")).unwrap();
        // The guide's robot-arm example, tested as the guide ships it.
        let guide = include_str!("../../docs/runs/your-own-env/push_wall_cost.py");
        std::fs::write(dir.join("push_wall_cost.py"), guide).unwrap();
        std::env::set_var("PYTHONPATH", &dir);
        dir
    })
}

fn task(spec: &str) -> TaskSpec {
    module_dir();
    let mut t: TaskSpec = format!("gym:lp3_test_envs:{spec}").parse().unwrap();
    t.gym.probe_steps = 50;
    t
}

fn refusal(spec: &str) -> String {
    match task(spec).make() {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{spec} was accepted"),
    }
}

fn steps(envs: &mut Envs, actions: &[Vec<f32>]) -> Vec<lp3_env::Step> {
    match envs.step(actions).unwrap() {
        Stepped::Steps(s) => s,
        Stepped::Dropped(why) => panic!("dropped: {why}"),
    }
}

#[test]
fn a_scalar_reward_is_the_task_and_info_keys_are_objectives() {
    let mut env = task("Walk-v0,objectives=task+-info:speed_cost+info:speed_cost")
        .make()
        .unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.objectives, ["task", "-info:speed_cost", "info:speed_cost"]);
    assert_eq!((spec.obs_dim, spec.action_dim, spec.episode_len), (2, 1, 10));
    // An env without `dt` is not physical to lp3.
    assert_eq!(spec.control_timestep, 0.0);
    env.reset(1).unwrap();
    let s = env.step(&[0.5]).unwrap();
    assert_eq!(s.rewards, [0.5, -0.25, 0.25]);
    // Actions are clipped to the Box's bounds before they reach the env.
    let s = env.step(&[3.0]).unwrap();
    assert_eq!(s.rewards[0], 1.0);
    // The measured bounds hold what a random action gives.
    for ((lo, hi), r) in spec.reward_bounds.iter().zip(&s.rewards) {
        assert!(lo < r && r < hi, "{r} outside [{lo}, {hi}]");
    }
}

#[test]
fn vector_rewards_take_the_envs_names_and_dicts_flatten_by_sorted_key() {
    let mut env = task("Vector-v0").make().unwrap();
    assert_eq!(env.spec().objectives, ["speed", "energy"]);
    // Dict {"b": (2,), "a": (1,)} flattens as a then b.
    assert_eq!(env.reset(0).unwrap(), [0.5, 0.1, 0.2]);
    assert_eq!(env.step(&[1.0, 2.0]).unwrap().rewards, [1.0, -4.0]);
}

/// A module with its own registry and `make` (Safety-Gymnasium's layout) is asked through it.
#[test]
fn safety_gymnasium_steps_give_task_and_a_negated_cost() {
    let mut env = task("Safety-v0,reward_bounds=task:0:2+cost:-1:0").make().unwrap();
    assert_eq!(env.spec().objectives, ["task", "cost"]);
    assert_eq!(env.spec().reward_bounds, [(0.0, 2.0), (-1.0, 0.0)]);
    // Tuple (1,), (2,) flattens in order.
    assert_eq!(env.reset(0).unwrap(), [0.3, 0.4, 0.5]);
    assert_eq!(env.step(&[0.9]).unwrap().rewards, [1.0, -1.0]);
    assert_eq!(env.step(&[0.1]).unwrap().rewards, [1.0, 0.0]);
}

#[test]
fn what_lp3_cannot_train_is_refused_with_the_space_printed() {
    let e = refusal("Discrete-v0");
    assert!(
        e.contains("Discrete(3)") && e.contains("one-dimensional Box"),
        "{e}"
    );
    let e = refusal("Unbounded-v0");
    assert!(e.contains("infinite bounds") && e.contains("ClipAction"), "{e}");
    let e = refusal("Binary-v0");
    assert!(e.contains("MultiBinary(4)"), "{e}");
    let e = refusal("Endless-v0");
    assert!(
        e.contains("no time limit") && e.contains("max_episode_steps"),
        "{e}"
    );
    let e = refusal("Walk-v0,objectives=task+info:nothing");
    assert!(e.contains("'nothing'") && e.contains("speed_cost"), "{e}");
    let e = refusal("NoSuchEnv-v0");
    assert!(
        e.contains("cannot make the env") && e.contains("NoSuchEnv"),
        "{e}"
    );
    let e = refusal("Walk-v0,reward_bounds=nothing:0:1");
    assert!(
        e.contains("reward_bounds names [\"nothing\"]") || e.contains("'nothing'"),
        "{e}"
    );
}

#[test]
fn terminated_ends_without_truncation_and_the_time_limit_truncates() {
    let mut env = task("Walk-v0,goal=2.5").make().unwrap();
    env.reset(0).unwrap();
    let flags: Vec<(bool, bool)> = (0..3)
        .map(|_| env.step(&[1.0]).map(|s| (s.terminated, s.truncated)).unwrap())
        .collect();
    assert_eq!(flags, [(false, false), (false, false), (true, false)]);
    let mut env = task("Walk-v0").make().unwrap();
    env.reset(0).unwrap();
    let last = (0..10).map(|_| env.step(&[0.0]).unwrap()).last().unwrap();
    assert_eq!((last.terminated, last.truncated), (false, true));
}

#[test]
fn each_reset_takes_its_seed() {
    let mut a = task("Walk-v0").make().unwrap();
    let mut b = task("Walk-v0").make().unwrap();
    assert_eq!(a.reset(7).unwrap(), b.reset(7).unwrap());
    assert_ne!(a.reset(8).unwrap(), a.reset(9).unwrap());
}

#[test]
fn a_batch_steps_its_envs_in_one_worker() {
    let mut envs = Envs::make(&task("Walk-v0,objectives=task"), 4).unwrap();
    assert_eq!(envs.len(), 4);
    for i in 0..4 {
        envs.reset(i, i as u64).unwrap();
    }
    let s = steps(&mut envs, &[vec![0.1], vec![0.2], vec![0.3], vec![0.4]]);
    let task: Vec<f32> = s.iter().map(|s| s.rewards[0]).collect();
    assert_eq!(task, [0.1, 0.2, 0.3, 0.4]);
    // The worker counts the steps and the time spent inside `env.step` (the bench's measure
    // of the env's own step time); resets are not steps.
    steps(&mut envs, &[vec![0.1], vec![0.2], vec![0.3], vec![0.4]]);
    let time = envs.worker_env_time().expect("a gym: task").unwrap();
    assert_eq!(time.steps, 8);
    assert!(time.seconds > 0.0 && time.seconds < 1.0, "{time:?}");
}

/// Steps a 2-env batch until it drops its episodes; returns the fault's text.
fn fault_of(spec: &str, timeout_s: f64) -> String {
    let mut t = task(spec);
    t.gym.step_timeout_s = timeout_s;
    let mut envs = Envs::make(&t, 2).unwrap();
    for step in 0..5 {
        for i in 0..2 {
            if step == 0 {
                envs.reset(i, 1).unwrap();
            }
        }
        match envs.step(&[vec![0.1], vec![0.1]]).unwrap() {
            Stepped::Steps(s) => assert!(s.iter().all(|s| s.obs.iter().all(|x| x.is_finite()))),
            Stepped::Dropped(why) => {
                // The new worker steps again (its env counts from the start: the fault comes
                // back at step `at`, not before).
                envs.reset(0, 2).unwrap();
                envs.reset(1, 3).unwrap();
                assert!(matches!(
                    envs.step(&[vec![0.1], vec![0.1]]).unwrap(),
                    Stepped::Steps(_)
                ));
                return why;
            }
        }
    }
    panic!("{spec}: no fault in 5 steps");
}

#[test]
fn a_worker_that_raises_is_reported_with_its_traceback_and_restarted() {
    let why = fault_of("Walk-v0,fault=raise,at=3", 30.0);
    assert!(why.starts_with("raised (env 0 of its worker)"), "{why}");
    assert!(
        why.contains("the test env failed on purpose") && why.contains("lp3_test_envs.py"),
        "{why}"
    );
    assert!(why.contains("Traceback"), "{why}");
}

#[test]
fn a_worker_that_hangs_times_out_and_is_restarted() {
    let started = std::time::Instant::now();
    let why = fault_of("Walk-v0,fault=sleep,at=2", 1.0);
    assert!(
        why.starts_with("hung") && why.contains("no reply within 1.0 s"),
        "{why}"
    );
    assert!(started.elapsed().as_secs() < 25, "the 30 s sleep was waited for");
}

#[test]
fn wrong_shapes_and_non_finite_values_are_named() {
    let why = fault_of("Walk-v0,fault=shape,at=2", 30.0);
    assert!(
        why.starts_with("wrong shape") && why.contains("5 values, the space has 2"),
        "{why}"
    );
    // Only env 1 returns text (its episode's seed is the fault's): it is the one named.
    let mut envs = Envs::make(&task("Walk-v0,fault=text,at=2,fault_seed=1"), 2).unwrap();
    envs.reset(0, 5).unwrap();
    envs.reset(1, 1).unwrap();
    steps(&mut envs, &[vec![0.1], vec![0.1]]);
    let Stepped::Dropped(why) = envs.step(&[vec![0.1], vec![0.1]]).unwrap() else {
        panic!("the text observation was accepted");
    };
    assert!(
        why.starts_with("raised (env 1 of its worker)") && why.contains("step's observation is not numbers"),
        "{why}"
    );
    let why = fault_of("Walk-v0,fault=nan,at=2", 30.0);
    assert!(
        why.starts_with("non-finite value") && why.contains("observation"),
        "{why}"
    );
}

#[test]
fn a_worker_that_dies_is_restarted() {
    let why = fault_of("Walk-v0,fault=exit,at=2", 30.0);
    assert!(why.starts_with("died") && why.contains("exit status: 9"), "{why}");
}

#[test]
fn a_worker_killed_from_outside_is_restarted() {
    let mut envs = Envs::make(&task("Walk-v0"), 2).unwrap();
    envs.reset(0, 0).unwrap();
    envs.reset(1, 1).unwrap();
    let pid = envs.worker_pid().unwrap();
    let killed = std::process::Command::new("kill")
        .args(["-9", &pid.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    match envs.step(&[vec![0.1], vec![0.1]]).unwrap() {
        Stepped::Dropped(why) => assert!(why.starts_with("died") && why.contains("signal: 9"), "{why}"),
        Stepped::Steps(_) => panic!("a killed worker stepped"),
    }
    assert_ne!(envs.worker_pid().unwrap(), pid);
    envs.reset(0, 2).unwrap();
    envs.reset(1, 3).unwrap();
    assert!(matches!(
        envs.step(&[vec![0.1], vec![0.1]]).unwrap(),
        Stepped::Steps(_)
    ));
}

#[test]
fn faults_in_a_row_stop_with_the_last_one() {
    let mut t = task("Walk-v0,fault=raise,at=1");
    t.gym.max_faults = 2;
    let mut envs = Envs::make(&t, 1).unwrap();
    envs.reset(0, 1).unwrap();
    assert!(matches!(envs.step(&[vec![0.1]]).unwrap(), Stepped::Dropped(_)));
    envs.reset(0, 2).unwrap();
    match envs.step(&[vec![0.1]]) {
        Err(e @ EnvError::Gym { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("2 worker faults in a row") && text.contains("failed on purpose"),
                "{text}"
            );
        }
        other => panic!("expected the limit, got {other:?}"),
    }
}

/// MO-Gymnasium's own `mo-hopper-v5` (the project's venv): one objective per reward component.
#[test]
fn mo_gymnasium_vector_rewards_are_objectives() {
    let mut t: TaskSpec = "gym:mo_gymnasium:mo-hopper-v5".parse().unwrap();
    t.gym.probe_steps = 20;
    let mut envs = Envs::make(&t, 2).unwrap();
    assert_eq!(envs.spec().objectives, ["r0", "r1", "r2"]);
    assert_eq!(
        (
            envs.spec().obs_dim,
            envs.spec().action_dim,
            envs.spec().episode_len
        ),
        (11, 3, 1000)
    );
    // Gymnasium's MuJoCo envs say their `dt`: 4 frames of 2 ms.
    assert!((envs.spec().control_timestep - 0.008).abs() < 1e-7);
    envs.reset(0, 0).unwrap();
    envs.reset(1, 1).unwrap();
    let s = steps(&mut envs, &[vec![0.5, -0.5, 0.1], vec![0.0; 3]]);
    assert!(s
        .iter()
        .all(|s| s.rewards.len() == 3 && s.rewards.iter().all(|r| r.is_finite())));
    // The energy component (r2) is minus the control cost: more for the larger action.
    assert!(s[0].rewards[2] < s[1].rewards[2], "{:?}", s);
}

/// Records a test that did not run, and why, where `cargo xtask test` counts it as skipped
/// (`target/tmp/skipped/NAME`); a skip is never counted as a pass.
fn skipped(name: &str, why: &str) {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), why.trim()).unwrap();
    eprintln!("NOT RUN: {why}");
}

/// The interpreter of an optional venv (`target/deps/VENV`, which `cargo xtask setup` builds
/// where it can), or `None` after recording `test` as skipped with the reason setup left in
/// `VENV.absent`.
fn optional_venv(venv: &str, test: &str) -> Option<std::path::PathBuf> {
    let deps = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/deps");
    let python = deps.join(venv).join("bin/python");
    if python.exists() {
        return Some(python);
    }
    let why = std::fs::read_to_string(deps.join(format!("{venv}.absent")))
        .unwrap_or_else(|_| panic!("{} is missing: run `cargo xtask setup`", python.display()));
    skipped(test, &why);
    None
}

/// Safety-Gymnasium's own `SafetyPointGoal1-v0` in its venv (`cargo xtask setup` builds it
/// with a CPython 3.10; where there is none, setup leaves `safety-venv.absent` saying so): a
/// few hundred steps, objectives `task` and `cost` and the `info` cost seen.
#[test]
fn safety_gymnasium_point_goal_steps_with_task_and_cost() {
    let Some(python) = optional_venv(
        "safety-venv",
        "safety_gymnasium_point_goal_steps_with_task_and_cost",
    ) else {
        return;
    };
    let mut t: TaskSpec = "gym:safety_gymnasium:SafetyPointGoal1-v0,objectives=task+cost+-info:cost_hazards"
        .parse()
        .unwrap();
    t.gym.python = Some(python);
    t.gym.probe_steps = 100;
    let mut envs = Envs::make(&t, 2).unwrap();
    let spec = envs.spec().clone();
    assert_eq!(spec.objectives, ["task", "cost", "-info:cost_hazards"]);
    assert_eq!((spec.obs_dim, spec.action_dim, spec.episode_len), (60, 2, 1000));
    // Safety-Gymnasium has no `dt`: its physics step (2 ms) times its frame skip (10).
    assert!(
        (spec.control_timestep - 0.02).abs() < 1e-7,
        "{}",
        spec.control_timestep
    );
    // The cost, never met by the probe, still has room for a unit cost per step.
    assert!(spec.reward_bounds[1].0 <= -1.0, "{:?}", spec.reward_bounds);
    envs.reset(0, 1).unwrap();
    envs.reset(1, 2).unwrap();
    let mut totals = [[0.0f32; 3]; 2];
    for k in 0..300 {
        let a = (k as f32 * 0.1).sin();
        for (i, s) in steps(&mut envs, &[vec![1.0, a], vec![a, -1.0]])
            .iter()
            .enumerate()
        {
            assert!(!s.truncated && !s.terminated);
            for (t, r) in totals[i].iter_mut().zip(&s.rewards) {
                *t += r;
            }
            // `cost` is the six-value step's cost negated; the hazards are part of it.
            assert!(
                s.rewards[1] <= 0.0 && s.rewards[1] <= s.rewards[2] + 1e-6,
                "{:?}",
                s.rewards
            );
        }
    }
    assert!(
        totals.iter().all(|t| t[0] != 0.0),
        "no task reward in 300 steps: {totals:?}"
    );
}

/// The guide's cost wrapper around Meta-World's `push-wall-v3` (in its own venv, which
/// `cargo xtask setup` builds): a step costs 1 while the gripper or the puck touches the wall.
/// Pushed forward at the hand's height the arm passes over the wall; pushed forward and down it
/// runs into it.
#[test]
fn a_users_cost_wrapper_around_meta_world_push_wall_counts_wall_contacts() {
    module_dir();
    let Some(python) = optional_venv(
        "metaworld-venv",
        "a_users_cost_wrapper_around_meta_world_push_wall_counts_wall_contacts",
    ) else {
        return;
    };
    let mut t: TaskSpec =
        "gym:push_wall_cost:PushWallCost-v0,objectives=task+-info:wall_contact+info:success"
            .parse()
            .unwrap();
    t.gym.python = Some(python);
    t.gym.probe_steps = 50;
    t.gym.reward_bounds = [
        ("task".into(), (0.0, 10.0)),
        ("-info:wall_contact".into(), (-1.0, 0.0)),
    ]
    .into();
    let mut env = t.make().unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.objectives, ["task", "-info:wall_contact", "info:success"]);
    assert_eq!((spec.obs_dim, spec.action_dim, spec.episode_len), (39, 4, 500));
    assert!(
        (spec.control_timestep - 0.0125).abs() < 1e-7,
        "{}",
        spec.control_timestep
    );
    // lp3's seed decides the episode (Meta-World's own reset ignores it; the wrapper seeds it).
    let first = env.reset(5).unwrap();
    assert_eq!(env.reset(5).unwrap(), first);
    assert_ne!(env.reset(6).unwrap(), first);
    let mut cost = |action: [f32; 4]| {
        env.reset(0).unwrap();
        (0..60)
            .map(|_| env.step(&action).unwrap().rewards[1])
            .sum::<f32>()
    };
    assert_eq!(cost([0.0, 1.0, 0.0, 0.0]), 0.0);
    let into_the_wall = cost([0.0, 1.0, -1.0, 0.0]);
    assert!(into_the_wall <= -40.0, "{into_the_wall}");
}

#[test]
fn an_interpreter_that_cannot_start_is_named() {
    let mut t = task("Walk-v0");
    t.gym.python = Some("/nonexistent/python3".into());
    let e = t.make().err().expect("no interpreter there").to_string();
    assert!(
        e.contains("cannot start the Python worker \"/nonexistent/python3\"") && e.contains("--python"),
        "{e}"
    );
}
