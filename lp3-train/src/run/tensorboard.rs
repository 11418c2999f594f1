//! TensorBoard event files beside `metrics.csv`: every numeric column of a row as a scalar
//! under the same name (`losses/critic`, `charts/SPS`, `return/task`, …) at the row's learner
//! step, so `tensorboard --logdir runs` shows a run as CleanRL's and OmniSafe's are shown.
//!
//! The file is TFRecord-framed `Event` protocol buffers, written directly: each record is its
//! length (u64, little-endian), the masked CRC-32C of that length, the event's bytes and their
//! masked CRC-32C. The first event carries the file version `brain.Event:2`.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The prefix TensorBoard looks for in a log directory.
pub const FILE_PREFIX: &str = "events.out.tfevents.";
/// The suffix of the event files lp3 writes.
pub const FILE_SUFFIX: &str = ".lp3";

/// An open event file.
pub struct EventFile {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl EventFile {
    /// Creates `dir/events.out.tfevents.{seconds}.{host}.{pid}.lp3` after removing the event
    /// files lp3 wrote there before (a resumed run rewrites its events from its kept CSV
    /// rows); another program's event files (no `.lp3` suffix) are left alone.
    pub fn create(dir: &Path, host: &str) -> std::io::Result<Self> {
        for entry in std::fs::read_dir(dir)? {
            let path = entry?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            if name.starts_with(FILE_PREFIX) && name.ends_with(FILE_SUFFIX) {
                std::fs::remove_file(&path)?;
            }
        }
        let now = wall_time();
        let name = format!(
            "{FILE_PREFIX}{}.{host}.{}{FILE_SUFFIX}",
            now as u64,
            std::process::id()
        );
        let path = dir.join(name);
        let mut f = EventFile {
            file: std::io::BufWriter::new(std::fs::File::create(&path)?),
            path,
        };
        f.record(&event(now, 0, Body::FileVersion("brain.Event:2")))?;
        f.file.flush()?;
        Ok(f)
    }

    /// Writes one event of scalars at `step` and flushes it, so a watching TensorBoard sees
    /// it.
    pub fn scalars(&mut self, step: i64, values: &[(&str, f32)]) -> std::io::Result<()> {
        self.record(&event(wall_time(), step, Body::Scalars(values)))?;
        self.file.flush()
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.file.write_all(&len)?;
        self.file.write_all(&masked_crc(&len).to_le_bytes())?;
        self.file.write_all(data)?;
        self.file.write_all(&masked_crc(data).to_le_bytes())
    }
}

fn wall_time() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// What an event carries besides its time and step.
enum Body<'a> {
    FileVersion(&'a str),
    Scalars(&'a [(&'a str, f32)]),
}

/// `Event { wall_time = 1; step = 2; file_version = 3 | summary = 5 }`, where
/// `Summary { repeated Value value = 1 }` and `Value { tag = 1; simple_value = 2 }`.
fn event(wall_time: f64, step: i64, body: Body<'_>) -> Vec<u8> {
    let mut out = vec![0x09];
    out.extend(wall_time.to_le_bytes());
    out.push(0x10);
    varint(&mut out, step as u64);
    match body {
        Body::FileVersion(v) => bytes_field(&mut out, 3, v.as_bytes()),
        Body::Scalars(values) => {
            let mut summary = Vec::new();
            for (tag, v) in values {
                let mut value = Vec::new();
                bytes_field(&mut value, 1, tag.as_bytes());
                value.push(0x15);
                value.extend(v.to_le_bytes());
                bytes_field(&mut summary, 1, &value);
            }
            bytes_field(&mut out, 5, &summary);
        }
    }
    out
}

/// A length-delimited field (wire type 2).
fn bytes_field(out: &mut Vec<u8>, field: u8, bytes: &[u8]) {
    out.push(field << 3 | 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v as u8 | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// TFRecord's masked CRC-32C (Castagnoli).
fn masked_crc(data: &[u8]) -> u32 {
    const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);
    let c = CRC32C.checksum(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-32C of "123456789" is 0xE3069283 (its check value); the masked values are those of
    /// TensorBoard's own `masked_crc32c` (`tensorboard.compat.tensorflow_stub`).
    #[test]
    fn the_checksum_is_the_masked_castagnoli_crc() {
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
        assert_eq!(masked_crc(&300u64.to_le_bytes()), 0x9d5b_fef2);
    }

    /// A new event file replaces lp3's earlier ones in the folder and leaves another
    /// program's alone.
    #[test]
    fn a_new_file_replaces_only_lp3s_own() {
        let dir = std::env::temp_dir().join(format!("lp3-tb-files-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let foreign = format!("{FILE_PREFIX}1700000000.elsewhere");
        std::fs::write(dir.join(&foreign), b"theirs").unwrap();
        std::fs::write(dir.join(format!("{FILE_PREFIX}1.old.7{FILE_SUFFIX}")), b"ours").unwrap();
        let f = EventFile::create(&dir, "here").unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let new = f.path().file_name().unwrap().to_string_lossy().into_owned();
        assert!(new.ends_with(FILE_SUFFIX) && new.contains(".here."), "{new}");
        let mut expected = vec![foreign, new];
        expected.sort();
        assert_eq!(names, expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The bytes of a one-scalar event, field by field.
    #[test]
    fn an_event_is_encoded_field_by_field() {
        let e = event(1.5, 300, Body::Scalars(&[("a/b", 2.0)]));
        let mut expected = vec![0x09];
        expected.extend(1.5f64.to_le_bytes());
        expected.extend([0x10, 0xac, 0x02]); // 300 as a varint
        expected.extend([0x2a, 12, 0x0a, 10, 0x0a, 3, b'a', b'/', b'b', 0x15]);
        expected.extend(2.0f32.to_le_bytes());
        assert_eq!(e, expected);
    }
}
