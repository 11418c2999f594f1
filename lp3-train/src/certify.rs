//! The preference dial made safe: before a learned p(ε) is exported, the policy at each of its
//! support points is run for a few episodes through lp3-runtime (the code the robot runs), and
//! the points whose policy breaks a constraint lose their probability. The runtime never picks
//! a point without probability mass, so every percentile of the exported distribution selects
//! a policy that met every constraint in those episodes (`docs/algorithms.md` §6).
//!
//! Module 2's p(ε) is a Boltzmann distribution over fitness: it keeps some mass on points that
//! violate, by design, so that they can regain mass while training goes on. That mass is for
//! exploration, not for the controller; this step removes it.
//!
//! The episodes use their own seeds ([`FIRST_SEED`] on), not the final evaluation's, so the
//! evaluation in `summary.json` checks the certified distribution on episodes it was not chosen
//! on. With several distributions, each is certified with the others at their learned medians.

use crate::eval::{judge, task_env, EvalError};
use lp3_runtime::Policy;
use serde::Serialize;
use std::collections::BTreeMap;

/// Seed of the first certification episode.
pub const FIRST_SEED: u64 = 1_000_001;

/// What certification found for one distribution.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Certificate {
    /// The objective the distribution is over.
    pub objective: String,
    /// Its support points.
    pub support: Vec<f32>,
    /// The learned probabilities.
    pub learned: Vec<f32>,
    /// Mean return of each constrained objective at each support point.
    pub values: Vec<BTreeMap<String, f32>>,
    /// Whether the policy at each support point met every constraint.
    pub satisfied: Vec<bool>,
    /// The probabilities exported: the learned ones on satisfying points, renormalized.
    pub exported: Vec<f32>,
    /// False when no point with learned mass satisfied: the learned probabilities are exported
    /// unchanged, and the dial is not safe (the run says so).
    pub certified: bool,
}

/// A constraint certification checks, on objective `objective` (its index in the model): the
/// model's own constraints by default, or others the run names (`certify_constraints`), e.g.
/// the inequality `cost >= -100` for a policy trained on the equality `cost == -100` to
/// converge to the boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// Objective index.
    pub objective: usize,
    /// The relation its mean episode return must meet.
    pub kind: lp3_model_format::ConstraintKind,
}

/// Certifies every learned distribution of the model `bytes` with `episodes` episodes per
/// support point, against `rules` (none: the model's constraints).
pub fn certify(bytes: &[u8], episodes: usize, rules: &[Rule]) -> Result<Vec<Certificate>, EvalError> {
    let policy = Policy::from_bytes(bytes)?;
    let mut env = task_env(&policy)?;
    let model = policy.model();
    let names: Vec<String> = model.objectives.iter().map(|o| o.name.to_owned()).collect();
    // Every distribution at its learned median: the point each one is certified around.
    let medians = policy.selector().preference().values().to_vec();
    let mut certificates = Vec::new();
    for d in model.preference.distributions.iter() {
        let k = d.objective as usize;
        let support: Vec<f32> = d.support.iter().collect();
        let learned: Vec<f32> = d.probabilities.iter().collect();
        let (mut values, mut satisfied) = (Vec::new(), Vec::new());
        for &point in &support {
            let mut eps = medians.clone();
            eps[k] = point;
            let (returns, verdicts) = judge(&policy, env.as_mut(), &eps, episodes, FIRST_SEED)?;
            values.push(verdicts.iter().map(|v| (v.objective.clone(), v.value)).collect());
            satisfied.push(if rules.is_empty() {
                verdicts.iter().all(|v| v.satisfied)
            } else {
                rules.iter().all(|r| {
                    r.kind
                        .is_satisfied(returns[r.objective], r.kind.equality_tolerance())
                })
            });
        }
        let kept: Vec<f32> = learned
            .iter()
            .zip(&satisfied)
            .map(|(p, ok)| if *ok { *p } else { 0.0 })
            .collect();
        let total: f32 = kept.iter().sum();
        let certified = total > 0.0;
        let exported = if certified {
            kept.iter().map(|p| p / total).collect()
        } else {
            learned.clone()
        };
        certificates.push(Certificate {
            objective: names[k].clone(),
            support,
            learned,
            values,
            satisfied,
            exported,
            certified,
        });
    }
    Ok(certificates)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A violating point never keeps mass; an all-violating distribution is reported.
    #[test]
    fn the_exported_mass_sits_on_satisfying_points_only() {
        let cfg = {
            let mut c =
                crate::config::TrainConfig::for_task("toy-fonseca-fleming", crate::config::Algorithm::MoMpoD);
            c.constraints = vec!["r2>=-0.7".into()];
            c
        };
        let spec = crate::env::make(&cfg.task).unwrap().spec().clone();
        let constraints: Vec<crate::objective::Constraint> =
            cfg.constraints.iter().map(|c| c.parse().unwrap()).collect();
        let problem = crate::problem::Problem::new(&spec, &constraints, cfg.gamma).unwrap();
        let learner = crate::learner::Learner::new(
            cfg.clone(),
            spec,
            problem,
            burn::tensor::Device::flex().autodiff(),
        );
        let bytes = crate::export::export(&learner, &cfg.task, 0, 2).unwrap();
        let certs = certify(&bytes, 2, &[]).unwrap();
        assert_eq!(certs.len(), 1);
        let c = &certs[0];
        assert_eq!(c.satisfied.len(), c.support.len());
        for ((p, ok), v) in c.exported.iter().zip(&c.satisfied).zip(&c.values) {
            assert!(
                *ok || *p == 0.0 || !c.certified,
                "mass {p} on a violating point {v:?}"
            );
            assert_eq!(*ok, v["r2"] >= -0.7, "verdict against value {v:?}");
        }
        if c.certified {
            assert!((c.exported.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        } else {
            assert_eq!(c.exported, c.learned);
        }
        // Certified against another relation instead, the verdicts follow it.
        let rule = Rule {
            objective: 1,
            kind: lp3_model_format::ConstraintKind::AtMost(-0.7),
        };
        let other = certify(&bytes, 2, &[rule]).unwrap();
        for (ok, v) in other[0].satisfied.iter().zip(&other[0].values) {
            assert_eq!(*ok, v["r2"] <= -0.7, "verdict against value {v:?}");
        }
    }
}
