//! `cargo xtask bench env` (its second table): env steps per second of a Gymnasium environment
//! through lp3's bridge (`batch::Envs` of a `gym:` task: one worker process, one message per
//! batch) beside the same environments stepped in a plain Python loop (`gym_loop.py`), at 1
//! and 16 environments per worker. Both draw uniform random actions; the bridge's come from
//! Rust and cross the pipe, with the worker's checks (finite values, shapes) and flattening.
//!
//! Three measures: wall-clock steps/s; CPU time per step (the worker's and the Rust side's
//! together, read from `/proc`, against the loop's `time.process_time()`); and, from the same
//! bridge run, the env's own step time (wall-clock time inside `env.step`, which the worker
//! counts). The overhead the goal is set on is the last pair's: the bridge's CPU time per step
//! over the env's own step time in that run, so that it does not depend on two runs' timings
//! agreeing (on a shared virtual machine the plain loop's own CPU time per step moves by half
//! between runs). The loop's columns stay as the peer a user would write.
//!
//! A third row repeats 16 environments with the bench and its worker (and the plain loop) held
//! on one CPU: the bridge's messages then wake a process on the same CPU instead of the other
//! one, which on a virtual machine is most of a message's cost. The difference between the two
//! 16-env rows is that wake-up's share of the overhead.
//!
//! Usage: `cargo bench -p lp3-env --bench gym_bridge [-- BATCHES]` (default 1000 batches;
//! each configuration is timed 5 times in turn with its peer; the best of each rate counts,
//! and the median of the 5 runs' overheads).

use lp3_env::batch::{Envs, Reset, Stepped};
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

/// A bridge timing: its rate, and the env's own µs per step inside it.
struct Bridged {
    rate: Rate,
    env_us: f64,
}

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
fn bridge(envs: usize, batches: usize) -> Bridged {
    let mut task: TaskSpec = format!("gym:{ENV}").parse().unwrap();
    task.gym.probe_steps = 10;
    let mut pool = Envs::make(&task, envs).unwrap();
    let spec = pool.spec().clone();
    for i in 0..envs {
        let Reset::Obs(_) = pool.reset(i, i as u64).unwrap() else {
            panic!("the worker failed");
        };
    }
    let mut rng = StdRng::seed_from_u64(1);
    let mut seed = envs as u64;
    let worker = pool.worker_pid().unwrap().to_string();
    let env_before = env_time(&mut pool);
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
                let Reset::Obs(_) = pool.reset(i, seed).unwrap() else {
                    panic!("the worker failed");
                };
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds(&worker) + cpu_seconds("self") - cpu;
    let env = env_time(&mut pool);
    let steps = (envs * batches) as f64;
    assert_eq!(
        env.steps - env_before.steps,
        steps as u64,
        "the worker counted every step"
    );
    Bridged {
        rate: (steps / wall, 1e6 * cpu / steps),
        env_us: 1e6 * (env.seconds - env_before.seconds) / steps,
    }
}

fn env_time(pool: &mut Envs) -> lp3_env::gym::EnvTime {
    pool.worker_env_time().expect("a gym: task").unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Holds this thread, and the processes it starts from now on, to the CPUs of `set`, or with
/// `None` to one CPU (the highest it may run on); returns the set it had, which `pin(Some(..))`
/// restores.
fn pin(set: Option<libc::cpu_set_t>) -> libc::cpu_set_t {
    let size = std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: cpu_set_t is plain data; both calls get a valid pointer and its size.
    unsafe {
        let mut old: libc::cpu_set_t = std::mem::zeroed();
        assert_eq!(libc::sched_getaffinity(0, size, &mut old), 0, "sched_getaffinity");
        let new = set.unwrap_or_else(|| {
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(last_cpu(&old), &mut one);
            one
        });
        assert_eq!(libc::sched_setaffinity(0, size, &new), 0, "sched_setaffinity");
        old
    }
}

/// The highest CPU in `set`.
fn last_cpu(set: &libc::cpu_set_t) -> usize {
    // SAFETY: CPU_ISSET only reads the set.
    (0..libc::CPU_SETSIZE as usize)
        .rev()
        .find(|&c| unsafe { libc::CPU_ISSET(c, set) })
        .unwrap_or(0)
}

fn main() {
    let batches: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1000);
    println!("{ENV}: {batches} batches of uniform random actions, best of 5 (one worker process)");
    println!(
        "{:>12} {:>12} {:>12} {:>7} {:>9} {:>8} {:>7} {:>8} {:>9}",
        "envs/worker",
        "loop steps/s",
        "lp3 steps/s",
        "ratio",
        "loop CPU",
        "lp3 CPU",
        "ratio",
        "env own",
        "overhead"
    );
    for (envs, one_cpu) in [(1, false), (16, false), (16, true)] {
        let all = one_cpu.then(|| pin(None));
        let (mut p, mut b) = ((0.0f64, f64::INFINITY), (0.0f64, f64::INFINITY));
        let (mut env_us, mut overheads) = (f64::INFINITY, Vec::new());
        for _ in 0..5 {
            let (rate, cpu) = plain(envs, batches);
            p = (p.0.max(rate), p.1.min(cpu));
            let run = bridge(envs, batches);
            b = (b.0.max(run.rate.0), b.1.min(run.rate.1));
            env_us = env_us.min(run.env_us);
            overheads.push(100.0 * (run.rate.1 / run.env_us - 1.0));
        }
        if let Some(all) = all {
            pin(Some(all));
        }
        let label = format!("{envs}{}", if one_cpu { ", 1 CPU" } else { "" });
        println!(
            "{label:>12} {:>12.0} {:>12.0} {:>7.3} {:>9.1} {:>8.1} {:>7.3} {:>8.1} {:>8.1}%",
            p.0,
            b.0,
            b.0 / p.0,
            p.1,
            b.1,
            b.1 / p.1,
            env_us,
            median(overheads)
        );
    }
    println!(
        "CPU columns: µs per env step (the loop's; the bridge's, its worker and the Rust side together);"
    );
    println!("env own: µs per step inside env.step, counted by the worker during the bridge's runs;");
    println!("overhead: the bridge's CPU time per step over the env's own, in the same run, median of 5 (goal: at most 10 % at 16 envs per worker);");
    println!(
        "1 CPU: the bench, its worker and the plain loop held on one CPU (a message wakes no other CPU);"
    );
    println!("the wall-clock columns are also the machine's load: compare them only on an idle machine");
}
