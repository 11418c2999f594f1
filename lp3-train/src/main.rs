//! `lp3`: train, evaluate, export and inspect LP3 policies.
//!
//! ```text
//! lp3 tasks
//! lp3 train --task T --algo ls|mo-mpo|mo-mpo-d [--constraint C]... [--steps N] [--seed S] [--actors K] [--config F] [--out DIR]
//! lp3 train --resume RUN_DIR
//! lp3 train ... --broker redis://HOST:PORT/DB [--run-id ID] [--broker-ca CA.pem]   (actor processes join)
//! lp3 actor --broker redis://HOST:PORT/DB --run RUN_ID [--envs N] [--id NAME] [--broker-ca CA.pem]
//! lp3 eval RUN_DIR_OR_POLICY [--episodes N] [--percentiles 0.1,0.5,0.9] [--json]
//! lp3 export RUN_DIR|FILE.lp3 [-o FILE.lp3] [--onnx FILE.onnx]
//! lp3 front RUN_DIR|FILE.lp3 [--grid N] [--episodes N] [--ref R1,R2,…] [--json]
//! lp3 inspect FILE.lp3 [--json]
//! lp3 plot RUN_DIR
//! lp3 rollout --task T --seed S --steps N [--actions zero|random|FILE]   (JSON lines)
//! ```
//! A bad or corrupted file gets a one-line error and exit status 2.

use clap::{Parser, Subcommand};
use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::env::all_specs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "lp3",
    version,
    about = "Constrained multi-objective RL with the LP3 framework"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// The Python interpreter of `gym:` tasks' workers (default: LP3_PYTHON, else the project's
    /// venv); a run's config `[gym] python` comes first.
    #[arg(long, global = true)]
    python: Option<PathBuf>,
}

/// `lp3 train`'s flags.
#[derive(clap::Args)]
struct TrainArgs {
    /// Task spec (see `lp3 tasks`): `NAME[,safety_coeff=C][,objectives=a+b]`, or
    /// `gym:ID[,key=value…][,objectives=…][,reward_bounds=NAME:LOW:HIGH+…]` for a Gymnasium env.
    #[arg(long)]
    task: Option<String>,
    /// ls | mo-mpo | mo-mpo-d.
    #[arg(long)]
    algo: Option<String>,
    /// A constraint, e.g. "r2>=-0.5", "r2<=x", "r2==x", "r2 in [lo,hi]" (repeatable); a negated
    /// `gym:` objective starts with a hyphen: "-info:cost>=-25".
    #[arg(long = "constraint", allow_hyphen_values = true)]
    constraints: Vec<String>,
    /// Learner steps (default: the task's preset; `--print-config` shows every setting).
    #[arg(long, allow_hyphen_values = true)]
    steps: Option<usize>,
    /// Seed (default: the config file's, else 0).
    #[arg(long, allow_hyphen_values = true)]
    seed: Option<u64>,
    /// Actor threads (0: the learner thread steps the environments, bit-reproducible; default:
    /// 0 for the toy tasks, 1 for every other task, the learner keeping the other core).
    #[arg(long, allow_hyphen_values = true)]
    actors: Option<usize>,
    /// A TOML file with any `TrainConfig` field; flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run directory (default runs/{task}__{algo}__{seed}__{time}).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Only errors on stderr.
    #[arg(long)]
    quiet: bool,
    /// Start afresh in an --out directory that holds a run: it is emptied first (refused for a
    /// directory with files but no run).
    #[arg(long, requires = "out", conflicts_with = "resume")]
    overwrite: bool,
    /// Check the settings these flags train with (and the --out directory, the broker URL) and
    /// print them as a config file with every default filled in (`--config` takes it back);
    /// exit without training.
    #[arg(long, conflicts_with = "resume")]
    print_config: bool,
    /// Continue the run in this directory from its last checkpoint, with its own settings (a
    /// flag that would change them is refused).
    #[arg(long, conflicts_with_all = ["task", "algo", "config", "out", "constraints", "steps", "seed", "actors"])]
    resume: Option<PathBuf>,
    #[command(flatten)]
    broker: BrokerArgs,
    /// The run's id on the broker (default: the run directory's name).
    #[arg(long, requires = "broker")]
    run_id: Option<String>,
}

/// Where a distributed run's broker is.
#[derive(clap::Args)]
struct BrokerArgs {
    /// Redis URL of the broker actor processes join through: redis://[:PASSWORD@]HOST:PORT/DB,
    /// or rediss:// for TLS.
    #[arg(long)]
    broker: Option<String>,
    /// PEM file of the CA that signed a rediss:// broker's certificate (default: the system's
    /// roots).
    #[arg(long, requires = "broker")]
    broker_ca: Option<PathBuf>,
}

impl BrokerArgs {
    /// The checked URL, if one was given.
    fn url(&self) -> Result<Option<lp3_broker::BrokerUrl>, Failure> {
        let Some(url) = &self.broker else {
            return Ok(None);
        };
        let ca = match &self.broker_ca {
            Some(path) => Some(std::fs::read(path).map_err(|e| (2, format!("{}: {e}", path.display())))?),
            None => None,
        };
        lp3_broker::BrokerUrl::parse(url, ca)
            .map(Some)
            .map_err(|e| (2, e.to_string()))
    }
}

/// The broker settings of `lp3 train`: the URL, and the run id (default: the directory's name).
fn broker_settings(
    args: &BrokerArgs,
    run_id: Option<&str>,
    dir: &Path,
) -> Result<Option<lp3_train::distributed::remote_feed::BrokerSettings>, Failure> {
    let Some(url) = args.url()? else {
        return Ok(None);
    };
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
    let id = run_id.map(str::to_owned).or(name).ok_or((
        2,
        format!(
            "{}: no directory name to use as run id: pass --run-id",
            dir.display()
        ),
    ))?;
    let run = lp3_broker::RunId::new(&id).map_err(|e| (2, format!("{e} (pass --run-id)")))?;
    Ok(Some(lp3_train::distributed::remote_feed::BrokerSettings {
        url,
        run,
    }))
}

/// `lp3 actor`'s arguments.
#[derive(clap::Args)]
struct ActorArgs {
    #[command(flatten)]
    broker: BrokerArgs,
    /// The run to act for (the learner's --run-id, by default its run directory's name).
    #[arg(long)]
    run: String,
    /// Environments stepped together (default: as many as one of the learner's threads).
    #[arg(long)]
    envs: Option<usize>,
    /// Name in the learner's per-actor counts (default: HOST-PID).
    #[arg(long)]
    id: Option<String>,
    /// Only errors on stderr.
    #[arg(long)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// List the tasks and their objectives, or describe one task spec (e.g. a `gym:ID`).
    #[command(after_help = "Example:\n  lp3 tasks cartpole-swingup")]
    Tasks {
        /// A task spec to describe.
        spec: Option<String>,
    },
    /// Train a policy and write a run directory.
    #[command(
        after_help = "Example:\n  lp3 train --task cartpole-swingup --algo mo-mpo-d --constraint \"balance_velocity>=-100\" --out runs/cartpole"
    )]
    Train(TrainArgs),
    /// Act for a distributed run: step environments with the learner's newest snapshot and send
    /// the transitions through the broker, until the learner finishes the run.
    #[command(after_help = "Example:\n  lp3 actor --broker redis://127.0.0.1:6379/0 --run cartpole")]
    Actor(ActorArgs),
    /// Evaluate an exported policy through lp3-runtime.
    #[command(after_help = "Example:\n  lp3 eval runs/cartpole --episodes 10 --percentiles 0.1,0.5,0.9")]
    Eval {
        /// A run directory or a .lp3 file.
        path: PathBuf,
        /// Episodes per policy.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Percentiles of each learned p(ε).
        #[arg(long, value_delimiter = ',', default_value = "0.1,0.5,0.9")]
        percentiles: Vec<f32>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Copy a run's exported policy to a file (after checking it).
    #[command(after_help = "Example:\n  lp3 export runs/cartpole -o cartpole.lp3 --weights f16")]
    #[command(group(clap::ArgGroup::new("written").required(true).multiple(true).args(["output", "onnx"])))]
    Export {
        /// Run directory or a .lp3 file.
        run: PathBuf,
        /// Write the .lp3 policy here.
        #[arg(short = 'o', long = "output")]
        output: Option<PathBuf>,
        /// Write the policy as an ONNX graph here (inputs `obs`, `preference`; outputs `mean`,
        /// `std`, `action`; see `docs/training.md`, "ONNX").
        #[arg(long)]
        onnx: Option<PathBuf>,
        /// Weight storage of the written policy: f32 (as trained), or f16 (IEEE binary16,
        /// half the flash, format version 3, or 4 with a certification record; golden cases recomputed)
        #[arg(long, value_enum, default_value_t = WeightStorage::F32)]
        weights: WeightStorage,
    },
    /// Reproduce the paper's experiments: `lp3 repro toy|cartpole|walker|quadruped`.
    #[command(after_help = "Example:\n  lp3 repro cartpole --seeds 100..105 --out runs/table1-cartpole")]
    Repro {
        /// Which: toy, cartpole, walker or quadruped.
        what: String,
        /// Learner steps per run (default: toy 1500; a control task's `lp3 train` default,
        /// cartpole 150000, walker 300000, quadruped 150000).
        #[arg(long)]
        steps: Option<usize>,
        /// Seeds: a count N (seeds 0..N) or a range A..B (seeds A to B−1), e.g. 100..105
        /// (default: toy and cartpole 3, walker 1, quadruped 1).
        #[arg(long)]
        seeds: Option<String>,
        /// Runs at a time.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Only this algorithm's row of a control experiment: mo-mpo-d or ls (default: both).
        #[arg(long)]
        algo: Option<String>,
        /// Where runs and the report go (default runs/repro-WHAT).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print a Control Suite episode as JSON lines (state, action, observation, rewards).
    #[command(
        after_help = "Example:\n  lp3 rollout --task cartpole-swingup --seed 1 --steps 5 --actions random"
    )]
    Rollout {
        /// Task spec, e.g. `cartpole-swingup` or `cartpole-swingup,safety_coeff=0.5`.
        #[arg(long)]
        task: String,
        /// Seed of the initial state (and of random actions).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Steps after the reset line.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        /// zero | random | a file with one action per line.
        #[arg(long, default_value = "zero")]
        actions: String,
    },
    /// Draw a run's learning curves, preference and (p(ε) runs) Pareto front into RUN_DIR/plots.
    #[command(after_help = "Example:\n  lp3 plot runs/cartpole")]
    Plot {
        /// Run directory.
        run: PathBuf,
    },
    /// Processor in the loop: the policy on the emulated Cortex-M4F (QEMU), the task in MuJoCo
    /// here, one frame each way per control step over the emulated UART; prints a JSON summary.
    #[command(after_help = "Example:\n  lp3 pil --policy cartpole.lp3 --switch 500:0.9 --inject 200:drop")]
    Pil(PilArgs),
    /// The learned trade-off: evaluate the policy at every support point of p(ε) (or a grid),
    /// mark the non-dominated and constraint-meeting points, report hypervolume and sparsity.
    #[command(after_help = "Example:\n  lp3 front runs/cartpole --grid 9 --json")]
    Front {
        /// A run directory (front.json is written into it) or a .lp3 file.
        path: PathBuf,
        /// Points per distribution between its smallest and largest support point, instead of
        /// the support points.
        #[arg(long)]
        grid: Option<usize>,
        /// Episodes per point.
        #[arg(long, default_value_t = 5)]
        episodes: usize,
        /// Hypervolume reference point, one value per objective, comma-separated (default:
        /// each objective's worst episode return).
        #[arg(long = "ref", value_delimiter = ',', allow_hyphen_values = true)]
        reference: Option<Vec<f64>>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Show what a model file holds and run its golden self-test.
    #[command(after_help = "Example:\n  lp3 inspect cartpole.lp3 --json")]
    Inspect {
        /// Model file.
        file: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    let cli = Cli::parse();
    if let Some(python) = &cli.python {
        // Read by lp3-env wherever it starts a worker (train, eval, front, pil, actor).
        std::env::set_var("LP3_PYTHON", python);
    }
    // The learner runs single-threaded by default: results then do not depend on the machine.
    rayon_single_thread();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, message)) => {
            eprintln!("error: {message}");
            ExitCode::from(code)
        }
    }
}

/// Sets `RAYON_NUM_THREADS=1` unless the user set it: called first thing in `main`, before any
/// thread exists.
fn rayon_single_thread() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}

type Failure = (u8, String);

fn read_policy(path: &Path) -> Result<Vec<u8>, Failure> {
    let file = if path.is_dir() {
        path.join("policy.lp3")
    } else {
        path.to_owned()
    };
    let bytes = std::fs::read(&file).map_err(|e| (2, format!("cannot read {}: {e}", file.display())))?;
    lp3_runtime::Policy::from_bytes(&bytes).map_err(|e| (2, format!("{}: {e}", file.display())))?;
    Ok(bytes)
}

/// A closed stdout (`lp3 tasks | head -1`) ends the program quietly with status 141 (128 +
/// SIGPIPE, as a shell reports `cat` there) instead of a panic's message and 101. SIGPIPE itself
/// stays ignored: a Python worker that dies must be an error of its run, not the end of lp3.
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or_default();
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

fn run(command: Command) -> Result<(), Failure> {
    match command {
        Command::Tasks { spec: None } => cmd_tasks(),
        Command::Tasks { spec: Some(spec) } => cmd_task(&spec),
        Command::Rollout {
            task,
            seed,
            steps,
            actions,
        } => cmd_rollout(&task, seed, steps, &actions),
        Command::Train(args) => cmd_train(args),
        Command::Actor(args) => cmd_actor(args),
        Command::Eval {
            path,
            episodes,
            percentiles,
            json,
        } => cmd_eval(&path, episodes, &percentiles, json),
        Command::Repro {
            what,
            steps,
            seeds,
            jobs,
            algo,
            out,
        } => {
            let out = out.unwrap_or_else(|| PathBuf::from(format!("runs/repro-{what}")));
            cmd_repro(&what, steps, seeds, jobs, algo.as_deref(), &out)
        }
        Command::Plot { run } => cmd_plot(&run),
        Command::Export {
            run,
            output,
            onnx,
            weights,
        } => cmd_export(&run, output.as_deref(), onnx.as_deref(), weights),
        Command::Front {
            path,
            grid,
            episodes,
            reference,
            json,
        } => cmd_front(&path, grid, episodes, reference, json),
        Command::Inspect { file, json } => cmd_inspect(&file, json),
        Command::Pil(args) => cmd_pil(args),
    }
}

/// `lp3 pil`'s arguments.
#[derive(clap::Args)]
struct PilArgs {
    /// The task (must be the policy's).
    #[arg(long)]
    task: Option<String>,
    /// The policy file.
    #[arg(long)]
    policy: PathBuf,
    /// The dial's percentile of each learned p(ε) at the start (default: the firmware's 0.5).
    #[arg(long)]
    percentile: Option<f32>,
    /// Move the dial at a step: STEP:PERCENTILE (repeatable).
    #[arg(long = "switch", value_parser = parse_switch)]
    switches: Vec<(usize, f32)>,
    /// Control steps (default: one episode).
    #[arg(long)]
    steps: Option<usize>,
    /// The episode's seed (`lp3 eval`'s first episode is seed 1).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Inject a fault at a step: STEP:corrupt|drop|late (repeatable).
    #[arg(long = "inject", value_parser = parse_fault)]
    faults: Vec<(usize, lp3_train::judge::pil::Injected)>,
    /// The controller's deadline for an observation, ms of emulated time (default: two control
    /// periods of the task).
    #[arg(long)]
    deadline_ms: Option<u32>,
    /// The `pil` firmware image (`cargo xtask firmware` builds it).
    #[arg(
        long,
        default_value = "firmware-example/target/thumbv7em-none-eabihf/release/pil"
    )]
    firmware: PathBuf,
}

fn parse_switch(s: &str) -> Result<(usize, f32), String> {
    let (step, q) = s
        .split_once(':')
        .ok_or(format!("{s:?}: expected STEP:PERCENTILE"))?;
    let step = step
        .parse()
        .map_err(|_| format!("{s:?}: the step is not a count"))?;
    let q: f32 = q
        .parse()
        .map_err(|_| format!("{s:?}: the percentile is not a number"))?;
    if !(0.0..=1.0).contains(&q) {
        return Err(format!("{s:?}: the percentile is outside [0, 1]"));
    }
    Ok((step, q))
}

fn parse_fault(s: &str) -> Result<(usize, lp3_train::judge::pil::Injected), String> {
    use lp3_train::judge::pil::Injected;
    let (step, kind) = s
        .split_once(':')
        .ok_or(format!("{s:?}: expected STEP:corrupt|drop|late"))?;
    let step = step
        .parse()
        .map_err(|_| format!("{s:?}: the step is not a count"))?;
    let kind = match kind {
        "corrupt" => Injected::Corrupt,
        "drop" => Injected::Drop,
        "late" => Injected::Late,
        _ => return Err(format!("{s:?}: the fault is corrupt, drop or late")),
    };
    Ok((step, kind))
}

/// Runs one PIL episode and prints its summary as JSON.
fn cmd_pil(args: PilArgs) -> Result<(), Failure> {
    read_policy(&args.policy)?;
    if let Some(q) = args.percentile.filter(|q| !(0.0..=1.0).contains(q)) {
        return Err((2, format!("percentile {q} is outside [0, 1]")));
    }
    let cfg = lp3_train::judge::pil::PilConfig {
        policy: args.policy,
        firmware: args.firmware,
        task: args.task,
        percentile: args.percentile,
        switches: args.switches,
        steps: args.steps,
        seed: args.seed,
        faults: args.faults,
        deadline_ms: args.deadline_ms,
    };
    let (summary, _) = lp3_train::judge::pil::run(&cfg).map_err(|e| {
        use lp3_train::judge::pil::PilError::*;
        let code = match e {
            Task { .. }
            | TaskSpec { .. }
            | Firmware(_)
            | ModelTooLarge(_)
            | Schedule(_)
            | Format(_)
            | Eval(_) => 2,
            _ => 1,
        };
        (code, e.to_string())
    })?;
    println!(
        "{}",
        serde_json::to_string_pretty(&summary).expect("summaries serialize")
    );
    eprintln!("{}", lp3_train::judge::pil::verdict(&summary));
    Ok(())
}

/// Lists the tasks with their dimensions and objectives.
fn cmd_tasks() -> Result<(), Failure> {
    println!(
        "{:<22} {:>4} {:>4} {:>6} {:>8}  objectives",
        "task", "obs", "act", "steps", "dt"
    );
    for s in all_specs().map_err(|e| (1, e.to_string()))? {
        println!(
            "{:<22} {:>4} {:>4} {:>6} {:>8}  {}",
            s.name,
            s.obs_dim,
            s.action_dim,
            s.episode_len,
            s.control_timestep,
            s.objectives.join(", ")
        );
    }
    println!(
        "the first objective is the task's reward; `lp3 tasks NAME` gives each objective's range \
         and a constraint in its form (costs are negative: a limit is a lower bound)"
    );
    Ok(())
}

/// Describes one task spec: its dimensions, bounds and objectives; for a `gym:` task also
/// the convention its objectives came from, the info keys an `info:` objective can name, the
/// spaces and which reward bounds were measured.
fn cmd_task(text: &str) -> Result<(), Failure> {
    let task: lp3_train::env::TaskSpec = text
        .parse()
        .map_err(|e: lp3_train::env::EnvError| (2, e.to_string()))?;
    // As `lp3 train` refuses the same spec: bad input, status 2.
    let spec = task.make().map_err(|e| (2, e.to_string()))?.spec().clone();
    println!("task        {task}");
    println!("obs         {}", spec.obs_dim);
    println!(
        "actions     {} in [{:?}, {:?}]",
        spec.action_dim, spec.action_low, spec.action_high
    );
    println!(
        "episode     {} steps, dt {} s",
        spec.episode_len, spec.control_timestep
    );
    if let Some(id) = task.gym_id() {
        let w = lp3_train::env::gym::GymBatch::new(id, &task.gym, 1, task.objectives.as_deref())
            .map_err(|e| (1, task.gym_error(e).to_string()))?;
        let w = w.worker_spec();
        println!("convention  {}", w.convention);
        println!("observation {}", w.observation_space);
        println!("action      {}", w.action_space);
        println!("info keys   {}", w.info_keys.join(", "));
    }
    for (k, (name, (lo, hi))) in spec.objectives.iter().zip(&spec.reward_bounds).enumerate() {
        let role = if k == 0 { "task reward" } else { "constrainable" };
        let episode = match lp3_train::problem::episode_range(&spec, k) {
            Some((low, high)) => format!(", episode return in [{low}, {high}]"),
            None => String::new(),
        };
        println!("objective   {name:<24} {role:<13}  per-step reward in [{lo}, {hi}]{episode}");
    }
    if let Some(example) = constraint_example(&spec) {
        println!(
            "constraint  every objective is higher-is-better (a cost is negative), so a cost's \
             limit is a lower bound: --constraint \"{example}\""
        );
    }
    Ok(())
}

/// A constraint in the right form for `spec`'s first cost (a constrainable objective whose
/// episode return is at most 0): a tenth of the way from its lowest return to 0 (for a
/// −1-per-step cost over 1000 steps, `NAME>=-100`: at most 100 violating steps). None for a
/// task without one, or a `gym:` task, whose ranges may be measured.
fn constraint_example(spec: &lp3_train::env::EnvSpec) -> Option<String> {
    let (name, low) = (1..spec.objectives.len()).find_map(|k| {
        let (low, high) = lp3_train::problem::episode_range(spec, k)?;
        (high <= 0.0 && low < 0.0).then(|| (spec.objectives[k], low))
    })?;
    Some(format!("{name}>={}", (low * 100.0).round() / 1000.0))
}

/// Prints one episode of a task as JSON lines.
fn cmd_rollout(task: &str, seed: u64, steps: usize, actions: &str) -> Result<(), Failure> {
    let task: lp3_train::env::TaskSpec = task
        .parse()
        .map_err(|e: lp3_train::env::EnvError| (2, e.to_string()))?;
    if !lp3_train::env::suite::TASKS.contains(&task.name.as_str()) {
        return Err((
            2,
            format!(
                "rollout takes a Control Suite task ({}); got {:?}",
                lp3_train::env::suite::TASKS.join(", "),
                task.name
            ),
        ));
    }
    print_rollout(&task, seed, steps, actions)
}

/// `lp3 rollout`'s episode, on stdout.
#[cfg(feature = "mujoco")]
fn print_rollout(
    task: &lp3_train::env::TaskSpec,
    seed: u64,
    steps: usize,
    actions: &str,
) -> Result<(), Failure> {
    let actions = lp3_train::env::rollout::Actions::parse(actions).map_err(|e| (2, e.to_string()))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    lp3_train::env::rollout::rollout(task, seed, steps, &actions, &mut out).map_err(|e| {
        use lp3_train::env::rollout::RolloutError;
        let code = match e {
            RolloutError::Actions(_) | RolloutError::NotControl(_) | RolloutError::Task(_) => 2,
            RolloutError::Env(_) | RolloutError::Io(_) => 1,
        };
        (code, e.to_string())
    })?;
    use std::io::Write as _;
    out.flush().map_err(|e| (1, e.to_string()))?;
    Ok(())
}

/// Without MuJoCo there is no Control Suite episode to print.
#[cfg(not(feature = "mujoco"))]
fn print_rollout(task: &lp3_train::env::TaskSpec, _: u64, _: usize, _: &str) -> Result<(), Failure> {
    Err((
        2,
        lp3_train::env::suite::SuiteError::NotBuilt(task.name.clone()).to_string(),
    ))
}

/// Trains (or resumes) a run and prints its evaluation.
fn cmd_train(args: TrainArgs) -> Result<(), Failure> {
    let TrainArgs {
        task,
        algo,
        constraints,
        steps,
        seed,
        actors,
        config,
        out,
        quiet,
        overwrite,
        print_config,
        resume,
        broker,
        run_id,
    } = args;
    if let Some(dir) = resume {
        let broker = broker_settings(&broker, run_id.as_deref(), &dir)?;
        let summary = lp3_train::run::resume_via(&dir, quiet, broker.as_ref())
            .map_err(|e| (e.exit_code(), e.to_string()))?;
        print_summary(&dir, &summary);
        return certified_or_exit(&summary);
    }
    let mut cfg = train_config(task.as_deref(), algo.as_deref(), &constraints, config.as_deref())?;
    if let Some(s) = steps {
        cfg.set_steps(s);
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    if let Some(k) = actors {
        cfg.actors = k;
    }
    let dir = out.unwrap_or_else(|| default_run_dir(&cfg));
    let broker = broker_settings(&broker, run_id.as_deref(), &dir)?;
    let dir_use = if overwrite {
        lp3_train::run::DirUse::Overwrite
    } else {
        lp3_train::run::DirUse::New
    };
    if print_config {
        // What `train` checks first, in its order: the settings and task, then the directory.
        lp3_train::run::check(&cfg).map_err(|e| (e.exit_code(), e.to_string()))?;
        lp3_train::run::check_dir(&dir, dir_use).map_err(|e| (e.exit_code(), e.to_string()))?;
        print!("{}", toml::to_string(&cfg).map_err(|e| (1, e.to_string()))?);
        return Ok(());
    }
    let summary = lp3_train::run::train_via(&cfg, &dir, quiet, broker.as_ref(), dir_use)
        .map_err(|e| (e.exit_code(), e.to_string()))?;
    print_summary(&dir, &summary);
    certified_or_exit(&summary)
}

/// `runs/{task}__{algo}__{seed}__{unix time}`.
fn default_run_dir(cfg: &TrainConfig) -> PathBuf {
    let time = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from(format!(
        "runs/{}__{}__{}__{}",
        cfg.task.replace(['/', ':'], "_"),
        cfg.algo.name(),
        cfg.seed,
        time
    ))
}

/// A finished run whose certificate failed exits with status 3, after its summary: it wrote a
/// file, and the file is marked uncertified.
fn certified_or_exit(summary: &lp3_train::run::Summary) -> Result<(), Failure> {
    if summary.certified == "failed" {
        return Err((
            3,
            "certification failed: no support point with learned mass met the constraints by the margin; \
             policy.lp3 is marked uncertified (summary.json: certification)"
                .to_string(),
        ));
    }
    Ok(())
}

/// The configuration `lp3 train` runs: the defaults of the task, algorithm and constraints
/// ([`TrainConfig::for_run`]), under the config file's fields when there is one. `task` is a
/// task spec (`cartpole-swingup,safety_coeff=0.3,objectives=task+balance_velocity`): its
/// options set `safety_coeff` and `objectives`.
fn train_config(
    task: Option<&str>,
    algo: Option<&str>,
    constraints: &[String],
    config: Option<&Path>,
) -> Result<TrainConfig, Failure> {
    let algo = match algo {
        Some(a) => Some(
            Algorithm::from_name(a)
                .ok_or_else(|| (2, format!("unknown algorithm {a:?}: use ls, mo-mpo or mo-mpo-d")))?,
        ),
        None => None,
    };
    let spec = match task {
        Some(t) => Some(
            t.parse::<lp3_train::env::TaskSpec>()
                .map_err(|e| (2, e.to_string()))?,
        ),
        None => None,
    };
    let name = spec.as_ref().map(|s| s.name.as_str());
    let given = (!constraints.is_empty()).then_some(constraints);
    let mut cfg = match config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| (2, format!("{}: {e}", path.display())))?;
            let (cfg, notes) = TrainConfig::from_toml_over_defaults(&text, name, algo, given)
                .map_err(|e| (2, format!("{}: {e}", path.display())))?;
            notes.iter().for_each(|n| eprintln!("{}: {n}", path.display()));
            cfg
        }
        None => {
            let name = name.ok_or((2, "--task is required (or a --config naming one)".to_string()))?;
            TrainConfig::for_run(name, algo.unwrap_or(Algorithm::MoMpo), constraints)
        }
    };
    if let (Some(spec), Some(text)) = (&spec, task) {
        // Only the options the spec names: a plain `--task NAME` keeps the file's.
        if text
            .split(',')
            .skip(1)
            .any(|p| p.trim().starts_with("safety_coeff"))
        {
            cfg.safety_coeff = spec.options.safety_coeff;
        }
        if let Some(o) = &spec.objectives {
            cfg.objectives = o.clone();
        }
        cfg.gym.make.extend(spec.gym.kwargs.clone());
        cfg.gym.reward_bounds.extend(spec.gym.reward_bounds.clone());
    }
    Ok(cfg)
}

/// Runs an actor process until its run is finished.
fn cmd_actor(args: ActorArgs) -> Result<(), Failure> {
    let url = args
        .broker
        .url()?
        .ok_or((2, "--broker is required".to_string()))?;
    let run = lp3_broker::RunId::new(&args.run).map_err(|e| (2, e.to_string()))?;
    let id = match args.id {
        Some(id) if id.is_empty() || id.contains('/') => {
            return Err((2, format!("--id {id:?}: use a non-empty name without '/'")))
        }
        Some(id) => id,
        None => format!("{}-{}", lp3_train::run::hostname(), std::process::id()),
    };
    let opts = lp3_train::run::remote_actor::ActorOptions {
        url,
        run,
        envs: args.envs,
        id,
        quiet: args.quiet,
    };
    lp3_train::run::remote_actor::run_remote_actor(opts).map_err(|e| (1, e.to_string()))?;
    Ok(())
}

/// What `lp3 train` prints when a run ends: where it is, how long it took, the certification
/// of its p(ε) and the evaluation of the exported file.
fn print_summary(dir: &Path, summary: &lp3_train::run::Summary) {
    println!("run directory: {}", dir.display());
    println!(
        "trained {} learner steps ({} env steps) in {:.1} s",
        summary.learner_steps, summary.env_steps, summary.wall_seconds
    );
    print_certification(&summary.certification);
    print_report(&summary.evaluation);
}

/// Evaluates a policy at percentiles of its p(ε).
fn cmd_eval(path: &Path, episodes: usize, percentiles: &[f32], json: bool) -> Result<(), Failure> {
    if episodes == 0 {
        return Err((2, "--episodes must be at least 1".to_string()));
    }
    let bytes = read_policy(path)?;
    if let Some(q) = percentiles.iter().find(|q| !(0.0..=1.0).contains(*q)) {
        return Err((2, format!("percentile {q} is outside [0, 1]")));
    }
    let report =
        lp3_train::judge::eval::evaluate(&bytes, episodes, percentiles).map_err(|e| (2, e.to_string()))?;
    if json {
        println!("{}", serde_json::to_string(&report).expect("reports serialize"));
    } else {
        print_report(&report);
    }
    Ok(())
}

/// The rows `lp3 repro` runs: both of a control experiment's unless `--algo` names one;
/// `--algo` is refused for the toy experiment and for an algorithm with no control row.
fn repro_algos(what: &str, algo: Option<&str>) -> Result<Vec<Algorithm>, Failure> {
    let rows = lp3_train::run::repro::CONTROL_ROWS;
    match algo {
        None => Ok(rows.to_vec()),
        Some(_) if what == "toy" => Err((
            2,
            "lp3 repro toy takes no --algo (its rows are fixed)".to_string(),
        )),
        Some(a) => match Algorithm::from_name(a) {
            Some(algo) if rows.contains(&algo) => Ok(vec![algo]),
            _ => Err((2, format!("--algo {a:?}: a control row is mo-mpo-d or ls"))),
        },
    }
}

/// Runs one of the paper's experiments and writes its report.
fn cmd_repro(
    what: &str,
    steps: Option<usize>,
    seeds: Option<String>,
    jobs: usize,
    algo: Option<&str>,
    out: &Path,
) -> Result<(), Failure> {
    let start = std::time::Instant::now();
    let seeds = seeds.as_deref().map(seed_range).transpose()?;
    let algos = repro_algos(what, algo)?;
    let report = if what == "toy" {
        let count = match seeds {
            None => 3,
            Some(r) if r.start == 0 => r.end,
            Some(_) => return Err((2, "lp3 repro toy takes a seed count (seeds 0..N)".to_string())),
        };
        lp3_train::run::repro::toy(out, steps.unwrap_or(1500), count, jobs).map_err(|e| (1, e.to_string()))?
    } else if let Some(exp) = lp3_train::run::repro::control_experiment(what) {
        let seeds = seeds.unwrap_or(0..exp.seeds);
        std::fs::create_dir_all(out).map_err(|e| (1, format!("{}: {e}", out.display())))?;
        lp3_train::run::repro::control(&exp, out, steps, seeds, &algos)
            .map_err(|e| (e.exit_code(), e.to_string()))?
    } else {
        return Err((
            2,
            format!("unknown experiment {what:?}: toy, cartpole, walker or quadruped"),
        ));
    };
    let path = out.join("report.md");
    std::fs::write(&path, &report).map_err(|e| (1, format!("{}: {e}", path.display())))?;
    println!("{report}");
    println!(
        "wall time {:.0} s; report written to {}",
        start.elapsed().as_secs_f64(),
        path.display()
    );
    Ok(())
}

/// `N` (seeds 0..N) or `A..B`, refused when empty or unreadable.
fn seed_range(text: &str) -> Result<std::ops::Range<u64>, Failure> {
    let bad = || {
        (
            2,
            format!("--seeds {text:?}: expected a count N or a range A..B with A < B"),
        )
    };
    let range = match text.split_once("..") {
        Some((a, b)) => a.trim().parse().map_err(|_| bad())?..b.trim().parse().map_err(|_| bad())?,
        None => 0..text.trim().parse().map_err(|_| bad())?,
    };
    if range.is_empty() {
        return Err(bad());
    }
    Ok(range)
}

/// Draws a run's figures.
fn cmd_plot(run: &Path) -> Result<(), Failure> {
    for f in lp3_train::judge::plot::plot(run).map_err(|e| (2, e.to_string()))? {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// How `lp3 export` stores the weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum WeightStorage {
    F32,
    F16,
}

/// Copies a run's validated policy file (its weights rounded to binary16 with `--weights f16`).
fn cmd_export(
    run: &Path,
    output: Option<&Path>,
    onnx: Option<&Path>,
    weights: WeightStorage,
) -> Result<(), Failure> {
    let mut bytes = read_policy(run)?;
    if weights == WeightStorage::F16 {
        let before = bytes.len();
        let report = lp3_train::export::with_f16_weights(&bytes).map_err(|e| match e {
            lp3_train::export::ExportError::F16Range { .. } => (2, e.to_string()),
            other => (1, other.to_string()),
        })?;
        bytes = report.bytes;
        println!(
            "f16 weights: {} weights rounded (largest change {:.3e}), {} -> {} bytes, golden cases recomputed",
            report.weights,
            report.max_error,
            before,
            bytes.len()
        );
    }
    let write = |path: &Path, bytes: &[u8]| {
        // A folder that is not there is the user's argument, not a failure of the run.
        let code = if path
            .parent()
            .is_some_and(|d| !d.as_os_str().is_empty() && !d.is_dir())
        {
            2
        } else {
            1
        };
        std::fs::write(path, bytes).map_err(|e| (code, format!("{}: {e}", path.display())))?;
        println!("wrote {} ({} bytes)", path.display(), bytes.len());
        Ok::<(), Failure>(())
    };
    if let Some(path) = output {
        write(path, &bytes)?;
    }
    if let Some(path) = onnx {
        let policy = lp3_runtime::Policy::from_bytes(&bytes).map_err(|e| (2, e.to_string()))?;
        write(path, &lp3_onnx::to_onnx(&policy))?;
    }
    Ok(())
}

/// Evaluates and prints a policy's front; in a run directory also writes `front.json`.
fn cmd_front(
    path: &Path,
    grid: Option<usize>,
    episodes: usize,
    reference: Option<Vec<f64>>,
    json: bool,
) -> Result<(), Failure> {
    let bytes = read_policy(path)?;
    let options = lp3_train::judge::front::FrontOptions {
        episodes,
        grid,
        reference,
    };
    let front = lp3_train::judge::front::front(&bytes, &options).map_err(|e| match e {
        lp3_train::judge::front::FrontError::Eval(e) => (1, e.to_string()),
        refused => (2, refused.to_string()),
    })?;
    let text = serde_json::to_string_pretty(&front).map_err(|e| (1, e.to_string()))?;
    if path.is_dir() {
        let file = path.join("front.json");
        std::fs::write(&file, &text).map_err(|e| (1, format!("{}: {e}", file.display())))?;
    }
    if json {
        println!("{text}");
        return Ok(());
    }
    let names = &front.objectives;
    println!(
        "{:<28} {:>8}  {}  meets  front",
        "ε",
        "p(ε)",
        names.iter().map(|n| format!("{n:>16}")).collect::<String>()
    );
    for p in &front.points {
        let eps: Vec<String> = names.iter().map(|n| format!("{}", p.preference[n])).collect();
        let prob = p.probability.map_or("-".to_owned(), |q| format!("{q:.3}"));
        let returns: String = names.iter().map(|n| format!("{:>16.3}", p.returns[n])).collect();
        let mark = |b: bool| if b { "yes" } else { "no" };
        println!(
            "{:<28} {prob:>8}  {returns}  {:<5}  {}",
            eps.join(" "),
            mark(p.satisfied),
            mark(p.non_dominated)
        );
    }
    println!(
        "reference point {:?}; hypervolume {:.6e}, of the constraint-meeting points {:.6e}; sparsity {:.6e} ({} episodes per point)",
        front.reference, front.hypervolume, front.feasible_hypervolume, front.sparsity, front.episodes
    );
    Ok(())
}

/// Describes a model file and runs its golden self-test.
fn cmd_inspect(file: &Path, json: bool) -> Result<(), Failure> {
    let bytes = read_policy(file)?;
    let policy =
        lp3_runtime::Policy::from_bytes(&bytes).map_err(|e| (2, format!("{}: {e}", file.display())))?;
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    let self_test = policy.self_test(&mut scratch, &mut out);
    if json {
        let m = policy.model();
        let dists: Vec<_> = m
            .preference
            .distributions
            .iter()
            .map(|d| {
                serde_json::json!({
                    "objective": m.objectives[d.objective as usize].name,
                    "support": d.support.iter().collect::<Vec<_>>(),
                    "probabilities": d.probabilities.iter().collect::<Vec<_>>(),
                    "percentiles": {
                        "0.1": lp3_runtime::percentile_point(d, 0.1),
                        "0.5": lp3_runtime::percentile_point(d, 0.5),
                        "0.9": lp3_runtime::percentile_point(d, 0.9),
                    }
                })
            })
            .collect();
        let j = serde_json::json!({
            "format_version": u16::from_le_bytes([bytes[4], bytes[5]]),
            "bytes": bytes.len(),
            "task": m.provenance.task,
            "algorithm": m.provenance.algorithm,
            "seed": m.provenance.seed,
            "training_steps": m.provenance.training_steps,
            "trainer_version": m.provenance.trainer_version,
            "objectives": m.objectives.iter().map(|o| o.name).collect::<Vec<_>>(),
            "observation_dim": policy.observation_dim(),
            "action_dim": policy.action_dim(),
            "preference_base": m.preference.base.iter().collect::<Vec<_>>(),
            "distributions": dists,
            "certification": certification_json(&m.certification),
            "golden_cases": m.golden.count,
            "self_test": match &self_test { Ok(n) => format!("{n} golden cases bit-exact"), Err(e) => format!("FAILED: {e}") },
        });
        println!("{j}");
    } else {
        println!("file          {} ({} bytes)", file.display(), bytes.len());
        println!("{}", policy.summary());
        match &self_test {
            Ok(n) => println!("self-test     {n} golden cases bit-exact"),
            Err(e) => println!("self-test     FAILED: {e}"),
        }
    }
    self_test
        .map(|_| ())
        .map_err(|e| (1, format!("self-test failed: {e}")))
}

/// The file's certification record as `lp3 inspect --json` prints it.
fn certification_json(c: &lp3_model_format::Certification) -> serde_json::Value {
    let mut j = serde_json::json!({ "status": c.name(), "certified": c.certified() });
    if let Some(check) = c.check() {
        j["episodes"] = check.episodes.into();
        j["confidence"] = check.confidence.into();
        j["points_held"] = check.points_held.into();
        j["points"] = check.points.into();
    }
    j
}

/// One line per checked p(ε): how many support points held the margin, and the verdict.
fn print_certification(certificates: &[lp3_train::judge::certify::Certificate]) {
    for c in certificates {
        let margin = if c.confidence > 0.0 {
            format!("by {} standard errors", c.confidence)
        } else {
            "on the mean".to_string()
        };
        let held = format!(
            "{} of {} support points met the constraints {margin}",
            c.points_held(),
            c.support.len()
        );
        let verdict = if c.certified {
            format!(
                "certified: {held}; learned mass removed {:.2}",
                c.mass_off_sure_points()
            )
        } else {
            format!(
                "UNCERTIFIED: {held}; exported as learned, {:.2} of its mass on points that did not",
                c.mass_off_sure_points()
            )
        };
        println!("p({}) {verdict} (summary.json: certification)", c.objective);
    }
}

fn print_report(report: &lp3_train::judge::eval::EvalReport) {
    match report.certification {
        "held" => println!("dial: certified (its p(eps) holds mass only on points that met their constraints by the margin)"),
        "failed" => println!(
            "dial: UNCERTIFIED: its p(eps) failed certification and is stored as learned; percentiles may select violating policies"
        ),
        _ => {}
    }
    for p in &report.policies {
        let pct = if p.percentiles.is_empty() {
            String::new()
        } else {
            format!(" percentiles {:?}", p.percentiles)
        };
        println!("policy{pct}: preference {:?}", p.preference);
        let returns: Vec<String> = p
            .returns
            .iter()
            .map(|(name, mean)| format!("{name} {mean:.3} ± {:.3}", p.std_devs[name]))
            .collect();
        println!(
            "  returns (mean ± standard deviation over {} episodes): {}",
            p.episodes,
            returns.join(", ")
        );
        for c in &p.constraints {
            println!(
                "  constraint {} {}: value {:.4}, {}",
                c.objective,
                c.rule,
                c.value,
                if c.satisfied { "satisfied" } else { "VIOLATED" }
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Splits an example command line into words: spaces separate, double quotes group.
    fn words(line: &str) -> Vec<String> {
        let (mut out, mut word, mut quoted) = (Vec::new(), String::new(), false);
        for c in line.chars() {
            match c {
                '"' => quoted = !quoted,
                ' ' if !quoted => {
                    if !word.is_empty() {
                        out.push(std::mem::take(&mut word));
                    }
                }
                c => word.push(c),
            }
        }
        out.extend((!word.is_empty()).then_some(word));
        out
    }

    /// Every subcommand's `--help` ends with an example, and the example parses as that
    /// subcommand with the flags `lp3` has now.
    #[test]
    fn each_command_shows_an_example_that_parses() {
        let cli = Cli::command();
        let names: Vec<String> = cli.get_subcommands().map(|c| c.get_name().to_owned()).collect();
        assert!(names.len() >= 11, "{names:?}");
        for sub in cli.get_subcommands() {
            let name = sub.get_name();
            let help = sub.get_after_help().map(|h| h.to_string()).unwrap_or_default();
            let example = help
                .strip_prefix("Example:\n  ")
                .unwrap_or_else(|| panic!("`lp3 {name} --help` shows no example: {help:?}"));
            let words = words(example);
            assert_eq!(words[..2], ["lp3", name], "{example}");
            if let Err(e) = Cli::try_parse_from(&words) {
                panic!("{example}: {e}");
            }
            let matches = Cli::command().try_get_matches_from(&words).unwrap();
            assert_eq!(matches.subcommand_name(), Some(name), "{example}");
        }
    }

    #[test]
    fn example_words_keep_quoted_spaces() {
        assert_eq!(
            words(r#"lp3 train --constraint "r2 in [-5,-4]"  --quiet"#),
            ["lp3", "train", "--constraint", "r2 in [-5,-4]", "--quiet"]
        );
    }
}
