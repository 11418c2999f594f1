//! `cargo xtask bench env` (its second table): env steps per second of a Gymnasium environment
//! through lp3's bridge (`batch::Envs` of a `gym:` task: one worker process, one message per
//! batch) beside the same environments stepped in a plain Python loop (`gym_loop.py`), at 1
//! and 16 environments per worker. Both draw uniform random actions; the bridge's come from
//! Rust and cross the pipe, with the worker's checks (finite values, shapes) and flattening.
//! The overhead is the bridge's extra time per step over the loop's.
//!
//! Two measures: wall-clock steps/s, and CPU time per step (the worker's and the Rust side's
//! together, read from `/proc`, against the loop's `time.process_time()`), which holds when
//! other work shares the machine.
//!
//! Usage: `cargo bench -p lp3-env --bench gym_bridge [-- BATCHES]` (default 1000 batches;
//! each configuration is timed 3 times in turn with its peer, the best of each counts).

use lp3_env::batch::{Envs, Stepped};
use lp3_env::TaskSpec;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

const ENV: &str = "HalfCheetah-v5";

fn python() -> PathBuf {
    lp3_env::gym::GymOptions::default().python()
}

/// A process's CPU seconds so far (user + system), from `/proc/PID/stat`.
fn cpu_seconds(pid: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    ticks / clock_ticks()
}

fn clock_ticks() -> f64 {
    static TICKS: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *TICKS.get_or_init(|| {
        let out = Command::new("getconf").arg("CLK_TCK").output().unwrap();
        String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
    })
}

/// (steps/s, CPU µs per step) of a timing.
type Rate = (f64, f64);

/// The plain Python loop.
fn plain(envs: usize, batches: usize) -> Rate {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/gym_loop.py");
    let out = Command::new(python())
        .arg(script)
        .args([ENV, &envs.to_string(), &batches.to_string()])
        .output()
        .expect("the venv's python (run `cargo xtask setup`)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let steps = v["steps"].as_f64().unwrap();
    (
        steps / v["seconds"].as_f64().unwrap(),
        1e6 * v["cpu_seconds"].as_f64().unwrap() / steps,
    )
}

/// Through the bridge (episodes that end are reset inside the timing, as the actor does).
fn bridge(envs: usize, batches: usize) -> Rate {
    let mut task: TaskSpec = format!("gym:{ENV}").parse().unwrap();
    task.gym.probe_steps = 10;
    let mut pool = Envs::make(&task, envs).unwrap();
    let spec = pool.spec().clone();
    for i in 0..envs {
        pool.reset(i, i as u64).unwrap();
    }
    let mut rng = StdRng::seed_from_u64(1);
    let mut seed = envs as u64;
    let worker = pool.worker_pid().unwrap().to_string();
    let cpu = cpu_seconds(&worker) + cpu_seconds("self");
    let started = Instant::now();
    for _ in 0..batches {
        let actions: Vec<Vec<f32>> = (0..envs)
            .map(|_| {
                (0..spec.action_dim)
                    .map(|d| rng.random_range(spec.action_low[d]..=spec.action_high[d]))
                    .collect()
            })
            .collect();
        let Stepped::Steps(steps) = pool.step(&actions).unwrap() else {
            panic!("the worker failed");
        };
        for (i, s) in steps.iter().enumerate() {
            if s.terminated || s.truncated {
                seed += 1;
                pool.reset(i, seed).unwrap();
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds(&worker) + cpu_seconds("self") - cpu;
    let steps = (envs * batches) as f64;
    (steps / wall, 1e6 * cpu / steps)
}

fn main() {
    let batches: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1000);
    println!("{ENV}: {batches} batches of uniform random actions, best of 3 (one worker process)");
    println!(
        "{:>12} {:>12} {:>12} {:>8} {:>16} {:>16} {:>8} {:>10}",
        "envs/worker",
        "loop steps/s",
        "lp3 steps/s",
        "ratio",
        "loop CPU µs/step",
        "lp3 CPU µs/step",
        "ratio",
        "overhead"
    );
    for envs in [1, 16] {
        let (mut p, mut b) = ((0.0f64, f64::INFINITY), (0.0f64, f64::INFINITY));
        for _ in 0..3 {
            let (rate, cpu) = plain(envs, batches);
            p = (p.0.max(rate), p.1.min(cpu));
            let (rate, cpu) = bridge(envs, batches);
            b = (b.0.max(rate), b.1.min(cpu));
        }
        println!(
            "{envs:>12} {:>12.0} {:>12.0} {:>8.3} {:>16.1} {:>16.1} {:>8.3} {:>9.1}%",
            p.0,
            b.0,
            b.0 / p.0,
            p.1,
            b.1,
            b.1 / p.1,
            100.0 * (b.1 / p.1 - 1.0)
        );
    }
    println!("overhead: the bridge's extra CPU time per env step over the plain loop's (goal: at most 10 % at 16 envs per worker);");
    println!("the wall-clock columns are also the machine's load: compare them only on an idle machine");
}
