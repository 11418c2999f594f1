//! `lp3 actor`: an actor process of a distributed run. It reads the run's config from the
//! broker, builds the same environments the learner's threads would, acts with the newest
//! policy snapshot (checked, then run on lp3-runtime) and sends its n-step transitions in
//! batches, each with its actor name, incarnation, sequence number and snapshot version. It
//! waits while the learner's limit is reached, rides out broker and learner restarts, and
//! exits when the learner marks the run finished.

use crate::acting::snapshot_actor::{SnapshotActor, SnapshotActorError};
use crate::config::TrainConfig;
use crate::distributed::remote_feed::to_batch;
use crate::objective::Constraint;
use crate::run::task_spec;
use lp3_broker::{ActorLink, BrokerError, BrokerUrl, Dims, Header, RunId, RunInfo, Send, Snapshot};
use lp3_runtime::Policy;
use std::time::{Duration, Instant};

/// What `lp3 actor` is told.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    /// The broker.
    pub url: BrokerUrl,
    /// The run to act for.
    pub run: RunId,
    /// Environments stepped together (default: as many as one of the learner's threads).
    pub envs: Option<usize>,
    /// The actor's name in the learner's counts (default: host-pid).
    pub id: String,
    /// Only errors on stderr.
    pub quiet: bool,
}

/// Why an actor process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RemoteActorError {
    /// The broker failed in a way retrying does not fix.
    #[error(transparent)]
    Broker(#[from] BrokerError),
    /// The run's info hash is not one this build reads.
    #[error("run {run}: {source}")]
    Info {
        /// The run.
        run: String,
        /// What is wrong.
        source: lp3_broker::info::InfoError,
    },
    /// The run's config does not parse or validate.
    #[error("run {run}: its config is refused: {reason}")]
    Config {
        /// The run.
        run: String,
        /// Why.
        reason: String,
    },
    /// This build's environments differ from the learner's.
    #[error("run {run}: the learner's transitions are {learner:?}, this build's environments give {here:?}")]
    Dims {
        /// The run.
        run: String,
        /// What the learner expects.
        learner: Dims,
        /// What this process's environments produce.
        here: Dims,
    },
    /// An environment or the policy failed.
    #[error(transparent)]
    Act(#[from] SnapshotActorError),
    /// `--envs 0`.
    #[error("--envs must be at least 1")]
    NoEnvs,
}

/// What an actor did, printed when it exits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActorTotals {
    /// Batches appended.
    pub batches: u64,
    /// Transitions in them.
    pub transitions: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Seconds spent waiting for the learner's limit.
    pub waiting_seconds: f64,
}

/// The snapshot acted with: its stamp and bytes.
struct Current {
    stamp: (u64, u64),
    model: Vec<u8>,
}

/// The process's state: its link, its environments, its place in the sequence.
struct RemoteActor {
    opts: ActorOptions,
    link: ActorLink,
    info: RunInfo,
    actor: SnapshotActor,
    incarnation: u64,
    seq: u64,
    current: Option<Current>,
    refused: Option<(u64, u64)>,
    totals: ActorTotals,
}

/// Runs an actor until the learner finishes the run.
pub fn run_remote_actor(opts: ActorOptions) -> Result<ActorTotals, RemoteActorError> {
    if opts.envs == Some(0) {
        return Err(RemoteActorError::NoEnvs);
    }
    let who = format!("actor {}", opts.id);
    let mut link = ActorLink::open(&opts.url, &opts.run, &who, opts.quiet)?;
    let info = wait_for_run(&mut link, &opts)?;
    if info.finished {
        opts.say(format!("run {} is already finished", opts.run));
        return Ok(ActorTotals::default());
    }
    let actor = build_actor(&info, &opts)?;
    let mut me = RemoteActor {
        incarnation: rand::random(),
        opts,
        link,
        info,
        actor,
        seq: 0,
        current: None,
        refused: None,
        totals: ActorTotals::default(),
    };
    me.opts.say(format!(
        "run {} on {}: task {}, {} environments, incarnation {:016x}",
        me.opts.run,
        me.opts.url,
        me.actor.spec().name,
        me.actor.len(),
        me.incarnation
    ));
    while me.act_once()? {}
    let t = &me.totals;
    me.opts.say(format!(
        "run {} finished: sent {} batches ({} transitions, {} environment steps), waited {:.1} s for the learner",
        me.opts.run, t.batches, t.transitions, t.env_steps, t.waiting_seconds
    ));
    Ok(me.totals.clone())
}

impl ActorOptions {
    fn say(&self, line: String) {
        if !self.quiet {
            eprintln!("actor {}: {line}", self.id);
        }
    }
}

/// Waits until a learner has published the run.
fn wait_for_run(link: &mut ActorLink, opts: &ActorOptions) -> Result<RunInfo, RemoteActorError> {
    let mut said = false;
    loop {
        match link.info()? {
            Some(Ok(info)) => return Ok(info),
            Some(Err(source)) => {
                return Err(RemoteActorError::Info {
                    run: opts.run.to_string(),
                    source,
                })
            }
            None if !said => {
                opts.say(format!(
                    "waiting for a learner to publish run {} on {}",
                    opts.run, opts.url
                ));
                said = true;
            }
            None => {}
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The environments the run's config describes, checked against the learner's sizes.
fn build_actor(info: &RunInfo, opts: &ActorOptions) -> Result<SnapshotActor, RemoteActorError> {
    let refuse = |reason: String| RemoteActorError::Config {
        run: opts.run.to_string(),
        reason,
    };
    let (cfg, _) = TrainConfig::from_toml(&info.config).map_err(|e| refuse(e.to_string()))?;
    cfg.validate().map_err(|e| refuse(e.to_string()))?;
    let constraints: Vec<Constraint> = cfg
        .constraints
        .iter()
        .map(|c| c.parse::<Constraint>())
        .collect::<Result<_, _>>()
        .map_err(|e| refuse(e.to_string()))?;
    let task = task_spec(&cfg, &constraints).map_err(|e| refuse(e.to_string()))?;
    let count = opts
        .envs
        .unwrap_or_else(|| cfg.env_steps_per_update.div_ceil(cfg.actors.max(1)));
    let envs = crate::env::batch::Envs::make(&task, count).map_err(|e| refuse(e.to_string()))?;
    let spec = envs.spec();
    let here = Dims {
        obs: spec.obs_dim as u32,
        action: spec.action_dim as u32,
        objectives: spec.objectives.len() as u32,
    };
    if here != info.dims {
        return Err(RemoteActorError::Dims {
            run: opts.run.to_string(),
            learner: info.dims,
            here,
        });
    }
    let seed = rand::random::<u64>() >> 16;
    SnapshotActor::new(envs, cfg.n_step, cfg.gamma, seed, cfg.preference_explore)
        .map_err(|e| RemoteActorError::Act(e.into()))
}

impl RemoteActor {
    /// Adopts a newer snapshot if one is published and passes its checks; waits while there
    /// is none to act with. A refused snapshot is named once and the previous one kept.
    fn refresh(&mut self) -> Result<(), RemoteActorError> {
        loop {
            let stamp = self.link.snapshot_stamp()?;
            let have = self.current.as_ref().map(|c| c.stamp);
            if stamp.is_some() && stamp != have && stamp != self.refused {
                match self.link.snapshot()? {
                    Some(Ok(s)) => self.try_adopt(s),
                    Some(Err(e)) => self.refuse(stamp, e.to_string()),
                    None => {}
                }
            }
            if self.current.is_some() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn try_adopt(&mut self, s: Snapshot) {
        let stamp = Some((s.session, s.version));
        let verdict = match Policy::from_bytes(&s.model) {
            Ok(p) => {
                let spec = self.actor.spec();
                let fits = p.observation_dim() == spec.obs_dim
                    && p.action_dim() == spec.action_dim
                    && p.model().objectives.len() == spec.objectives.len();
                if fits {
                    self.actor.adopt(&p);
                    Ok(())
                } else {
                    Err("its sizes differ from this run's environments".to_owned())
                }
            }
            Err(e) => Err(e.to_string()),
        };
        match verdict {
            Ok(()) => {
                self.current = Some(Current {
                    stamp: (s.session, s.version),
                    model: s.model,
                })
            }
            Err(e) => self.refuse(stamp, e),
        }
    }

    fn refuse(&mut self, stamp: Option<(u64, u64)>, why: String) {
        if let Some((session, version)) = stamp {
            self.opts.say(format!(
                "refused snapshot {version} of learner session {session:016x}: {why}"
            ));
        }
        self.refused = stamp;
    }

    /// Gathers one batch and sends it; false once the run is finished.
    fn act_once(&mut self) -> Result<bool, RemoteActorError> {
        self.refresh()?;
        let current = self.current.as_ref().expect("refresh leaves a snapshot");
        let (session, version) = current.stamp;
        let (mut transitions, mut episodes, mut env_steps) = (Vec::new(), Vec::new(), 0u32);
        {
            let policy = Policy::from_bytes(&current.model).expect("checked when adopted");
            while transitions.len() < self.info.entry_transitions as usize {
                env_steps += self.actor.step(&policy, &mut transitions, &mut episodes)? as u32;
            }
        }
        let header = Header {
            run: self.opts.run.to_string(),
            actor: self.opts.id.clone(),
            incarnation: self.incarnation,
            seq: self.seq,
            snapshot_session: session,
            snapshot_version: version,
            env_steps,
        };
        let payload = to_batch(header, self.info.dims, &transitions, &episodes).encode();
        let n = transitions.len() as u64;
        if !self.send(&payload, n)? {
            return Ok(false);
        }
        self.seq += 1;
        self.totals.batches += 1;
        self.totals.transitions += n;
        self.totals.env_steps += u64::from(env_steps);
        Ok(true)
    }

    /// Sends until the batch is in (or already was); false when the run is finished.
    fn send(&mut self, payload: &[u8], n: u64) -> Result<bool, RemoteActorError> {
        let key = format!("{}/{:016x}", self.opts.id, self.incarnation);
        let started = Instant::now();
        let mut delay = Duration::from_millis(1);
        let mut said_no_run = false;
        loop {
            match self.link.send(payload, n, &key, self.seq)? {
                Send::Sent | Send::Duplicate => break,
                Send::Wait => {}
                Send::NoRun => {
                    if let Some(Ok(info)) = self.link.info()? {
                        if info.finished {
                            return Ok(false);
                        }
                    }
                    if !said_no_run {
                        self.opts.say(format!(
                            "run {} is not running on the broker; waiting for its learner",
                            self.opts.run
                        ));
                        said_no_run = true;
                    }
                    delay = Duration::from_millis(100);
                }
            }
            std::thread::sleep(delay);
            delay = (delay * 2).min(Duration::from_millis(4)).max(delay);
        }
        if said_no_run {
            self.opts.say(format!("run {} is running again", self.opts.run));
        }
        self.totals.waiting_seconds += started.elapsed().as_secs_f64();
        Ok(true)
    }
}
