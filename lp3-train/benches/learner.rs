//! `cargo xtask bench learner`, in one run:
//! 1. learner updates per second with Acme-sized networks (policy 256-256-256, critic
//!    512-512-256, batch 256, 20 action samples, 51 atoms) on one and two threads, with the
//!    E-step critic forward's FLOP rate against the one-thread peak of the sgemm the learner
//!    uses, on a large square product (measured by this program);
//! 2. ms per update on cartpole-swingup's shapes at the control defaults and at Acme's sizes,
//!    on one and two threads; each phase with the FLOP rate of its matrix products against the
//!    sgemm peak at that thread count; and the update right after 1,000 inline-actor steps
//!    (what `env_steps_per_update = 1` does);
//! 3. env steps/s of `lp3 train` with the samples-per-insert limiter at 32 and 256.
//!
//! `-- updates` prints section 2's update times alone, in the lines that the previous
//! version's benchmark printed, for a side-by-side comparison.
//!
//! The element-wise kernels run in their AVX2 versions where the CPU has them
//! (`lp3_train::learner::simd`); the first line says which.

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::env::make;
use lp3_train::learner::{Learner, LearnerConfig, UpdateTimes, UpdateWork};
use lp3_train::objective::Constraint;
use lp3_train::problem::Problem;
use lp3_train::replay::Transition;
use std::time::Instant;

fn main() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    // `cargo bench -p lp3-train --bench learner -- loop THREADS`: the host learner at the
    // control defaults for 20 s, for a profiler (`perf record`) to attach to.
    let args: Vec<String> = std::env::args().collect();
    if let Some(at) = args.iter().position(|a| a == "loop") {
        let threads = args.get(at + 1).and_then(|t| t.parse().ok()).unwrap_or(1);
        return profile_loop(threads);
    }
    println!("element-wise kernels: {}", lp3_train::learner::simd::active());
    if args.iter().any(|a| a == "updates") {
        return updates_table();
    }
    acme_sizes_section();
    updates_table();
    rate_limited_runs();
}

/// Updates per second at Acme's sizes on one and two threads, with the E-step critic
/// forward's FLOP rate against the measured peak.
fn acme_sizes_section() {
    let lines: Vec<_> = [
        (Algorithm::MoMpo, 1),
        (Algorithm::MoMpoD, 1),
        (Algorithm::MoMpo, 2),
        (Algorithm::MoMpoD, 2),
    ]
    .into_iter()
    .map(|(algo, threads)| (algo, threads, acme_sizes(algo, threads)))
    .collect();
    // Measured after the updates above, on a warm core (a cold first measurement read low).
    let peak = sgemm_peak(1);
    for (algo, threads, (per_update, e_step, flops)) in lines {
        println!(
            "{:<9} learner, {threads} thr {:>6.2} updates/s ({:>7.1} ms/update); E-step critic forward {:>6.1} ms = {:>6.2} GFLOP/s, {:.0}% of the one-thread peak",
            algo.name(),
            1.0 / per_update,
            per_update * 1e3,
            e_step * 1e3,
            flops / e_step / 1e9,
            100.0 * flops / e_step / peak
        );
    }
    let peer = peak_of(Sgemm::Matrixmultiply, 1);
    println!(
        "peak: {:.2} GFLOP/s (1024x1024x1024 f32 product on one thread, best of 4, on the learner's sgemm, {} path; matrixmultiply's reaches {:.2}, ratio {:.2})",
        peak / 1e9,
        lp3_train::learner::gemm::kernel::active(),
        peer / 1e9,
        peak / peer
    );
}

/// (seconds per update, seconds per E-step critic forward, that forward's FLOPs) of `algo`
/// on `threads` learner threads at Acme's sizes on the toy shape.
fn acme_sizes(algo: Algorithm, threads: usize) -> (f64, f64, f64) {
    let task = "toy-fonseca-fleming";
    let mut cfg = TrainConfig::for_task(task, algo);
    cfg.learner_threads = threads;
    cfg.policy_hidden = vec![256, 256, 256];
    cfg.critic_hidden = vec![512, 512, 256];
    cfg.batch = 256;
    cfg.action_samples = 20;
    cfg.constraints = vec!["r2>=-0.5".into()];
    let spec = make(task).unwrap().spec().clone();
    let constraints: Vec<Constraint> = cfg.constraints.iter().map(|c| c.parse().unwrap()).collect();
    let problem = Problem::new(&spec, &constraints, cfg.gamma).unwrap();
    let mut learner = Learner::new(&LearnerConfig::of(&cfg), spec.clone(), problem);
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
    let input = spec.obs_dim + spec.action_dim + learner.features().objectives.len();
    let mut widths = vec![input];
    widths.extend(&cfg.critic_hidden);
    widths.push(spec.objectives.len() * cfg.atoms);
    let macs: f64 = widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum();
    (per_update, e_step, 2.0 * rows * macs)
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
    (Learner::new(&LearnerConfig::of(&cfg), spec, problem), batch)
}

/// Mean phase times of `reps` updates (ms), their sum, and the ms of the update right after
/// `acting` inline-actor steps of 16 states.
struct Measured {
    update: f64,
    phases: UpdateTimes,
    work: UpdateWork,
    after_acting: f64,
}

fn update_ms(
    task: &str,
    sizes: Option<(Vec<usize>, Vec<usize>, usize)>,
    threads: usize,
    acting: usize,
) -> Measured {
    let small = sizes.is_none();
    let (mut learner, batch) = learner_and_batch(task, 0.9, |cfg| {
        if let Some((policy, critic, batch)) = sizes {
            cfg.policy_hidden = policy;
            cfg.critic_hidden = critic;
            cfg.batch = batch;
        }
        cfg.learner_threads = threads;
    });
    let refs: Vec<&Transition> = batch.iter().collect();
    learner.step(&refs);
    let reps = if small { 30 } else { 5 };
    let (mut phases, mut work) = (UpdateTimes::default(), UpdateWork::default());
    let start = Instant::now();
    for _ in 0..reps {
        let stats = learner.step(&refs);
        phases += stats.times;
        work += stats.multiply_adds;
    }
    let update = start.elapsed().as_secs_f64() / reps as f64 * 1e3;
    let scale = 1e3 / reps as f64;
    let phases = UpdateTimes {
        critic: phases.critic * scale,
        e_step: phases.e_step * scale,
        m_step: phases.m_step * scale,
        preference: phases.preference * scale,
    };
    let obs: Vec<&[f32]> = refs.iter().take(16).map(|t| t.obs.as_slice()).collect();
    let mut after = 0.0;
    for _ in 0..if acting > 0 { reps } else { 0 } {
        let prefs: Vec<_> = (0..obs.len()).map(|_| learner.draw_preference()).collect();
        for _ in 0..acting {
            std::hint::black_box(learner.act_sample(&obs, &prefs));
        }
        let start = Instant::now();
        learner.step(&refs);
        after += start.elapsed().as_secs_f64();
    }
    let per = |w: u64| w / reps as u64;
    Measured {
        update,
        phases,
        work: UpdateWork {
            critic: per(work.critic),
            e_step: per(work.e_step),
            m_step: per(work.m_step),
            preference: per(work.preference),
        },
        after_acting: after / reps as f64 * 1e3,
    }
}

/// The host learner's phases of each shape on one and two threads: ms per update, and the
/// FLOP rate of the phase's matrix products (two FLOPs per multiply-add counted by the
/// learner) against the sgemm peak at the same thread count.
fn phases_table(lines: &[(&str, Measured, Measured)]) {
    let peaks = [sgemm_peak(1), sgemm_peak(2)];
    println!("learner phases: ms per update, the GFLOP/s of the phase's matrix products and their share of the sgemm peak at that thread count:");
    println!(
        "{:<40} {:>24} {:>24} {:>24} {:>24}",
        "shape, threads", "critic", "E-step", "M-step", "Module 2"
    );
    for (name, one, two) in lines {
        for (threads, m) in [(1, one), (2, two)] {
            let peak = peaks[threads - 1];
            let cell = |ms: f64, macs: u64| {
                let rate = 2.0 * macs as f64 / (ms * 1e-3) / 1e9;
                format!(
                    "{ms:>5.2} ms {rate:>5.1} GF/s {:>3.0}%",
                    100.0 * rate * 1e9 / peak
                )
            };
            let (t, w) = (&m.phases, &m.work);
            println!(
                "{:<40} {:>24} {:>24} {:>24} {:>24}",
                format!("{name}, {threads} thr"),
                cell(t.critic, w.critic),
                cell(t.e_step, w.e_step),
                cell(t.m_step, w.m_step),
                cell(t.preference, w.preference)
            );
        }
    }
    println!(
        "sgemm peak (the learner's, 1024x1024x1024 f32, rows split over the threads, best of 4): {:.1} GFLOP/s on 1 thread, {:.1} on 2",
        peaks[0] / 1e9,
        peaks[1] / 1e9
    );
}

/// ms per update on cartpole-swingup's shapes, one and two threads, then each phase.
fn updates_table() {
    println!("learner, MO-MPO-D on cartpole-swingup's shapes (one constraint), ms per update, this run:");
    println!("{:<34} {:>15} {:>15}", "shape", "learner 1 thr", "learner 2 thr");
    let acme = Some((vec![256, 256, 256], vec![512, 512, 256], 256));
    let shapes = [
        ("cartpole-swingup, control defaults", None),
        ("cartpole-swingup, Acme sizes", acme),
    ];
    let mut phase_lines = Vec::new();
    for (name, sizes) in shapes {
        let task = "cartpole-swingup";
        let one = update_ms(task, sizes.clone(), 1, 0);
        let two = update_ms(task, sizes, 2, 0);
        println!("{name:<34} {:>12.2} ms {:>12.2} ms", one.update, two.update);
        phase_lines.push((name, one, two));
    }
    phases_table(&phase_lines);
    println!("acting between updates (the update right after 1,000 act_sample calls on 16 states, as the inline actor makes them), control defaults:");
    let h = update_ms("cartpole-swingup", None, 1, 1000);
    println!(
        "  learner {:.1} ms -> {:.1} ms after acting",
        h.update, h.after_acting
    );
}

/// Environment steps per second of `lp3 train` (MPO on cartpole-swingup's task, one actor
/// thread, batch 256, control-default networks) with the samples-per-insert limiter at 32 and
/// 256: 1,500 learner steps after 1,000 warm-up transitions.
fn rate_limited_runs() {
    println!("lp3 train, MPO on cartpole-swingup (one actor thread, batch 256, 1,500 updates):");
    for samples_per_insert in [32, 256] {
        let mut cfg = TrainConfig::for_task("cartpole-swingup", Algorithm::MoMpo);
        cfg.objectives = vec!["task".into()];
        cfg.actors = 1;
        cfg.batch = 256;
        cfg.env_steps_per_update = 256 / samples_per_insert;
        cfg.replay_min = 1000;
        cfg.steps = 1500;
        cfg.log_every = 500;
        let dir = std::env::temp_dir().join(format!("lp3-bench-spi-{samples_per_insert}"));
        let _ = std::fs::remove_dir_all(&dir);
        let start = Instant::now();
        let summary = lp3_train::run::train(&cfg, &dir, true).expect("the bench run trains");
        let wall = start.elapsed().as_secs_f64();
        let _ = std::fs::remove_dir_all(&dir);
        println!(
            "  samples per insert {samples_per_insert:>3}: {:>8.0} env steps/s, {:>6.1} updates/s ({} env steps in {wall:.1} s, evaluation included)",
            summary.env_steps as f64 / wall,
            summary.learner_steps as f64 / wall,
            summary.env_steps
        );
    }
}

fn profile_loop(threads: usize) {
    let (mut learner, batch) = learner_and_batch("cartpole-swingup", 0.9, |cfg| {
        cfg.learner_threads = threads;
    });
    let refs: Vec<&Transition> = batch.iter().collect();
    let start = Instant::now();
    let mut updates = 0;
    let mut t = UpdateTimes::default();
    while start.elapsed().as_secs() < 20 {
        t += learner.step(&refs).times;
        updates += 1;
    }
    let ms = |s: f64| s * 1e3 / updates as f64;
    println!(
        "{:.2} ms per update: critic {:.2}, E-step {:.2}, M-step {:.2}, Module 2 {:.2}",
        ms(start.elapsed().as_secs_f64()),
        ms(t.critic),
        ms(t.e_step),
        ms(t.m_step),
        ms(t.preference)
    );
}

/// Which sgemm a peak is measured on.
#[derive(Clone, Copy)]
enum Sgemm {
    /// The learner's (`lp3_train::learner::gemm::kernel`: the same bits on every CPU).
    Learner,
    /// `matrixmultiply`'s, the learner's before this kernel (its FMA or non-FMA kernels chosen
    /// by the CPU): the peer.
    Matrixmultiply,
}

/// FLOP/s of a 1024x1024x1024 f32 product on `which` sgemm, its rows split over `threads`,
/// best of 4.
fn peak_of(which: Sgemm, threads: usize) -> f64 {
    use lp3_train::learner::gemm::kernel::{gemm, View};
    let n = 1024;
    let (a, b) = (vec![0.5f32; n * n], vec![0.25f32; n * n]);
    let mut c = vec![0.0f32; n * n];
    let rows = n / threads;
    let mut best = 0.0f64;
    for _ in 0..4 {
        let start = Instant::now();
        std::thread::scope(|scope| {
            for (t, block) in c.chunks_mut(rows * n).enumerate() {
                let (a, b) = (&a[t * rows * n..], &b);
                scope.spawn(move || match which {
                    Sgemm::Learner => {
                        let m = block.len() / n;
                        gemm(View::rows(&a[..m * n], n), View::rows(b, n), block, [m, n, n]);
                    }
                    // SAFETY: `a` holds this block's rows, `b` the whole matrix, `block` its
                    // `rows` rows of the result, all row-major with stride `n`.
                    Sgemm::Matrixmultiply => unsafe {
                        matrixmultiply::sgemm(
                            block.len() / n,
                            n,
                            n,
                            1.0,
                            a.as_ptr(),
                            n as isize,
                            1,
                            b.as_ptr(),
                            n as isize,
                            1,
                            0.0,
                            block.as_mut_ptr(),
                            n as isize,
                            1,
                        )
                    },
                });
            }
        });
        best = best.max(2.0 * (n * n * n) as f64 / start.elapsed().as_secs_f64());
    }
    best
}

/// The learner's sgemm peak on `threads` threads.
fn sgemm_peak(threads: usize) -> f64 {
    peak_of(Sgemm::Learner, threads)
}
