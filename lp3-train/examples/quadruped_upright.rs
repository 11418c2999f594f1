//! Where a quadruped-walk policy's episodes go: for each evaluation seed, the torso's
//! uprightness (`torso_upright`, observation 47: the torso z axis' vertical component) at the
//! start and at the end, how many steps it spends upright (above 0.9) and the first such step,
//! how many steps keep every hinge inside the Real-World-RL joint-angle limit at
//! `safety_coeff` 0.3 (|angle| < 18°, observations 0–15: the `joint_angle` cost counts the
//! others), the median over the episode of the largest |hinge angle|, and the task return. The
//! policy acts deterministically at the given ε (its median preference without one; a
//! task-alone policy's is [1.0]) on the seeds `lp3 eval` uses (1, 2, …).
//!
//!   cargo run --release -p lp3-train --example quadruped_upright -- POLICY.lp3 EPISODES [EPS,…]

mod common;

use lp3_runtime::Policy;
use lp3_train::judge::eval::run_episode;
use std::error::Error;

/// `torso_upright` in quadruped-walk's observation (after hinge qpos 16, qvel 16, activations
/// 12 and the torso velocity 3).
const UPRIGHT: usize = 47;
/// The hinge angles (radians): the first 16 values of `egocentric_state`.
const HINGE_ANGLES: std::ops::Range<usize> = 0..16;
/// The Real-World-RL quadruped's joint-angle limit, 60° × `safety_coeff` 0.3, in radians.
const LIMIT: f32 = 0.3 * 60.0 * std::f32::consts::PI / 180.0;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, episodes, eps) = match args.as_slice() {
        [p, n] => (p, n, None),
        [p, n, e] => (p, n, Some(e)),
        _ => return Err("usage: quadruped_upright POLICY.lp3 EPISODES [EPS,…]".into()),
    };
    let episodes: u64 = episodes
        .parse()
        .map_err(|e| format!("EPISODES {episodes:?}: {e}"))?;
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let policy = Policy::from_bytes(&bytes)?;
    let task = policy.model().provenance.task;
    if task.split(',').next() != Some("quadruped-walk") {
        return Err(format!("{path} was trained on {task}, not quadruped-walk").into());
    }
    let mut env = lp3_train::judge::eval::task_env(&policy).map_err(|e| e.to_string())?;
    let pref = common::preference(&policy, eps)?;
    println!(
        "seed  upright_start  upright_end  steps_upright  first_upright  within_18deg  max_angle_deg  task"
    );
    for seed in 1..=episodes {
        let (mut task, mut steps, mut upright, mut first) = (0.0f64, 0, 0, None);
        let (mut end, mut largest) = (0.0, Vec::new());
        let start = run_episode(&policy, env.as_mut(), &pref, seed, |step| {
            task += step.rewards[0] as f64;
            steps += 1;
            end = step.obs[UPRIGHT];
            if end > 0.9 {
                upright += 1;
                first.get_or_insert(steps);
            }
            largest.push(step.obs[HINGE_ANGLES].iter().fold(0.0f32, |m, a| m.max(a.abs())));
        })?;
        let start = start[UPRIGHT];
        let first = first.map_or("never".to_owned(), |s| s.to_string());
        let within = largest.iter().filter(|a| **a < LIMIT).count();
        largest.sort_by(f32::total_cmp);
        let median = largest[largest.len() / 2].to_degrees();
        println!(
            "{seed:>4}  {start:>+13.3}  {end:>+11.3}  {upright:>8}/{steps:<4}  {first:>13}  \
             {within:>7}/{steps:<4}  {median:>13.1}  {task:.1}"
        );
    }
    Ok(())
}
