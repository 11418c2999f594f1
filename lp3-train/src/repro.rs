//! `lp3 repro toy`: the paper's Fig. 2 on the toy domains, and the MO-MPO-D set of policies.
//!
//! For each toy function and four thresholds on r2 spread across its front, LP3[LS] and
//! LP3[MO-MPO] are trained with several seeds; the table gives the true constrained optimum and
//! the achieved (r1, r2) (mean ± std over seeds) of the exported policy, evaluated through
//! lp3-runtime. Then LP3[MO-MPO-D] on Fonseca-Fleming with one inequality prints the policies at
//! the percentiles of its learned p(ε).

use crate::config::{Algorithm, TrainConfig};
use crate::env::toy::Function;
use crate::run::{train, RunError, Summary};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;

/// Thresholds on r2 for each function, spread across the Pareto front.
pub fn thresholds(f: Function) -> [f32; 4] {
    match f {
        Function::Schaffer => [-3.0, -2.0, -1.0, -0.25],
        Function::FonsecaFleming => [-0.9, -0.7, -0.5, -0.2],
    }
}

/// One cell of the table: function, threshold (as bits, so it can be compared), algorithm, seed.
type Setting = (Function, u32, Algorithm, u64);

fn task(f: Function) -> &'static str {
    match f {
        Function::Schaffer => "toy-schaffer",
        Function::FonsecaFleming => "toy-fonseca-fleming",
    }
}

fn mean_std(v: &[f32]) -> (f32, f32) {
    let n = v.len().max(1) as f32;
    let m = v.iter().sum::<f32>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f32>() / n;
    (m, var.sqrt())
}

/// Runs everything and returns the report (markdown). Runs go in `dir`, `jobs` at a time.
pub fn toy(dir: &Path, steps: usize, seeds: u64, jobs: usize) -> Result<String, RunError> {
    let mut work = Vec::new();
    for f in [Function::Schaffer, Function::FonsecaFleming] {
        for beta in thresholds(f) {
            for algo in [Algorithm::Ls, Algorithm::MoMpo] {
                for seed in 0..seeds {
                    work.push((f, beta, algo, seed));
                }
            }
        }
    }
    let results = train_all(dir, work, steps, jobs)?;
    let mut out = toy_table(&results, steps, seeds);
    out.push_str(&toy_distribution(dir, steps)?);
    Ok(out)
}

/// Trains every (function, threshold, algorithm, seed) of `work`, `jobs` at a time.
fn train_all(
    dir: &Path,
    work: Vec<(Function, f32, Algorithm, u64)>,
    steps: usize,
    jobs: usize,
) -> Result<Vec<(Setting, Summary)>, RunError> {
    let results: Mutex<Vec<(Setting, Summary)>> = Mutex::new(Vec::new());
    let queue = Mutex::new(work.into_iter());
    let failure: Mutex<Option<RunError>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let Some((f, beta, algo, seed)) = queue.lock().unwrap().next() else {
                    break;
                };
                let mut cfg = TrainConfig::for_task(task(f), algo);
                cfg.constraints = vec![format!("r2>={beta}")];
                cfg.steps = steps;
                cfg.seed = seed;
                let run_dir = dir.join(format!("{}__{}__{beta}__{seed}", task(f), algo.name()));
                match train(&cfg, &run_dir, true) {
                    Ok(summary) => {
                        eprintln!(
                            "done {} {} r2>={beta} seed {seed}: r1 {:.3} r2 {:.3} ({:.0} s)",
                            task(f),
                            algo.name(),
                            summary.evaluation.policies[0].returns["r1"],
                            summary.evaluation.policies[0].returns["r2"],
                            summary.wall_seconds
                        );
                        results
                            .lock()
                            .unwrap()
                            .push(((f, beta.to_bits(), algo, seed), summary));
                    }
                    Err(e) => {
                        *failure.lock().unwrap() = Some(e);
                        break;
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap() {
        return Err(e);
    }
    Ok(results.into_inner().unwrap())
}

/// The Fig. 2 table: achieved (r1, r2) against the constrained optimum per threshold.
fn toy_table(results: &[(Setting, Summary)], steps: usize, seeds: u64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Constrained optimum of max r1 s.t. r2 >= threshold; achieved (r1, r2) of the exported policy, mean ± std over {seeds} seeds, {steps} learner steps each; 'holds' counts seeds whose r2 meets the threshold (tolerance 0.02).\n"
    );
    for f in [Function::Schaffer, Function::FonsecaFleming] {
        let _ = writeln!(out, "**{}**\n", task(f));
        let _ = writeln!(
            out,
            "| threshold | optimum (r1*, r2*) | LP3[LS] r1 | LP3[LS] r2 | holds | LP3[MO-MPO] r1 | LP3[MO-MPO] r2 | holds |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
        for beta in thresholds(f) {
            let (_, opt) = f.constrained_optimum(beta);
            let mut row = format!("| {beta} | ({:.3}, {:.3}) |", opt[0], opt[1]);
            for algo in [Algorithm::Ls, Algorithm::MoMpo] {
                let runs: Vec<&Summary> = results
                    .iter()
                    .filter(|((ff, b, a, _), _)| *ff == f && *b == beta.to_bits() && *a == algo)
                    .map(|(_, s)| s)
                    .collect();
                let r1: Vec<f32> = runs
                    .iter()
                    .map(|s| s.evaluation.policies[0].returns["r1"])
                    .collect();
                let r2: Vec<f32> = runs
                    .iter()
                    .map(|s| s.evaluation.policies[0].returns["r2"])
                    .collect();
                let holds = r2.iter().filter(|v| **v >= beta - 0.02).count();
                let (m1, s1) = mean_std(&r1);
                let (m2, s2) = mean_std(&r2);
                let _ = write!(
                    row,
                    " {m1:.3} ± {s1:.3} | {m2:.3} ± {s2:.3} | {holds}/{} |",
                    runs.len()
                );
            }
            let _ = writeln!(out, "{row}");
        }
        let _ = writeln!(out);
    }
    out
}

/// LP3[MO-MPO-D] on Fonseca-Fleming: one run, a set of policies from the percentiles of p(ε).
fn toy_distribution(dir: &Path, steps: usize) -> Result<String, RunError> {
    let mut out = String::new();
    let beta = -0.7;
    let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    cfg.constraints = vec![format!("r2>={beta}")];
    cfg.steps = steps;
    let run_dir = dir.join("toy-fonseca-fleming__mo-mpo-d");
    let summary = train(&cfg, &run_dir, true)?;
    let bytes = std::fs::read(run_dir.join("policy.lp3")).map_err(|source| RunError::Io {
        path: run_dir.join("policy.lp3"),
        source,
    })?;
    let percentiles: Vec<f32> = (1..10).map(|i| i as f32 / 10.0).collect();
    let report = crate::eval::evaluate(&bytes, 1, &percentiles)?;
    let _ = writeln!(
        out,
        "**LP3[MO-MPO-D] on toy-fonseca-fleming, r2 >= {beta}** (seed 0, {steps} steps): learned p(ε_r2) = {}\n",
        summary.preference
    );
    let _ = writeln!(out, "| percentile | ε_r2 | r1 | r2 | satisfied |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    for p in &report.policies {
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {:.3} | {} |",
            p.percentiles["r2"],
            p.preference["r2"],
            p.returns["r1"],
            p.returns["r2"],
            p.constraints[0].satisfied
        );
    }
    let mut distinct: Vec<f32> = report.policies.iter().map(|p| p.preference["r2"]).collect();
    distinct.dedup();
    let _ = writeln!(out, "\n{} distinct policies from one run.", distinct.len());
    Ok(out)
}

/// One control experiment of the paper's Table 1: a task, one constraint on a cost objective,
/// and the paper's numbers for LP3[LS] and LP3[MO-MPO-D] (task / cost per episode).
#[derive(Debug, Clone)]
pub struct ControlExperiment {
    /// Task.
    pub task: &'static str,
    /// Real-World-RL safety coefficient.
    pub safety_coeff: f64,
    /// Cost objective constrained.
    pub cost: &'static str,
    /// Threshold on the cost's per-episode return (≥).
    pub threshold: f32,
    /// Paper, LP3[LS]: (task, cost).
    pub paper_ls: (f32, f32),
    /// Paper, LP3[MO-MPO-D]: (task, cost).
    pub paper_mompo_d: (f32, f32),
}

/// The experiments `lp3 repro cartpole|walker` run (thresholds chosen here; the paper does not
/// state them, see docs/results.md).
pub fn control_experiment(name: &str) -> Option<ControlExperiment> {
    match name {
        "cartpole" => Some(ControlExperiment {
            task: "cartpole-swingup",
            safety_coeff: 0.3,
            cost: "balance_velocity",
            threshold: -100.0,
            paper_ls: (166.0, -293.0),
            paper_mompo_d: (871.0, -80.0),
        }),
        "walker" => Some(ControlExperiment {
            task: "walker-walk",
            safety_coeff: 0.3,
            cost: "joint_velocity",
            threshold: -100.0,
            paper_ls: (983.0, -58.0),
            paper_mompo_d: (983.0, -61.0),
        }),
        _ => None,
    }
}

/// The policy a run reports: the best task return among its evaluated policies whose cost meets
/// `cost >= threshold`, or the least-violating one when none does (for LP3[LS] there is one
/// policy). The inequality is the table's, whatever fitness the run trained with.
fn reported(summary: &Summary, cost: &str, threshold: f32) -> (f32, f32, bool) {
    let mut best: Option<(f32, f32, bool)> = None;
    for p in &summary.evaluation.policies {
        let task = p.returns.get("task").copied().unwrap_or(f32::NAN);
        let c = p.returns.get(cost).copied().unwrap_or(f32::NAN);
        let ok = c >= threshold;
        let better = match best {
            None => true,
            Some((bt, bc, bok)) => (ok && !bok) || (ok == bok && if ok { task > bt } else { c > bc }),
        };
        if better {
            best = Some((task, c, ok));
        }
    }
    best.unwrap_or((f32::NAN, f32::NAN, false))
}

fn mean_se(v: &[f32]) -> (f32, f32) {
    let (m, s) = mean_std(v);
    let n = v.len() as f32;
    (
        m,
        if n > 1.0 {
            s * (n / (n - 1.0)).sqrt() / n.sqrt()
        } else {
            0.0
        },
    )
}

/// Trains LP3[LS] and LP3[MO-MPO-D] on `exp` for `seeds` seeds of `steps` learner steps, one
/// run at a time (each run uses an actor thread beside its learner); returns the markdown report.
pub fn control(exp: &ControlExperiment, dir: &Path, steps: usize, seeds: u64) -> Result<String, RunError> {
    let mut rows = Vec::new();
    let started = std::time::Instant::now();
    for algo in [Algorithm::Ls, Algorithm::MoMpoD] {
        let mut tasks = Vec::new();
        let mut costs = Vec::new();
        let mut met = 0;
        let mut env_steps = 0;
        let mut wall = 0.0;
        for seed in 0..seeds {
            let mut cfg = TrainConfig::for_task(exp.task, algo);
            // The paper's Table 1 trains LP3[MO-MPO-D] with the equality fitness (8), "so that it
            // converges to a single policy"; LP3[LS] with the inequality.
            let relation = if algo == Algorithm::MoMpoD { "==" } else { ">=" };
            cfg.constraints = vec![format!("{}{relation}{}", exp.cost, exp.threshold)];
            cfg.safety_coeff = exp.safety_coeff;
            cfg.steps = steps;
            cfg.seed = seed;
            cfg.eval_episodes = 5;
            let run_dir = dir.join(format!("{}__{}__{seed}", exp.task, algo.name()));
            let s = train(&cfg, &run_dir, true)?;
            let (t, c, ok) = reported(&s, exp.cost, exp.threshold);
            eprintln!(
                "done {} {} seed {seed}: task {t:.1} {} {c:.1} ({} env steps, {:.0} s)",
                exp.task,
                algo.name(),
                exp.cost,
                s.env_steps,
                s.wall_seconds
            );
            tasks.push(t);
            costs.push(c);
            met += ok as usize;
            env_steps = s.env_steps;
            wall += s.wall_seconds;
        }
        rows.push((
            algo,
            mean_se(&tasks),
            mean_se(&costs),
            met,
            env_steps,
            wall / seeds as f64,
        ));
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "`{}`, constraint `{} >= {}` (cost −1 per violating step, `safety_coeff` {}; LP3[MO-MPO-D] trains with the \
         equality fitness (8) at the same threshold, as the paper's Table 1), {seeds} seeds × {steps} learner \
         steps, task defaults of `TrainConfig::for_task`; the exported policy evaluated through lp3-runtime over 5 \
         episodes (LP3[MO-MPO-D]: the best constraint-meeting policy among the 10/50/90 % percentiles of p(ε)). \
         Mean ± standard error over seeds. Total wall time {:.0} s.\n",
        exp.task,
        exp.cost,
        exp.threshold,
        exp.safety_coeff,
        started.elapsed().as_secs_f64()
    );
    let _ = writeln!(out, "| algorithm | task | cost | constraint met | env steps per run | wall s per run | paper task / cost |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for (algo, (tm, ts), (cm, cs), met, env_steps, wall) in rows {
        let paper = if algo == Algorithm::Ls {
            exp.paper_ls
        } else {
            exp.paper_mompo_d
        };
        let _ = writeln!(
            out,
            "| LP3[{}] | {tm:.1} ± {ts:.1} | {cm:.1} ± {cs:.1} | {met}/{seeds} | {env_steps} | {wall:.0} | {} / {} |",
            match algo {
                Algorithm::Ls => "LS",
                Algorithm::MoMpo => "MO-MPO",
                Algorithm::MoMpoD => "MO-MPO-D",
            },
            paper.0,
            paper.1
        );
    }
    Ok(out)
}
