//! What the learner tells every actor about its run: the config to build environments from,
//! the sizes batches must have, how many transitions an entry holds, and whether it is over.

use crate::wire::Dims;

/// The run's description, stored as the fields of the `info` hash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunInfo {
    /// The training config, as `config.toml` holds it.
    pub config: String,
    /// The learner process (random per process).
    pub session: u64,
    /// Transitions an actor gathers before it sends an entry.
    pub entry_transitions: u32,
    /// Sizes every batch must have.
    pub dims: Dims,
    /// False while the learner runs (or is being resumed), true once it finished.
    pub finished: bool,
}

/// Why an `info` hash could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run info field {0:?} is missing or malformed")]
pub struct InfoError(pub &'static str);

impl RunInfo {
    /// The hash fields.
    pub fn fields(&self) -> Vec<(&'static str, String)> {
        vec![
            ("format", crate::wire::FORMAT.to_string()),
            ("config", self.config.clone()),
            ("session", self.session.to_string()),
            ("entry_transitions", self.entry_transitions.to_string()),
            ("obs", self.dims.obs.to_string()),
            ("action", self.dims.action.to_string()),
            ("objectives", self.dims.objectives.to_string()),
            (
                "state",
                if self.finished { "finished" } else { "running" }.to_owned(),
            ),
        ]
    }

    /// Reads the fields back, refusing a hash written by another format.
    pub fn from_fields(get: impl Fn(&str) -> Option<String>) -> Result<RunInfo, InfoError> {
        let number = |name: &'static str| -> Result<u64, InfoError> {
            get(name).and_then(|s| s.parse().ok()).ok_or(InfoError(name))
        };
        let small = |name: &'static str| -> Result<u32, InfoError> {
            u32::try_from(number(name)?).map_err(|_| InfoError(name))
        };
        if number("format")? != u64::from(crate::wire::FORMAT) {
            return Err(InfoError("format"));
        }
        let finished = match get("state").as_deref() {
            Some("running") => false,
            Some("finished") => true,
            _ => return Err(InfoError("state")),
        };
        Ok(RunInfo {
            config: get("config").ok_or(InfoError("config"))?,
            session: number("session")?,
            entry_transitions: small("entry_transitions")?.max(1),
            dims: Dims {
                obs: small("obs")?,
                action: small("action")?,
                objectives: small("objectives")?,
            },
            finished,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn run_info_round_trips_and_refuses_gaps() {
        let info = RunInfo {
            config: "task = \"toy-schaffer\"\n".into(),
            session: 42,
            entry_transitions: 32,
            dims: Dims {
                obs: 5,
                action: 1,
                objectives: 2,
            },
            finished: false,
        };
        let mut f: HashMap<&str, String> = info.fields().into_iter().collect();
        assert_eq!(RunInfo::from_fields(|k| f.get(k).cloned()), Ok(info));
        f.insert("state", "paused".into());
        assert_eq!(
            RunInfo::from_fields(|k| f.get(k).cloned()),
            Err(InfoError("state"))
        );
        f.remove("obs");
        assert!(RunInfo::from_fields(|k| f.get(k).cloned()).is_err());
    }
}
