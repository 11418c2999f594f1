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
//! With `confidence` z > 0 (`certify_confidence`), a point is kept only if its constraints hold
//! on the whole interval mean ± z standard errors of its episodes: a policy that sits on the
//! threshold, which the equality fitness (8) trains for, is then not certified on the luck of
//! a few episodes. A point is certified only when it holds by the margin. If no point with
//! learned mass does, nothing is certified: the learned p(ε) is exported unchanged and the file
//! is marked uncertified ([`lp3_model_format::Certification::Failed`]).
//!
//! The episodes use their own seeds ([`FIRST_SEED`] on), not the final evaluation's, so the
//! evaluation in `summary.json` checks the certified distribution on episodes it was not chosen
//! on. With several distributions, each is certified with the others at their learned medians.

use crate::judge::eval::{episode_returns, task_env, EvalError};
use crate::problem::Problem;
use lp3_model_format::{ConstraintKind, Role};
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
    /// The standard error of each of those means (the episodes' standard deviation over √n).
    pub standard_errors: Vec<BTreeMap<String, f32>>,
    /// The standard errors a constraint had to hold by (`certify_confidence`; 0: on the mean).
    pub confidence: f32,
    /// Whether the policy at each support point met every constraint, on the mean.
    pub satisfied: Vec<bool>,
    /// Whether it met every constraint by `confidence` standard errors (= `satisfied` at 0):
    /// the points certified.
    pub sure: Vec<bool>,
    /// The probabilities exported: the learned ones on the `sure` points, renormalized; the
    /// learned ones unchanged when no point with learned mass is sure.
    pub exported: Vec<f32>,
    /// Whether some point with learned mass held the margin, so that the exported mass sits on
    /// `sure` points only. False: the learned probabilities are exported unchanged, the file
    /// is marked uncertified and the run warns.
    pub certified: bool,
}

impl Certificate {
    /// Support points that held the margin.
    pub fn points_held(&self) -> usize {
        self.sure.iter().filter(|s| **s).count()
    }

    /// The learned mass on points that did not hold the margin: what certification removed
    /// (or, uncertified, what the dial still carries on such points).
    pub fn mass_off_sure_points(&self) -> f32 {
        self.learned
            .iter()
            .zip(&self.sure)
            .filter(|(_, ok)| !**ok)
            // From +0.0: an empty f32 sum is -0.0.
            .fold(0.0, |mass, (p, _)| mass + p)
    }
}

/// The record the model file carries for `certificates` (checked on `episodes` episodes per
/// point): held only when every distribution was certified.
pub fn record(certificates: &[Certificate], episodes: usize) -> lp3_model_format::Certification {
    use lp3_model_format::{Certification, CertificationCheck};
    let Some(first) = certificates.first() else {
        return Certification::NotChecked;
    };
    let check = CertificationCheck {
        episodes: u16::try_from(episodes).unwrap_or(u16::MAX),
        confidence: first.confidence,
        points_held: certificates.iter().map(|c| c.points_held() as u16).sum(),
        points: certificates.iter().map(|c| c.support.len() as u16).sum(),
    };
    if certificates.iter().all(|c| c.certified) {
        Certification::Held(check)
    } else {
        Certification::Failed(check)
    }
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

/// Whether `kind` holds for every value within `margin` of `mean` (with no margin: at the
/// mean, as an evaluation judges it). Each relation but a union is an interval, so it holds on
/// `[mean − margin, mean + margin]` when it holds at both ends; a union needs one of its
/// intervals to hold both.
pub fn holds_with_margin(kind: &ConstraintKind, mean: f32, margin: f32) -> bool {
    let tolerance = kind.equality_tolerance();
    if margin == 0.0 {
        return kind.is_satisfied(mean, tolerance);
    }
    let (lo, hi) = (mean - margin, mean + margin);
    match kind {
        ConstraintKind::AnyOf(intervals) => intervals.iter().any(|b| b.lo <= lo && hi <= b.hi),
        _ => kind.is_satisfied(lo, tolerance) && kind.is_satisfied(hi, tolerance),
    }
}

/// The relation objective `k` of `problem` is judged by: its rule in `certified_for` when it
/// has one, else its training constraint; `None` for an unconstrained objective. The export
/// records it as the objective's constraint, and the progress line judges by it.
pub fn judged_by<'a>(
    problem: &'a Problem,
    k: usize,
    certified_for: &'a [Rule],
) -> Option<&'a ConstraintKind> {
    let certified = certified_for.iter().find(|r| r.objective == k).map(|r| &r.kind);
    certified.or(problem.objectives[k].constraint.as_ref())
}

/// The model's own constraints as rules.
fn model_rules(policy: &Policy<'_>) -> Vec<Rule> {
    let objectives = policy.model().objectives.iter().enumerate();
    objectives
        .filter_map(|(k, o)| match &o.role {
            Role::Task => None,
            Role::Constrained(c) => Some(Rule {
                objective: k,
                kind: c.kind.clone(),
            }),
        })
        .collect()
}

/// Certifies every learned distribution of the model `bytes` with `episodes` episodes per
/// support point, against `rules` (none: the model's constraints), each holding by
/// `confidence` standard errors.
pub fn certify(
    bytes: &[u8],
    episodes: usize,
    rules: &[Rule],
    confidence: f32,
) -> Result<Vec<Certificate>, EvalError> {
    let policy = Policy::from_bytes(bytes)?;
    let mut env = task_env(&policy)?;
    let model = policy.model();
    let names: Vec<String> = model.objectives.iter().map(|o| o.name.to_owned()).collect();
    let own = model_rules(&policy);
    // `values` and `standard_errors` report the model's constrained objectives.
    let constrained: Vec<usize> = own.iter().map(|r| r.objective).collect();
    let checks = if rules.is_empty() { own } else { rules.to_vec() };
    // Every distribution at its learned median: the point each one is certified around.
    let medians = policy.selector().preference().values().to_vec();
    let mut certificates = Vec::new();
    for d in model.preference.distributions.iter() {
        let k = d.objective as usize;
        let support: Vec<f32> = d.support.iter().collect();
        let learned: Vec<f32> = d.probabilities.iter().collect();
        let (mut values, mut standard_errors) = (Vec::new(), Vec::new());
        let (mut satisfied, mut sure) = (Vec::new(), Vec::new());
        for &point in &support {
            let mut eps = medians.clone();
            eps[k] = point;
            let returns = episode_returns(&policy, env.as_mut(), &eps, episodes, FIRST_SEED)?;
            let errors = returns.standard_errors();
            let per_objective = |v: &[f32]| constrained.iter().map(|&c| (names[c].clone(), v[c])).collect();
            values.push(per_objective(&returns.mean));
            standard_errors.push(per_objective(&errors));
            let holds = |z: f32| {
                checks
                    .iter()
                    .all(|r| holds_with_margin(&r.kind, returns.mean[r.objective], z * errors[r.objective]))
            };
            satisfied.push(holds(0.0));
            sure.push(holds(confidence));
        }
        let kept = kept_mass(&learned, &sure);
        let certified = kept.is_some();
        let exported = kept.unwrap_or_else(|| learned.clone());
        certificates.push(Certificate {
            objective: names[k].clone(),
            support,
            learned,
            values,
            standard_errors,
            confidence,
            satisfied,
            sure,
            exported,
            certified,
        });
    }
    Ok(certificates)
}

/// `learned` restricted to the points `keep` marks, renormalized; None if that leaves no mass.
fn kept_mass(learned: &[f32], keep: &[bool]) -> Option<Vec<f32>> {
    let kept: Vec<f32> = learned
        .iter()
        .zip(keep)
        .map(|(p, ok)| if *ok { *p } else { 0.0 })
        .collect();
    let total: f32 = kept.iter().sum();
    (total > 0.0).then(|| kept.iter().map(|p| p / total).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lp3_model_format::Bounds;

    /// The mass goes to the sure points; with none, nowhere (the caller exports the learned
    /// distribution, marked uncertified).
    #[test]
    fn the_mass_goes_to_the_sure_points_or_nowhere() {
        let learned = [0.5, 0.3, 0.2];
        assert_eq!(
            kept_mass(&learned, &[false, true, true]),
            Some(vec![0.0, 0.6, 0.4])
        );
        assert_eq!(kept_mass(&learned, &[false, false, false]), None);
        assert_eq!(
            kept_mass(&[0.0, 1.0], &[true, false]),
            None,
            "no learned mass kept"
        );
    }

    fn certificate(learned: Vec<f32>, sure: Vec<bool>) -> Certificate {
        let kept = kept_mass(&learned, &sure);
        Certificate {
            objective: "cost".into(),
            support: vec![0.01; learned.len()],
            values: Vec::new(),
            standard_errors: Vec::new(),
            confidence: 1.645,
            satisfied: sure.clone(),
            certified: kept.is_some(),
            exported: kept.unwrap_or_else(|| learned.clone()),
            learned,
            sure,
        }
    }

    /// The file's record: held only when every distribution kept mass on sure points; the
    /// points held are counted over all distributions.
    #[test]
    fn the_record_is_held_only_when_every_distribution_was_certified() {
        use lp3_model_format::{Certification, CertificationCheck};
        let good = certificate(vec![0.5, 0.5, 0.0], vec![false, true, true]);
        let bad = certificate(vec![0.5, 0.5, 0.0], vec![false, false, true]);
        assert!(good.certified && !bad.certified);
        assert_eq!((good.points_held(), good.mass_off_sure_points()), (2, 0.5));
        assert_eq!(bad.mass_off_sure_points(), 1.0);
        let check = |held| CertificationCheck {
            episodes: 5,
            confidence: 1.645,
            points_held: held,
            points: 6,
        };
        assert_eq!(
            record(&[good.clone(), good.clone()], 5),
            Certification::Held(check(4))
        );
        assert_eq!(record(&[good, bad], 5), Certification::Failed(check(3)));
        assert_eq!(record(&[], 5), Certification::NotChecked);
    }

    /// Each relation held by a margin: at the mean without one, on both ends with one.
    #[test]
    fn a_margin_must_fit_inside_the_relation() {
        let at_least = ConstraintKind::AtLeast(-100.0);
        assert!(holds_with_margin(&at_least, -95.0, 0.0));
        assert!(holds_with_margin(&at_least, -95.0, 5.0));
        assert!(!holds_with_margin(&at_least, -95.0, 5.5));
        let at_most = ConstraintKind::AtMost(1.0);
        assert!(holds_with_margin(&at_most, 0.5, 0.5) && !holds_with_margin(&at_most, 0.5, 0.6));
        // An equality's tolerance is 2 % of 100: the mean ± margin must stay within ±2.
        let equal = ConstraintKind::Equal(-100.0);
        assert!(holds_with_margin(&equal, -101.0, 1.0) && !holds_with_margin(&equal, -101.0, 1.5));
        let interval = ConstraintKind::Interval { lo: 0.0, hi: 1.0 };
        assert!(holds_with_margin(&interval, 0.5, 0.5) && !holds_with_margin(&interval, 0.9, 0.2));
        // A union: both ends in one interval, not one end in each.
        let mut intervals = heapless::Vec::new();
        intervals.push(Bounds { lo: 0.0, hi: 1.0 }).unwrap();
        intervals.push(Bounds { lo: 1.5, hi: 3.0 }).unwrap();
        let union = ConstraintKind::AnyOf(intervals);
        assert!(holds_with_margin(&union, 2.0, 0.4) && !holds_with_margin(&union, 2.0, 0.9));
        assert!(
            !holds_with_margin(&union, 1.25, 0.3),
            "ends in two intervals, the middle in none"
        );
        assert!(holds_with_margin(&union, 1.25, 0.0) == union.is_satisfied(1.25, 0.0));
    }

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
        let learner = crate::learner::Learner::new(&crate::learner::LearnerConfig::of(&cfg), spec, problem);
        let bytes = crate::export::export(&learner, &cfg.task, 0, 2).unwrap();
        let certs = certify(&bytes, 2, &[], 0.0).unwrap();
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
        let other = certify(&bytes, 2, std::slice::from_ref(&rule), 0.0).unwrap();
        for (ok, v) in other[0].satisfied.iter().zip(&other[0].values) {
            assert_eq!(*ok, v["r2"] <= -0.7, "verdict against value {v:?}");
        }
        // With a margin of z standard errors, exactly the points whose mean clears the
        // threshold by z·SE are kept, on the same episodes.
        let sure = certify(&bytes, 3, &[rule], 2.0).unwrap();
        let c = &sure[0];
        assert_eq!(c.confidence, 2.0);
        for (((ok, sure), v), se) in c
            .satisfied
            .iter()
            .zip(&c.sure)
            .zip(&c.values)
            .zip(&c.standard_errors)
        {
            assert!(se["r2"] >= 0.0);
            assert_eq!(*ok, v["r2"] <= -0.7, "{v:?}");
            assert_eq!(*sure, v["r2"] + 2.0 * se["r2"] <= -0.7, "{v:?} ± {se:?}");
        }
    }
}
