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
    #[error("constraint {constraint:?} names objective {objective:?}; task {task} has {available:?}")]
    UnknownObjective {
        /// The constraint, as written.
        constraint: String,
        /// The objective name it gives.
        objective: String,
        /// The task's name.
        task: String,
        /// The task's objectives.
        available: Vec<String>,
    },
    /// The same objective is constrained twice.
    #[error("objective {0:?} is constrained twice")]
    Duplicate(String),
    /// The task objective itself is constrained.
    #[error("objective {0:?} is the task reward; constrain another objective")]
    TaskConstrained(String),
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
                    available: spec.objectives.iter().map(|s| s.to_string()).collect(),
                });
            };
            if k == 0 {
                return Err(ProblemError::TaskConstrained(c.objective.clone()));
            }
            if objectives[k].constraint.is_some() {
                return Err(ProblemError::Duplicate(c.objective.clone()));
            }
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
