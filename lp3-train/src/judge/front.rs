//! `lp3 front`: the trade-off a preference-conditioned policy has learned. The policy is
//! evaluated (through lp3-runtime, deterministic action) at every support point of each learned
//! p(ε), or at a grid between the support's ends, and the points of returns are measured with
//! [`crate::judge::pareto`]: which are non-dominated, which meet every constraint, the hypervolume
//! against a stated reference point, and the front's sparsity.

use crate::judge::eval::{judge, task_env, EvalError};
use crate::judge::pareto::{hypervolume, non_dominated, sparsity};
use lp3_runtime::Policy;
use serde::Serialize;
use std::collections::BTreeMap;

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct FrontOptions {
    /// Episodes per point.
    pub episodes: usize,
    /// Points per distribution between its smallest and largest support point (log-spaced
    /// when both are positive), instead of the support points themselves.
    pub grid: Option<usize>,
    /// Reference point of the hypervolume, one value per objective; default: each
    /// objective's worst episode return (its smallest reward times the episode length).
    pub reference: Option<Vec<f64>>,
}

/// One evaluated preference.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FrontPoint {
    /// ε per objective.
    pub preference: BTreeMap<String, f32>,
    /// Its probability under the exported p(ε) (product over distributions), for support
    /// points; `None` for a grid point between them.
    pub probability: Option<f32>,
    /// Mean undiscounted return per objective.
    pub returns: BTreeMap<String, f32>,
    /// Every constraint met.
    pub satisfied: bool,
    /// No other evaluated point dominates it.
    pub non_dominated: bool,
}

/// The front (`lp3 front --json`, and `front.json` in a run directory).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Front {
    /// Objective names, in the order of `reference`.
    pub objectives: Vec<String>,
    /// The hypervolume's reference point.
    pub reference: Vec<f64>,
    /// Every evaluated point.
    pub points: Vec<FrontPoint>,
    /// Hypervolume of all points above the reference.
    pub hypervolume: f64,
    /// Hypervolume of the points that meet every constraint.
    pub feasible_hypervolume: f64,
    /// Sparsity of the non-dominated points.
    pub sparsity: f64,
    /// Episodes per point.
    pub episodes: usize,
}

/// Why a front could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum FrontError {
    /// Reading, the task or the evaluation failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A single-preference policy has one point, not a front.
    #[error("the policy has no learned p(ε), so its front is one point: use `lp3 eval`")]
    NoDistribution,
    /// Too few grid points.
    #[error("--grid {0}: needs at least 2 points per distribution")]
    Grid(usize),
    /// No episodes.
    #[error("--episodes must be at least 1")]
    Episodes,
    /// The reference point has the wrong length or a non-finite value.
    #[error("--ref: {found} finite values given, the policy has {expected} objectives")]
    Reference {
        /// Objectives.
        expected: usize,
        /// Values given.
        found: usize,
    },
}

/// Evaluates the front of the policy file `bytes`.
pub fn front(bytes: &[u8], options: &FrontOptions) -> Result<Front, FrontError> {
    let policy = Policy::from_bytes(bytes).map_err(EvalError::from)?;
    let model = policy.model();
    let names: Vec<String> = model.objectives.iter().map(|o| o.name.to_owned()).collect();
    if model.preference.distributions.is_empty() {
        return Err(FrontError::NoDistribution);
    }
    if options.episodes == 0 {
        return Err(FrontError::Episodes);
    }
    if let Some(n) = options.grid.filter(|n| *n < 2) {
        return Err(FrontError::Grid(n));
    }
    let mut env = task_env(&policy)?;
    let reference = match &options.reference {
        Some(r) if r.len() == names.len() && r.iter().all(|x| x.is_finite()) => r.clone(),
        Some(r) => {
            return Err(FrontError::Reference {
                expected: names.len(),
                found: r.iter().filter(|x| x.is_finite()).count(),
            })
        }
        None => {
            let spec = env.spec();
            spec.reward_bounds
                .iter()
                .map(|(lo, _)| *lo as f64 * spec.episode_len as f64)
                .collect()
        }
    };
    let mut points = Vec::new();
    let mut returns = Vec::new();
    for (eps, probability) in preference_points(&policy, options.grid) {
        let (r, constraints) = judge(&policy, env.as_mut(), &eps, options.episodes, 1)?;
        returns.push(r.iter().map(|x| *x as f64).collect::<Vec<f64>>());
        points.push(FrontPoint {
            preference: names.iter().cloned().zip(eps).collect(),
            probability,
            returns: names.iter().cloned().zip(r).collect(),
            satisfied: constraints.iter().all(|c| c.satisfied),
            non_dominated: false,
        });
    }
    let kept = non_dominated(&returns);
    let mut front_returns: Vec<Vec<f64>> = Vec::new();
    for ((p, keep), r) in points.iter_mut().zip(&kept).zip(&returns) {
        p.non_dominated = *keep;
        if *keep && !front_returns.contains(r) {
            front_returns.push(r.clone());
        }
    }
    let feasible: Vec<Vec<f64>> = points
        .iter()
        .zip(&returns)
        .filter(|(p, _)| p.satisfied)
        .map(|(_, r)| r.clone())
        .collect();
    Ok(Front {
        hypervolume: hypervolume(&returns, &reference),
        feasible_hypervolume: hypervolume(&feasible, &reference),
        sparsity: sparsity(&front_returns),
        objectives: names,
        reference,
        points,
        episodes: options.episodes,
    })
}

/// Every combination of each distribution's points (support points with their probability
/// under p(ε), the product over distributions; or the grid, where a point off the support has
/// none), the other objectives at the file's base ε.
pub fn preference_points(policy: &Policy<'_>, grid: Option<usize>) -> Vec<(Vec<f32>, Option<f32>)> {
    let model = policy.model();
    let base: Vec<f32> = policy.selector().preference().values().to_vec();
    let mut settings = vec![(base, Some(1.0f32))];
    for d in model.preference.distributions.iter() {
        let support: Vec<f32> = d.support.iter().collect();
        let probabilities: Vec<f32> = d.probabilities.iter().collect();
        let values: Vec<(f32, Option<f32>)> = match grid {
            None => support
                .iter()
                .copied()
                .zip(probabilities.iter().map(|p| Some(*p)))
                .collect(),
            Some(n) => grid_points(support[0], support[support.len() - 1], n)
                .into_iter()
                .map(|v| (v, support.iter().position(|s| *s == v).map(|i| probabilities[i])))
                .collect(),
        };
        settings = settings
            .into_iter()
            .flat_map(|(eps, p)| {
                values.iter().map(move |(v, q)| {
                    let mut eps = eps.clone();
                    eps[d.objective as usize] = *v;
                    (eps, p.zip(*q).map(|(a, b)| a * b))
                })
            })
            .collect();
    }
    settings
}

/// `n` points from `lo` to `hi`, both included: log-spaced when both are positive (ε as KL
/// bounds spans decades), else evenly spaced.
fn grid_points(lo: f32, hi: f32, n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            let (lo, hi) = (lo as f64, hi as f64);
            let v = if lo > 0.0 {
                (lo.ln() + t * (hi.ln() - lo.ln())).exp()
            } else {
                lo + t * (hi - lo)
            };
            v as f32
        })
        .map(|v| v.clamp(lo, hi))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::grid_points;

    #[test]
    fn the_grid_ends_on_the_support_ends() {
        let g = grid_points(0.005, 0.5, 5);
        assert_eq!(g.len(), 5);
        assert_eq!((g[0], g[4]), (0.005, 0.5));
        assert!((g[2] - 0.05).abs() < 1e-6, "{g:?}");
        assert_eq!(grid_points(0.0, 1.0, 3), vec![0.0, 0.5, 1.0]);
    }
}
