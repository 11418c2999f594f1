//! Parity with dm_control, the reference implementation: for each task, a 1000-step rollout
//! with random actions is replayed in dm_control 1.0.50 (the venv `cargo xtask setup` builds)
//! from the same initial physics state; observations and task rewards must agree within 1e-5
//! (absolute) at every step. The multi-objective variants are checked through the identity
//! that recombines their terms into the suite's reward.

use lp3_env::rollout::{rollout, Actions};
use lp3_env::TaskSpec;
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

const TOLERANCE: f64 = 1e-5;

fn python() -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/deps/venv/bin/python");
    let python = std::env::var_os("LP3_ORACLE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or(venv);
    assert!(
        python.exists(),
        "the dm_control oracle is missing at {}: run `cargo xtask setup`",
        python.display()
    );
    python
}

fn lines(text: &str) -> Vec<Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Our reward for the suite's task, from the rollout's named rewards.
fn task_reward(task: &str, rewards: &Value) -> f64 {
    let r = |k: &str| {
        rewards[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{task}: no reward {k}"))
    };
    match task {
        // dm_control walker run: stand · (5·move + 1) / 6.
        "walker-run-mo" => r("height") * (5.0 * r("forward") + 1.0) / 6.0,
        _ => r("task"),
    }
}

fn check(task: &str, domain: &str, dm_task: &str, seed: u64) {
    let mut ours = Vec::new();
    rollout(&TaskSpec::named(task), seed, 1000, &Actions::Random, &mut ours).unwrap();
    let path = std::env::temp_dir().join(format!("lp3-parity-{task}-{}.jsonl", std::process::id()));
    std::fs::write(&path, &ours).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/oracle/dm_control_replay.py");
    let out = Command::new(python())
        .arg(&script)
        .args([domain, dm_task])
        .arg(&path)
        .output()
        .expect("start the dm_control oracle");
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "dm_control oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = lines(std::str::from_utf8(&ours).unwrap());
    let reference = lines(std::str::from_utf8(&out.stdout).unwrap());
    assert_eq!(ours.len(), 1001, "{task}: our rollout length");
    assert_eq!(
        reference.len(),
        ours.len(),
        "{task}: dm_control replayed a different number of steps"
    );
    let (mut worst_obs, mut worst_reward) = (0.0f64, 0.0f64);
    for (a, b) in ours.iter().zip(&reference) {
        let t = a["t"].as_u64().unwrap();
        let (oa, ob) = (floats(&a["obs"]), floats(&b["obs"]));
        assert_eq!(oa.len(), ob.len(), "{task}: observation sizes differ");
        for (i, (x, y)) in oa.iter().zip(&ob).enumerate() {
            let d = (x - y).abs();
            assert!(
                d <= TOLERANCE,
                "{task}: step {t}, obs[{i}]: ours {x}, dm_control {y}"
            );
            worst_obs = worst_obs.max(d);
        }
        if let Some(reward) = b["reward"].as_f64() {
            let mine = task_reward(task, &a["rewards"]);
            let d = (mine - reward).abs();
            assert!(
                d <= TOLERANCE,
                "{task}: step {t}, reward: ours {mine}, dm_control {reward}"
            );
            worst_reward = worst_reward.max(d);
        }
    }
    println!("{task}: 1000 steps, largest difference obs {worst_obs:.1e}, reward {worst_reward:.1e}");
}

#[test]
fn cartpole_swingup() {
    check("cartpole-swingup", "cartpole", "swingup", 1);
}

#[test]
fn cartpole_balance() {
    check("cartpole-balance", "cartpole", "balance", 2);
}

#[test]
fn walker_walk() {
    check("walker-walk", "walker", "walk", 3);
}

#[test]
fn walker_run() {
    check("walker-run", "walker", "run", 4);
}

#[test]
fn walker_run_mo() {
    check("walker-run-mo", "walker", "run", 5);
}

#[test]
fn quadruped_walk() {
    check("quadruped-walk", "quadruped", "walk", 6);
}

#[test]
fn humanoid_walk() {
    check("humanoid-walk", "humanoid", "walk", 7);
}

#[test]
fn humanoid_run() {
    check("humanoid-run", "humanoid", "run", 8);
}

#[test]
fn humanoid_walk_mo() {
    check("humanoid-walk-mo", "humanoid", "walk", 9);
}

#[test]
fn point_mass_easy() {
    check("point-mass-easy", "point_mass", "easy", 10);
}
