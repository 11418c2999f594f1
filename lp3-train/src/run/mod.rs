//! A training run, top to bottom: set up the problem and the learner (or restore them from a
//! checkpoint), then for each learner step collect, sample, update, checkpoint and log; at the
//! end export `policy.lp3`, evaluate it and write `summary.json`. The run directory holds
//! `config.toml`, `metrics.csv`, `checkpoint.bin`, `policy.lp3` and `summary.json`; runs with
//! learned distributions add `preference.csv`, and runs with `eval_every > 0` `eval.csv`.

pub mod checkpoint;
pub mod csv_log;
pub mod metrics;
pub mod progress;
pub mod remote_actor;
pub mod repro;
pub mod tensorboard;

use crate::acting::collector::{Collector, CollectorError, DataConfig, ResumePoint};
use crate::acting::fitness_episodes::{self, EpisodeEnvs, MeasureError};
use crate::config::{PreferenceFitness, TrainConfig};
use crate::distributed::remote_feed::{BrokerSettings, FeedReport};
use crate::env::{EnvError, TaskSpec};
use crate::export::{export, export_certified, ExportError};
use crate::judge::certify::{certify, Certificate, Rule};
use crate::judge::eval::{evaluate, EvalError, EvalReport};
use crate::learner::preference::PreferenceModule;
use crate::learner::{Learner, LearnerConfig, StepStats};
use crate::objective::{Constraint, ConstraintParseError};
use crate::problem::{Problem, ProblemError};
use crate::replay::{Replay, Transition};
use crate::run::csv_log::CsvLog;
use crate::run::metrics::{ConstraintMetrics, Extras, MetricsLog, MetricsRow, PhaseTimes};
use crate::run::progress::{limits, Progress};
use checkpoint::{CheckpointError, RunState};
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad configuration.
    #[error("{0}")]
    Config(#[from] crate::config::ConfigError),
    /// Bad constraint text.
    #[error("{0}")]
    Constraint(#[from] ConstraintParseError),
    /// A `certify_constraints` entry is not on a constrained objective.
    #[error("certify_constraints entry {constraint:?} is not on a constrained objective (constrained: {constrained:?})")]
    CertifyConstraint {
        /// The entry, as written.
        constraint: String,
        /// The run's constrained objectives.
        constrained: Vec<String>,
    },
    /// Constraint does not fit the task.
    #[error("{0}")]
    Problem(#[from] ProblemError),
    /// The task cannot be made as configured (unknown name, bad options or objectives).
    #[error("{0}")]
    Task(EnvError),
    /// An environment failed during the run.
    #[error("{0}")]
    Env(#[from] EnvError),
    /// The deterministic policy's episodes (measured fitness, `eval.csv`) failed.
    #[error("{0}")]
    Measure(#[from] MeasureError),
    /// Export failed.
    #[error("{0}")]
    Export(#[from] ExportError),
    /// Evaluation failed.
    #[error("{0}")]
    Eval(#[from] EvalError),
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Collecting transitions failed (an environment, the actor threads).
    #[error("{0}")]
    Collector(#[from] CollectorError),
    /// Checkpoint failed.
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    /// The checkpoint's replay buffer does not fit the run.
    #[error("{0}")]
    Replay(#[from] crate::replay::ReplayDecodeError),
    /// `--resume` with or without `--broker`, unlike the run's training.
    #[error(
        "{}: the run was trained {} a broker; resume it {} (`--broker` must be the same choice)",
        dir.display(),
        if *trained_with { "with" } else { "without" },
        if *trained_with { "with --broker URL" } else { "without --broker" }
    )]
    OtherBrokerChoice {
        /// The run directory.
        dir: PathBuf,
        /// Whether it was trained with a broker.
        trained_with: bool,
    },
    /// `--resume` found no checkpoint.
    #[error("{0}: no checkpoint to resume from (a run writes one every checkpoint_every steps)")]
    NothingToResume(PathBuf),
    /// A fresh run was asked to write into a directory that holds a run.
    #[error("{0}: holds a run already (its config.toml); `lp3 train --resume {0}` continues it, another --out starts a new one, --overwrite replaces it")]
    RunExists(PathBuf),
    /// Another process holds the run directory's lock.
    #[error("{}: another lp3 process is training this run ({holder}; it holds {}/lock)", dir.display(), dir.display())]
    Busy {
        /// The run directory.
        dir: PathBuf,
        /// Who holds it, as its lock file says (`pid P on HOST`).
        holder: String,
    },
    /// `--overwrite` was given a directory that holds files but no run: nothing is deleted.
    #[error("{0}: holds files but no run (no config.toml); --overwrite empties only a run's directory or an empty one")]
    NotARunToOverwrite(PathBuf),
    /// `--resume` was given a directory without a run's `config.toml`.
    #[error("{0}: not a run directory (no config.toml; `lp3 train --out DIR` makes one)")]
    NotARun(PathBuf),
    /// A run directory to continue holds a run with other settings.
    #[error("{dir}: holds a run with other settings ({fields}); move it away or write elsewhere")]
    OtherRun {
        /// The run directory.
        dir: PathBuf,
        /// The `config.toml` keys whose values differ.
        fields: String,
    },
    /// A finished run's `summary.json` is not of the run its `config.toml` describes, or holds
    /// no evaluation.
    #[error("{dir}/summary.json: not the summary of the run in its config.toml ({fields}); train the run again into another directory")]
    OtherSummary {
        /// The run directory.
        dir: PathBuf,
        /// The summary's fields that disagree with the config, or `evaluation` when it is empty.
        fields: String,
    },
    /// Stopped by SIGINT or SIGTERM after writing a checkpoint.
    #[error(
        "interrupted at learner step {step}; checkpoint written; continue with `lp3 train --resume {dir}`"
    )]
    Interrupted {
        /// The learner step whose checkpoint was written.
        step: usize,
        /// Run directory.
        dir: String,
    },
    /// Training diverged.
    #[error("training diverged at learner step {step}: {quantity} is not finite (the last good checkpoint is kept)")]
    Diverged {
        /// The learner step whose losses were not finite.
        step: usize,
        /// Which loss.
        quantity: &'static str,
    },
}

impl RunError {
    /// `lp3`'s exit status for this error: 2 for input refused before any work starts (the
    /// configuration, a constraint, the task, a run to resume without a checkpoint), 1 for a
    /// failure during the run.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Config(_)
            | RunError::Constraint(_)
            | RunError::Problem(_)
            | RunError::CertifyConstraint { .. }
            | RunError::Task(_)
            | RunError::NothingToResume(_)
            | RunError::NotARun(_)
            | RunError::RunExists(_)
            | RunError::NotARunToOverwrite(_)
            | RunError::OtherBrokerChoice { .. }
            | RunError::OtherRun { .. }
            | RunError::OtherSummary { .. }
            | RunError::Busy { .. } => 2,
            _ => 1,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Task, as configured (with its options).
    pub task: String,
    /// Algorithm name (`ls`, `mo-mpo`, `mo-mpo-d`).
    pub algo: String,
    /// Training seed.
    pub seed: u64,
    /// Learner steps.
    pub learner_steps: usize,
    /// Environment steps.
    pub env_steps: u64,
    /// Wall time, seconds.
    pub wall_seconds: f64,
    /// Constraints as given.
    pub constraints: Vec<String>,
    /// Constraints in Q units, as the learner compared them.
    pub constraints_q_units: Vec<String>,
    /// The learned preference: ε per objective (single), or p(ε) per constrained objective.
    pub preference: serde_json::Value,
    /// What certifying each exported p(ε) found ([`crate::judge::certify`]); empty for single
    /// preferences or with `certify_episodes = 0`.
    pub certification: Vec<Certificate>,
    /// What `policy.lp3` records of that: `held` (every p(ε)'s mass on points that met their
    /// constraints by the margin), `failed` (exported as learned, uncertified) or
    /// `not_checked`.
    pub certified: &'static str,
    /// The constraints the exported p(ε) is certified for, and that `policy.lp3` records:
    /// `certify_constraints`, or the run's constraints (empty when nothing was certified).
    pub certified_for: Vec<String>,
    /// Seconds spent in the actor, replay sampling and the learner (this process's part of
    /// the run, after any resume).
    pub timing: serde_json::Value,
    /// Evaluation of the exported policy through lp3-runtime.
    pub evaluation: EvalReport,
    /// A distributed run's broker counts (this process's part of the run): entries read,
    /// accepted, dropped and why, per actor, and the transport's time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub broker: Option<FeedReport>,
    /// Episodes dropped when a `gym:` task's worker failed and was restarted (this session's
    /// actors; none for other tasks).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dropped_episodes: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The environment a run trains on: `cfg.task` with its options, and the objectives kept
/// (`cfg.objectives`; by default the task objective plus the constrained ones when there are
/// constraints, so that a cost the user did not constrain does not pull on the policy).
pub fn task_spec(cfg: &TrainConfig, constraints: &[Constraint]) -> Result<TaskSpec, EnvError> {
    let mut task = TaskSpec::named(&cfg.task);
    task.options.safety_coeff = cfg.safety_coeff;
    task.gym = cfg.gym.options(cfg.seed);
    if !cfg.objectives.is_empty() {
        task.objectives = Some(cfg.objectives.clone());
    } else if task.gym_id().is_some() && !constraints.is_empty() {
        // The env's first objective and the constrained ones (an `info:` objective exists
        // only when named, so the env's own list cannot be filtered).
        let first = task.make()?.spec().objectives[0].to_owned();
        let mut keep = vec![first];
        for c in constraints {
            if !keep.contains(&c.objective) {
                keep.push(c.objective.clone());
            }
        }
        task.objectives = Some(keep);
    } else if !constraints.is_empty() {
        let full = task.make()?.spec().clone();
        if constraints
            .iter()
            .any(|c| !full.objectives.iter().any(|o| *o == c.objective))
        {
            // Keep every objective, so that the refusal lists all the task has.
            return Ok(task);
        }
        let keep: Vec<String> = full
            .objectives
            .iter()
            .enumerate()
            .filter(|(i, o)| *i == 0 || constraints.iter().any(|c| c.objective == **o))
            .map(|(_, o)| o.to_string())
            .collect();
        if keep.len() < full.objectives.len() {
            task.objectives = Some(keep);
        }
    }
    Ok(task)
}

/// This machine's name (`/proc/sys/kernel/hostname`), or "localhost".
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".to_owned())
}

/// Checks `cfg` as [`train`] does before any work starts (settings, constraints, the task and
/// its objectives' ranges), without training or writing anything.
pub fn check(cfg: &TrainConfig) -> Result<(), RunError> {
    Setup::new(cfg).map(|_| ())
}

/// How a run takes its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DirUse {
    /// A new run: refused where a run already is.
    New,
    /// A new run in place of the one there (`--overwrite`): the directory is emptied once its
    /// lock is held. Refused for a directory that holds files but no run.
    Overwrite,
    /// The run there continues from its checkpoint.
    Resume,
}

/// Trains with `cfg`, writing into `dir` (created). Returns the summary.
pub fn train(cfg: &TrainConfig, dir: &Path, quiet: bool) -> Result<Summary, RunError> {
    train_or_resume(cfg, dir, quiet, DirUse::New, None)
}

/// [`train`], with actor processes feeding the replay through `broker` when given, into `dir`
/// as `dir_use` says ([`DirUse::New`] or [`DirUse::Overwrite`]; [`resume_via`] continues one).
pub fn train_via(
    cfg: &TrainConfig,
    dir: &Path,
    quiet: bool,
    broker: Option<&BrokerSettings>,
    dir_use: DirUse,
) -> Result<Summary, RunError> {
    train_or_resume(cfg, dir, quiet, dir_use, broker)
}

/// Continues the run in `dir` from its last checkpoint, with the config it saved.
pub fn resume(dir: &Path, quiet: bool) -> Result<Summary, RunError> {
    resume_via(dir, quiet, None)
}

/// [`resume`], with actor processes feeding the replay through `broker` when given.
pub fn resume_via(dir: &Path, quiet: bool, broker: Option<&BrokerSettings>) -> Result<Summary, RunError> {
    if !dir.join("config.toml").is_file() {
        return Err(RunError::NotARun(dir.to_owned()));
    }
    refuse_other_broker_choice(dir, broker.is_some())?;
    let cfg = saved_config(dir)?;
    train_or_resume(&cfg, dir, quiet, DirUse::Resume, broker)
}

/// Trains `cfg` in `dir`, or continues the run already there: a directory whose `config.toml`
/// is `cfg` resumes from its checkpoint (a finished run only exports, certifies and evaluates
/// again); one with other settings, or without a checkpoint to continue from, is refused.
pub fn train_or_continue(cfg: &TrainConfig, dir: &Path, quiet: bool) -> Result<Summary, RunError> {
    if !dir.join("config.toml").exists() {
        return train(cfg, dir, quiet);
    }
    same_settings(cfg, dir)?;
    if !dir.join(checkpoint::FILE).exists() {
        return Err(RunError::NothingToResume(dir.to_owned()));
    }
    resume(dir, quiet)
}

/// Refuses to resume a run with a `--broker` choice other than the one it was trained with
/// (`metrics.csv` has `broker/…` columns exactly when it was): the columns would not match.
fn refuse_other_broker_choice(dir: &Path, with_broker: bool) -> Result<(), RunError> {
    let path = dir.join("metrics.csv");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let had_broker = text.lines().next().is_some_and(|h| h.contains(",broker/"));
    if had_broker == with_broker {
        return Ok(());
    }
    Err(RunError::OtherBrokerChoice {
        dir: dir.to_owned(),
        trained_with: had_broker,
    })
}

/// Refuses the run in `dir` unless its `config.toml` holds `cfg`, naming the fields that differ.
pub fn same_settings(cfg: &TrainConfig, dir: &Path) -> Result<(), RunError> {
    let saved = saved_config(dir)?;
    if saved != *cfg {
        return Err(RunError::OtherRun {
            dir: dir.to_owned(),
            fields: differing_fields(&saved, cfg).join(", "),
        });
    }
    Ok(())
}

/// The `config.toml` a run saved in `dir`.
fn saved_config(dir: &Path) -> Result<TrainConfig, RunError> {
    let config_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&config_path).map_err(io(&config_path))?;
    let (cfg, notes) = TrainConfig::from_toml(&text).map_err(|e| RunError::Io {
        path: config_path.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
    })?;
    notes
        .iter()
        .for_each(|n| eprintln!("{}: {n}", config_path.display()));
    Ok(cfg)
}

/// The `config.toml` keys on which `a` and `b` differ.
fn differing_fields(a: &TrainConfig, b: &TrainConfig) -> Vec<String> {
    let table = |c: &TrainConfig| toml::Table::try_from(c).expect("configs serialize");
    let (a, b) = (table(a), table(b));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .cloned()
        .collect()
}

/// What a run trains on: the parsed constraints, the task with its objectives, its spec, and
/// the problem built from them; every argument checked before any work starts.
struct Setup {
    task: TaskSpec,
    problem: Problem,
    spec: crate::env::EnvSpec,
    /// What certification checks (`certify_constraints`; empty: the model's constraints).
    certify_rules: Vec<Rule>,
}

impl Setup {
    fn new(cfg: &TrainConfig) -> Result<Self, RunError> {
        cfg.validate()?;
        let constraints: Vec<Constraint> = cfg
            .constraints
            .iter()
            .map(|c| c.parse())
            .collect::<Result<_, _>>()?;
        let task = task_spec(cfg, &constraints).map_err(RunError::Task)?;
        let spec = task.make().map_err(RunError::Task)?.spec().clone();
        // The rules as the user wrote them first (a default may train `>=` as `==`).
        let written: Vec<Constraint> = cfg
            .certify_constraints
            .iter()
            .map(|c| c.parse())
            .collect::<Result<_, _>>()?;
        for c in &written {
            crate::problem::refuse_unreachable(&spec, c)?;
        }
        let problem = Problem::new(&spec, &constraints, cfg.gamma)
            .map_err(|e| crate::problem::as_written(e, &written))?;
        let certify_rules = certify_rules(cfg, &problem)?;
        Ok(Setup {
            task,
            problem,
            spec,
            certify_rules,
        })
    }
}

/// `certify_constraints` parsed, each on one of the problem's constrained objectives.
fn certify_rules(cfg: &TrainConfig, problem: &Problem) -> Result<Vec<Rule>, RunError> {
    let mut rules = Vec::new();
    for text in &cfg.certify_constraints {
        let c: Constraint = text.parse()?;
        let objective = problem
            .objectives
            .iter()
            .position(|o| o.name == c.objective && o.constraint.is_some())
            .ok_or_else(|| RunError::CertifyConstraint {
                constraint: text.clone(),
                constrained: problem
                    .objectives
                    .iter()
                    .filter(|o| o.constraint.is_some())
                    .map(|o| o.name.clone())
                    .collect(),
            })?;
        rules.push(Rule {
            objective,
            kind: c.kind,
        });
    }
    Ok(rules)
}

/// Where a resumed run continues: its loop state, and the replay when the checkpoint kept it.
struct Resumed {
    run: RunState,
    replay: Option<Replay>,
}

fn restore(dir: &Path, cfg: &TrainConfig, learner: &mut Learner, quiet: bool) -> Result<Resumed, RunError> {
    let restored =
        checkpoint::read(dir, learner)?.ok_or_else(|| RunError::NothingToResume(dir.to_owned()))?;
    let replay = match restored.replay {
        Some(bytes) => Some(Replay::decode(&bytes, cfg.replay_max)?),
        None => None,
    };
    if !quiet && restored.run.learner_steps >= cfg.steps {
        eprintln!(
            "{} has done its {} learner steps: exporting, certifying and evaluating again, without training",
            dir.display(),
            cfg.steps
        );
    } else if !quiet {
        eprintln!(
            "resuming {} at learner step {}",
            dir.display(),
            restored.run.learner_steps + 1
        );
        match &replay {
            Some(r) => eprintln!("restored {} transitions of replay", r.len()),
            None => eprintln!("replay not in the checkpoint: refilling it with the restored policy"),
        }
    }
    Ok(Resumed {
        run: restored.run,
        replay,
    })
}

/// Where this session of a run begins: its first learner step, the wall time of earlier
/// sessions, and when this one started.
#[derive(Debug, Clone, Copy)]
struct Session {
    first_step: usize,
    resuming: bool,
    wall_before: f64,
    started: Instant,
}

impl Session {
    /// Learner steps done before this session.
    fn done(&self) -> usize {
        self.first_step - 1
    }

    /// Wall seconds of the run so far, earlier sessions included.
    fn wall_seconds(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }
}

/// The state a run's loop starts from: the learner (fresh or restored), the replay sampler's
/// generator, the collector, the session and the stop flag.
struct Start {
    learner: Learner,
    sample_rng: ChaCha12Rng,
    collector: Collector,
    session: Session,
    stop: Arc<AtomicBool>,
}

/// How a run begins: with its loop, or, resumed after its last step, straight at the export.
enum Begun {
    Loop(Box<Start>),
    Done(Box<(Learner, Finished)>),
}

/// Raises the stop flag on signals, writes `config.toml` (fresh runs), builds the learner,
/// restores the checkpoint (resumed runs) and starts collecting. A resumed run that has done
/// all its steps collects nothing: it goes to the export with its saved counters (and the
/// timing of `summary.json`, when there is one), so that exporting again gives the same file.
fn start(
    cfg: &TrainConfig,
    dir: &Path,
    setup: &Setup,
    quiet: bool,
    resuming: bool,
    broker: Option<&BrokerSettings>,
) -> Result<Begun, RunError> {
    let stop = stop_flag(dir)?;
    let started = Instant::now();
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    if !resuming {
        let config_path = dir.join("config.toml");
        let text = toml::to_string(cfg).expect("configs serialize");
        std::fs::write(&config_path, text).map_err(io(&config_path))?;
    }
    let mut learner = Learner::new(&LearnerConfig::of(cfg), setup.spec.clone(), setup.problem.clone());
    let mut sample_rng = ChaCha12Rng::seed_from_u64(cfg.seed.wrapping_add(17));
    let (mut first_step, mut wall_before, mut resume_point, mut replay) = (1, 0.0, None, None);
    if resuming {
        let Resumed { run, replay: saved } = restore(dir, cfg, &mut learner, quiet)?;
        if run.learner_steps >= cfg.steps {
            let finished = Finished {
                env_steps: run.env_steps,
                wall_seconds: run.wall_seconds,
                timing: saved_timing(dir),
                broker: None,
                dropped_episodes: 0,
            };
            return Ok(Begun::Done(Box::new((learner, finished))));
        }
        (first_step, wall_before) = (run.learner_steps + 1, run.wall_seconds);
        resume_point = Some(ResumePoint {
            actor_seed: run.actor_seed,
            env_steps: run.env_steps,
        });
        sample_rng = run.sample_rng;
        replay = saved;
    }
    // A distributed run is published on its broker (a fresh one clearing what an earlier run
    // under its id left) before its actors start.
    let feed = broker
        .map(|b| b.open_feed(cfg, learner.spec(), resume_point.is_none()))
        .transpose()
        .map_err(CollectorError::from)?;
    let data = DataConfig::of(cfg);
    let collector = Collector::start(&data, &setup.task, &mut learner, resume_point, replay, feed)?;
    let session = Session {
        first_step,
        resuming,
        wall_before,
        started,
    };
    Ok(Begun::Loop(Box::new(Start {
        learner,
        sample_rng,
        collector,
        session,
        stop,
    })))
}

/// The `timing` of the run's `summary.json`, or none (null) when it has none.
fn saved_timing(dir: &Path) -> serde_json::Value {
    std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .and_then(|summary| summary.get("timing").cloned())
        .unwrap_or(serde_json::Value::Null)
}

/// Module 2's measured fitness (`preference_fitness = "episodes"`): episodes of the
/// deterministic policy at each preference Module 2 scores, handed to the learner.
fn measure_fitness(
    cfg: &TrainConfig,
    learner: &mut Learner,
    envs: &mut EpisodeEnvs,
    step: usize,
) -> Result<(), RunError> {
    let seed = fitness_episodes::FIRST_SEED + step as u64;
    let prefs = learner.fitness_preferences();
    let returns = envs.deterministic_returns(learner, &prefs, cfg.fitness_episodes, seed)?;
    learner.set_measured_returns(&prefs, &returns);
    Ok(())
}

/// The run directory for this process alone: a new run is refused where a run already is (an
/// overwriting one empties it once the lock is held), and while the returned file lives no
/// other process can train the run (an exclusive lock on `DIR/lock`, released when the process
/// ends, however it ends).
fn claim(dir: &Path, dir_use: DirUse) -> Result<std::fs::File, RunError> {
    check_dir(dir, dir_use)?;
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let path = dir.join("lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(io(&path))?;
    match file.try_lock() {
        Ok(()) => {
            // Who holds it, for a process refused while this one trains. The lock is the
            // kernel's (flock): it ends with the process, however it ends, so no stale lock
            // outlives a crash.
            use std::io::Write as _;
            if dir_use == DirUse::Overwrite {
                empty_but(dir, &path)?;
            }
            let mut f = &file;
            f.set_len(0).map_err(io(&path))?;
            writeln!(f, "pid {} on {}", std::process::id(), hostname()).map_err(io(&path))?;
            Ok(file)
        }
        Err(std::fs::TryLockError::WouldBlock) => Err(RunError::Busy {
            dir: dir.to_owned(),
            holder: std::fs::read_to_string(&path)
                .map(|h| h.trim().to_owned())
                .unwrap_or_else(|_| "a process".to_owned()),
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(io(&path)(e)),
    }
}

/// Refuses `dir` for a new run where a run already is, and for an overwriting one where files
/// but no run are; touches nothing. (Another process training the run is found when the lock
/// is taken.)
pub fn check_dir(dir: &Path, dir_use: DirUse) -> Result<(), RunError> {
    let holds_run = dir.join("config.toml").exists();
    if dir_use == DirUse::New && holds_run {
        return Err(RunError::RunExists(dir.to_owned()));
    }
    let holds_files = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some());
    if dir_use == DirUse::Overwrite && holds_files && !holds_run {
        return Err(RunError::NotARunToOverwrite(dir.to_owned()));
    }
    Ok(())
}

/// Removes everything in `dir` but `keep`.
fn empty_but(dir: &Path, keep: &Path) -> Result<(), RunError> {
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path == keep {
            continue;
        }
        let removed = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        removed.map_err(io(&path))?;
    }
    Ok(())
}

/// A flag that SIGINT and SIGTERM raise: the loop checkpoints and stops at the next step. A
/// second signal, once the flag is up, ends the process at once (exit status 1): the way out of
/// a certification or evaluation that the flag does not interrupt.
fn stop_flag(dir: &Path) -> Result<Arc<AtomicBool>, RunError> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered first, so it sees the flag as the earlier signal left it.
        signal_hook::flag::register_conditional_shutdown(signal, 1, stop.clone()).map_err(io(dir))?;
        signal_hook::flag::register(signal, stop.clone()).map_err(io(dir))?;
    }
    Ok(stop)
}

fn train_or_resume(
    cfg: &TrainConfig,
    dir: &Path,
    quiet: bool,
    dir_use: DirUse,
    broker: Option<&BrokerSettings>,
) -> Result<Summary, RunError> {
    let setup = Setup::new(cfg)?;
    let _lock = claim(dir, dir_use)?;
    let resuming = dir_use == DirUse::Resume;
    let begun = match start(cfg, dir, &setup, quiet, resuming, broker)? {
        Begun::Loop(start) => *start,
        Begun::Done(done) => {
            let (learner, finished) = *done;
            return finish(cfg, dir, &setup, &learner, finished);
        }
    };
    let mut books = Books::open(cfg, dir, &setup, &begun, quiet, broker.is_some())?;
    let Start {
        mut learner,
        mut sample_rng,
        mut collector,
        session,
        ..
    } = begun;
    let loop_env_steps_start = collector.env_steps();
    let mut fitness_envs = match cfg.preference_fitness {
        PreferenceFitness::Episodes => {
            let count = learner.fitness_preferences().len() * cfg.fitness_episodes;
            Some(EpisodeEnvs::new(&setup.task, count).map_err(RunError::Task)?)
        }
        PreferenceFitness::Critic => None,
    };
    let recent_window =
        (cfg.fitness_window > 0 && !setup.problem.constrained().is_empty()).then_some(cfg.fitness_window);
    for step in session.first_step..=cfg.steps {
        // ---- collect: one step of every environment inline; threads act on their own ----
        let t0 = Instant::now();
        collector.collect(&mut learner)?;
        books.episodes.extend(collector.take_finished());
        // ---- sample: a batch, and Module 2's recent states (constrained runs with a
        //      `fitness_window`; otherwise Module 2 scores the batch's) ----
        let t1 = Instant::now();
        let batch = collector.sample(cfg.batch, &mut sample_rng)?;
        let recent = recent_window
            .map(|w| collector.recent_states(cfg.batch, w, &mut sample_rng))
            .unwrap_or_default();
        // ---- learn: one step of each module ----
        let t2 = Instant::now();
        let stats = learn(&mut learner, &batch, &recent);
        collector.refresh(&learner, &setup.task, step, cfg.actor_refresh)?;
        // ---- episodes of the deterministic policy: Module 2's measured fitness, eval.csv ----
        let t3 = Instant::now();
        if let Some(envs) = fitness_envs.as_mut().filter(|_| step % cfg.fitness_every == 0) {
            measure_fitness(cfg, &mut learner, envs, step)?;
        }
        if let Some(eval) = books.policy_eval.as_mut() {
            eval.after_step(step, &learner, collector.env_steps())?;
        }
        books.times.add([t0, t1, t2, t3, Instant::now()], &stats);
        books.progress.step(step);
        // ---- plumbing: divergence, signals, checkpoints, the metrics row ----
        books.after_step(step, &learner, &collector, &sample_rng, stats)?;
    }
    books.progress.finish(&books.times.run);
    let stopped = collector.stop();
    let env_steps = stopped.env_steps;
    let finished = Finished {
        env_steps,
        wall_seconds: session.wall_seconds(),
        timing: books.times.summary(
            env_steps - loop_env_steps_start,
            (cfg.steps + 1).saturating_sub(session.first_step),
            stopped.limiter,
        ),
        broker: stopped.broker,
        dropped_episodes: stopped.dropped_episodes,
    };
    finish(cfg, dir, &setup, &learner, finished)
}

/// One learner step on `batch`, with Module 2 on `recent` states when there are any.
fn learn(learner: &mut Learner, batch: &[Transition], recent: &[Vec<f32>]) -> StepStats {
    let batch: Vec<&Transition> = batch.iter().collect();
    if recent.is_empty() {
        learner.step(&batch)
    } else {
        let states: Vec<&[f32]> = recent.iter().map(|s| s.as_slice()).collect();
        learner.step_with_fitness_states(&batch, &states)
    }
}

/// The loop's plumbing: the stop flag, checkpoints, the metrics log (and `preference.csv`
/// beside it), the evaluations of `eval.csv`, the progress line, the phase times and the
/// episodes finished since the last metrics row.
struct Books<'a> {
    cfg: &'a TrainConfig,
    dir: &'a Path,
    problem: &'a Problem,
    /// Objectives per return row.
    objectives: usize,
    session: Session,
    stop: Arc<AtomicBool>,
    metrics: MetricsLog,
    /// `preference.csv`, for runs with learned distributions.
    preference: Option<CsvLog>,
    /// `eval.csv`'s evaluations, with `eval_every > 0`.
    policy_eval: Option<PolicyEval>,
    progress: Progress,
    times: LoopTimes,
    episodes: Vec<Vec<f32>>,
}

impl<'a> Books<'a> {
    /// Opens `metrics.csv`, `preference.csv` and `eval.csv` (a resumed run's cut back to its
    /// checkpoint) and starts the clocks, for the loop that begins at `begun`.
    fn open(
        cfg: &'a TrainConfig,
        dir: &'a Path,
        setup: &'a Setup,
        begun: &Start,
        quiet: bool,
        broker: bool,
    ) -> Result<Self, RunError> {
        let session = begun.session;
        let names: Vec<String> = setup.spec.objectives.iter().map(|s| s.to_string()).collect();
        let metrics_path = dir.join("metrics.csv");
        let extras = Extras { broker };
        let resume_at = session.resuming.then_some(session.done());
        let metrics = MetricsLog::open(
            &metrics_path,
            names,
            &setup.problem.constrained(),
            extras,
            resume_at,
        )
        .map_err(io(&metrics_path))?;
        let preference_path = dir.join("preference.csv");
        let preference = preference_header(&begun.learner)
            .map(|header| CsvLog::open(&preference_path, header, resume_at))
            .transpose()
            .map_err(io(&preference_path))?;
        let policy_eval = PolicyEval::open(cfg, dir, setup, resume_at)?;
        Ok(Books {
            cfg,
            dir,
            problem: &setup.problem,
            objectives: setup.spec.objectives.len(),
            session,
            stop: begun.stop.clone(),
            metrics,
            preference,
            policy_eval,
            progress: Progress::new(
                quiet,
                cfg.steps,
                session.done(),
                limits(&setup.problem, &setup.certify_rules),
            ),
            times: LoopTimes::new(session.done()),
            episodes: Vec::new(),
        })
    }

    /// After learner step `step`: refuses non-finite losses, checkpoints and stops on a signal,
    /// checkpoints every `checkpoint_every` steps and at the end, and writes the metrics row
    /// (and `preference.csv`'s) every `log_every` steps.
    fn after_step(
        &mut self,
        step: usize,
        learner: &Learner,
        collector: &Collector,
        rng: &ChaCha12Rng,
        stats: StepStats,
    ) -> Result<(), RunError> {
        let cfg = self.cfg;
        check_finite(&stats, step)?;
        if self.stop.load(Ordering::Relaxed) {
            self.save(learner, collector, rng, step)?;
            let dir = self.dir.display().to_string();
            return Err(RunError::Interrupted { step, dir });
        }
        if (cfg.checkpoint_every > 0 && step.is_multiple_of(cfg.checkpoint_every)) || step == cfg.steps {
            self.save(learner, collector, rng, step)?;
        }
        if step.is_multiple_of(cfg.log_every) || step == cfg.steps {
            let returns = mean_returns(&std::mem::take(&mut self.episodes), self.objectives);
            let broker = collector.broker_report();
            let row = self
                .times
                .row(step, collector.env_steps(), broker, returns, learner, stats);
            self.metrics.write(&row).map_err(io(self.metrics.path()))?;
            if let Some(log) = self.preference.as_mut() {
                log.write(&preference_row(step, learner))
                    .map_err(io(log.path()))?;
            }
            let eps = learner.current_preference().eps;
            let returns = row.returns.as_deref();
            self.progress
                .report(step, row.steps_per_second, returns, self.problem, &eps);
        }
        Ok(())
    }

    /// Writes `checkpoint.bin` at learner step `step`.
    fn save(
        &self,
        learner: &Learner,
        collector: &Collector,
        rng: &ChaCha12Rng,
        step: usize,
    ) -> Result<(), RunError> {
        let run = RunState {
            learner_steps: step,
            env_steps: collector.env_steps(),
            actor_seed: collector.seed_counter(),
            sample_rng: rng.clone(),
            wall_seconds: self.session.wall_seconds(),
        };
        let replay = self.cfg.checkpoint_replay.then(|| collector.encode_replay());
        checkpoint::write(self.dir, learner, &run, replay)?;
        Ok(())
    }
}

/// `preference.csv`'s header: `steps`, then `p/OBJECTIVE/ε` for each support point of each
/// learned distribution; `None` for a learner without distributions.
fn preference_header(learner: &Learner) -> Option<Vec<String>> {
    let PreferenceModule::Distribution(ds) = learner.preference() else {
        return None;
    };
    let objectives = &learner.problem().objectives;
    let mut header = vec!["steps".to_owned()];
    for d in ds {
        let name = &objectives[d.objective].name;
        header.extend(d.support.iter().map(|eps| format!("p/{name}/{eps}")));
    }
    Some(header)
}

/// `preference.csv`'s row at `step`: each support point's probability, in the header's order.
fn preference_row(step: usize, learner: &Learner) -> Vec<String> {
    let mut row = vec![step.to_string()];
    if let PreferenceModule::Distribution(ds) = learner.preference() {
        for d in ds {
            row.extend(d.probabilities().iter().map(|p| format!("{p:.5}")));
        }
    }
    row
}

/// Seeds of `eval.csv`'s episodes: `EVAL_FIRST_SEED + learner step + episode`, apart from the
/// measured fitness's ([`fitness_episodes::FIRST_SEED`] on) and certification's.
pub const EVAL_FIRST_SEED: u64 = 4_000_000_000;

/// `eval.csv`: every `eval_every` learner steps, the mean return per objective of
/// `eval_every_episodes` episodes of the deterministic policy at the preference in force (for
/// p(ε), every distribution at its median), on an environment of its own, so that no random
/// stream of the run is touched.
struct PolicyEval {
    envs: EpisodeEnvs,
    log: CsvLog,
    every: usize,
    episodes: usize,
}

impl PolicyEval {
    /// `eval.csv` opened (a resumed run's cut back to `resume_at`) with its environment, or
    /// `None` with `eval_every = 0`.
    fn open(
        cfg: &TrainConfig,
        dir: &Path,
        setup: &Setup,
        resume_at: Option<usize>,
    ) -> Result<Option<Self>, RunError> {
        if cfg.eval_every == 0 {
            return Ok(None);
        }
        let path = dir.join("eval.csv");
        let mut header = vec!["steps".to_owned(), "env_steps".to_owned()];
        header.extend(setup.spec.objectives.iter().map(|o| o.to_string()));
        Ok(Some(PolicyEval {
            envs: EpisodeEnvs::new(&setup.task, cfg.eval_every_episodes).map_err(RunError::Task)?,
            log: CsvLog::open(&path, header, resume_at).map_err(io(&path))?,
            every: cfg.eval_every,
            episodes: cfg.eval_every_episodes,
        }))
    }

    /// Evaluates and writes a row when `step` is due.
    fn after_step(&mut self, step: usize, learner: &Learner, env_steps: u64) -> Result<(), RunError> {
        if !step.is_multiple_of(self.every) {
            return Ok(());
        }
        let pref = learner.current_preference();
        let seed = EVAL_FIRST_SEED + step as u64;
        let returns = self
            .envs
            .deterministic_returns(learner, std::slice::from_ref(&pref), self.episodes, seed)?
            .remove(0);
        let mut row = vec![step.to_string(), env_steps.to_string()];
        row.extend(returns.iter().map(|r| format!("{r:.5}")));
        self.log.write(&row).map_err(io(self.log.path()))
    }
}

/// Where the loop's time goes: since the last metrics row and over this session of the run.
struct LoopTimes {
    row: PhaseTimes,
    run: PhaseTimes,
    last_row: Instant,
    last_row_step: usize,
}

impl LoopTimes {
    /// Times for a loop whose previous sessions did `done` learner steps.
    fn new(done: usize) -> Self {
        LoopTimes {
            row: PhaseTimes::default(),
            run: PhaseTimes::default(),
            last_row: Instant::now(),
            last_row_step: done,
        }
    }

    /// Adds one iteration: `t` = [start, after collecting, after sampling, after learning,
    /// after the deterministic policy's episodes].
    fn add(&mut self, t: [Instant; 5], stats: &StepStats) {
        let secs = |i: usize| (t[i + 1] - t[i]).as_secs_f64();
        for times in [&mut self.row, &mut self.run] {
            times.add(secs(0), secs(1), secs(2), &stats.times, secs(3));
        }
    }

    /// The metrics row at `step`, closing the row's time window.
    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        step: usize,
        env_steps: u64,
        broker: Option<FeedReport>,
        returns: Option<Vec<f32>>,
        learner: &Learner,
        stats: StepStats,
    ) -> MetricsRow {
        let steps_in_row = step - self.last_row_step;
        let row = MetricsRow {
            step,
            env_steps,
            returns,
            constraints: constraint_metrics(learner, &stats),
            stats,
            steps_per_second: steps_in_row as f64 / self.last_row.elapsed().as_secs_f64(),
            times: std::mem::take(&mut self.row),
            steps_in_row,
            broker,
        };
        (self.last_row, self.last_row_step) = (Instant::now(), step);
        row
    }

    /// `summary.json`'s `timing`.
    fn summary(
        &self,
        loop_env_steps: u64,
        loop_learner_steps: usize,
        limiter: Option<(u64, u64)>,
    ) -> serde_json::Value {
        let (t, u) = (&self.run, &self.run.update);
        serde_json::json!({
            "actor_seconds": t.actor,
            "replay_seconds": t.replay,
            "learner_seconds": t.learner,
            "learner_critic_seconds": u.critic,
            "learner_e_step_seconds": u.e_step,
            "learner_m_step_seconds": u.m_step,
            "learner_preference_seconds": u.preference,
            "episodes_seconds": t.episodes,
            "loop_env_steps": loop_env_steps,
            "loop_learner_steps": loop_learner_steps,
            "limiter_inserts_samples": limiter,
        })
    }
}

/// Refuses a step whose losses are not finite (the last good checkpoint stays on disk).
fn check_finite(stats: &StepStats, step: usize) -> Result<(), RunError> {
    let quantity = if !stats.critic_loss.is_finite() {
        "critic loss"
    } else if !stats.improvement.policy_loss.is_finite() {
        "policy loss"
    } else {
        return Ok(());
    };
    Err(RunError::Diverged { step, quantity })
}

/// The mean return per objective of `episodes`, or `None` when none finished.
fn mean_returns(episodes: &[Vec<f32>], objectives: usize) -> Option<Vec<f32>> {
    (!episodes.is_empty()).then(|| {
        (0..objectives)
            .map(|o| episodes.iter().map(|r| r[o]).sum::<f32>() / episodes.len() as f32)
            .collect()
    })
}

/// Q̄, its fitness and ε in force for each constrained objective.
fn constraint_metrics(learner: &Learner, stats: &StepStats) -> Vec<ConstraintMetrics> {
    let eps = learner.current_preference().eps;
    let problem = learner.problem();
    problem
        .constrained()
        .into_iter()
        .map(|c| {
            let o = &problem.objectives[c];
            let kind = o.constraint_q.as_ref().expect("constrained");
            ConstraintMetrics {
                name: o.name.clone(),
                q_bar: stats.q_bar[c],
                fitness: kind.fitness(stats.q_bar[c]),
                preference: eps[c],
            }
        })
        .collect()
}

/// What the loop hands to [`finish`].
struct Finished {
    env_steps: u64,
    wall_seconds: f64,
    timing: serde_json::Value,
    broker: Option<FeedReport>,
    dropped_episodes: u64,
}

/// Exports `policy.lp3`, evaluates it through lp3-runtime and writes `summary.json`.
/// The policy file: each learned p(ε) certified on `certify_episodes` episodes per support
/// point (points whose policy did not meet its constraints by the margin lose their mass), or
/// as learned with `certify_episodes = 0`. A distribution with no such point is exported as
/// learned, the file is marked uncertified, and the run warns.
fn certified_export(
    cfg: &TrainConfig,
    learner: &Learner,
    task: &str,
    env_steps: u64,
    rules: &[Rule],
) -> Result<(Vec<u8>, Vec<Certificate>), RunError> {
    let learned = export(learner, task, env_steps, 16)?;
    let has_distributions = matches!(learner.preference(), PreferenceModule::Distribution(_));
    if cfg.certify_episodes == 0 || !has_distributions {
        return Ok((learned, Vec::new()));
    }
    let certificates = certify(&learned, cfg.certify_episodes, rules, cfg.certify_confidence)?;
    for c in certificates.iter().filter(|c| !c.certified) {
        eprintln!(
            "warning: UNCERTIFIED: no support point of p({}) with learned mass met every constraint by {} standard \
             errors in {} certification episodes; policy.lp3 carries the learned distribution, marked uncertified, \
             and its percentiles may select violating policies",
            c.objective, c.confidence, cfg.certify_episodes
        );
    }
    let probabilities: Vec<Vec<f32>> = certificates.iter().map(|c| c.exported.clone()).collect();
    let record = crate::judge::certify::record(&certificates, cfg.certify_episodes);
    let bytes = export_certified(learner, task, env_steps, &probabilities, rules, record)?;
    Ok((bytes, certificates))
}

fn finish(
    cfg: &TrainConfig,
    dir: &Path,
    setup: &Setup,
    learner: &Learner,
    done: Finished,
) -> Result<Summary, RunError> {
    let (bytes, certification) = certified_export(
        cfg,
        learner,
        &setup.task.to_string(),
        done.env_steps,
        &setup.certify_rules,
    )?;
    let policy_path = dir.join("policy.lp3");
    std::fs::write(&policy_path, &bytes).map_err(io(&policy_path))?;
    let evaluation = evaluate(&bytes, cfg.eval_episodes, &[0.1, 0.5, 0.9])?;
    let names: Vec<String> = learner
        .problem()
        .objectives
        .iter()
        .map(|o| o.name.clone())
        .collect();
    let preference = match learner.preference() {
        PreferenceModule::Single(_) => {
            let eps = learner.current_preference().eps;
            serde_json::json!(names
                .iter()
                .cloned()
                .zip(eps)
                .collect::<std::collections::BTreeMap<_, _>>())
        }
        PreferenceModule::Distribution(ds) => serde_json::json!(ds
            .iter()
            .map(|d| (
                names[d.objective].clone(),
                serde_json::json!({"support": d.support, "probabilities": d.probabilities()})
            ))
            .collect::<std::collections::BTreeMap<_, _>>()),
    };
    let summary = Summary {
        task: cfg.task.clone(),
        algo: cfg.algo.name().to_owned(),
        seed: cfg.seed,
        learner_steps: cfg.steps,
        env_steps: done.env_steps,
        wall_seconds: done.wall_seconds,
        constraints: cfg.constraints.clone(),
        constraints_q_units: learner
            .problem()
            .objectives
            .iter()
            .filter_map(|o| o.constraint_q.as_ref().map(|c| format!("{}: {c:?}", o.name)))
            .collect(),
        preference,
        certified_for: match (certification.is_empty(), cfg.certify_constraints.is_empty()) {
            (true, _) => Vec::new(),
            (false, true) => cfg.constraints.clone(),
            (false, false) => cfg.certify_constraints.clone(),
        },
        certified: crate::judge::certify::record(&certification, cfg.certify_episodes).name(),
        certification,
        timing: done.timing,
        evaluation,
        broker: done.broker,
        dropped_episodes: done.dropped_episodes,
    };
    let summary_path = dir.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).expect("summaries serialize");
    std::fs::write(&summary_path, json).map_err(io(&summary_path))?;
    Ok(summary)
}
