//! A stream entry: one batch of n-step transitions from one actor, postcard-encoded between a
//! magic/format prefix and a CRC-32, and validated against the run before any of it is used.

use serde::{Deserialize, Serialize};

/// First bytes of every entry.
pub const MAGIC: [u8; 4] = *b"LP3T";
/// Version of the entry layout.
pub const FORMAT: u16 = 1;
const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Who sent a batch, and with which policy.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// The run the batch belongs to.
    pub run: String,
    /// The actor's name (`lp3 actor --id`).
    pub actor: String,
    /// Random per actor process: a restarted actor is a new incarnation, its sequence starts
    /// again at 0.
    pub incarnation: u64,
    /// Position of the batch in this incarnation's sequence (0, 1, 2, …).
    pub seq: u64,
    /// Learner session of the policy snapshot that acted.
    pub snapshot_session: u64,
    /// Version of the policy snapshot that acted.
    pub snapshot_version: u64,
    /// Environment steps taken to produce the batch.
    pub env_steps: u32,
}

/// Sizes every batch of a run must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    /// Observation length.
    pub obs: u32,
    /// Action length.
    pub action: u32,
    /// Number of objectives (reward and return lengths).
    pub objectives: u32,
}

/// A batch: `transitions` n-step transitions stored field by field (row-major), and the
/// undiscounted returns of the episodes that ended while it was collected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Batch {
    /// Sender and policy.
    pub header: Header,
    /// Sizes of each row.
    pub dims: Dims,
    /// Number of transitions.
    pub transitions: u32,
    /// `transitions × obs`.
    pub obs: Vec<f32>,
    /// `transitions × action`.
    pub action: Vec<f32>,
    /// `transitions × objectives`: n-step discounted rewards.
    pub rewards: Vec<f32>,
    /// `transitions`: γ^m, or 0 at termination.
    pub discount: Vec<f32>,
    /// `transitions × obs`: bootstrap observations.
    pub next_obs: Vec<f32>,
    /// `episodes × objectives`: returns of finished episodes.
    pub episodes: Vec<f32>,
}

/// Why an entry was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// Shorter than prefix and CRC.
    #[error("entry of {0} bytes is too short to be a transition batch")]
    TooShort(usize),
    /// Not an lp3 transition batch.
    #[error("entry does not start with the lp3 batch magic")]
    Magic,
    /// Written by an incompatible version.
    #[error("entry format {found}, this build reads format {FORMAT}")]
    Format {
        /// The format the entry has.
        found: u16,
    },
    /// Bytes damaged.
    #[error("entry CRC-32 {found:#010x} does not match its contents ({computed:#010x})")]
    Crc {
        /// Stored.
        found: u32,
        /// Computed over the entry.
        computed: u32,
    },
    /// The body does not decode.
    #[error("entry body does not decode: {0}")]
    Encoding(String),
    /// Sent for another run.
    #[error("entry belongs to run {found:?}, not {expected:?}")]
    ForeignRun {
        /// The batch's run.
        found: String,
        /// This run.
        expected: String,
    },
    /// Sizes differ from the run's.
    #[error("entry dimensions {found:?} differ from the run's {expected:?}")]
    Dims {
        /// The batch's.
        found: Dims,
        /// The run's.
        expected: Dims,
    },
    /// A field's length does not match the transition count.
    #[error("entry field {field} has {found} values, {expected} expected")]
    Length {
        /// The field.
        field: &'static str,
        /// Values present.
        found: usize,
        /// Values expected.
        expected: usize,
    },
    /// NaN or infinity.
    #[error("entry field {field} holds a value that is not finite")]
    NotFinite {
        /// The field.
        field: &'static str,
    },
}

impl Batch {
    /// The entry's bytes: magic, format, postcard body, CRC-32 of all before it.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&FORMAT.to_le_bytes());
        let body = postcard::to_stdvec(self).expect("batches serialize");
        out.extend_from_slice(&body);
        let crc = CRC.checksum(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Decodes an entry and checks it belongs to `run` with `dims`, every field the length
    /// its counts say, every value finite.
    pub fn decode(bytes: &[u8], run: &str, dims: Dims) -> Result<Batch, WireError> {
        if bytes.len() < MAGIC.len() + 2 + 4 {
            return Err(WireError::TooShort(bytes.len()));
        }
        if bytes[..4] != MAGIC {
            return Err(WireError::Magic);
        }
        let found = u16::from_le_bytes([bytes[4], bytes[5]]);
        if found != FORMAT {
            return Err(WireError::Format { found });
        }
        let (content, tail) = bytes.split_at(bytes.len() - 4);
        let stored = u32::from_le_bytes(tail.try_into().expect("4 bytes"));
        let computed = CRC.checksum(content);
        if stored != computed {
            return Err(WireError::Crc {
                found: stored,
                computed,
            });
        }
        let batch: Batch =
            postcard::from_bytes(&content[6..]).map_err(|e| WireError::Encoding(e.to_string()))?;
        batch.check(run, dims)?;
        Ok(batch)
    }

    fn check(&self, run: &str, dims: Dims) -> Result<(), WireError> {
        if self.header.run != run {
            return Err(WireError::ForeignRun {
                found: self.header.run.clone(),
                expected: run.to_owned(),
            });
        }
        if self.dims != dims {
            return Err(WireError::Dims {
                found: self.dims,
                expected: dims,
            });
        }
        let n = self.transitions as usize;
        let (o, a, k) = (dims.obs as usize, dims.action as usize, dims.objectives as usize);
        let fields: [(&'static str, &[f32], usize); 5] = [
            ("obs", &self.obs, n * o),
            ("action", &self.action, n * a),
            ("rewards", &self.rewards, n * k),
            ("discount", &self.discount, n),
            ("next_obs", &self.next_obs, n * o),
        ];
        for (field, values, expected) in fields {
            if values.len() != expected {
                return Err(WireError::Length {
                    field,
                    found: values.len(),
                    expected,
                });
            }
        }
        if k == 0 || !self.episodes.len().is_multiple_of(k) {
            return Err(WireError::Length {
                field: "episodes",
                found: self.episodes.len(),
                expected: self.episodes.len().div_ceil(k.max(1)) * k,
            });
        }
        let all = fields.iter().map(|(f, v, _)| (*f, *v));
        for (field, values) in all.chain([("episodes", self.episodes.as_slice())]) {
            if values.iter().any(|v| !v.is_finite()) {
                return Err(WireError::NotFinite { field });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DIMS: Dims = Dims {
        obs: 2,
        action: 1,
        objectives: 2,
    };

    fn batch() -> Batch {
        Batch {
            header: Header {
                run: "r".into(),
                actor: "a".into(),
                incarnation: 7,
                seq: 3,
                snapshot_session: 1,
                snapshot_version: 100,
                env_steps: 2,
            },
            dims: DIMS,
            transitions: 2,
            obs: vec![0.0, 1.0, 2.0, 3.0],
            action: vec![0.5, -0.5],
            rewards: vec![1.0, 0.0, 1.0, -1.0],
            discount: vec![0.99, 0.0],
            next_obs: vec![2.0, 3.0, 4.0, 5.0],
            episodes: vec![10.0, -3.0],
        }
    }

    #[test]
    fn a_batch_round_trips() {
        let b = batch();
        assert_eq!(Batch::decode(&b.encode(), "r", DIMS), Ok(b));
    }

    #[test]
    fn every_damage_is_named() {
        let good = batch().encode();
        let mut flipped = good.clone();
        flipped[10] ^= 1;
        assert!(matches!(
            Batch::decode(&flipped, "r", DIMS),
            Err(WireError::Crc { .. })
        ));
        assert_eq!(Batch::decode(&good[..5], "r", DIMS), Err(WireError::TooShort(5)));
        assert_eq!(Batch::decode(b"JUNKJUNKJUNK", "r", DIMS), Err(WireError::Magic));
        assert!(matches!(
            Batch::decode(&good, "other", DIMS),
            Err(WireError::ForeignRun { .. })
        ));
        let wide = Dims { obs: 3, ..DIMS };
        assert!(matches!(
            Batch::decode(&good, "r", wide),
            Err(WireError::Dims { .. })
        ));
        let mut short = batch();
        short.discount.pop();
        assert!(matches!(
            Batch::decode(&short.encode(), "r", DIMS),
            Err(WireError::Length {
                field: "discount",
                ..
            })
        ));
        let mut nan = batch();
        nan.next_obs[1] = f32::NAN;
        assert_eq!(
            Batch::decode(&nan.encode(), "r", DIMS),
            Err(WireError::NotFinite { field: "next_obs" })
        );
        let mut odd = batch();
        odd.episodes.push(1.0);
        assert!(matches!(
            Batch::decode(&odd.encode(), "r", DIMS),
            Err(WireError::Length {
                field: "episodes",
                ..
            })
        ));
        // A CRC-valid entry whose body is not a batch.
        let mut garbage = MAGIC.to_vec();
        garbage.extend_from_slice(&FORMAT.to_le_bytes());
        garbage.extend_from_slice(&[0xff; 8]);
        let crc = CRC.checksum(&garbage);
        garbage.extend_from_slice(&crc.to_le_bytes());
        assert!(matches!(
            Batch::decode(&garbage, "r", DIMS),
            Err(WireError::Encoding(_))
        ));
    }
}
