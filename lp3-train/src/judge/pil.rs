//! `lp3 pil`: processor-in-the-loop simulation. The plant (a real MuJoCo task) steps here; the
//! controller is the `pil` firmware on the emulated Cortex-M4F (QEMU `mps2-an386`, one
//! instruction per nanosecond of virtual time with `-icount shift=0`). They exchange one
//! observation frame and one action frame (`lp3-pil`) per control step over the emulated
//! UART, which QEMU connects to a Unix socket this side listens on.
//!
//! Faults can be injected at given steps: a corrupted observation frame (one byte flipped), a
//! dropped one (never sent) and a late one (sent after the controller's deadline). The firmware
//! answers each with its safe action and counts it; the summary reports both sides' counts.

use crate::env::{Env, EnvError, TaskSpec};
use crate::judge::eval::{self, ConstraintResult, EvalError};
use lp3_pil::{
    decode, encode, image_header, DialState, Faults, Receiver, ToController, ToHost, MAX_FRAME, MODEL_ADDR,
    MODEL_MAX,
};
use lp3_runtime::Policy;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The clock of the part the budget is stated for: a 168 MHz Cortex-M4F.
pub const TARGET_HZ: f64 = 168e6;

/// A fault injected by the host at one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Injected {
    /// One byte of the observation frame flipped.
    Corrupt,
    /// The observation frame never sent.
    Drop,
    /// The observation frame sent after the controller's deadline (once its held answer for
    /// that step has arrived).
    Late,
}

/// What `lp3 pil` runs.
#[derive(Debug, Clone)]
pub struct PilConfig {
    /// The policy file.
    pub policy: PathBuf,
    /// The `pil` firmware image (ELF).
    pub firmware: PathBuf,
    /// The task it must be for (its provenance names one; `None`: that one).
    pub task: Option<String>,
    /// The dial's percentile at the start (`None`: the firmware's median).
    pub percentile: Option<f32>,
    /// Dial changes: (step, percentile).
    pub switches: Vec<(usize, f32)>,
    /// Control steps (`None`: one whole episode).
    pub steps: Option<usize>,
    /// The episode's seed (`lp3 eval` evaluates its first episode on seed 1).
    pub seed: u64,
    /// Injected faults: (step, kind).
    pub faults: Vec<(usize, Injected)>,
    /// The controller's deadline for an observation, ms of emulated time (`None`: two control
    /// periods of the task).
    pub deadline_ms: Option<u32>,
}

/// One control step as the host saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// The observation sent.
    pub obs: Vec<f32>,
    /// The action the controller answered.
    pub action: Vec<f32>,
    /// Whether it was the safe action.
    pub held: bool,
    /// The dial's percentile in force.
    pub percentile: f32,
    /// Instructions of the evaluation.
    pub instructions: u32,
}

/// A dial command and what became of it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DialEvent {
    pub step: usize,
    pub percentile: f32,
    pub state: &'static str,
}

/// Instructions per control step against the budget of a 168 MHz part at the task's rate.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Budget {
    pub instructions_mean: f64,
    pub instructions_max: u32,
    pub control_hz: f64,
    /// Cycles per control period at 168 MHz.
    pub cycles_per_period: f64,
    /// `instructions_max / cycles_per_period` (an instruction takes at least one cycle).
    pub share_of_period: f64,
}

/// The JSON summary `lp3 pil` prints.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PilSummary {
    /// The policy's task as its file names it, with its options and objectives.
    pub task: String,
    pub steps: usize,
    pub seed: u64,
    pub returns: BTreeMap<String, f32>,
    pub constraints: Vec<ConstraintResult>,
    /// The controller's fault counts at the last step.
    pub faults: Faults,
    /// The faults the host injected.
    pub injected: BTreeMap<String, usize>,
    /// Steps answered with the safe action.
    pub held_steps: usize,
    pub dial: Vec<DialEvent>,
    pub budget: Budget,
}

/// Why a PIL run failed.
#[derive(Debug, thiserror::Error)]
pub enum PilError {
    #[error("{0}")]
    Eval(#[from] EvalError),
    #[error("{0}")]
    Env(#[from] EnvError),
    #[error("{0}")]
    Format(#[from] lp3_model_format::FormatError),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("the policy is for task {file}, not {asked}")]
    Task { file: String, asked: String },
    #[error("--task {asked}: {reason}")]
    TaskSpec { asked: String, reason: String },
    #[error("the firmware image {0} is missing: `cargo xtask firmware` builds it")]
    Firmware(String),
    #[error("the model is {0} bytes; the firmware reads at most {MODEL_MAX}")]
    ModelTooLarge(usize),
    #[error("{0}")]
    Schedule(String),
    #[error("cannot start {0}: {1}")]
    Qemu(String, std::io::Error),
    #[error("the controller stopped: {0}")]
    Controller(String),
    #[error("step {step}: {what}")]
    Protocol { step: usize, what: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PilError + '_ {
    move |source| PilError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Runs one PIL episode; returns its summary and every step.
pub fn run(cfg: &PilConfig) -> Result<(PilSummary, Vec<StepRecord>), PilError> {
    let bytes = std::fs::read(&cfg.policy).map_err(io(&cfg.policy))?;
    let policy = Policy::from_bytes(&bytes)?;
    let mut env = eval::task_env(&policy)?;
    let model = policy.model();
    let task = model.provenance.task.to_owned();
    if let Some(asked) = &cfg.task {
        let kept: Vec<&str> = model.objectives.iter().map(|o| o.name).collect();
        check_task(asked, model.provenance.task, &kept)?;
    }
    if !cfg.firmware.is_file() {
        return Err(PilError::Firmware(cfg.firmware.display().to_string()));
    }
    check_schedule(cfg, cfg.steps.unwrap_or(env.spec().episode_len))?;
    let period_ms = (env.spec().control_timestep * 1000.0).ceil().max(1.0) as u32;
    let deadline_ms = cfg.deadline_ms.unwrap_or(2 * period_ms);
    let mut link = Link::start(&cfg.firmware, &bytes, deadline_ms)?;
    let result = episode(cfg, &policy, env.as_mut(), &mut link);
    let output = link.stop();
    let run = result.map_err(|e| match e {
        PilError::Io { .. } | PilError::Controller(_) => {
            PilError::Controller(format!("{e}; the firmware printed:\n{output}"))
        }
        e => e,
    })?;
    let summary = summarize(cfg, &policy, env.spec().control_timestep, task, &run);
    Ok((summary, run.records))
}

/// Refuses `asked` unless it names the policy's task `file` (both written as a `TaskSpec`): the
/// same task with the same options (a `gym:` task's `make` keywords, and its reward bounds
/// where `asked` gives them), and the same objectives where `asked` lists them (`kept`: the
/// policy's objectives, for a file that lists none).
fn check_task(asked: &str, file: &str, kept: &[&str]) -> Result<(), PilError> {
    let a = asked.parse::<TaskSpec>().map_err(|e| PilError::TaskSpec {
        asked: asked.to_owned(),
        reason: e.to_string(),
    })?;
    let f = file.parse::<TaskSpec>()?;
    let objectives_agree = match (&a.objectives, &f.objectives) {
        (None, _) => true,
        (Some(a), Some(f)) => a == f,
        (Some(a), None) => a.iter().map(String::as_str).eq(kept.iter().copied()),
    };
    let bounds_agree = a.gym.reward_bounds.is_empty() || a.gym.reward_bounds == f.gym.reward_bounds;
    let options_agree = a.options == f.options && a.gym.kwargs == f.gym.kwargs && bounds_agree;
    if a.name == f.name && options_agree && objectives_agree {
        return Ok(());
    }
    Err(PilError::Task {
        file: file.to_owned(),
        asked: asked.to_owned(),
    })
}

/// Refuses injected faults and dial switches that could not happen as asked: at a step the
/// episode does not reach, or a fault at step 0 (the controller's deadline starts with its first
/// observation, so a first frame dropped or corrupted would leave nothing to answer).
fn check_schedule(cfg: &PilConfig, steps: usize) -> Result<(), PilError> {
    if let Some((at, f)) = cfg.faults.iter().find(|(at, _)| *at == 0 || *at >= steps) {
        return Err(PilError::Schedule(format!(
            "cannot inject {f:?} at step {at}: faults go at steps 1 to {} (the deadline starts with the first observation)",
            steps.saturating_sub(1)
        )));
    }
    if let Some((at, _)) = cfg.switches.iter().find(|(at, _)| *at >= steps) {
        return Err(PilError::Schedule(format!(
            "cannot move the dial at step {at}: the episode has {steps} steps"
        )));
    }
    let mut seen: Vec<usize> = cfg.faults.iter().map(|(at, _)| *at).collect();
    seen.sort_unstable();
    if let Some(w) = seen.windows(2).find(|w| w[0] == w[1]) {
        return Err(PilError::Schedule(format!(
            "two faults at step {}: one per step",
            w[0]
        )));
    }
    Ok(())
}

/// What an episode leaves.
struct Episode {
    records: Vec<StepRecord>,
    dial: Vec<DialEvent>,
    returns: Vec<f32>,
    /// The controller's counts in its last answer.
    faults: Faults,
}

/// The control loop: observation out, action back, plant step, `steps` times or to the
/// episode's end.
fn episode(
    cfg: &PilConfig,
    policy: &Policy<'_>,
    env: &mut dyn Env,
    link: &mut Link,
) -> Result<Episode, PilError> {
    let mut totals = vec![0.0f64; policy.model().objectives.len()];
    let mut run = Episode {
        records: Vec::new(),
        dial: Vec::new(),
        returns: Vec::new(),
        faults: Faults::default(),
    };
    let mut pending = Vec::new();
    let mut obs = env.reset(cfg.seed)?;
    for step in 0..cfg.steps.unwrap_or(env.spec().episode_len) {
        send_dials(cfg, step, link, &mut pending)?;
        let answer = exchange(cfg, step, &obs, link)?;
        acknowledge(&answer, &mut pending, &mut run.dial);
        let action: Vec<f32> = answer.action.iter().copied().collect();
        let out = env.step(&action)?;
        for (t, r) in totals.iter_mut().zip(&out.rewards) {
            *t += *r as f64;
        }
        run.records.push(StepRecord {
            obs: std::mem::replace(&mut obs, out.obs),
            action,
            held: answer.held,
            percentile: answer.percentile,
            instructions: answer.instructions,
        });
        run.faults = answer.faults;
        if out.terminated || out.truncated {
            break;
        }
    }
    run.returns = totals.iter().map(|t| *t as f32).collect();
    Ok(run)
}

/// Sends the dial commands due before `step`'s observation (the starting percentile before
/// step 0), noting each as awaiting its acknowledgement.
fn send_dials(
    cfg: &PilConfig,
    step: usize,
    link: &mut Link,
    pending: &mut Vec<(usize, f32)>,
) -> Result<(), PilError> {
    let initial = cfg.percentile.filter(|_| step == 0).map(|q| (0, q));
    let switches = cfg.switches.iter().filter(|(at, _)| *at == step).copied();
    for (at, q) in initial.into_iter().chain(switches) {
        link.send(&ToController::Dial { percentile: q }, false)?;
        pending.push((at, q));
    }
    Ok(())
}

/// Sends `step`'s observation (or not, or corrupted, or late, as `cfg` injects) and returns the
/// controller's answer for that step.
fn exchange(cfg: &PilConfig, step: usize, obs: &[f32], link: &mut Link) -> Result<ToHost, PilError> {
    let frame = ToController::Observation {
        step: step as u32,
        values: obs.iter().copied().collect(),
    };
    let fault = cfg.faults.iter().find(|(at, _)| *at == step).map(|(_, f)| *f);
    match fault {
        // Late: sent once the controller has given up on it (its held answer is in), so
        // "late" does not depend on how fast QEMU runs.
        Some(Injected::Drop | Injected::Late) => {}
        Some(Injected::Corrupt) => link.send(&frame, true)?,
        None => link.send(&frame, false)?,
    }
    let answer = link.receive(step)?;
    if fault == Some(Injected::Late) {
        link.send(&frame, false)?;
    }
    if answer.step as usize != step {
        return Err(PilError::Protocol {
            step,
            what: format!("the controller answered step {}", answer.step),
        });
    }
    Ok(answer)
}

/// Records what became of the pending dial commands when `answer` reports it.
fn acknowledge(answer: &ToHost, pending: &mut Vec<(usize, f32)>, events: &mut Vec<DialEvent>) {
    let state = match answer.dial {
        DialState::Unchanged => return,
        DialState::Applied => "applied",
        DialState::Refused => "refused",
    };
    events.extend(pending.drain(..).map(|(step, percentile)| DialEvent {
        step,
        percentile,
        state,
    }));
}

/// `summary` in one line for a reader: the task return first, then each other objective's
/// return with its constraint's verdict, the dial's moves and the steps held on the safe action.
pub fn verdict(summary: &PilSummary) -> String {
    let mut names: Vec<&String> = summary.returns.keys().collect();
    names.sort_by_key(|n| *n != "task");
    let returns: Vec<String> = names
        .into_iter()
        .map(|name| {
            let r = summary.returns[name];
            match summary.constraints.iter().find(|c| &c.objective == name) {
                Some(c) if c.satisfied => format!("{name} {r:.1} ({}: met)", c.rule),
                Some(c) => format!("{name} {r:.1} ({}: violated)", c.rule),
                None => format!("{name} {r:.1}"),
            }
        })
        .collect();
    let dial: Vec<String> = summary
        .dial
        .iter()
        .map(|d| format!("dial {} at step {}: {}", d.percentile, d.step, d.state))
        .collect();
    let mut line = format!(
        "pil: {}, {} steps: {}",
        summary.task,
        summary.steps,
        returns.join(", ")
    );
    for part in dial {
        line.push_str("; ");
        line.push_str(&part);
    }
    line.push_str(&format!(
        "; {} step(s) held on the safe action",
        summary.held_steps
    ));
    line
}

/// The summary of `run` on `task`.
fn summarize(
    cfg: &PilConfig,
    policy: &Policy<'_>,
    control_timestep: f32,
    task: String,
    run: &Episode,
) -> PilSummary {
    let names = policy.model().objectives.iter().map(|o| o.name.to_owned());
    let records = &run.records;
    let acted: Vec<u32> = records
        .iter()
        .filter(|r| !r.held)
        .map(|r| r.instructions)
        .collect();
    let max = acted.iter().copied().max().unwrap_or(0);
    let mean = acted.iter().map(|i| *i as f64).sum::<f64>() / acted.len().max(1) as f64;
    // In f32, as the task states its timestep: 1 / 0.01f32 is exactly 100 there.
    let control_hz = if control_timestep > 0.0 {
        (1.0 / control_timestep) as f64
    } else {
        0.0
    };
    let cycles = if control_hz > 0.0 {
        TARGET_HZ / control_hz
    } else {
        0.0
    };
    let mut injected = BTreeMap::new();
    for (_, f) in &cfg.faults {
        *injected.entry(format!("{f:?}").to_lowercase()).or_insert(0) += 1;
    }
    PilSummary {
        task,
        steps: records.len(),
        seed: cfg.seed,
        returns: names.zip(run.returns.iter().copied()).collect(),
        constraints: eval::verdicts(policy, &run.returns),
        faults: run.faults,
        injected,
        held_steps: records.iter().filter(|r| r.held).count(),
        dial: run.dial.clone(),
        budget: Budget {
            instructions_mean: mean,
            instructions_max: max,
            control_hz,
            cycles_per_period: cycles,
            share_of_period: if cycles > 0.0 { max as f64 / cycles } else { 0.0 },
        },
    }
}

/// QEMU running the firmware, and the UART's socket.
struct Link {
    qemu: Child,
    stream: UnixStream,
    output: std::sync::Arc<std::sync::Mutex<String>>,
    reader: Option<std::thread::JoinHandle<()>>,
    rx: Receiver,
    dir: PathBuf,
    deadline: Duration,
}

impl Link {
    /// Writes the model image, starts QEMU and waits for it to connect the UART.
    fn start(firmware: &Path, model: &[u8], deadline_ms: u32) -> Result<Link, PilError> {
        if model.len() > MODEL_MAX {
            return Err(PilError::ModelTooLarge(model.len()));
        }
        let dir = std::env::temp_dir().join(format!("lp3-pil-{}-{}", std::process::id(), unique()));
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let image = dir.join("model.bin");
        let mut bytes = image_header(model.len() as u32, deadline_ms).to_vec();
        bytes.extend(model);
        std::fs::write(&image, &bytes).map_err(io(&image))?;
        let socket = dir.join("uart.sock");
        let listener = UnixListener::bind(&socket).map_err(io(&socket))?;
        let mut qemu = Command::new("qemu-system-arm")
            .args(["-M", "mps2-an386", "-nographic", "-monitor", "none"])
            .args([
                "-semihosting-config",
                "enable=on,target=native",
                "-icount",
                "shift=0",
            ])
            .arg("-kernel")
            .arg(firmware)
            .arg("-device")
            .arg(format!(
                "loader,file={},addr={MODEL_ADDR:#x},force-raw=on",
                image.display()
            ))
            .arg("-serial")
            .arg(format!("unix:{}", socket.display()))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| PilError::Qemu("qemu-system-arm".into(), e))?;
        let output = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let reader = collect_output(&mut qemu, output.clone());
        let stream = accept(&listener, &mut qemu, &output)?;
        let deadline = Duration::from_millis(deadline_ms as u64);
        Ok(Link {
            qemu,
            stream,
            output,
            reader: Some(reader),
            rx: Receiver::default(),
            dir,
            deadline,
        })
    }

    /// Sends `frame`, with one byte flipped if `corrupt`.
    fn send(&mut self, frame: &ToController, corrupt: bool) -> Result<(), PilError> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(frame, &mut buf).map_err(|e| PilError::Controller(e.to_string()))?;
        if corrupt {
            // A payload byte, flipped to another non-zero value (the delimiter stays).
            let at = n / 2;
            buf[at] = if buf[at] == 0xff {
                0x01
            } else {
                buf[at] ^ 0x80 | 0x01
            };
        }
        let path = self.dir.join("uart.sock");
        self.stream.write_all(&buf[..n]).map_err(io(&path))
    }

    /// The controller's answer for `step`.
    fn receive(&mut self, step: usize) -> Result<ToHost, PilError> {
        let patience = self.deadline * 4 + Duration::from_secs(30);
        let start = Instant::now();
        let mut byte = [0u8; 1];
        loop {
            match self.stream.read(&mut byte) {
                Ok(0) => return Err(PilError::Controller("the UART closed (QEMU exited)".into())),
                Ok(_) => {
                    if let Some(frame) = self.rx.push(byte[0]) {
                        let decoded = frame.and_then(decode::<ToHost>);
                        return decoded.map_err(|e| PilError::Protocol {
                            step,
                            what: format!("the controller's frame: {e}"),
                        });
                    }
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    if start.elapsed() > patience {
                        return Err(PilError::Controller(format!(
                            "no answer for step {step} in {patience:?}"
                        )));
                    }
                    if let Ok(Some(status)) = self.qemu.try_wait() {
                        return Err(PilError::Controller(format!("QEMU exited with {status}")));
                    }
                }
                Err(e) => return Err(io(&self.dir.join("uart.sock"))(e)),
            }
        }
    }

    /// Stops QEMU; returns what the firmware printed.
    fn stop(mut self) -> String {
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        self.output.lock().map(|o| o.clone()).unwrap_or_default()
    }
}

/// A number no other `lp3 pil` run of this process has used.
fn unique() -> usize {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// Copies QEMU's stdout and stderr into `output` as they come.
fn collect_output(
    qemu: &mut Child,
    output: std::sync::Arc<std::sync::Mutex<String>>,
) -> std::thread::JoinHandle<()> {
    let (mut out, mut err) = (qemu.stdout.take(), qemu.stderr.take());
    std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_string(&mut text);
        }
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_string(&mut text);
        }
        if let Ok(mut o) = output.lock() {
            o.push_str(&text);
        }
    })
}

/// Waits (up to 30 s) for QEMU to connect the UART.
fn accept(
    listener: &UnixListener,
    qemu: &mut Child,
    output: &std::sync::Mutex<String>,
) -> Result<UnixStream, PilError> {
    let path = PathBuf::from("uart socket");
    listener.set_nonblocking(true).map_err(io(&path))?;
    let start = Instant::now();
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).map_err(io(&path))?;
                stream
                    .set_read_timeout(Some(Duration::from_millis(100)))
                    .map_err(io(&path))?;
                return Ok(stream);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if let Ok(Some(status)) = qemu.try_wait() {
                    let text = output.lock().map(|o| o.clone()).unwrap_or_default();
                    return Err(PilError::Controller(format!(
                        "QEMU exited with {status} before connecting: {text}"
                    )));
                }
                if start.elapsed() > Duration::from_secs(30) {
                    return Err(PilError::Controller(
                        "QEMU did not connect the UART in 30 s".into(),
                    ));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(io(&path)(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE1: &str = "cartpole-swingup,safety_coeff=0.3,objectives=task+balance_velocity";

    #[test]
    fn a_task_spec_names_the_policys_task_when_its_options_and_objectives_agree() {
        assert!(check_task("cartpole-swingup,safety_coeff=0.3", TABLE1, &[]).is_ok());
        assert!(check_task(TABLE1, TABLE1, &[]).is_ok());
        assert!(check_task("cartpole-swingup", "cartpole-swingup,objectives=task", &[]).is_ok());
        let toy = ["r1", "r2"];
        assert!(check_task("toy-schaffer,objectives=r1+r2", "toy-schaffer", &toy).is_ok());
        assert!(check_task("toy-schaffer,objectives=r2+r1", "toy-schaffer", &toy).is_err());
        let gym = "gym:Pendulum-v1,g=9.81,reward_bounds=task:-16.3:0";
        assert!(check_task("gym:Pendulum-v1,g=9.81", gym, &["task"]).is_ok());
        assert!(check_task(gym, gym, &["task"]).is_ok());
        for other in [
            "gym:Pendulum-v1",
            "gym:Pendulum-v1,g=5",
            "gym:Pendulum-v1,g=9.81,reward_bounds=task:-1:0",
        ] {
            assert!(check_task(other, gym, &["task"]).is_err(), "{other}");
        }
        for other in [
            "cartpole-swingup",
            "cartpole-swingup,safety_coeff=0.5",
            "cartpole-swingup,safety_coeff=0.3,objectives=task",
            "walker-walk,safety_coeff=0.3",
        ] {
            let e = check_task(other, TABLE1, &[]).unwrap_err().to_string();
            assert_eq!(e, format!("the policy is for task {TABLE1}, not {other}"));
        }
        let e = check_task("cartpole-swingup,safety_coeff=x", TABLE1, &[]).unwrap_err();
        assert!(matches!(e, PilError::TaskSpec { .. }), "{e}");
    }

    #[test]
    fn the_verdict_line_puts_the_task_first_and_judges_each_constraint() {
        let summary = PilSummary {
            task: "cartpole-swingup".into(),
            steps: 1000,
            seed: 1,
            returns: [
                ("balance_velocity".to_string(), -80.0),
                ("task".to_string(), 848.26),
            ]
            .into_iter()
            .collect(),
            constraints: vec![ConstraintResult {
                objective: "balance_velocity".into(),
                satisfied: false,
                value: -80.0,
                threshold: -50.0,
                rule: ">=-50".into(),
            }],
            faults: Faults::default(),
            injected: BTreeMap::new(),
            held_steps: 1,
            dial: vec![DialEvent {
                step: 500,
                percentile: 0.9,
                state: "applied",
            }],
            budget: Budget {
                instructions_mean: 0.0,
                instructions_max: 0,
                control_hz: 100.0,
                cycles_per_period: 0.0,
                share_of_period: 0.0,
            },
        };
        assert_eq!(
            verdict(&summary),
            "pil: cartpole-swingup, 1000 steps: task 848.3, balance_velocity -80.0 (>=-50: \
             violated); dial 0.9 at step 500: applied; 1 step(s) held on the safe action"
        );
        let mut met = summary.clone();
        met.constraints[0].satisfied = true;
        met.constraints[0].rule = ">=-100".into();
        met.dial.clear();
        assert_eq!(
            verdict(&met),
            "pil: cartpole-swingup, 1000 steps: task 848.3, balance_velocity -80.0 (>=-100: met); \
             1 step(s) held on the safe action"
        );
        met.constraints.clear();
        assert!(
            verdict(&met).contains("task 848.3, balance_velocity -80.0; 1 step"),
            "{}",
            verdict(&met)
        );
    }
}
