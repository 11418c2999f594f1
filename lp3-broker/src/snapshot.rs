//! The policy snapshot the learner publishes: an exported `.lp3` model, its version and a
//! CRC-32 over version and bytes, checked by the actor before it acts with it.

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// A versioned policy snapshot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Snapshot {
    /// The learner process that published it (random per process).
    pub session: u64,
    /// The learner step it was exported at.
    pub version: u64,
    /// The `.lp3` model file's bytes.
    pub model: Vec<u8>,
}

/// Why a snapshot read from the broker was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// A field is absent or not a number.
    #[error("snapshot field {0:?} is missing or malformed")]
    Field(&'static str),
    /// The bytes do not match their CRC.
    #[error("snapshot CRC-32 {found:#010x} does not match its contents ({computed:#010x}): refused")]
    Crc {
        /// Stored.
        found: u32,
        /// Computed.
        computed: u32,
    },
}

impl Snapshot {
    /// CRC-32 over session, version (little endian) and model.
    pub fn crc(&self) -> u32 {
        let mut d = CRC.digest();
        d.update(&self.session.to_le_bytes());
        d.update(&self.version.to_le_bytes());
        d.update(&self.model);
        d.finalize()
    }

    /// The hash fields the snapshot is stored as.
    pub fn fields(&self) -> [(&'static str, Vec<u8>); 4] {
        [
            ("session", self.session.to_string().into_bytes()),
            ("version", self.version.to_string().into_bytes()),
            ("crc", self.crc().to_string().into_bytes()),
            ("model", self.model.clone()),
        ]
    }

    /// A snapshot from its hash fields, refused unless every field is there and the CRC holds.
    pub fn from_fields(mut get: impl FnMut(&str) -> Option<Vec<u8>>) -> Result<Snapshot, SnapshotError> {
        let mut number = |name: &'static str| {
            get(name)
                .and_then(|b| String::from_utf8(b).ok())
                .and_then(|s| s.parse::<u64>().ok())
                .ok_or(SnapshotError::Field(name))
        };
        let session = number("session")?;
        let version = number("version")?;
        let found = u32::try_from(number("crc")?).map_err(|_| SnapshotError::Field("crc"))?;
        let model = get("model").ok_or(SnapshotError::Field("model"))?;
        let snapshot = Snapshot {
            session,
            version,
            model,
        };
        let computed = snapshot.crc();
        if found != computed {
            return Err(SnapshotError::Crc { found, computed });
        }
        Ok(snapshot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn a_damaged_snapshot_is_refused() {
        let s = Snapshot {
            session: 9,
            version: 1200,
            model: b"model bytes".to_vec(),
        };
        let mut fields: HashMap<&str, Vec<u8>> = s.fields().into_iter().collect();
        assert_eq!(Snapshot::from_fields(|k| fields.get(k).cloned()), Ok(s.clone()));
        fields.get_mut("model").unwrap()[0] ^= 1;
        assert!(matches!(
            Snapshot::from_fields(|k| fields.get(k).cloned()),
            Err(SnapshotError::Crc { .. })
        ));
        fields.insert("version", b"x".to_vec());
        assert_eq!(
            Snapshot::from_fields(|k| fields.get(k).cloned()),
            Err(SnapshotError::Field("version"))
        );
    }
}
