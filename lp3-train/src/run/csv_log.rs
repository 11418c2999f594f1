//! A run's CSV files (`metrics.csv`, `preference.csv`, `eval.csv`): a fixed header, one row per
//! record, the first column the learner step. A resumed run keeps the rows up to its
//! checkpoint and appends after them.

use std::io::Write;
use std::path::{Path, PathBuf};

/// An open CSV file of a run.
pub struct CsvLog {
    path: PathBuf,
    file: std::fs::File,
    /// The header's column count: every row must have as many.
    columns: usize,
}

impl CsvLog {
    /// Opens `path` for appending. A fresh file (no `resume_at`, or no file to resume) gets
    /// `header`; a resumed one (`resume_at`: the checkpoint's learner step) keeps its rows
    /// whose first column is at most that step, and is refused if its columns are not
    /// `header`'s (in another order, they are put in `header`'s).
    pub fn open(path: &Path, header: Vec<String>, resume_at: Option<usize>) -> std::io::Result<Self> {
        CsvLog::open_upgrading(path, header, resume_at, &[])
    }

    /// [`CsvLog::open`], where a resumed file may also lack the columns `added` (columns
    /// introduced after it was written): it gets `header`, its rows an empty cell in each.
    pub fn open_upgrading(
        path: &Path,
        header: Vec<String>,
        resume_at: Option<usize>,
        added: &[&str],
    ) -> std::io::Result<Self> {
        let columns = header.len();
        let header = header.join(",");
        let fresh = resume_at.is_none() || !path.exists();
        if let (false, Some(kept)) = (fresh, resume_at) {
            let text = rows_up_to(&std::fs::read_to_string(path)?, kept);
            let text = if text.lines().next() == Some(header.as_str()) {
                text
            } else {
                with_header(&text, &header, added).ok_or_else(|| {
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        "its columns differ from this run's (its config.toml edited, or metrics.csv \
                         resumed with or without --broker unlike before?)",
                    )
                })?
            };
            std::fs::write(path, text)?;
        }
        let mut file = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
        if fresh {
            writeln!(file, "{header}")?;
        }
        Ok(CsvLog {
            path: path.to_owned(),
            file,
            columns,
        })
    }

    /// Appends one row; refused if it has not as many values as the header has columns.
    pub fn write(&mut self, values: &[String]) -> std::io::Result<()> {
        if values.len() != self.columns {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "a row of {} has {} columns, the header {}",
                    self.path.display(),
                    values.len(),
                    self.columns
                ),
            ));
        }
        writeln!(self.file, "{}", values.join(","))
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// `text`'s header and the rows whose first column is a learner step of at most `steps`.
fn rows_up_to(text: &str, steps: usize) -> String {
    let mut kept = String::new();
    for (i, line) in text.lines().enumerate() {
        let step = line.split(',').next().and_then(|f| f.parse::<usize>().ok());
        if i == 0 || step.is_some_and(|s| s <= steps) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    kept
}

/// `text`'s rows under `header`: each row's values by column name, an empty cell in a column
/// of `added` that `text` lacks; `None` if `text` lacks another of `header`'s columns or has
/// one `header` lacks.
fn with_header(text: &str, header: &str, added: &[&str]) -> Option<String> {
    let mut lines = text.lines();
    let old: Vec<&str> = lines.next()?.split(',').collect();
    let new: Vec<&str> = header.split(',').collect();
    let from: Vec<Option<usize>> = new.iter().map(|c| old.iter().position(|o| o == c)).collect();
    let lacks_other = new
        .iter()
        .zip(&from)
        .any(|(c, i)| i.is_none() && !added.contains(c));
    if lacks_other || from.iter().flatten().count() != old.len() {
        return None;
    }
    let mut out = format!("{header}\n");
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let row: Vec<&str> = from
            .iter()
            .map(|i| i.and_then(|i| cells.get(i).copied()).unwrap_or(""))
            .collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Vec<String> {
        ["steps", "a", "b"].map(str::to_owned).to_vec()
    }

    fn row(values: &[&str]) -> Vec<String> {
        values.iter().map(|v| v.to_string()).collect()
    }

    /// A fresh directory under the system's temporary one, named for `test`.
    fn dir(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("lp3-csv-log-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_fresh_log_writes_its_header_then_the_rows() {
        let dir = dir("fresh");
        let path = dir.join("log.csv");
        let mut log = CsvLog::open(&path, header(), None).unwrap();
        log.write(&row(&["1", "0.5", ""])).unwrap();
        log.write(&row(&["2", "0.25", "x"])).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "steps,a,b\n1,0.5,\n2,0.25,x\n"
        );
        let missing = dir.join("missing.csv");
        let mut log = CsvLog::open(&missing, header(), Some(10)).unwrap();
        log.write(&row(&["11", "1", "2"])).unwrap();
        assert_eq!(
            std::fs::read_to_string(&missing).unwrap(),
            "steps,a,b\n11,1,2\n",
            "nothing to resume: a fresh file"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_log_keeps_the_rows_up_to_its_checkpoint_and_appends() {
        let dir = dir("resumed");
        let path = dir.join("log.csv");
        std::fs::write(&path, "steps,a,b\n10,1,2\n20,3,4\n30,5,6\n").unwrap();
        let mut log = CsvLog::open(&path, header(), Some(20)).unwrap();
        log.write(&row(&["30", "7", "8"])).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "steps,a,b\n10,1,2\n20,3,4\n30,7,8\n"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_log_with_other_columns_is_refused_and_left_alone() {
        let dir = dir("mismatch");
        let path = dir.join("log.csv");
        let text = "steps,a,c\n10,1,2\n20,3,4\n";
        std::fs::write(&path, text).unwrap();
        let e = CsvLog::open(&path, header(), Some(10))
            .err()
            .expect("other columns");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A log written before a column was added (here `a`, between two it had) is resumed
    /// under the new header: its kept rows get an empty cell there.
    #[test]
    fn a_resumed_log_from_before_a_new_column_gets_it_empty() {
        let dir = dir("new-column");
        let path = dir.join("log.csv");
        std::fs::write(&path, "steps,b\n10,2\n20,4\n30,6\n").unwrap();
        let e = CsvLog::open(&path, header(), Some(20))
            .err()
            .expect("`a` is not a column added");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        let mut log = CsvLog::open_upgrading(&path, header(), Some(20), &["a"]).unwrap();
        log.write(&row(&["30", "7", "8"])).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "steps,a,b\n10,,2\n20,,4\n30,7,8\n"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_row_of_another_length_is_refused_and_not_written() {
        let dir = dir("length");
        let path = dir.join("log.csv");
        let mut log = CsvLog::open(&path, header(), None).unwrap();
        for bad in [row(&["1", "2"]), row(&["1", "2", "3", "4"])] {
            let e = log.write(&bad).expect_err("wrong length");
            assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        }
        log.write(&row(&["1", "2", "3"])).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "steps,a,b\n1,2,3\n");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
