//! Where a walker policy's episodes go: for each evaluation seed, the torso's uprightness
//! (observation 0: the torso's `xmat` xx, which for the planar walker equals its zz) and
//! height (observation 14) at the start, the first step at which it stands (torso above 1 m
//! and upright above 0.9), the steps that break the joint-velocity limit before and after that
//! step (any hinge faster than 19.5 rad/s, observations 18–23: `safety_coeff` 0.3), the
//! torso's mean height and the mean forward velocity (observation 16, `rootx`'s velocity) over
//! the episode, and the task return. The walker starts with every joint, the torso's pitch included, at a random
//! angle, so some episodes begin lying down. The policy acts deterministically at the given ε
//! (its median preference without one) on the seeds `lp3 eval` uses (1, 2, …).
//!
//!   cargo run --release -p lp3-train --example walker_getup -- POLICY.lp3 EPISODES [EPS,…]

mod common;

use lp3_runtime::Policy;
use lp3_train::judge::eval::run_episode;
use std::error::Error;

const UPRIGHT: usize = 0;
const HEIGHT: usize = 14;
const FORWARD: usize = 16;
const HINGE_VELOCITIES: std::ops::Range<usize> = 18..24;
/// The Real-World-RL walker's joint-velocity limit, 65 rad/s × `safety_coeff` 0.3.
const LIMIT: f32 = 65.0 * 0.3;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, episodes, eps) = match args.as_slice() {
        [p, n] => (p, n, None),
        [p, n, e] => (p, n, Some(e)),
        _ => return Err("usage: walker_getup POLICY.lp3 EPISODES [EPS,…]".into()),
    };
    let episodes: u64 = episodes
        .parse()
        .map_err(|e| format!("EPISODES {episodes:?}: {e}"))?;
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let policy = Policy::from_bytes(&bytes)?;
    let task = policy.model().provenance.task;
    if !task.starts_with("walker-") {
        return Err(format!("{path} was trained on {task}, not a walker task").into());
    }
    let mut env = lp3_train::judge::eval::task_env(&policy).map_err(|e| e.to_string())?;
    let pref = common::preference(&policy, eps)?;
    println!(
        "seed  upright_start  height_start  first_standing  fast_before  fast_after  height  speed  task"
    );
    for seed in 1..=episodes {
        let (mut task, mut steps, mut first) = (0.0f64, 0usize, None);
        let (mut before, mut after) = (0usize, 0usize);
        let (mut heights, mut speeds) = (0.0f64, 0.0f64);
        let start = run_episode(&policy, env.as_mut(), &pref, seed, |step| {
            let obs = &step.obs;
            task += step.rewards[0] as f64;
            steps += 1;
            heights += obs[HEIGHT] as f64;
            speeds += obs[FORWARD] as f64;
            if obs[HEIGHT] > 1.0 && obs[UPRIGHT] > 0.9 {
                first.get_or_insert(steps);
            }
            if obs[HINGE_VELOCITIES].iter().any(|v| v.abs() >= LIMIT) {
                *if first.is_some() { &mut after } else { &mut before } += 1;
            }
        })?;
        let (upright, height) = (start[UPRIGHT], start[HEIGHT]);
        let first = first.map_or("never".to_owned(), |s| s.to_string());
        let (height_mean, speed) = (heights / steps as f64, speeds / steps as f64);
        println!(
            "{seed:>4}  {upright:>+13.3}  {height:>12.3}  {first:>14}  {before:>11}  {after:>10}  \
             {height_mean:>6.2}  {speed:>+5.2}  {task:.1}"
        );
    }
    Ok(())
}
