//! A constrained multi-objective problem: a task's named objectives with the user's constraints.

use crate::env::EnvSpec;
use crate::objective::{episode_to_q, Constraint, ConstraintKind};

/// One objective of the problem.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectiveDef {
    /// Name (from the task).
    pub name: String,
    /// The constraint in per-episode units, if any.
    pub constraint: Option<ConstraintKind>,
    /// The same constraint in discounted Q units (what the learner compares Q̄ with).
    pub constraint_q: Option<ConstraintKind>,
}

/// The problem a run solves.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Objectives in the task's order; objective 0 is the task reward.
    pub objectives: Vec<ObjectiveDef>,
}

/// A constraint names an objective the task lacks, or constrains one twice.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProblemError {
    /// Unknown objective.
    #[error(
        "constraint {constraint:?} names objective {objective:?}; task {task} can constrain {available:?} (its first objective is the task reward)"
    )]
    UnknownObjective {
        /// The constraint, as written.
        constraint: String,
        /// The objective name it gives.
        objective: String,
        /// The task's name.
        task: String,
        /// The task's objectives a constraint can name (all but the task reward).
        available: Vec<String>,
    },
    /// The same objective is constrained twice.
    #[error("objective {0:?} is constrained twice")]
    Duplicate(String),
    /// The task objective itself is constrained.
    #[error("objective {0:?} is the task reward; constrain another objective")]
    TaskConstrained(String),
    /// A rule the user wrote as an inequality is trained at its boundary (the equality), and
    /// the boundary lies outside the objective's episode returns: the rule itself always
    /// holds, and training would pull the objective as far toward the boundary as it goes.
    #[error(
        "constraint {written:?} always holds: on {task}, {objective}'s episode return lies in \
         [{low}, {high}], and LP3[MO-MPO-D] trains it at its boundary ({trained:?}), which no \
         return reaches; a threshold inside the range constrains the policy (`lp3 tasks {task}`)"
    )]
    BoundaryOutOfRange {
        /// The rule as the user wrote it (certified).
        written: String,
        /// The rule training uses.
        trained: String,
        /// The objective both name.
        objective: String,
        /// The task's name.
        task: String,
        /// The lowest episode return.
        low: f32,
        /// The highest episode return.
        high: f32,
    },
    /// No episode return of the objective can meet the constraint.
    #[error(
        "constraint {constraint:?} cannot be met: on {task}, {objective}'s episode return lies in \
         [{low}, {high}] (per-step reward in [{step_low}, {step_high}], at most {steps} steps; \
         `lp3 tasks {task}` shows each objective's range)"
    )]
    OutOfRange {
        /// The constraint, as written.
        constraint: String,
        /// The objective it names.
        objective: String,
        /// The task's name.
        task: String,
        /// The lowest episode return.
        low: f32,
        /// The highest episode return.
        high: f32,
        /// The per-step reward's lower bound.
        step_low: f32,
        /// The per-step reward's upper bound.
        step_high: f32,
        /// Steps per episode.
        steps: usize,
    },
}

impl Problem {
    /// Attaches `constraints` to `spec`'s objectives; thresholds converted with γ and the episode
    /// length.
    pub fn new(spec: &EnvSpec, constraints: &[Constraint], gamma: f32) -> Result<Self, ProblemError> {
        let mut objectives: Vec<ObjectiveDef> = spec
            .objectives
            .iter()
            .map(|n| ObjectiveDef {
                name: n.to_string(),
                constraint: None,
                constraint_q: None,
            })
            .collect();
        for c in constraints {
            let Some(k) = spec.objective_index(&c.objective) else {
                return Err(ProblemError::UnknownObjective {
                    constraint: c.to_string(),
                    objective: c.objective.clone(),
                    task: spec.name.to_owned(),
                    available: spec.objectives[1..].iter().map(|s| s.to_string()).collect(),
                });
            };
            if k == 0 {
                return Err(ProblemError::TaskConstrained(c.objective.clone()));
            }
            if objectives[k].constraint.is_some() {
                return Err(ProblemError::Duplicate(c.objective.clone()));
            }
            refuse_unreachable(spec, c)?;
            objectives[k].constraint_q = Some(c.kind.map(|b| episode_to_q(b, spec.episode_len, gamma)));
            objectives[k].constraint = Some(c.kind.clone());
        }
        Ok(Problem { objectives })
    }

    /// Indices of the constrained objectives.
    pub fn constrained(&self) -> Vec<usize> {
        (0..self.objectives.len())
            .filter(|k| self.objectives[*k].constraint.is_some())
            .collect()
    }
}

/// The episode returns objective `k` can take on a compiled task: its per-step bounds summed
/// over any episode length from 1 step (a task may terminate) to the time limit. `None` for a `gym:` task, whose bounds may
/// have been measured by a random probe and so do not bound what a policy can reach.
pub fn episode_range(spec: &EnvSpec, k: usize) -> Option<(f32, f32)> {
    if spec.name.starts_with(crate::env::gym::PREFIX) {
        return None;
    }
    let (lo, hi) = *spec.reward_bounds.get(k)?;
    let n = spec.episode_len as f32;
    Some(((lo * n).min(lo), (hi * n).max(hi)))
}

/// Whether some return in `[low, high]` meets `kind` (an equality within its evaluation
/// tolerance).
pub fn can_meet(kind: &ConstraintKind, low: f32, high: f32) -> bool {
    let overlaps = |a: f32, b: f32| a <= high && b >= low;
    match kind {
        ConstraintKind::AtLeast(b) => *b <= high,
        ConstraintKind::AtMost(b) => *b >= low,
        ConstraintKind::Equal(b) => {
            let tol = kind.equality_tolerance();
            overlaps(b - tol, b + tol)
        }
        ConstraintKind::Interval { lo, hi } => overlaps(*lo, *hi),
        ConstraintKind::AnyOf(pieces) => pieces.iter().any(|p| overlaps(p.lo, p.hi)),
    }
}

/// A training constraint [`Problem::new`] refused (out of range, or on an objective the task
/// lacks), said in the words of the rule the user wrote for the same objective (in `written`,
/// the certified rules) when there is one: a default that trains `>=` as `==` changed it.
pub fn as_written(e: ProblemError, written: &[Constraint]) -> ProblemError {
    if let ProblemError::UnknownObjective {
        constraint,
        objective,
        task,
        available,
    } = e
    {
        let constraint = written
            .iter()
            .find(|w| w.objective == objective)
            .map_or(constraint, |w| w.to_string());
        return ProblemError::UnknownObjective {
            constraint,
            objective,
            task,
            available,
        };
    }
    let ProblemError::OutOfRange {
        constraint,
        objective,
        task,
        low,
        high,
        ..
    } = &e
    else {
        return e;
    };
    let trained = constraint.parse::<Constraint>().ok();
    let same_boundary = |w: &&Constraint| {
        &w.objective == objective
            && trained
                .as_ref()
                .is_some_and(|t| t.kind.threshold() == w.kind.threshold())
    };
    let Some(w) = written.iter().find(same_boundary) else {
        return e;
    };
    ProblemError::BoundaryOutOfRange {
        written: w.to_string(),
        trained: constraint.clone(),
        objective: objective.clone(),
        task: task.clone(),
        low: *low,
        high: *high,
    }
}

/// Refuses a constraint no episode return of its objective on `spec` can meet (one on an
/// objective the task lacks is left to [`Problem::new`] to name).
pub fn refuse_unreachable(spec: &EnvSpec, c: &Constraint) -> Result<(), ProblemError> {
    let Some(k) = spec.objective_index(&c.objective) else {
        return Ok(());
    };
    let Some((low, high)) = episode_range(spec, k) else {
        return Ok(());
    };
    if can_meet(&c.kind, low, high) {
        return Ok(());
    }
    let (step_low, step_high) = spec.reward_bounds[k];
    Err(ProblemError::OutOfRange {
        constraint: c.to_string(),
        objective: c.objective.clone(),
        task: spec.name.to_owned(),
        low,
        high,
        step_low,
        step_high,
        steps: spec.episode_len,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kind(text: &str) -> ConstraintKind {
        text.parse::<Constraint>().unwrap().kind
    }

    #[test]
    fn a_constraint_is_met_somewhere_in_the_range_or_refused() {
        let (lo, hi) = (-1000.0, 0.0);
        for (text, expected) in [
            ("c>=-100", true),
            ("c>=0", true),
            ("c>=0.5", false),
            ("c<=-1000", true),
            ("c<=-1001", false),
            ("c==-3", true),
            ("c==0.01", true),
            ("c==0.5", false),
            ("c in [-5,-4]", true),
            ("c in [1,2]", false),
            ("c in [-2000,-1500]|[-1,5]", true),
            ("c in [-2000,-1500]|[1,5]", false),
        ] {
            assert_eq!(can_meet(&kind(text), lo, hi), expected, "{text}");
        }
    }
}
