//! `metrics.csv`: one row every `log_every` learner steps. [`MetricsRow::cells`] defines the
//! columns, names and values together, so the header cannot drift from the rows. The same rows
//! go to a TensorBoard event file beside it ([`crate::run::tensorboard`]).

use crate::learner::{StepStats, UpdateTimes};
use crate::run::csv_log::CsvLog;
use crate::run::tensorboard::EventFile;
use std::path::Path;

/// Columns added after runs were written: a resumed run's older `metrics.csv` gets them, empty
/// in its rows so far.
const ADDED_COLUMNS: [&str; 1] = ["time/episodes_ms"];

/// Seconds spent in each part of the training loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// Acting: environment steps and policy inference (inline actor only).
    pub actor: f64,
    /// Sampling the replay (with threads, waiting for the rate limiter too).
    pub replay: f64,
    /// The learner update, and publishing policy snapshots to the actor threads.
    pub learner: f64,
    /// Inside the update: what [`UpdateTimes`] records.
    pub update: UpdateTimes,
    /// Episodes of the deterministic policy: Module 2's measured fitness and `eval.csv`'s.
    pub episodes: f64,
}

impl PhaseTimes {
    /// Adds one loop iteration's times.
    pub fn add(&mut self, actor: f64, replay: f64, learner: f64, update: &UpdateTimes, episodes: f64) {
        self.actor += actor;
        self.replay += replay;
        self.learner += learner;
        self.update += *update;
        self.episodes += episodes;
    }

    /// Every phase in `metrics.csv`'s column order: actor, replay, learner, critic, E-step,
    /// M-step, preference, episodes.
    fn all(&self) -> [f64; 8] {
        let u = &self.update;
        [
            self.actor,
            self.replay,
            self.learner,
            u.critic,
            u.e_step,
            u.m_step,
            u.preference,
            self.episodes,
        ]
    }
}

/// A constrained objective's part of a row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConstraintMetrics {
    /// The objective's name.
    pub name: String,
    /// Q̄ at the preference in force (Q units).
    pub q_bar: f32,
    /// The fitness of that Q̄.
    pub fitness: f32,
    /// ε in force.
    pub preference: f32,
}

/// What one row of `metrics.csv` records.
#[derive(Debug, Clone, Default)]
pub struct MetricsRow {
    /// Learner steps done.
    pub step: usize,
    /// Environment steps done.
    pub env_steps: u64,
    /// Mean undiscounted return per objective of the episodes finished since the last row;
    /// `None` (empty cells) when none finished.
    pub returns: Option<Vec<f32>>,
    /// One entry per constrained objective.
    pub constraints: Vec<ConstraintMetrics>,
    /// The latest learner step's statistics.
    pub stats: StepStats,
    /// Learner steps per second since the last row.
    pub steps_per_second: f64,
    /// Time per phase since the last row, summed.
    pub times: PhaseTimes,
    /// Learner steps since the last row (to turn `times` into per-step milliseconds).
    pub steps_in_row: usize,
    /// A distributed run's broker counts so far (columns `broker/…`, only in such runs).
    pub broker: Option<crate::distributed::remote_feed::FeedReport>,
}

impl MetricsRow {
    /// The row's cells as (column, value), for objectives named `objectives`.
    pub fn cells(&self, objectives: &[String]) -> Vec<(String, String)> {
        let mut cells = vec![
            ("steps".to_owned(), self.step.to_string()),
            ("env_steps".to_owned(), self.env_steps.to_string()),
        ];
        for (k, name) in objectives.iter().enumerate() {
            let value = self.returns.as_ref().and_then(|r| r.get(k));
            cells.push((
                format!("return/{name}"),
                value.map_or(String::new(), |v| format!("{v:.5}")),
            ));
        }
        for c in &self.constraints {
            cells.push((format!("q_bar/{}", c.name), format!("{:.5}", c.q_bar)));
        }
        for c in &self.constraints {
            cells.push((format!("fitness/{}", c.name), format!("{:.5}", c.fitness)));
        }
        for c in &self.constraints {
            cells.push((format!("preference/{}", c.name), format!("{:.5}", c.preference)));
        }
        let s = &self.stats;
        let temperature =
            s.improvement.temperatures.iter().sum::<f32>() / s.improvement.temperatures.len() as f32;
        cells.extend([
            ("losses/critic".to_owned(), format!("{:.5}", s.critic_loss)),
            (
                "losses/policy".to_owned(),
                format!("{:.5}", s.improvement.policy_loss),
            ),
            (
                "losses/temperature".to_owned(),
                format!("{:.5}", s.improvement.temperature_loss),
            ),
            ("kl_mean".to_owned(), format!("{:.6}", s.improvement.kl_mean)),
            ("temperature".to_owned(), format!("{temperature:.5}")),
        ]);
        cells.push(("charts/SPS".to_owned(), format!("{:.1}", self.steps_per_second)));
        let per_step = (self.steps_in_row as f64).max(1.0);
        let phases = [
            "actor",
            "replay",
            "learner",
            "critic",
            "e_step",
            "m_step",
            "preference",
            "episodes",
        ];
        for (name, t) in phases.iter().zip(self.times.all()) {
            cells.push((format!("time/{name}_ms"), format!("{:.3}", 1e3 * t / per_step)));
        }
        if let Some(b) = &self.broker {
            cells.extend(broker_cells(b));
        }
        cells
    }
}

/// A distributed run's columns: counts and transport seconds since the learner started.
fn broker_cells(b: &crate::distributed::remote_feed::FeedReport) -> Vec<(String, String)> {
    let lost: u64 = b.actors.values().map(|a| a.lost).sum();
    let incarnations: usize = b.actors.values().map(|a| a.incarnations).sum();
    let counts = [
        ("actors", b.actors.len() as u64),
        ("incarnations", incarnations as u64),
        ("entries", b.entries),
        ("transitions", b.transitions),
        ("duplicates", b.duplicates),
        ("dropped", b.malformed + b.foreign),
        ("lost", lost),
        ("reconnects", b.reconnects),
    ];
    let t = &b.seconds;
    let seconds = [
        ("read", t.read),
        ("decode", t.decode),
        ("insert", t.insert),
        ("ack", t.ack),
        ("publish", t.publish),
    ];
    counts
        .iter()
        .map(|(name, v)| (format!("broker/{name}"), v.to_string()))
        .chain(
            seconds
                .iter()
                .map(|(name, v)| (format!("broker/{name}_s"), format!("{v:.3}"))),
        )
        .collect()
}

/// The open `metrics.csv` of a run, and its TensorBoard event file.
pub struct MetricsLog {
    log: CsvLog,
    events: EventFile,
    objectives: Vec<String>,
}

/// The optional columns of a run's `metrics.csv`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Extras {
    /// A distributed run's broker columns.
    pub broker: bool,
}

impl MetricsLog {
    /// Opens `path` for appending. A fresh file gets the header for `objectives`, the
    /// constrained objectives `constrained` and the `extras`; a resumed one (`resume_at`: the
    /// checkpoint's learner step) keeps its rows up to that step, and is refused if its header
    /// is not that one. The event file beside it is written anew from the rows kept.
    pub fn open(
        path: &Path,
        objectives: Vec<String>,
        constrained: &[usize],
        extras: Extras,
        resume_at: Option<usize>,
    ) -> std::io::Result<Self> {
        let blank = MetricsRow {
            constraints: constrained
                .iter()
                .map(|k| ConstraintMetrics {
                    name: objectives[*k].clone(),
                    ..ConstraintMetrics::default()
                })
                .collect(),
            broker: extras.broker.then(Default::default),
            ..MetricsRow::default()
        };
        let header: Vec<String> = blank.cells(&objectives).into_iter().map(|c| c.0).collect();
        let log = CsvLog::open_upgrading(path, header.clone(), resume_at, &ADDED_COLUMNS)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut events = EventFile::create(dir, &crate::run::hostname())?;
        for line in std::fs::read_to_string(path)?.lines().skip(1) {
            let values: Vec<&str> = line.split(',').collect();
            write_scalars(&mut events, &header, &values)?;
        }
        Ok(MetricsLog {
            log,
            events,
            objectives,
        })
    }

    /// Appends one row, to the CSV file and the event file; refused if its columns are not the
    /// header's.
    pub fn write(&mut self, row: &MetricsRow) -> std::io::Result<()> {
        let cells = row.cells(&self.objectives);
        let values: Vec<String> = cells.iter().map(|c| c.1.clone()).collect();
        self.log.write(&values)?;
        let names: Vec<String> = cells.into_iter().map(|c| c.0).collect();
        let values: Vec<&str> = values.iter().map(String::as_str).collect();
        write_scalars(&mut self.events, &names, &values)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        self.log.path()
    }
}

/// One CSV row as one event: its first column (`steps`) the step, every other numeric cell a
/// scalar under its column's name; empty cells (no episode finished) are left out.
fn write_scalars(events: &mut EventFile, names: &[String], values: &[&str]) -> std::io::Result<()> {
    let Some(step) = values.first().and_then(|v| v.parse::<i64>().ok()) else {
        return Ok(());
    };
    let scalars: Vec<(&str, f32)> = names
        .iter()
        .zip(values)
        .skip(1)
        .filter_map(|(name, v)| Some((name.as_str(), v.parse::<f32>().ok()?)))
        .collect();
    events.scalars(step, &scalars)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn the_header_and_a_row_have_the_same_columns() {
        let objectives = vec!["task".to_owned(), "cost".to_owned()];
        let row = MetricsRow {
            step: 20,
            env_steps: 320,
            returns: Some(vec![1.5, -2.0]),
            constraints: vec![ConstraintMetrics {
                name: "cost".to_owned(),
                q_bar: -1.0,
                fitness: -0.25,
                preference: 0.1,
            }],
            steps_in_row: 20,
            ..MetricsRow::default()
        };
        let cells = row.cells(&objectives);
        let names: Vec<&str> = cells.iter().map(|c| c.0.as_str()).collect();
        assert_eq!(
            names[..8],
            [
                "steps",
                "env_steps",
                "return/task",
                "return/cost",
                "q_bar/cost",
                "fitness/cost",
                "preference/cost",
                "losses/critic"
            ]
        );
        assert_eq!(cells[4].1, "-1.00000");
        assert_eq!(cells[5].1, "-0.25000");
        assert_eq!(cells[6].1, "0.10000");
        assert_eq!(names.last(), Some(&"time/episodes_ms"));
        let blank = MetricsRow { returns: None, ..row };
        assert_eq!(
            blank.cells(&objectives)[2].1,
            "",
            "no episode ended: an empty cell"
        );
    }

    /// The broker's columns are in the header when the run has them, and a row whose columns
    /// are not the header's is refused rather than written shifted.
    #[test]
    fn the_broker_columns_are_in_the_header_and_a_mismatched_row_is_refused() {
        let dir = std::env::temp_dir().join(format!("lp3-metrics-extras-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let objectives = vec!["task".to_owned()];
        let mut row = MetricsRow::default();
        row.stats.improvement.temperatures = vec![1.0];
        row.broker = Some(Default::default());
        let with = Extras { broker: true };
        let mut widths = Vec::new();
        for (name, extras, accepted) in [("with", with, true), ("without", Extras::default(), false)] {
            let path = dir.join(format!("{name}.csv"));
            let _ = std::fs::remove_file(&path);
            let mut log = MetricsLog::open(&path, objectives.clone(), &[], extras, None).unwrap();
            assert_eq!(log.write(&row).is_ok(), accepted, "{name}");
            let text = std::fs::read_to_string(&path).unwrap();
            let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
            widths.push(header.len());
            if accepted {
                let cells: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
                assert_eq!(cells.len(), header.len());
            }
        }
        assert!(widths[0] > widths[1], "the broker adds columns: {widths:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A fresh directory named for `test`, its `metrics.csv` path, objectives `[task]` and
    /// the header a run with them writes.
    fn resume_fixture(test: &str) -> (PathBuf, PathBuf, Vec<String>, Vec<String>) {
        let dir = std::env::temp_dir().join(format!("lp3-metrics-{test}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let objectives = vec!["task".to_owned()];
        let header = MetricsRow::default()
            .cells(&objectives)
            .into_iter()
            .map(|c| c.0)
            .collect();
        (dir.clone(), dir.join("metrics.csv"), objectives, header)
    }

    /// A run written before `time/episodes_ms` existed resumes: its rows get an empty cell.
    #[test]
    fn a_resumed_log_from_before_the_episodes_column_gets_it() {
        let (dir, path, objectives, header) = resume_fixture("old");
        assert_eq!(header.last().map(String::as_str), Some("time/episodes_ms"));
        let old = &header[..header.len() - 1];
        let row: Vec<String> = (0..old.len()).map(|i| i.to_string()).collect();
        std::fs::write(&path, format!("{}\n{}\n", old.join(","), row.join(","))).unwrap();
        MetricsLog::open(&path, objectives, &[], Extras::default(), Some(20)).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("{}\n{},\n", header.join(","), row.join(","))
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_log_keeps_the_rows_up_to_its_checkpoint() {
        let (dir, path, objectives, header) = resume_fixture("kept");
        let header = header.join(",");
        std::fs::write(&path, format!("{header}\n10,a\n20,b\n30,c\n")).unwrap();
        MetricsLog::open(&path, objectives.clone(), &[], Extras::default(), Some(20)).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("{header}\n10,a\n20,b\n")
        );
        let broker = Extras { broker: true };
        let e = MetricsLog::open(&path, objectives, &[], broker, Some(20))
            .err()
            .expect("broker columns");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
