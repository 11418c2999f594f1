//! A training run: env → actor → replay → learner → export, with its run directory
//! (`config.toml`, `metrics.csv`, `policy.lp3`, `summary.json`).

use crate::actor::Actor;
use crate::actors::{ActorPool, PoolError};
use crate::checkpoint::{self, CheckpointError, RunState};
use crate::config::TrainConfig;
use crate::env::{EnvError, TaskSpec};
use crate::eval::{evaluate, EvalError, EvalReport};
use crate::export::{export, ExportError};
use crate::learner::Learner;
use crate::objective::{Constraint, ConstraintParseError};
use crate::preference::PreferenceModule;
use crate::problem::{Problem, ProblemError};
use crate::replay::{Replay, Transition};
use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use serde::Serialize;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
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
    /// Constraint does not fit the task.
    #[error("{0}")]
    Problem(#[from] ProblemError),
    /// Environment error.
    #[error("{0}")]
    Env(#[from] EnvError),
    /// Export failed.
    #[error("{0}")]
    Export(#[from] ExportError),
    /// Evaluation failed.
    #[error("{0}")]
    Eval(#[from] EvalError),
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The actor threads failed.
    #[error("{0}")]
    Pool(#[from] PoolError),
    /// Checkpoint failed.
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    /// The checkpoint's replay buffer does not fit the run.
    #[error("{0}")]
    Replay(#[from] crate::replay::ReplayDecodeError),
    /// `--resume` found no checkpoint.
    #[error("{0}: no checkpoint to resume from (a run writes one every checkpoint_every steps)")]
    NothingToResume(PathBuf),
    /// Stopped by SIGINT or SIGTERM after writing a checkpoint.
    #[error(
        "interrupted at learner step {step}; checkpoint written; continue with `lp3 train --resume {dir}`"
    )]
    Interrupted {
        /// Step.
        step: usize,
        /// Run directory.
        dir: String,
    },
    /// Training diverged.
    #[error("training diverged at learner step {step}: {quantity} is not finite (the last good checkpoint is kept)")]
    Diverged {
        /// Step.
        step: usize,
        /// What.
        quantity: &'static str,
    },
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
    /// Task.
    pub task: String,
    /// Algorithm.
    pub algo: String,
    /// Seed.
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
    /// Seconds spent in the actor, replay sampling and the learner (this process's part of
    /// the run, after any resume).
    pub timing: serde_json::Value,
    /// Evaluation of the exported policy through lp3-runtime.
    pub evaluation: EvalReport,
}

/// The autodiff device named by `TrainConfig::device` (validated: only "flex" today; another
/// backend plugs in here).
pub fn learner_device(name: &str) -> Device {
    debug_assert_eq!(name, "flex");
    Device::flex().autodiff()
}

/// The environment a run trains on: `cfg.task` with its options, and the objectives kept
/// (`cfg.objectives`; by default the task objective plus the constrained ones when there are
/// constraints, so that a cost the user did not constrain does not pull on the policy).
pub fn task_spec(cfg: &TrainConfig, constraints: &[Constraint]) -> Result<TaskSpec, EnvError> {
    let mut task = TaskSpec::named(&cfg.task);
    task.options.safety_coeff = cfg.safety_coeff;
    if !cfg.objectives.is_empty() {
        task.objectives = Some(cfg.objectives.clone());
    } else if !constraints.is_empty() {
        let full = task.make()?.spec().clone();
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

/// Trains with `cfg`, writing into `dir` (created). Returns the summary.
pub fn train(cfg: &TrainConfig, dir: &Path, quiet: bool) -> Result<Summary, RunError> {
    train_or_resume(cfg, dir, quiet, false)
}

/// Continues the run in `dir` from its last checkpoint, with the config it saved.
pub fn resume(dir: &Path, quiet: bool) -> Result<Summary, RunError> {
    let config_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&config_path).map_err(io(&config_path))?;
    let cfg: TrainConfig = toml::from_str(&text).map_err(|e| RunError::Io {
        path: config_path.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
    })?;
    train_or_resume(&cfg, dir, quiet, true)
}

/// Where transitions come from: the learner thread stepping the environments itself
/// (`actors = 0`, bit-reproducible), or actor threads behind a rate limiter.
enum Collector {
    Inline {
        actor: Actor,
        replay: Replay,
    },
    Pool {
        pool: ActorPool,
        env_steps_before: u64,
        seed: u64,
    },
}

impl Collector {
    fn env_steps(&self) -> u64 {
        match self {
            Collector::Inline { actor, .. } => actor.env_steps,
            Collector::Pool {
                pool,
                env_steps_before,
                ..
            } => env_steps_before + pool.env_steps(),
        }
    }

    fn seed_counter(&self) -> u64 {
        match self {
            Collector::Inline { actor, .. } => actor.seed_counter(),
            // Threads number their own episodes; a resume starts them from a fresh base.
            Collector::Pool { seed, pool, .. } => seed.wrapping_add(pool.env_steps()),
        }
    }

    fn recent_states(&self, n: usize, window: usize, rng: &mut ChaCha12Rng) -> Vec<Vec<f32>> {
        match self {
            Collector::Inline { replay, .. } => replay
                .sample_recent(n, window, rng)
                .into_iter()
                .map(|t| t.obs.clone())
                .collect(),
            Collector::Pool { pool, .. } => pool.recent_states(n, window, rng),
        }
    }

    fn encode_replay(&self) -> Vec<u8> {
        match self {
            Collector::Inline { replay, .. } => replay.encode(),
            Collector::Pool { pool, .. } => pool.encode_replay(),
        }
    }

    fn take_finished(&mut self) -> Vec<Vec<f32>> {
        match self {
            Collector::Inline { actor, .. } => actor.take_finished(),
            Collector::Pool { pool, .. } => pool.take_finished(),
        }
    }

    /// The data for one learner step: inline, one step of every environment; with threads,
    /// nothing (they run on their own).
    fn collect(&mut self, learner: &mut Learner) -> Result<(), RunError> {
        if let Collector::Inline { actor, replay } = self {
            actor.step(learner, replay)?;
        }
        Ok(())
    }

    /// A batch (waiting for the rate limiter with threads).
    fn sample(&mut self, n: usize, rng: &mut ChaCha12Rng) -> Result<Vec<Transition>, RunError> {
        match self {
            Collector::Inline { replay, .. } => Ok(replay.sample(n, rng).into_iter().cloned().collect()),
            Collector::Pool { pool, .. } => Ok(pool.sample(n, rng)?),
        }
    }
}

/// Keeps `metrics.csv`'s header and the rows up to learner step `steps`.
fn truncate_metrics(path: &Path, steps: usize) -> Result<(), RunError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let mut kept = String::new();
    for (i, line) in text.lines().enumerate() {
        let step = line.split(',').next().and_then(|f| f.parse::<usize>().ok());
        if i == 0 || step.is_some_and(|s| s <= steps) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    std::fs::write(path, kept).map_err(io(path))
}

fn train_or_resume(cfg: &TrainConfig, dir: &Path, quiet: bool, resuming: bool) -> Result<Summary, RunError> {
    cfg.validate()?;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).map_err(io(dir))?;
    }
    let constraints: Vec<Constraint> = cfg
        .constraints
        .iter()
        .map(|c| c.parse())
        .collect::<Result<_, _>>()?;
    let task = task_spec(cfg, &constraints)?;
    let spec = task.make()?.spec().clone();
    let problem = Problem::new(&spec, &constraints, cfg.gamma)?;
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    if !resuming {
        let config_path = dir.join("config.toml");
        let text = toml::to_string(cfg).expect("configs serialize");
        std::fs::write(&config_path, text).map_err(io(&config_path))?;
    }

    let start = Instant::now();
    let device = learner_device(&cfg.device);
    let mut learner = Learner::new(cfg.clone(), spec.clone(), problem.clone(), device);
    let mut sample_rng = ChaCha12Rng::seed_from_u64(cfg.seed.wrapping_add(17));
    let mut first_step = 1;
    let mut wall_before = 0.0;
    let mut resumed = None;
    let mut restored_replay = None;
    if resuming {
        let restored =
            checkpoint::read(dir, &mut learner)?.ok_or_else(|| RunError::NothingToResume(dir.to_owned()))?;
        let state = restored.run;
        if let Some(bytes) = restored.replay {
            restored_replay = Some(Replay::decode(&bytes, cfg.replay_max)?);
        }
        resumed = Some((state.actor_seed, state.env_steps));
        sample_rng = state.sample_rng;
        first_step = state.learner_steps + 1;
        wall_before = state.wall_seconds;
        if !quiet {
            eprintln!("resuming {} at learner step {first_step}", dir.display());
            match &restored_replay {
                Some(r) => eprintln!("restored {} transitions of replay", r.len()),
                None => eprintln!("replay not in the checkpoint: refilling it with the restored policy"),
            }
        }
    }
    let task_text = task.to_string();
    let mut collector = if cfg.actors == 0 {
        let mut actor = Actor::new(&task, cfg.env_steps_per_update, cfg.seed, &mut learner)?;
        let mut replay = restored_replay
            .take()
            .unwrap_or_else(|| Replay::new(cfg.replay_max));
        if let Some((seed, env_steps)) = resumed {
            actor.restart(seed, &mut learner)?;
            actor.env_steps = env_steps;
        }
        while replay.len() < cfg.replay_min.max(cfg.batch) {
            actor.step(&mut learner, &mut replay)?;
        }
        actor.take_finished();
        Collector::Inline { actor, replay }
    } else {
        let (seed, env_steps_before) = resumed.unwrap_or((cfg.seed, 0));
        let per_actor = cfg.env_steps_per_update.div_ceil(cfg.actors);
        let pool = ActorPool::start(
            &task,
            cfg.actors,
            per_actor,
            cfg.n_step,
            cfg.gamma,
            cfg.replay_min.max(cfg.batch),
            cfg.replay_max,
            cfg.batch as f64 / (per_actor * cfg.actors) as f64,
            2.0 * cfg.batch as f64,
            seed,
            cfg.preference_explore,
            export(&learner, &task_text, env_steps_before, 1)?,
        )?;
        if let Some(replay) = restored_replay.take() {
            pool.preload(replay);
        }
        Collector::Pool {
            pool,
            env_steps_before,
            seed,
        }
    };

    let metrics_path = dir.join("metrics.csv");
    let fresh_metrics = !resuming || !metrics_path.exists();
    if !fresh_metrics {
        truncate_metrics(&metrics_path, first_step - 1)?;
    }
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(io(&metrics_path))?;
    let names: Vec<String> = spec.objectives.iter().map(|s| s.to_string()).collect();
    let constrained = problem.constrained();
    let mut header = vec!["steps".to_string(), "env_steps".to_string()];
    header.extend(names.iter().map(|n| format!("return/{n}")));
    header.extend(constrained.iter().map(|k| format!("q_bar/{}", names[*k])));
    header.extend(constrained.iter().map(|k| format!("fitness/{}", names[*k])));
    header.extend(constrained.iter().map(|k| format!("preference/{}", names[*k])));
    header.extend(
        [
            "losses/critic",
            "losses/policy",
            "losses/temperature",
            "kl_mean",
            "temperature",
            "charts/SPS",
            "time/actor_ms",
            "time/replay_ms",
            "time/learner_ms",
            "time/critic_ms",
            "time/e_step_ms",
            "time/m_step_ms",
            "time/preference_ms",
        ]
        .map(String::from),
    );
    if fresh_metrics {
        writeln!(metrics, "{}", header.join(",")).map_err(io(&metrics_path))?;
    }
    let save = |learner: &Learner, actor: &Collector, rng: &ChaCha12Rng, step: usize| {
        checkpoint::write(
            dir,
            learner,
            &RunState {
                learner_steps: step,
                env_steps: actor.env_steps(),
                actor_seed: actor.seed_counter(),
                sample_rng: rng.clone(),
                wall_seconds: wall_before + start.elapsed().as_secs_f64(),
            },
            cfg.checkpoint_replay.then(|| actor.encode_replay()),
        )
    };
    let mut window: Vec<Vec<f32>> = Vec::new();
    let mut last_log = Instant::now();
    let mut last_steps = first_step - 1;
    // Where the time goes: [actor (env steps and policy inference), replay sampling, learner
    // update, and inside it: critic, E-step, M-step, preference], since the last log row and
    // over the run.
    let mut phase = [0.0f64; 7];
    let loop_env_steps_start = collector.env_steps();
    let mut phase_total = [0.0f64; 7];
    let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(cfg.steps as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
            )
            .expect("valid template"),
        );
        bar.set_position(first_step as u64 - 1);
        bar
    });
    let mut latest = String::new();
    for step in first_step..=cfg.steps {
        let t0 = Instant::now();
        collector.collect(&mut learner)?;
        window.extend(collector.take_finished());
        let t1 = Instant::now();
        let owned = collector.sample(cfg.batch, &mut sample_rng)?;
        let batch: Vec<&Transition> = owned.iter().collect();
        // Module 2 scores the preference on recent states (`fitness_window`), or on the batch's.
        let recent = if cfg.fitness_window > 0 && !constrained.is_empty() {
            collector.recent_states(cfg.batch, cfg.fitness_window, &mut sample_rng)
        } else {
            Vec::new()
        };
        let t2 = Instant::now();
        let stats = if recent.is_empty() {
            learner.step(&batch)
        } else {
            let states: Vec<&[f32]> = recent.iter().map(|s| s.as_slice()).collect();
            learner.step_with_fitness_states(&batch, &states)
        };
        if let Collector::Pool { pool, .. } = &collector {
            if step % cfg.actor_refresh == 0 {
                pool.publish(export(&learner, &task_text, collector.env_steps(), 1)?);
            }
        }
        let t3 = Instant::now();
        for (i, d) in [t1 - t0, t2 - t1, t3 - t2].iter().enumerate() {
            phase[i] += d.as_secs_f64();
            phase_total[i] += d.as_secs_f64();
        }
        let t = &stats.times;
        for (i, d) in [t.critic, t.e_step, t.m_step, t.preference].iter().enumerate() {
            phase[3 + i] += d;
            phase_total[3 + i] += d;
        }
        if let Some(bar) = &bar {
            bar.set_position(step as u64);
        }
        if !(stats.critic_loss.is_finite() && stats.improvement.policy_loss.is_finite()) {
            let quantity = if stats.critic_loss.is_finite() {
                "policy loss"
            } else {
                "critic loss"
            };
            return Err(RunError::Diverged { step, quantity });
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            save(&learner, &collector, &sample_rng, step)?;
            return Err(RunError::Interrupted {
                step,
                dir: dir.display().to_string(),
            });
        }
        if (cfg.checkpoint_every > 0 && step % cfg.checkpoint_every == 0) || step == cfg.steps {
            save(&learner, &collector, &sample_rng, step)?;
        }
        if step % cfg.log_every == 0 || step == cfg.steps {
            let k = names.len();
            let mean_returns: Vec<f32> = (0..k)
                .map(|o| window.iter().map(|r| r[o]).sum::<f32>() / window.len().max(1) as f32)
                .collect();
            let episodes = std::mem::take(&mut window);
            let last_steps_before = last_steps;
            let pref = learner.current_preference();
            let mut row = vec![step.to_string(), collector.env_steps().to_string()];
            // Empty when no episode ended since the last row (long episodes).
            row.extend(mean_returns.iter().map(|v| {
                if episodes.is_empty() {
                    String::new()
                } else {
                    format!("{v:.5}")
                }
            }));
            row.extend(constrained.iter().map(|c| format!("{:.5}", stats.q_bar[*c])));
            row.extend(constrained.iter().map(|c| {
                let kind = problem.objectives[*c].constraint_q.as_ref().expect("constrained");
                format!("{:.5}", kind.fitness(stats.q_bar[*c]))
            }));
            row.extend(constrained.iter().map(|c| format!("{:.5}", pref.eps[*c])));
            let sps = (step - last_steps) as f64 / last_log.elapsed().as_secs_f64();
            last_log = Instant::now();
            last_steps = step;
            row.extend([
                format!("{:.5}", stats.critic_loss),
                format!("{:.5}", stats.improvement.policy_loss),
                format!("{:.5}", stats.improvement.temperature_loss),
                format!("{:.6}", stats.improvement.kl_mean),
                format!(
                    "{:.5}",
                    stats.improvement.temperatures.iter().sum::<f32>()
                        / stats.improvement.temperatures.len() as f32
                ),
                format!("{sps:.1}"),
            ]);
            let per_step = (step - (last_steps_before)) as f64;
            row.extend(
                phase
                    .iter()
                    .map(|t| format!("{:.3}", 1e3 * t / per_step.max(1.0))),
            );
            phase = [0.0; 7];
            writeln!(metrics, "{}", row.join(",")).map_err(io(&metrics_path))?;
            if !episodes.is_empty() {
                // The latest episodes' returns, each constraint's verdict on them, ε.
                let satisfied: Vec<String> = constrained
                    .iter()
                    .map(|c| {
                        let kind = problem.objectives[*c].constraint.as_ref().expect("constrained");
                        let ok = kind.is_satisfied(mean_returns[*c], 0.0);
                        format!("{} {}", names[*c], if ok { "met" } else { "violated" })
                    })
                    .collect();
                latest = format!(
                    "returns {}  {}  preference {:?}",
                    names
                        .iter()
                        .zip(&mean_returns)
                        .map(|(n, v)| format!("{n} {v:.3}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    satisfied.join(", "),
                    constrained.iter().map(|c| pref.eps[*c]).collect::<Vec<_>>()
                );
            }
            match &bar {
                Some(bar) => bar.set_message(latest.clone()),
                None if !quiet => {
                    let eta = (cfg.steps - step) as f64 / sps.max(1e-9);
                    eprintln!(
                        "step {step:>6}/{}  {sps:.0} steps/s  ETA {eta:.0} s  {latest}",
                        cfg.steps
                    );
                }
                None => {}
            }
        }
    }
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let env_steps = collector.env_steps();
    let limiter = match &collector {
        Collector::Pool { pool, .. } => Some(pool.limiter_counts()),
        Collector::Inline { .. } => None,
    };
    if let Collector::Pool { pool, .. } = collector {
        pool.stop();
    }
    let timing = serde_json::json!({
        "actor_seconds": phase_total[0],
        "replay_seconds": phase_total[1],
        "learner_seconds": phase_total[2],
        "learner_critic_seconds": phase_total[3],
        "learner_e_step_seconds": phase_total[4],
        "learner_m_step_seconds": phase_total[5],
        "learner_preference_seconds": phase_total[6],
        "loop_env_steps": env_steps - loop_env_steps_start,
        "loop_learner_steps": (cfg.steps + 1).saturating_sub(first_step),
        "limiter_inserts_samples": limiter,
    });
    if !quiet {
        let all: f64 = phase_total[..3].iter().sum::<f64>().max(1e-9);
        let pct = |i: usize| 100.0 * phase_total[i] / all;
        eprintln!(
            "time: actor {:.1} s ({:.0}%), replay {:.1} s ({:.0}%), learner {:.1} s ({:.0}%): critic {:.0}%, \
             E-step {:.0}%, M-step {:.0}%, preference {:.0}%",
            phase_total[0],
            pct(0),
            phase_total[1],
            pct(1),
            phase_total[2],
            pct(2),
            pct(3),
            pct(4),
            pct(5),
            pct(6)
        );
    }
    let bytes = export(&learner, &task_text, env_steps, 16)?;
    let policy_path = dir.join("policy.lp3");
    std::fs::write(&policy_path, &bytes).map_err(io(&policy_path))?;
    let evaluation = evaluate(&bytes, cfg.eval_episodes, &[0.1, 0.5, 0.9])?;
    let preference = match &learner.preference {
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
        env_steps,
        wall_seconds: wall_before + start.elapsed().as_secs_f64(),
        constraints: cfg.constraints.clone(),
        constraints_q_units: problem
            .objectives
            .iter()
            .filter_map(|o| o.constraint_q.as_ref().map(|c| format!("{}: {c:?}", o.name)))
            .collect(),
        preference,
        timing,
        evaluation,
    };
    let summary_path = dir.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).expect("summaries serialize");
    std::fs::write(&summary_path, json).map_err(io(&summary_path))?;
    Ok(summary)
}
