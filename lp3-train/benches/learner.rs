//! `cargo xtask bench learner`: learner updates per second with Acme-sized networks (policy
//! 256-256-256, critic 512-512-256, batch 256, 20 action samples, 51 atoms), the E-step
//! critic forward's achieved FLOP rate, and its ratio to the peak this machine reaches with the
//! same backend on a large square matmul (measured by this program). One thread.
//!
//! Then the E-step with and without `e_step_shared_state` (the state part of the critic's first
//! layer computed once per state rather than once per sampled action), on the toy shape and on
//! humanoid-walk's (67 observations, 21 actions), side by side.
//!
//! Last, the forward-only passes (target networks, acting, Module 2) on the autodiff device
//! (`plain_forward = false`, the learner before it) and on the plain backend (`plain_forward =
//! true`), side by side: ms per update at the control defaults (cartpole-swingup's shapes) and
//! at Acme's sizes, and after 1,000 inline-actor steps between two updates (what
//! `env_steps_per_update = 1` does).

use burn::tensor::{Device, Tensor, TensorData};
use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::env::make;
use lp3_train::learner::{host, Learner};
use lp3_train::objective::Constraint;
use lp3_train::problem::Problem;
use lp3_train::replay::Transition;
use std::time::Instant;

fn main() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let task = "toy-fonseca-fleming";
    let mut lines = Vec::new();
    for (algo, threads) in [
        (Algorithm::MoMpo, 1),
        (Algorithm::MoMpoD, 1),
        (Algorithm::MoMpo, 2),
        (Algorithm::MoMpoD, 2),
    ] {
        let mut cfg = TrainConfig::for_task(task, algo);
        cfg.learner_threads = threads;
        cfg.policy_hidden = vec![256, 256, 256];
        cfg.critic_hidden = vec![512, 512, 256];
        cfg.batch = 256;
        cfg.action_samples = 20;
        cfg.constraints = vec!["r2>=-0.5".into()];
        cfg.e_step_shared_state = false;
        let spec = make(task).unwrap().spec().clone();
        let constraints: Vec<Constraint> = cfg.constraints.iter().map(|c| c.parse().unwrap()).collect();
        let problem = Problem::new(&spec, &constraints, cfg.gamma).unwrap();
        let mut learner = Learner::new(cfg.clone(), spec.clone(), problem, Device::flex().autodiff());
        let batch: Vec<Transition> = (0..cfg.batch)
            .map(|i| Transition {
                obs: vec![1.0],
                action: vec![(i as f32 / cfg.batch as f32) * 4.0 - 2.0],
                rewards: vec![-0.5, -0.5],
                discount: 0.0,
                next_obs: vec![1.0],
            })
            .collect();
        let refs: Vec<&Transition> = batch.iter().collect();
        learner.step(&refs); // warm-up
        let updates = 10;
        let start = Instant::now();
        for _ in 0..updates {
            learner.step(&refs);
        }
        let per_update = start.elapsed().as_secs_f64() / updates as f64;
        learner.e_step_q(&refs);
        let reps = 5;
        let start = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(learner.e_step_q(&refs));
        }
        let e_step = start.elapsed().as_secs_f64() / reps as f64;
        // FLOPs of the critic forward over N·B rows (2 per multiply-accumulate).
        let rows = (cfg.batch * cfg.action_samples) as f64;
        let input = spec.obs_dim + spec.action_dim + learner.features.objectives.len();
        let mut widths = vec![input];
        widths.extend(&cfg.critic_hidden);
        widths.push(spec.objectives.len() * cfg.atoms);
        let macs: f64 = widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum();
        let flops = 2.0 * rows * macs;
        lines.push((algo, threads, per_update, e_step, flops));
    }
    // Measured after the updates above, on a warm core (a cold first measurement read low).
    let peak = matmul_peak();
    for (algo, threads, per_update, e_step, flops) in lines {
        println!(
            "{:<9} {threads} thread(s): {:>6.2} updates/s ({:>7.1} ms/update); E-step critic forward {:>6.1} ms = {:>6.2} GFLOP/s, {:.0}% of the one-thread peak",
            algo.name(),
            1.0 / per_update,
            per_update * 1e3,
            e_step * 1e3,
            flops / e_step / 1e9,
            100.0 * flops / e_step / peak
        );
    }
    println!(
        "peak: {:.2} GFLOP/s (1024x1024x1024 f32 matmul, burn's backend, one thread, best of 3)",
        peak / 1e9
    );
    plain_forward_table();
    println!("(the E-step lines above: target networks on the host, the state part of the critic's first layer shared; below, burn's target forward with and without sharing)");
    println!(
        "{:<22} {:>16} {:>16} {:>9} {:>15} {:>15} {:>9}",
        "shape (MO-MPO-D)",
        "E-step repeated",
        "E-step shared",
        "ratio",
        "update repeated",
        "update shared",
        "ratio"
    );
    for task in ["toy-fonseca-fleming", "humanoid-walk"] {
        let (e0, u0) = e_step_and_update_ms(task, false);
        let (e1, u1) = e_step_and_update_ms(task, true);
        println!(
            "{task:<22} {e0:>13.1} ms {e1:>13.1} ms {:>8.2}x {u0:>12.1} ms {u1:>12.1} ms {:>8.2}x",
            e0 / e1,
            u0 / u1
        );
    }
}

/// ms per E-step critic forward and per update, for `task`'s shape with Acme-sized networks
/// and burn's target forward.
fn e_step_and_update_ms(task: &str, shared: bool) -> (f64, f64) {
    let (mut learner, batch) = learner_and_batch(task, 0.0, |cfg| {
        cfg.policy_hidden = vec![256, 256, 256];
        cfg.critic_hidden = vec![512, 512, 256];
        cfg.batch = 256;
        cfg.action_samples = 20;
        cfg.e_step_shared_state = shared;
        cfg.host_target_forward = false;
    });
    let refs: Vec<&Transition> = batch.iter().collect();
    learner.step(&refs);
    learner.e_step_q(&refs);
    let reps = 5;
    let start = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(learner.e_step_q(&refs));
    }
    let e = start.elapsed().as_secs_f64() / reps as f64;
    let start = Instant::now();
    for _ in 0..reps {
        learner.step(&refs);
    }
    let u = start.elapsed().as_secs_f64() / reps as f64;
    (e * 1e3, u * 1e3)
}

/// A MO-MPO-D learner on `task` (its first cost constrained), its config changed by
/// `configure`, and a batch of made-up transitions of its shape with `discount`.
fn learner_and_batch(
    task: &str,
    discount: f32,
    configure: impl FnOnce(&mut TrainConfig),
) -> (Learner, Vec<Transition>) {
    let mut cfg = TrainConfig::for_task(task, Algorithm::MoMpoD);
    configure(&mut cfg);
    let spec = make(task).unwrap().spec().clone();
    cfg.constraints = vec![format!("{}>=-0.5", spec.objectives[1])];
    let constraints: Vec<Constraint> = cfg.constraints.iter().map(|c| c.parse().unwrap()).collect();
    let problem = Problem::new(&spec, &constraints, cfg.gamma).unwrap();
    let batch = (0..cfg.batch)
        .map(|i| Transition {
            obs: (0..spec.obs_dim)
                .map(|j| ((i * 7 + j) % 13) as f32 / 13.0 - 0.5)
                .collect(),
            action: (0..spec.action_dim)
                .map(|j| ((i + j) % 5) as f32 / 5.0 - 0.4)
                .collect(),
            rewards: vec![-0.5; spec.objectives.len()],
            discount,
            next_obs: vec![0.1; spec.obs_dim],
        })
        .collect();
    (Learner::new(cfg, spec, problem, Device::flex().autodiff()), batch)
}

/// (ms per update, ms per update right after `acting` inline-actor steps of 16 states).
/// Where the forward-only passes run.
#[derive(Clone, Copy)]
enum Forward {
    /// On the autodiff device (the learner before `plain_forward`).
    Autodiff,
    /// On burn's plain backend (`plain_forward`).
    Plain,
    /// Target networks on the host (`host_target_forward`, the default), the rest plain.
    Host,
    /// As `Host`, with this many learner threads.
    HostThreads(usize),
}

fn update_ms(
    task: &str,
    sizes: Option<(Vec<usize>, Vec<usize>, usize)>,
    forward: Forward,
    acting: usize,
) -> (f64, f64) {
    let (mut learner, batch) = learner_and_batch(task, 0.9, |cfg| {
        if let Some((policy, critic, batch)) = sizes {
            cfg.policy_hidden = policy;
            cfg.critic_hidden = critic;
            cfg.batch = batch;
        }
        (cfg.plain_forward, cfg.host_target_forward, cfg.learner_threads) = match forward {
            Forward::Autodiff => (false, false, 1),
            Forward::Plain => (true, false, 1),
            Forward::Host => (true, true, 1),
            Forward::HostThreads(n) => (true, true, n),
        };
    });
    let refs: Vec<&Transition> = batch.iter().collect();
    learner.step(&refs);
    let reps = 5;
    let start = Instant::now();
    for _ in 0..reps {
        learner.step(&refs);
    }
    let plain_update = start.elapsed().as_secs_f64() / reps as f64;
    let obs: Vec<&[f32]> = refs.iter().take(16).map(|t| t.obs.as_slice()).collect();
    let mut after = 0.0;
    for _ in 0..reps {
        let prefs: Vec<_> = (0..obs.len()).map(|_| learner.draw_preference()).collect();
        for _ in 0..acting {
            std::hint::black_box(learner.act_sample(&obs, &prefs));
        }
        let start = Instant::now();
        learner.step(&refs);
        after += start.elapsed().as_secs_f64();
    }
    (plain_update * 1e3, after / reps as f64 * 1e3)
}

fn plain_forward_table() {
    println!("forward-only passes: on the autodiff device (before), on burn's plain backend (plain_forward), target networks on the host (host_target_forward); MO-MPO-D, ms per update:");
    println!(
        "{:<34} {:>10} {:>10} {:>10} {:>8} {:>15} {:>12} {:>8}",
        "shape", "autodiff", "plain", "host", "ratio", "autodiff +1000", "host +1000", "ratio"
    );
    let acme = Some((vec![256, 256, 256], vec![512, 512, 256], 256));
    for (name, task, sizes) in [
        ("cartpole-swingup, control defaults", "cartpole-swingup", None),
        ("cartpole-swingup, Acme sizes", "cartpole-swingup", acme),
    ] {
        let (a, a_acting) = update_ms(task, sizes.clone(), Forward::Autodiff, 1000);
        let (p, _) = update_ms(task, sizes.clone(), Forward::Plain, 0);
        let (h, h_acting) = update_ms(task, sizes, Forward::Host, 1000);
        println!(
            "{name:<34} {a:>7.1} ms {p:>7.1} ms {h:>7.1} ms {:>7.2}x {a_acting:>12.1} ms {h_acting:>9.1} ms {:>7.2}x",
            a / h,
            a_acting / h_acting
        );
    }
    println!("(ratio: autodiff over host; +1000: the update right after 1,000 act_sample calls on 16 states, as the inline actor makes them)");
    println!("learner threads (the host E-step's critic split across threads; same bits), MO-MPO-D, ms per update:");
    println!(
        "{:<34} {:>10} {:>10} {:>8}",
        "shape", "1 thread", "2 threads", "ratio"
    );
    let acme = Some((vec![256, 256, 256], vec![512, 512, 256], 256));
    for (name, sizes) in [
        ("cartpole-swingup, control defaults", None),
        ("cartpole-swingup, Acme sizes", acme),
    ] {
        let (one, _) = update_ms("cartpole-swingup", sizes.clone(), Forward::HostThreads(1), 0);
        let (two, _) = update_ms("cartpole-swingup", sizes, Forward::HostThreads(2), 0);
        println!("{name:<34} {one:>7.1} ms {two:>7.1} ms {:>7.2}x", one / two);
    }
}

fn matmul_peak() -> f64 {
    let device = Device::flex();
    let n = 1024;
    let a: Tensor<2> = Tensor::from_data(TensorData::new(vec![0.5f32; n * n], [n, n]), &device);
    let b: Tensor<2> = Tensor::from_data(TensorData::new(vec![0.25f32; n * n], [n, n]), &device);
    host(a.clone().matmul(b.clone()));
    let mut best = 0.0f64;
    for _ in 0..3 {
        let start = Instant::now();
        host(a.clone().matmul(b.clone()));
        best = best.max(2.0 * (n * n * n) as f64 / start.elapsed().as_secs_f64());
    }
    best
}
