//! Run ids and the key names a run uses on the broker.

use crate::link::BrokerError;

/// A run's id on the broker: 1 to 64 ASCII letters, digits, `.`, `_` or `-` (so that key
/// names stay scoped and printable).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunId(String);

impl RunId {
    /// Checks `id`.
    pub fn new(id: &str) -> Result<Self, BrokerError> {
        let ok = !id.is_empty()
            && id.len() <= 64
            && id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
        if ok {
            Ok(RunId(id.to_owned()))
        } else {
            Err(BrokerError::RunId(id.to_owned()))
        }
    }

    /// The id as written.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The keys of one run, all under `lp3:{run}:`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    /// Hash: config, session, entry size, state.
    pub info: String,
    /// Hash: the newest policy snapshot.
    pub snapshot: String,
    /// Stream of transition batches.
    pub transitions: String,
    /// Transitions appended by actors.
    pub produced: String,
    /// Transitions the learner has taken from the stream.
    pub consumed: String,
    /// Actors append while `produced < limit`.
    pub limit: String,
    /// Hash: last accepted sequence number per actor incarnation.
    pub seqs: String,
}

/// The consumer group (and its one consumer) the learner reads the stream with.
pub const GROUP: &str = "learner";

impl RunKeys {
    /// The keys of `run`.
    pub fn new(run: &RunId) -> Self {
        let key = |name: &str| format!("lp3:{run}:{name}");
        RunKeys {
            info: key("info"),
            snapshot: key("snapshot"),
            transitions: key("transitions"),
            produced: key("produced"),
            consumed: key("consumed"),
            limit: key("limit"),
            seqs: key("seqs"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_refused_unless_plain() {
        for bad in ["", "a b", "x:y", "ü", "a*", &"x".repeat(65)] {
            assert!(RunId::new(bad).is_err(), "{bad:?} accepted");
        }
        let id = RunId::new("cartpole-seed0_v1.2").unwrap();
        assert_eq!(RunKeys::new(&id).limit, "lp3:cartpole-seed0_v1.2:limit");
    }
}
