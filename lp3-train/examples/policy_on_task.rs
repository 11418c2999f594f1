//! A policy's returns on another variant of its task: the same domain and shapes, other
//! objectives. It measures, for example, what a policy trained on the task objective alone
//! costs under a constraint it never saw. The policy acts at its median preference (or at the
//! given ε), deterministically, on seeds 1, 2, … as `lp3 eval` does; every objective of TASK
//! is reported, each episode and the mean.
//!
//!   cargo run --release -p lp3-train --example policy_on_task -- POLICY.lp3 TASK EPISODES [EPS,…]
//!   e.g. … walker-task.lp3 walker-walk,safety_coeff=0.3,objectives=task+joint_velocity 10

mod common;

use lp3_runtime::Policy;
use lp3_train::judge::eval::run_episode;
use std::error::Error;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, task, episodes, eps) = match args.as_slice() {
        [p, t, n] => (p, t, n, None),
        [p, t, n, e] => (p, t, n, Some(e)),
        _ => return Err("usage: policy_on_task POLICY.lp3 TASK EPISODES [EPS,…]".into()),
    };
    let episodes: u64 = episodes
        .parse()
        .map_err(|e| format!("EPISODES {episodes:?}: {e}"))?;
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let policy = Policy::from_bytes(&bytes)?;
    let mut env = lp3_train::judge::eval::env_for(&policy, task).map_err(|e| e.to_string())?;
    let spec = env.spec().clone();
    let pref = common::preference(&policy, eps)?;
    let names: Vec<String> = spec.objectives.iter().map(|o| o.to_string()).collect();
    println!("seed  {}", names.join("  "));
    let mut totals = vec![0.0f64; names.len()];
    for seed in 1..=episodes {
        let mut episode = vec![0.0f64; names.len()];
        run_episode(&policy, env.as_mut(), &pref, seed, |step| {
            for (e, r) in episode.iter_mut().zip(&step.rewards) {
                *e += *r as f64;
            }
        })?;
        let cells: Vec<String> = episode.iter().map(|v| format!("{v:.1}")).collect();
        println!("{seed:>4}  {}", cells.join("  "));
        for (t, e) in totals.iter_mut().zip(&episode) {
            *t += e;
        }
    }
    let means: Vec<String> = totals
        .iter()
        .map(|t| format!("{:.1}", t / episodes.max(1) as f64))
        .collect();
    println!("mean  {}", means.join("  "));
    Ok(())
}
