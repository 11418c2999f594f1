//! `cargo xtask bench env`: control steps per second per task, single thread, side by side in
//! one run with
//! (a) the limit: a raw loop of `mj_step` calls on the same model doing the same number of
//!     physics substeps, with the same actions written to `ctrl`;
//! (b) the peer: dm_control's Python environment on the same task (`dm_control_speed.py`, in
//!     the venv `cargo xtask setup` builds).
//! Ours is timed through the `Env` trait the trainer uses (f32 in and out: clipping,
//! observation and every objective's reward included). Resets are outside every timing.
//!
//! Usage: `cargo bench -p lp3-env --bench env [-- EPISODES]` (default 5 episodes of 1000 steps; the
//! fastest episode of each counts, and dm_control's rate is over all of its episodes).

use lp3_env::suite::{ControlEnv, TaskOptions, TASKS};
use lp3_env::Env;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

fn dm_control(domain: &str, task: &str, episodes: usize) -> Result<f64, String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let python = root.join("../target/deps/venv/bin/python");
    let out = Command::new(&python)
        .arg(root.join("benches/dm_control_speed.py"))
        .args([domain, task, &episodes.to_string()])
        .output()
        .map_err(|e| format!("{}: {e} (run `cargo xtask setup`)", python.display()))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    Ok(v["steps"].as_f64().unwrap_or(0.0) / v["seconds"].as_f64().unwrap_or(f64::NAN))
}

fn main() {
    let episodes: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(5);
    println!("control steps per second, single thread, best of {episodes} episodes x 1000 steps of uniform random actions");
    println!(
        "{:<18} {:>4} {:>12} {:>14} {:>12} {:>10} {:>12}",
        "task", "sub", "lp3 (Env)", "raw mj_step", "dm_control", "overhead", "vs dm_ctrl"
    );
    for task in TASKS {
        let (domain, dm_task) = match task {
            "walker-run-mo" | "humanoid-walk-mo" => continue, // same physics as walker-run / humanoid-walk
            "point-mass-easy" => ("point_mass", "easy"),
            t => t.split_once('-').expect("domain-task"),
        };
        let mut env = ControlEnv::new(task, &TaskOptions::default()).unwrap().unwrap();
        let spec = env.spec().clone();
        let mut rng = StdRng::seed_from_u64(1);
        let actions: Vec<Vec<f32>> = (0..1000)
            .map(|_| {
                (0..spec.action_dim)
                    .map(|i| rng.random_range(spec.action_low[i]..=spec.action_high[i]))
                    .collect()
            })
            .collect();
        // Ours through the trait and the raw loop, episode by episode in turn (so that the
        // machine's drift hits both alike); each keeps its fastest episode.
        let n = env.physics().n_sub_steps();
        let mut raw = ControlEnv::new(task, &TaskOptions::default()).unwrap().unwrap();
        let actions64: Vec<Vec<f64>> = actions
            .iter()
            .map(|a| a.iter().map(|v| *v as f64).collect())
            .collect();
        let (mut ours_s, mut raw_s) = (f64::INFINITY, f64::INFINITY);
        for e in 0..episodes {
            env.reset(e as u64).unwrap();
            let p = env.physics();
            let (qpos, qvel, act) = (p.qpos().to_vec(), p.qvel().to_vec(), p.act().to_vec());
            let t0 = Instant::now();
            for a in &actions {
                let s = env.step(a).unwrap();
                std::hint::black_box(&s);
            }
            ours_s = ours_s.min(t0.elapsed().as_secs_f64());
            raw.reset_to_state(&qpos, &qvel, &act).unwrap();
            let t0 = Instant::now();
            raw.raw_control_steps(&actions64, n);
            raw_s = raw_s.min(t0.elapsed().as_secs_f64());
        }
        let steps = actions.len();
        let ours = steps as f64 / ours_s;
        let limit = steps as f64 / raw_s;
        let peer = dm_control(domain, dm_task, episodes);
        let (peer_text, ratio) = match &peer {
            Ok(p) => (format!("{p:.0}"), format!("{:.1}x", ours / p)),
            Err(e) => {
                eprintln!("dm_control peer failed on {task}: {e}");
                ("-".into(), "-".into())
            }
        };
        println!(
            "{:<18} {:>4} {:>12.0} {:>14.0} {:>12} {:>9.1}% {:>12}",
            task,
            n,
            ours,
            limit,
            peer_text,
            (limit / ours - 1.0) * 100.0,
            ratio
        );
    }
    println!("overhead = time per step of lp3 over the raw mj_step loop, minus 1 (target <= 10%)");
    println!("vs dm_ctrl = lp3 steps/s over dm_control's (target >= 10x on cartpole-swingup)");
}
