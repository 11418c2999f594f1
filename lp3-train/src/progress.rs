//! What a run prints while it trains: an indicatif bar on a terminal, plain lines otherwise
//! (nothing with `quiet`), with the latest returns, constraint verdicts and preference; and the
//! end-of-run line of where the time went.

use crate::metrics::PhaseTimes;
use crate::problem::Problem;
use std::io::IsTerminal;

/// The run's progress display.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    total: usize,
    latest: String,
}

impl Progress {
    /// Progress toward `total` learner steps, starting after step `done`.
    pub fn new(quiet: bool, total: usize, done: usize) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
                )
                .expect("valid template"),
            );
            bar.set_position(done as u64);
            bar
        });
        Progress {
            bar,
            quiet,
            total,
            latest: String::new(),
        }
    }

    /// Learner step `step` is done.
    pub fn step(&self, step: usize) {
        if let Some(bar) = &self.bar {
            bar.set_position(step as u64);
        }
    }

    /// A metrics row was written at `step`: shows the latest episodes' mean `returns` (when any
    /// finished), each constraint's verdict on them, and ε of the constrained objectives.
    pub fn report(
        &mut self,
        step: usize,
        steps_per_second: f64,
        returns: Option<&[f32]>,
        problem: &Problem,
        eps: &[f32],
    ) {
        if let Some(returns) = returns {
            self.latest = summary_line(returns, problem, eps);
        }
        match &self.bar {
            Some(bar) => bar.set_message(self.latest.clone()),
            None if !self.quiet => {
                let eta = (self.total - step) as f64 / steps_per_second.max(1e-9);
                eprintln!(
                    "step {step:>6}/{}  {steps_per_second:.0} steps/s  ETA {eta:.0} s  {}",
                    self.total, self.latest
                );
            }
            None => {}
        }
    }

    /// Clears the bar and, unless quiet, prints where the run's time went.
    pub fn finish(&self, total: &PhaseTimes) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        if self.quiet {
            return;
        }
        let (t, u) = (total, &total.update);
        let all = (t.actor + t.replay + t.learner).max(1e-9);
        let pct = |seconds: f64| 100.0 * seconds / all;
        eprintln!(
            "time: actor {:.1} s ({:.0}%), replay {:.1} s ({:.0}%), learner {:.1} s ({:.0}%): critic {:.0}%, \
             E-step {:.0}%, M-step {:.0}%, preference {:.0}%",
            t.actor,
            pct(t.actor),
            t.replay,
            pct(t.replay),
            t.learner,
            pct(t.learner),
            pct(u.critic),
            pct(u.e_step),
            pct(u.m_step),
            pct(u.preference)
        );
    }
}

/// `returns task 1.000, cost -2.000  cost met  preference [0.1]`.
fn summary_line(returns: &[f32], problem: &Problem, eps: &[f32]) -> String {
    let constrained = problem.constrained();
    let verdicts: Vec<String> = constrained
        .iter()
        .map(|c| {
            let o = &problem.objectives[*c];
            let kind = o.constraint.as_ref().expect("constrained");
            let ok = kind.is_satisfied(returns[*c], 0.0);
            format!("{} {}", o.name, if ok { "met" } else { "violated" })
        })
        .collect();
    let returns: Vec<String> = problem
        .objectives
        .iter()
        .zip(returns)
        .map(|(o, v)| format!("{} {v:.3}", o.name))
        .collect();
    format!(
        "returns {}  {}  preference {:?}",
        returns.join(", "),
        verdicts.join(", "),
        constrained.iter().map(|c| eps[*c]).collect::<Vec<_>>()
    )
}
