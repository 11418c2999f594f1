//! Where a quadruped-walk policy's episodes go: for each evaluation seed, the torso's
//! uprightness (`torso_upright`, observation 47: the torso z axis' vertical component) at the
//! start and at the end, how many steps it spends upright (above 0.9) and the first such step,
//! and the task return. It reads a task-alone `policy.lp3` (the preference [1.0]) and runs the
//! same seeds as `lp3 eval` (1, 2, …).
//!
//!   cargo run --release -p lp3-train --example quadruped_upright -- POLICY.lp3 EPISODES

use lp3_runtime::Policy;
use lp3_train::judge::eval::run_episode;
use std::error::Error;

/// `torso_upright` in quadruped-walk's observation (after hinge qpos 16, qvel 16, activations
/// 12 and the torso velocity 3).
const UPRIGHT: usize = 47;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, episodes] = args.as_slice() else {
        return Err("usage: quadruped_upright POLICY.lp3 EPISODES".into());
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
    let pref = policy.preference(&[1.0])?;
    println!("seed  upright_start  upright_end  steps_upright  first_upright  task");
    for seed in 1..=episodes {
        let (mut task, mut steps, mut upright, mut first) = (0.0f64, 0, 0, None);
        let mut end = 0.0;
        let start = run_episode(&policy, env.as_mut(), &pref, seed, |step| {
            task += step.rewards[0] as f64;
            steps += 1;
            end = step.obs[UPRIGHT];
            if end > 0.9 {
                upright += 1;
                first.get_or_insert(steps);
            }
        })?;
        let start = start[UPRIGHT];
        let first = first.map_or("never".to_owned(), |s| s.to_string());
        println!("{seed:>4}  {start:>+13.3}  {end:>+11.3}  {upright:>8}/{steps:<4}  {first:>13}  {task:.1}");
    }
    Ok(())
}
