//! Checkpoints: the whole learner (networks, target networks, duals, Adam states, Module 2,
//! RNG, step count) and the run's counters, in one file, `checkpoint.bin` in the run directory.
//!
//! A checkpoint is written to `checkpoint.bin.tmp`, fsynced, renamed over `checkpoint.bin`, and
//! the directory is fsynced: a crash at any moment leaves either the previous checkpoint or the
//! new one, never a half-written file. The file ends with a CRC-32 of everything before it, so a
//! damaged file is refused by name rather than loaded.
//!
//! Layout: `LP3CKPT1`, part count (u32 LE), then per part: name length (u16 LE), name, data
//! length (u64 LE), data; then the CRC-32/ISO-HDLC (u32 LE).
//!
//! The replay buffer is a part of its own (`replay`, [`crate::replay::Replay::encode`]) when the
//! run sets `checkpoint_replay`; without it a resumed run refills the buffer to `replay_min` with
//! the restored policy before learning again. Episodes in progress are never saved: the actors
//! start fresh episodes from the saved seed counter.

use crate::learner::{Learner, ModuleState, NetworkState, RestoreError};
use rand_chacha::ChaCha12Rng;
use std::io::Write;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"LP3CKPT1";
/// The model format's CRC-32/ISO-HDLC, reused for checkpoints.
use lp3_model_format::CRC;

/// The file name inside a run directory.
pub const FILE: &str = "checkpoint.bin";

/// The run loop's own state.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunState {
    /// Learner steps done.
    pub learner_steps: usize,
    /// Environment steps done.
    pub env_steps: u64,
    /// The actors' next episode seed.
    pub actor_seed: u64,
    /// The replay sampler's generator.
    pub sample_rng: ChaCha12Rng,
    /// Seconds trained before this checkpoint (wall time adds up across resumes).
    pub wall_seconds: f64,
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The file is not a checkpoint or is damaged.
    #[error("{path}: not a valid checkpoint ({reason})")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: &'static str,
    },
    /// The learner refused its state.
    #[error("checkpoint state: {0}")]
    State(#[from] StateError),
    /// The run state does not parse.
    #[error("checkpoint run state: {0}")]
    Json(#[from] serde_json::Error),
}

/// Why the learner's state could not be turned into checkpoint parts or read back from them.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// A part is missing from the checkpoint.
    #[error("checkpoint has no part {0:?}")]
    Missing(&'static str),
    /// A part of a learner or an option that lp3 no longer has.
    #[error("checkpoint has a part {part:?}: {why}; it cannot be resumed by this version")]
    Removed {
        /// The part.
        part: &'static str,
        /// What wrote it.
        why: &'static str,
    },
    /// The module state does not parse.
    #[error("learner state: {0}")]
    Json(#[from] serde_json::Error),
    /// The networks do not decode.
    #[error("learner networks: {0}")]
    Networks(#[from] postcard::Error),
    /// The learner refused the state.
    #[error("learner networks: {0}")]
    Restore(#[from] RestoreError),
}

/// Parts that earlier versions wrote and this one cannot continue from.
const REMOVED_PARTS: [(&str, &str); 2] = [
    (
        "opt_policy",
        "written by the burn learner (host_learner = false), removed with burn",
    ),
    (
        "action_penalty",
        "written with action_penalty = true, an option removed as measured worse",
    ),
];

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What a checkpoint gives back besides the learner.
#[derive(Debug)]
pub struct Restored {
    /// The run loop's state.
    pub run: RunState,
    /// The encoded replay buffer, when the run saved it.
    pub replay: Option<Vec<u8>>,
}

/// Writes the checkpoint of `learner`, `run` and, when given, the encoded replay buffer into
/// `dir`, atomically.
pub fn write(
    dir: &Path,
    learner: &Learner,
    run: &RunState,
    replay: Option<Vec<u8>>,
) -> Result<PathBuf, CheckpointError> {
    let mut parts = learner_parts(learner)?;
    parts.push(("run", serde_json::to_vec(run)?));
    if let Some(replay) = replay {
        parts.push(("replay", replay));
    }
    let mut bytes = Vec::with_capacity(parts.iter().map(|(_, b)| b.len() + 32).sum::<usize>() + 16);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(parts.len() as u32).to_le_bytes());
    for (name, data) in &parts {
        bytes.extend_from_slice(&(name.len() as u16).to_le_bytes());
        bytes.extend_from_slice(name.as_bytes());
        bytes.extend_from_slice(&(data.len() as u64).to_le_bytes());
        bytes.extend_from_slice(data);
    }
    let crc = CRC.checksum(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    let path = dir.join(FILE);
    let tmp = dir.join(format!("{FILE}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(&bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io(dir))?;
    Ok(path)
}

/// Reads `dir`'s checkpoint into `learner` (built with the run's config); returns the run
/// state and the replay part, or `None` when the directory has no checkpoint.
pub fn read(dir: &Path, learner: &mut Learner) -> Result<Option<Restored>, CheckpointError> {
    let path = dir.join(FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io(&path)(e)),
    };
    let corrupt = |reason| CheckpointError::Corrupt {
        path: path.clone(),
        reason,
    };
    if bytes.len() < MAGIC.len() + 8 || &bytes[..8] != MAGIC {
        return Err(corrupt("bad magic"));
    }
    let (body, trailer) = bytes.split_at(bytes.len() - 4);
    if CRC.checksum(body) != u32::from_le_bytes(trailer.try_into().expect("4 bytes")) {
        return Err(corrupt("CRC mismatch"));
    }
    let mut at = 8;
    let mut take = |n: usize| -> Result<&[u8], CheckpointError> {
        let s = body.get(at..at + n).ok_or_else(|| corrupt("truncated part"))?;
        at += n;
        Ok(s)
    };
    let count = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes"));
    let mut parts = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let n = u16::from_le_bytes(take(2)?.try_into().expect("2 bytes")) as usize;
        let name = String::from_utf8(take(n)?.to_vec()).map_err(|_| corrupt("part name is not UTF-8"))?;
        let len = u64::from_le_bytes(take(8)?.try_into().expect("8 bytes")) as usize;
        parts.push((name, take(len)?.to_vec()));
    }
    let run = parts
        .iter()
        .find(|(n, _)| n == "run")
        .ok_or_else(|| corrupt("no run state"))?;
    let run: RunState = serde_json::from_slice(&run.1)?;
    restore_learner(learner, &parts)?;
    let replay = parts.into_iter().find(|(n, _)| n == "replay").map(|(_, b)| b);
    Ok(Some(Restored { run, replay }))
}

/// Everything the learner needs to continue exactly where it is, as named byte parts: the
/// networks (online and target networks, duals, the three Adam states) and Module 2 with the
/// generator and the step.
fn learner_parts(learner: &Learner) -> Result<Vec<(&'static str, Vec<u8>)>, StateError> {
    Ok(vec![
        ("host_networks", postcard::to_allocvec(&learner.network_state())?),
        ("host", serde_json::to_vec(&learner.module_state())?),
    ])
}

/// Restores what [`learner_parts`] wrote into a learner built with the same config.
fn restore_learner(learner: &mut Learner, parts: &[(String, Vec<u8>)]) -> Result<(), StateError> {
    for (part, why) in REMOVED_PARTS {
        if parts.iter().any(|(n, _)| n == part) {
            return Err(StateError::Removed { part, why });
        }
    }
    let get = |part: &'static str| {
        parts
            .iter()
            .find(|(n, _)| n == part)
            .map(|(_, b)| b.as_slice())
            .ok_or(StateError::Missing(part))
    };
    let networks: NetworkState = postcard::from_bytes(get("host_networks")?)?;
    let modules: ModuleState = serde_json::from_slice(get("host")?)?;
    learner.restore(networks, modules)?;
    Ok(())
}
