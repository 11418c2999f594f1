//! What a run prints while it trains: an indicatif bar on a terminal, plain lines otherwise
//! (nothing with `quiet`), with the latest returns, constraint verdicts and preference; and the
//! end-of-run line of where the time went.

use crate::judge::certify::{judged_by, Rule};
use crate::problem::Problem;
use crate::run::metrics::PhaseTimes;
use std::io::IsTerminal;

/// The run's progress display.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    total: usize,
    latest: String,
    /// What each constraint's verdict is judged by ([`limits`]).
    limits: Vec<Rule>,
}

impl Progress {
    /// Progress toward `total` learner steps, starting after step `done`, judging the
    /// constraints by `limits`.
    pub fn new(quiet: bool, total: usize, done: usize, limits: Vec<Rule>) -> Self {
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
            limits,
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
            self.latest = summary_line(returns, problem, &self.limits, eps);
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
        let all = (t.actor + t.replay + t.learner + t.episodes).max(1e-9);
        let pct = |seconds: f64| 100.0 * seconds / all;
        eprintln!(
            "time: actor {:.1} s ({:.0}%), replay {:.1} s ({:.0}%), learner {:.1} s ({:.0}%): critic {:.0}%, \
             E-step {:.0}%, M-step {:.0}%, preference {:.0}%; deterministic episodes {:.1} s ({:.0}%)",
            t.actor,
            pct(t.actor),
            t.replay,
            pct(t.replay),
            t.learner,
            pct(t.learner),
            pct(u.critic),
            pct(u.e_step),
            pct(u.m_step),
            pct(u.preference),
            t.episodes,
            pct(t.episodes)
        );
    }
}

/// What each constrained objective is judged by while it trains: what the export records as
/// its constraint ([`judged_by`]), so the line agrees with `lp3 eval` on the exported policy.
pub fn limits(problem: &Problem, certify: &[Rule]) -> Vec<Rule> {
    problem
        .constrained()
        .into_iter()
        .map(|objective| Rule {
            objective,
            kind: judged_by(problem, objective, certify)
                .expect("constrained")
                .clone(),
        })
        .collect()
}

/// `returns task 1.000, cost -2.000  cost met  preference [0.1]`; each verdict by its rule
/// in `limits`, an equality within the evaluation's tolerance.
fn summary_line(returns: &[f32], problem: &Problem, limits: &[Rule], eps: &[f32]) -> String {
    let verdicts: Vec<String> = limits
        .iter()
        .map(|r| {
            let ok = r.kind.meets(returns[r.objective]);
            let name = &problem.objectives[r.objective].name;
            format!("{name} {}", if ok { "met" } else { "violated" })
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
        problem.constrained().iter().map(|c| eps[*c]).collect::<Vec<_>>()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::ObjectiveDef;
    use lp3_model_format::ConstraintKind;

    fn walker_like() -> Problem {
        let def = |name: &str, constraint: Option<ConstraintKind>| ObjectiveDef {
            name: name.to_owned(),
            constraint_q: constraint.clone(),
            constraint,
        };
        Problem {
            objectives: vec![
                def("task", None),
                def("cost", Some(ConstraintKind::Equal(-100.0))),
            ],
        }
    }

    #[test]
    fn the_line_judges_by_the_certified_limit_when_there_is_one() {
        let problem = walker_like();
        let certify = [Rule {
            objective: 1,
            kind: ConstraintKind::AtLeast(-100.0),
        }];
        let by_limit = limits(&problem, &certify);
        assert_eq!(by_limit, certify.to_vec());
        let line = summary_line(&[900.0, -30.0], &problem, &by_limit, &[0.1, 0.005]);
        assert_eq!(
            line,
            "returns task 900.000, cost -30.000  cost met  preference [0.005]"
        );
        let line = summary_line(&[900.0, -130.0], &problem, &by_limit, &[0.1, 0.005]);
        assert!(line.contains("cost violated"), "{line}");
    }

    #[test]
    fn without_a_certified_limit_an_equality_is_met_within_the_evaluation_tolerance() {
        let problem = walker_like();
        let by_training = limits(&problem, &[]);
        assert_eq!(by_training[0].kind, ConstraintKind::Equal(-100.0));
        // Tolerance 2 % of 100: -101.5 is met, -30 is not (it is not equal to -100).
        assert!(summary_line(&[1.0, -101.5], &problem, &by_training, &[0.1, 0.01]).contains("cost met"));
        assert!(summary_line(&[1.0, -30.0], &problem, &by_training, &[0.1, 0.01]).contains("cost violated"));
    }
}
