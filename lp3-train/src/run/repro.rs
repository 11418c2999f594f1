//! `lp3 repro toy`: the paper's Fig. 2 on the toy domains, and the MO-MPO-D set of policies.
//!
//! For each toy function and four thresholds on r2 spread across its front, LP3[LS] and
//! LP3[MO-MPO] are trained with several seeds; the table gives the true constrained optimum and
//! the achieved (r1, r2) (mean ± std over seeds) of the exported policy, evaluated through
//! lp3-runtime. Then LP3[MO-MPO-D] on Fonseca-Fleming with one inequality prints the policies at
//! the percentiles of its learned p(ε).

use crate::config::{Algorithm, TrainConfig};
use crate::env::toy::Function;
use crate::run::{same_settings, train, train_or_continue, RunError, Summary};
use serde::Deserialize;
use std::collections::BTreeMap;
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
    let report = crate::judge::eval::evaluate(&bytes, 1, &percentiles)?;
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
    /// Seeds per algorithm unless told.
    pub seeds: u64,
    /// Paper, LP3[LS]: (task, cost).
    pub paper_ls: (f32, f32),
    /// Paper, LP3[MO-MPO-D]: (task, cost).
    pub paper_mompo_d: (f32, f32),
}

/// The experiments `lp3 repro cartpole|walker` run (thresholds chosen here; the paper does not
/// state them, see docs/journal.md).
pub fn control_experiment(name: &str) -> Option<ControlExperiment> {
    match name {
        "cartpole" => Some(ControlExperiment {
            task: "cartpole-swingup",
            safety_coeff: 0.3,
            cost: "balance_velocity",
            threshold: -100.0,
            seeds: 3,
            paper_ls: (166.0, -293.0),
            paper_mompo_d: (871.0, -80.0),
        }),
        "walker" => Some(ControlExperiment {
            task: "walker-walk",
            safety_coeff: 0.3,
            cost: "joint_velocity",
            threshold: -100.0,
            // A walker run takes about twice a cartpole run's time: one seed fits the budget.
            seeds: 1,
            paper_ls: (983.0, -58.0),
            paper_mompo_d: (983.0, -61.0),
        }),
        // The Real-World-RL quadruped constraint (every hinge within 60°·c), at the cartpole's
        // and walker's safety coefficient and threshold; the paper gives no threshold.
        "quadruped" => Some(ControlExperiment {
            task: "quadruped-walk",
            safety_coeff: 0.3,
            cost: "joint_angle",
            threshold: -100.0,
            seeds: 1,
            paper_ls: (1000.0, -33.0),
            paper_mompo_d: (1000.0, 0.0),
        }),
        _ => None,
    }
}

/// What a row's report reads of a finished run: its `summary.json`, as committed. A run's
/// data without its checkpoint is enough to report it.
#[derive(Debug, Deserialize)]
struct Finished {
    task: String,
    algo: String,
    seed: u64,
    learner_steps: usize,
    env_steps: u64,
    wall_seconds: f64,
    /// `held`, `failed` or `not_checked`.
    certified: String,
    certification: Vec<FinishedCertificate>,
    evaluation: FinishedEvaluation,
}

#[derive(Debug, Deserialize)]
struct FinishedCertificate {
    /// Per support point: whether it held the certificate's margin.
    sure: Vec<bool>,
}

#[derive(Debug, Deserialize)]
struct FinishedEvaluation {
    /// One per evaluated percentile of p(ε) (one for a single preference).
    policies: Vec<FinishedPolicy>,
}

#[derive(Debug, Deserialize)]
struct FinishedPolicy {
    returns: BTreeMap<String, f32>,
}

impl Finished {
    /// Refuses a summary that is not of the run `cfg` describes (task, algorithm, seed, learner
    /// steps), or that holds no evaluated policy.
    fn of_run(self, cfg: &TrainConfig, dir: &Path) -> Result<Self, RunError> {
        let mut fields = Vec::new();
        let checks = [
            ("task", self.task == cfg.task),
            ("algo", self.algo == cfg.algo.name()),
            ("seed", self.seed == cfg.seed),
            ("learner_steps", self.learner_steps == cfg.steps),
            ("evaluation", !self.evaluation.policies.is_empty()),
        ];
        fields.extend(checks.iter().filter(|(_, ok)| !ok).map(|(f, _)| *f));
        if fields.is_empty() {
            return Ok(self);
        }
        Err(RunError::OtherSummary {
            dir: dir.to_owned(),
            fields: fields.join(", "),
        })
    }

    fn read(dir: &Path) -> Result<Self, RunError> {
        let path = dir.join("summary.json");
        let text = std::fs::read_to_string(&path).map_err(|source| RunError::Io {
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| RunError::Io {
            path,
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
        })
    }

    /// The (task, cost) a run reports, and whether it meets `cost >= threshold`: the best task
    /// return among its evaluated policies whose cost meets it, or the least-violating one when
    /// none does (for LP3[LS] there is one policy). The inequality is the table's, whatever
    /// fitness the run trained with.
    fn reported(&self, cost: &str, threshold: f32) -> (f32, f32, bool) {
        let mut best: Option<(f32, f32, bool)> = None;
        for p in &self.evaluation.policies {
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

    /// Whether every evaluated policy (every percentile of p(ε)) meets `cost >= threshold`.
    fn met_everywhere(&self, cost: &str, threshold: f32) -> bool {
        let meets = |p: &FinishedPolicy| p.returns.get(cost).is_some_and(|c| *c >= threshold);
        !self.evaluation.policies.is_empty() && self.evaluation.policies.iter().all(meets)
    }

    /// The certificate as the report prints it: `held 3/7`, `failed 0/7`, or `—` (nothing
    /// certified: LP3[LS] has no p(ε)).
    fn certificate(&self) -> String {
        if self.certification.is_empty() {
            return "—".to_string();
        }
        let held: usize = self
            .certification
            .iter()
            .map(|c| c.sure.iter().filter(|s| **s).count())
            .sum();
        let points: usize = self.certification.iter().map(|c| c.sure.len()).sum();
        format!("{} {held}/{points}", self.certified)
    }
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

/// The constraint of `exp`'s row, as a user writes it.
pub fn constraint(exp: &ControlExperiment) -> String {
    format!("{}>={}", exp.cost, exp.threshold)
}

/// One run of `algo` on `exp`'s row: exactly what `lp3 train --task TASK,safety_coeff=C --algo
/// ALGO --constraint "COST>=β" --seed SEED` runs ([`TrainConfig::for_run`]), for `steps`
/// learner steps when given (else the task's default).
pub fn table1_config(
    exp: &ControlExperiment,
    algo: Algorithm,
    steps: Option<usize>,
    seed: u64,
) -> TrainConfig {
    let mut cfg = TrainConfig::for_run(exp.task, algo, &[constraint(exp)]);
    cfg.safety_coeff = exp.safety_coeff;
    cfg.seed = seed;
    if let Some(steps) = steps {
        cfg.set_steps(steps);
    }
    cfg
}

/// One row of the control table: an algorithm's runs so far.
struct ControlRow {
    algo: Algorithm,
    tasks: Vec<f32>,
    costs: Vec<f32>,
    met: usize,
    /// Seeds whose every evaluated percentile meets the constraint.
    met_everywhere: usize,
    /// Per seed: the certificate's verdict and the support points that held its margin.
    certified: Vec<String>,
    /// Per seed: its environment steps (a resumed run refills its replay: more steps).
    env_steps: Vec<u64>,
    wall: f64,
}

/// The environment steps of a row's runs: one figure where all agree, else their range.
fn steps_range(steps: &[u64]) -> String {
    match (steps.iter().min(), steps.iter().max()) {
        (Some(lo), Some(hi)) if lo == hi => lo.to_string(),
        (Some(lo), Some(hi)) => format!("{lo}–{hi}"),
        _ => "—".to_string(),
    }
}

/// The algorithms of a control experiment's rows, in the order they are trained.
pub const CONTROL_ROWS: [Algorithm; 2] = [Algorithm::MoMpoD, Algorithm::Ls];

/// Trains the rows `algos` (of [`CONTROL_ROWS`]) on `exp` (in that order) on `seeds`, for `steps` learner
/// steps (else the task's default) with [`table1_config`], one run at a time. After every run the report so far
/// is written to `dir/report.md`. A stopped reproduction continues where it stopped when run
/// again into the same `dir`: finished runs are re-exported and re-evaluated from their
/// checkpoints, a stopped one resumes from its last checkpoint ([`train_or_continue`]), and a
/// finished run whose checkpoint was removed (a run's committed data) is read from its
/// `summary.json`, once its `config.toml` is shown to hold the same settings.
/// Returns the markdown report.
pub fn control(
    exp: &ControlExperiment,
    dir: &Path,
    steps: Option<usize>,
    seeds: std::ops::Range<u64>,
    algos: &[Algorithm],
) -> Result<String, RunError> {
    let started = std::time::Instant::now();
    let length = steps.unwrap_or(crate::config::ControlDefaults::of(exp.task).steps);
    let mut rows: Vec<ControlRow> = Vec::new();
    for &algo in algos {
        rows.push(ControlRow {
            algo,
            tasks: Vec::new(),
            costs: Vec::new(),
            met: 0,
            met_everywhere: 0,
            certified: Vec::new(),
            env_steps: Vec::new(),
            wall: 0.0,
        });
        for seed in seeds.clone() {
            let cfg = table1_config(exp, algo, steps, seed);
            let run_dir = dir.join(format!("{}__{}__{seed}", exp.task, algo.name()));
            let finished = run_dir.join("summary.json").is_file()
                && !run_dir.join(crate::run::checkpoint::FILE).exists();
            if finished {
                same_settings(&cfg, &run_dir)?;
            } else {
                train_or_continue(&cfg, &run_dir, true)?;
            }
            let s = Finished::read(&run_dir)?.of_run(&cfg, &run_dir)?;
            let (t, c, ok) = s.reported(exp.cost, exp.threshold);
            eprintln!(
                "done {} {} seed {seed}: task {t:.1} {} {c:.1} ({} env steps, {:.0} s)",
                exp.task,
                algo.name(),
                exp.cost,
                s.env_steps,
                s.wall_seconds
            );
            let row = rows.last_mut().expect("pushed above");
            row.tasks.push(t);
            row.costs.push(c);
            row.met += ok as usize;
            row.met_everywhere += s.met_everywhere(exp.cost, exp.threshold) as usize;
            row.certified.push(s.certificate());
            row.env_steps.push(s.env_steps);
            row.wall += s.wall_seconds;
            let report = control_report(exp, &rows, length, &seeds, started.elapsed().as_secs_f64());
            let path = dir.join("report.md");
            std::fs::write(&path, &report).map_err(|source| RunError::Io { path, source })?;
        }
    }
    Ok(control_report(
        exp,
        &rows,
        length,
        &seeds,
        started.elapsed().as_secs_f64(),
    ))
}

/// The markdown table of the rows so far (seeds finished per row in its own column).
fn control_report(
    exp: &ControlExperiment,
    rows: &[ControlRow],
    steps: usize,
    seeds: &std::ops::Range<u64>,
    wall: f64,
) -> String {
    let (first, count) = (seeds.start, seeds.end.saturating_sub(seeds.start));
    let mut out = String::new();
    let _ = writeln!(
        out,
        "`{}`, constraint `{} >= {}` (cost −1 per violating step, `safety_coeff` {}; LP3[MO-MPO-D] trains with the \
         equality fitness (8) at the same threshold, as the paper's Table 1), seeds {first}..{} ({count}) × {steps} learner \
         steps, the defaults of `lp3 train` for this task, algorithm and constraint (`TrainConfig::for_run`); the exported policy \
         evaluated through lp3-runtime over 10 episodes (LP3[MO-MPO-D]: the best constraint-meeting policy among the \
         10/50/90 % percentiles of p(ε); \"certified\": the run's certificate, with the support points that held its margin \
         of 1.645 standard errors, of all: a failed certificate's file is marked uncertified). Mean ± standard error over seeds. \
         This process ran {wall:.0} s (a finished run read from its files adds only the reading).\n",
        exp.task, exp.cost, exp.threshold, exp.safety_coeff, seeds.end,
    );
    let _ = writeln!(out, "| algorithm | seeds done | task | cost | constraint met | met at every percentile | certified | per seed (task / cost) | env steps per run | wall s per run | paper task / cost |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let paper = if r.algo == Algorithm::Ls {
            exp.paper_ls
        } else {
            exp.paper_mompo_d
        };
        let ((tm, ts), (cm, cs)) = (mean_se(&r.tasks), mean_se(&r.costs));
        let n = r.tasks.len();
        let each: Vec<String> = r
            .tasks
            .iter()
            .zip(&r.costs)
            .map(|(t, c)| format!("{t:.1} / {c:.1}"))
            .collect();
        let _ = writeln!(
            out,
            "| LP3[{}] | {n}/{count} | {tm:.1} ± {ts:.1} | {cm:.1} ± {cs:.1} | {}/{n} | {}/{n} | {} | {} | {} | {:.0} | {} / {} |",
            match r.algo {
                Algorithm::Ls => "LS",
                Algorithm::MoMpo => "MO-MPO",
                Algorithm::MoMpoD => "MO-MPO-D",
            },
            r.met,
            r.met_everywhere,
            r.certified.join(", "),
            each.join(", "),
            steps_range(&r.env_steps),
            r.wall / n.max(1) as f64,
            paper.0,
            paper.1
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproduction runs what `lp3 train` runs for the row: the defaults for the task,
    /// algorithm and constraint, at the row's safety coefficient and seed.
    #[test]
    fn table1_configs_are_the_defaults_of_lp3_train() {
        for name in ["cartpole", "walker", "quadruped"] {
            let exp = control_experiment(name).unwrap();
            for algo in [Algorithm::MoMpoD, Algorithm::Ls] {
                let c = table1_config(&exp, algo, None, 2);
                c.validate().unwrap();
                let mut own = TrainConfig::for_run(exp.task, algo, &[format!("{}>=-100", exp.cost)]);
                own.safety_coeff = exp.safety_coeff;
                own.seed = 2;
                assert_eq!(c, own);
            }
            let short = table1_config(&exp, Algorithm::MoMpoD, Some(1000), 0);
            assert_eq!(short.steps, 1000);
            assert!(short.preference_warmup <= 1000);
        }
    }

    /// A report written before every seed has run says how many have, per row.
    #[test]
    fn a_partial_report_counts_the_seeds_done() {
        let exp = control_experiment("cartpole").unwrap();
        let row = |algo, tasks: Vec<f32>, costs: Vec<f32>, met, certified: &[&str]| ControlRow {
            algo,
            env_steps: (0..tasks.len() as u64).map(|i| 110_012 + 5_006 * i).collect(),
            tasks,
            costs,
            met,
            met_everywhere: met,
            certified: certified.iter().map(|c| c.to_string()).collect(),
            wall: 1700.0,
        };
        let rows = [
            row(
                Algorithm::MoMpoD,
                vec![850.0, 830.0],
                vec![-89.4, -120.0],
                1,
                &["held 3/7", "failed 0/7"],
            ),
            row(Algorithm::Ls, vec![], vec![], 0, &[]),
        ];
        let report = control_report(&exp, &rows, 100_000, &(0..3), 1700.0);
        assert!(
            report.contains("| LP3[MO-MPO-D] | 2/3 | 840.0 ± 10.0 | -104.7 ± 15.3 | 1/2 | 1/2 | held 3/7, failed 0/7 | 850.0 / -89.4, 830.0 / -120.0 | 110012–115018 | 850 | 871 / -80 |"),
            "{report}"
        );
        assert!(report.contains("| LP3[LS] | 0/3 |"), "{report}");
        assert!(report.contains("|  | — | 1700 | 166 / -293 |"), "{report}");
    }

    /// A finished run's committed data (config, summary; no checkpoint) is reported as it is,
    /// without training; one whose settings or summary are not the row's is refused by field,
    /// and a stopped run without its checkpoint is refused, not trained again.
    #[test]
    fn a_finished_run_without_its_checkpoint_is_read_from_its_summary() {
        let exp = control_experiment("cartpole").unwrap();
        let dir = std::env::temp_dir().join(format!("lp3-repro-finished-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let policy = |task: f32, cost: f32| {
            format!(r#"{{"returns": {{"task": {task}, "balance_velocity": {cost}}}}}"#)
        };
        let runs = [
            (
                Algorithm::MoMpoD,
                "held",
                r#"[{"sure": [false, true, true]}]"#,
                [policy(840.0, -90.0), policy(850.0, -101.0)].join(","),
            ),
            (Algorithm::Ls, "not_checked", "[]", policy(700.0, -60.0)),
        ];
        let write = |algo: Algorithm, certified: &str, certification: &str, policies: &str| {
            let run = dir.join(format!("{}__{}__7", exp.task, algo.name()));
            std::fs::create_dir_all(&run).unwrap();
            let cfg = table1_config(&exp, algo, None, 7);
            std::fs::write(run.join("config.toml"), toml::to_string(&cfg).unwrap()).unwrap();
            let summary = format!(
                r#"{{"task": "{}", "algo": "{}", "seed": 7, "learner_steps": {},
                    "env_steps": 155006, "wall_seconds": 600.0, "certified": "{certified}",
                    "certification": {certification}, "evaluation": {{"policies": [{policies}]}}}}"#,
                cfg.task,
                algo.name(),
                cfg.steps
            );
            std::fs::write(run.join("summary.json"), summary).unwrap();
            run
        };
        for (algo, certified, certification, policies) in &runs {
            write(*algo, certified, certification, policies);
        }
        let report = control(&exp, &dir, None, 7..8, &CONTROL_ROWS).unwrap();
        assert!(
            report.contains(
                "| LP3[MO-MPO-D] | 1/1 | 840.0 ± 0.0 | -90.0 ± 0.0 | 1/1 | 0/1 | held 2/3 | 840.0 / -90.0 |"
            ),
            "{report}"
        );
        assert!(
            report.contains("| LP3[LS] | 1/1 | 700.0 ± 0.0 | -60.0 ± 0.0 | 1/1 | 1/1 | — | 700.0 / -60.0 |"),
            "{report}"
        );
        assert_eq!(std::fs::read_to_string(dir.join("report.md")).unwrap(), report);
        let mo = dir.join(format!("{}__mo-mpo-d__7", exp.task));
        let text = std::fs::read_to_string(mo.join("summary.json")).unwrap();
        std::fs::write(
            mo.join("summary.json"),
            text.replace(r#""seed": 7"#, r#""seed": 8"#),
        )
        .unwrap();
        match control(&exp, &dir, None, 7..8, &CONTROL_ROWS) {
            Err(RunError::OtherSummary { fields, .. }) => assert_eq!(fields, "seed"),
            other => panic!("{other:?}"),
        }
        std::fs::write(mo.join("summary.json"), text).unwrap();
        let ls = dir.join(format!("{}__ls__7", exp.task));
        let ls_summary = std::fs::read_to_string(ls.join("summary.json")).unwrap();
        std::fs::remove_file(ls.join("summary.json")).unwrap();
        match control(&exp, &dir, None, 7..8, &CONTROL_ROWS) {
            Err(RunError::NothingToResume(d)) => assert_eq!(d, ls),
            other => panic!("a stopped run without its checkpoint: {other:?}"),
        }
        // One row alone (`lp3 repro --algo mo-mpo-d`) neither trains nor reads the other's runs.
        let one = control(&exp, &dir, None, 7..8, &[Algorithm::MoMpoD]).unwrap();
        assert!(
            one.contains("| LP3[MO-MPO-D] | 1/1 |") && !one.contains("| LP3[LS] |"),
            "{one}"
        );
        std::fs::write(ls.join("summary.json"), ls_summary).unwrap();
        let mut other = table1_config(&exp, Algorithm::Ls, None, 7);
        other.lr_policy *= 2.0;
        std::fs::write(ls.join("config.toml"), toml::to_string(&other).unwrap()).unwrap();
        match control(&exp, &dir, None, 7..8, &CONTROL_ROWS) {
            Err(RunError::OtherRun { fields, .. }) => assert_eq!(fields, "lr_policy"),
            other => panic!("{other:?}"),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
