//! How much a p(ε) policy's preference dial changes what it does: it runs episodes at the
//! median of every learned distribution and, at each visited state, also computes the
//! deterministic action at every support point of the first distribution. It prints, per
//! support point, the root-mean-square distance of that action from the median's (over states
//! and action dimensions; actions lie in [-1, 1]), and the same distance between two
//! consecutive states' actions at the median, for scale. Then the first layer's weights: the
//! norm of the ε feature's row against the root-mean-square norm of an observation input's row.
//!
//!   cargo run --release -p lp3-train --example dial_range -- POLICY.lp3 EPISODES

use lp3_model_format::Layer;
use lp3_runtime::Policy;
use std::error::Error;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, episodes] = args.as_slice() else {
        return Err("usage: dial_range POLICY.lp3 EPISODES".into());
    };
    let episodes: u64 = episodes
        .parse()
        .map_err(|e| format!("EPISODES {episodes:?}: {e}"))?;
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let policy = Policy::from_bytes(&bytes)?;
    let model = policy.model();
    let Some(d) = model.preference.distributions.first() else {
        return Err(format!("{path} has no learned p(ε): its dial has one setting").into());
    };
    let median = *policy.selector().preference();
    let points: Vec<f32> = d.support.iter().collect();
    let prefs = points
        .iter()
        .map(|p| {
            let mut eps = median.values().to_vec();
            eps[d.objective as usize] = *p;
            policy.preference(&eps)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut env = lp3_train::judge::eval::task_env(&policy).map_err(|e| e.to_string())?;
    let a = policy.action_dim();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let (mut at_median, mut other, mut previous) = (vec![0.0; a], vec![0.0; a], vec![0.0; a]);
    let mut squares = vec![0.0f64; points.len()];
    let (mut step_squares, mut states, mut steps) = (0.0f64, 0u64, 0u64);
    let act_err = |e| format!("{e:?}");
    for seed in 1..=episodes {
        let mut obs = env.reset(seed)?;
        let mut first = true;
        loop {
            policy
                .act(&obs, &median, &mut scratch, &mut at_median)
                .map_err(act_err)?;
            for (sq, pref) in squares.iter_mut().zip(&prefs) {
                policy
                    .act(&obs, pref, &mut scratch, &mut other)
                    .map_err(act_err)?;
                *sq += distance2(&other, &at_median);
            }
            if !first {
                step_squares += distance2(&at_median, &previous);
                steps += 1;
            }
            (first, states) = (false, states + 1);
            previous.copy_from_slice(&at_median);
            let step = env.step(&at_median)?;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    let rms = |sum: f64, n: u64| (sum / (n.max(1) * a as u64) as f64).sqrt();
    let name = model.objectives[d.objective as usize].name;
    println!("{states} states at the median of p({name}); RMS action distance from the median's:");
    for (p, sq) in points.iter().zip(&squares) {
        println!("  ε = {p:<8} {:.4}", rms(*sq, states));
    }
    println!(
        "between consecutive states at the median: {:.4}",
        rms(step_squares, steps)
    );
    if let Some(Layer::Linear {
        input,
        output,
        weights,
        ..
    }) = model.network.layers.first()
    {
        let (input, output) = (*input as usize, *output as usize);
        let obs = policy.observation_dim();
        let row = |i: usize| -> f64 {
            let w = (0..output).map(|j| weights.get(i * output + j).unwrap_or(0.0) as f64);
            w.map(|v| v * v).sum::<f64>().sqrt()
        };
        let obs_rms = ((0..obs).map(|i| row(i).powi(2)).sum::<f64>() / obs as f64).sqrt();
        let eps_rows: Vec<String> = (obs..input).map(|i| format!("{:.3}", row(i))).collect();
        println!(
            "first layer: ε feature row norm {} against {obs_rms:.3} (RMS over the {obs} observation rows)",
            eps_rows.join(", ")
        );
    }
    Ok(())
}

/// Squared Euclidean distance.
fn distance2(x: &[f32], y: &[f32]) -> f64 {
    x.iter().zip(y).map(|(a, b)| ((a - b) as f64).powi(2)).sum()
}
