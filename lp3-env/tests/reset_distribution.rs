//! Each Control Suite task's initial states follow dm_control's reset distribution: N resets
//! here (seeds 0…N−1) and N resets of dm_control 1.0.50's own task (its random state, seed 0)
//! give, for every coordinate of qpos and qvel, means within 5 standard errors of each other
//! (plus 1e-6), standard deviations within a factor 1.5 of each other, and a coordinate that
//! is fixed in one is fixed at the same value in the other. (The parity test starts both
//! simulators from the same state; this one checks where the states come from.)

use lp3_env::suite::ControlEnv;
use lp3_env::TaskOptions;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

const RESETS: usize = 300;

/// lp3's task names with dm_control's (domain, task): one per reset rule.
const TASKS: [(&str, &str, &str); 6] = [
    ("cartpole-swingup", "cartpole", "swingup"),
    ("cartpole-balance", "cartpole", "balance"),
    ("walker-walk", "walker", "walk"),
    ("quadruped-walk", "quadruped", "walk"),
    ("humanoid-walk", "humanoid", "walk"),
    ("point-mass-easy", "point_mass", "easy"),
];

fn python() -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/deps/venv/bin/python");
    assert!(
        venv.exists(),
        "the dm_control oracle is missing at {}: run `cargo xtask setup`",
        venv.display()
    );
    venv
}

/// dm_control's resets of every task, by "domain-task".
fn reference() -> serde_json::Value {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/oracle/dm_control_resets.py");
    let mut child = Command::new(python())
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let tasks: Vec<[&str; 2]> = TASKS.iter().map(|(_, d, t)| [*d, *t]).collect();
    let request = serde_json::json!({ "tasks": tasks, "resets": RESETS });
    child
        .stdin
        .take()
        .unwrap()
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "the dm_control oracle failed");
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Mean and sample standard deviation of each coordinate over `rows`.
fn moments(rows: &[Vec<f64>]) -> Vec<(f64, f64)> {
    let n = rows.len() as f64;
    (0..rows[0].len())
        .map(|i| {
            let mean = rows.iter().map(|r| r[i]).sum::<f64>() / n;
            let var = rows.iter().map(|r| (r[i] - mean).powi(2)).sum::<f64>() / (n - 1.0);
            (mean, var.sqrt())
        })
        .collect()
}

fn rows(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

/// Every coordinate of `ours` against `theirs`, as the module says; returns how many vary.
fn same_law(what: &str, ours: &[Vec<f64>], theirs: &[Vec<f64>]) -> usize {
    let (a, b) = (moments(ours), moments(theirs));
    assert_eq!(a.len(), b.len(), "{what}: sizes");
    let root_n = (ours.len() as f64).sqrt();
    let mut varying = 0;
    for (i, ((ma, sa), (mb, sb))) in a.iter().zip(&b).enumerate() {
        if *sa < 1e-12 || *sb < 1e-12 {
            assert!(
                *sa < 1e-12 && *sb < 1e-12 && (ma - mb).abs() < 1e-9,
                "{what}[{i}]: ours {ma} ± {sa}, dm_control {mb} ± {sb}"
            );
            continue;
        }
        varying += 1;
        let se = (sa * sa + sb * sb).sqrt() / root_n;
        assert!(
            (ma - mb).abs() <= 5.0 * se + 1e-6,
            "{what}[{i}]: mean ours {ma}, dm_control {mb} (standard error {se})"
        );
        assert!(
            sa / sb < 1.5 && sb / sa < 1.5,
            "{what}[{i}]: standard deviation ours {sa}, dm_control {sb}"
        );
    }
    varying
}

#[test]
fn every_task_resets_as_dm_control_does() {
    let reference = reference();
    for (name, domain, task) in TASKS {
        let mut env = ControlEnv::new(name, &TaskOptions::default()).unwrap().unwrap();
        let (mut qpos, mut qvel) = (Vec::new(), Vec::new());
        for seed in 0..RESETS as u64 {
            env.reset_f64(seed).unwrap();
            qpos.push(env.physics().qpos().to_vec());
            qvel.push(env.physics().qvel().to_vec());
        }
        let theirs = &reference[format!("{domain}-{task}")];
        let varying = same_law(&format!("{name} qpos"), &qpos, &rows(&theirs["qpos"]))
            + same_law(&format!("{name} qvel"), &qvel, &rows(&theirs["qvel"]));
        assert!(
            varying > 0,
            "{name}: no coordinate varies, so nothing was compared"
        );
        println!("{name}: {varying} random coordinates agree in mean and spread over {RESETS} resets");
    }
}
