//! Named objectives and the constraints a user attaches to them (ALGORITHMS.md §1).
//!
//! Thresholds are given in per-episode undiscounted units (what users think in); the learner
//! works in discounted Q units. [`Constraint::to_q_units`] converts explicitly, and both are
//! logged.

use std::fmt;
use std::str::FromStr;

/// The relation a constrained objective's expected return `J` must satisfy.
#[derive(Debug, Clone, PartialEq)]
pub enum ConstraintKind {
    /// `J ≥ β`.
    AtLeast(f32),
    /// `J ≤ β`.
    AtMost(f32),
    /// `J = β`.
    Equal(f32),
    /// `lo ≤ J ≤ hi`.
    Interval(f32, f32),
    /// `J` in any of the intervals.
    AnyOf(Vec<(f32, f32)>),
}

/// A constraint on one named objective.
#[derive(Debug, Clone, PartialEq)]
pub struct Constraint {
    /// The objective's name.
    pub objective: String,
    /// The relation, thresholds in per-episode undiscounted return.
    pub kind: ConstraintKind,
}

/// A constraint string that could not be parsed.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("bad constraint {text:?}: {why} (forms: \"r2>=-0.5\", \"r2<=x\", \"r2==x\", \"r2 in [lo,hi]\", \"r2 in [a,b]|[c,d]\")")]
pub struct ConstraintParseError {
    /// The text given.
    pub text: String,
    /// What is wrong.
    pub why: &'static str,
}

impl FromStr for Constraint {
    type Err = ConstraintParseError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let err = |why| ConstraintParseError {
            text: text.to_owned(),
            why,
        };
        let number = |s: &str| -> Result<f32, ConstraintParseError> {
            let v: f32 = s.trim().parse().map_err(|_| err("threshold is not a number"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err("threshold is not finite"))
            }
        };
        let name_ok = |n: &str| !n.is_empty() && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        for (op, make) in [
            (">=", ConstraintKind::AtLeast as fn(f32) -> ConstraintKind),
            ("<=", ConstraintKind::AtMost),
            ("==", ConstraintKind::Equal),
        ] {
            if let Some((name, value)) = text.split_once(op) {
                let name = name.trim();
                if !name_ok(name) {
                    return Err(err("objective name must be letters, digits or '_'"));
                }
                return Ok(Constraint {
                    objective: name.to_owned(),
                    kind: make(number(value)?),
                });
            }
        }
        if let Some((name, rest)) = text.split_once(" in ") {
            let name = name.trim();
            if !name_ok(name) {
                return Err(err("objective name must be letters, digits or '_'"));
            }
            let mut intervals = Vec::new();
            for part in rest.split('|') {
                let inner = part
                    .trim()
                    .strip_prefix('[')
                    .and_then(|p| p.strip_suffix(']'))
                    .ok_or(err("an interval is written [lo,hi]"))?;
                let (lo, hi) = inner
                    .split_once(',')
                    .ok_or(err("an interval is written [lo,hi]"))?;
                let (lo, hi) = (number(lo)?, number(hi)?);
                if lo > hi {
                    return Err(err("interval has lo > hi"));
                }
                intervals.push((lo, hi));
            }
            let kind = match intervals.as_slice() {
                [(lo, hi)] => ConstraintKind::Interval(*lo, *hi),
                _ => ConstraintKind::AnyOf(intervals),
            };
            return Ok(Constraint {
                objective: name.to_owned(),
                kind,
            });
        }
        Err(err("no relation (>=, <=, ==, in) found"))
    }
}

impl fmt::Display for Constraint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let o = &self.objective;
        match &self.kind {
            ConstraintKind::AtLeast(b) => write!(f, "{o}>={b}"),
            ConstraintKind::AtMost(b) => write!(f, "{o}<={b}"),
            ConstraintKind::Equal(b) => write!(f, "{o}=={b}"),
            ConstraintKind::Interval(lo, hi) => write!(f, "{o} in [{lo},{hi}]"),
            ConstraintKind::AnyOf(v) => {
                write!(f, "{o} in ")?;
                for (i, (lo, hi)) in v.iter().enumerate() {
                    if i > 0 {
                        write!(f, "|")?;
                    }
                    write!(f, "[{lo},{hi}]")?;
                }
                Ok(())
            }
        }
    }
}

/// Per-episode return → discounted Q units for an episode of `len` steps: a per-step mean
/// `c = R / len` is worth `c (1 − γ^len) / (1 − γ)` from the first state.
pub fn episode_to_q(value: f32, len: usize, gamma: f32) -> f32 {
    let len = len.max(1) as f32;
    let per_step = value / len;
    if gamma >= 1.0 {
        per_step * len
    } else {
        per_step * (1.0 - gamma.powf(len)) / (1.0 - gamma)
    }
}

impl ConstraintKind {
    /// The same relation with every threshold mapped by `f`.
    pub fn map(&self, f: impl Fn(f32) -> f32) -> ConstraintKind {
        match self {
            ConstraintKind::AtLeast(b) => ConstraintKind::AtLeast(f(*b)),
            ConstraintKind::AtMost(b) => ConstraintKind::AtMost(f(*b)),
            ConstraintKind::Equal(b) => ConstraintKind::Equal(f(*b)),
            ConstraintKind::Interval(lo, hi) => ConstraintKind::Interval(f(*lo), f(*hi)),
            ConstraintKind::AnyOf(v) => {
                ConstraintKind::AnyOf(v.iter().map(|(l, h)| (f(*l), f(*h))).collect())
            }
        }
    }

    /// Fitness of an expected return `q` (ALGORITHMS.md §1): 0 when satisfied, negative by the
    /// amount of violation otherwise. `≥` is eq. (9), `=` eq. (8), intervals penalize the
    /// distance to the interval, a union takes the best interval (paper, footnote 2).
    pub fn fitness(&self, q: f32) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) => (q - b).min(0.0),
            ConstraintKind::AtMost(b) => (b - q).min(0.0),
            ConstraintKind::Equal(b) => -(q - b).abs(),
            ConstraintKind::Interval(lo, hi) => interval_fitness(q, *lo, *hi),
            ConstraintKind::AnyOf(v) => v
                .iter()
                .map(|(lo, hi)| interval_fitness(q, *lo, *hi))
                .fold(f32::NEG_INFINITY, f32::max),
        }
    }

    /// The signed gap `q − target(q)` that the single-preference update descends on (the
    /// Lagrangian form of eq. 5, `L(ε) = Σ ε_k f_k`): negative when the objective needs more
    /// weight, positive when it has more than the constraint needs, 0 inside an interval.
    /// Raising an objective's preference raises its return, so `≤` and `=` use the same sign.
    pub fn signed_gap(&self, q: f32) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => q - b,
            ConstraintKind::Interval(lo, hi) => q - q.clamp(*lo, *hi),
            ConstraintKind::AnyOf(v) => {
                let nearest = v
                    .iter()
                    .map(|(lo, hi)| q.clamp(*lo, *hi))
                    .min_by(|a, b| (a - q).abs().total_cmp(&(b - q).abs()))
                    .unwrap_or(q);
                q - nearest
            }
        }
    }

    /// Whether `value` satisfies the relation (`=` within `tolerance`).
    pub fn is_satisfied(&self, value: f32, tolerance: f32) -> bool {
        self.fitness(value) >= -tolerance
    }

    /// The tolerance an evaluation allows an equality (2 % of the threshold's magnitude, at
    /// least 0.02); 0 for every other relation.
    pub fn equality_tolerance(&self) -> f32 {
        match self {
            ConstraintKind::Equal(b) => (0.02 * b.abs()).max(0.02),
            _ => 0.0,
        }
    }

    /// The values that satisfy the relation, as closed ranges (±∞ for open ends; an equality
    /// within [`ConstraintKind::equality_tolerance`]).
    pub fn satisfying_ranges(&self) -> Vec<(f32, f32)> {
        match self {
            ConstraintKind::AtLeast(b) => vec![(*b, f32::INFINITY)],
            ConstraintKind::AtMost(b) => vec![(f32::NEG_INFINITY, *b)],
            ConstraintKind::Equal(b) => {
                let t = self.equality_tolerance();
                vec![(b - t, b + t)]
            }
            ConstraintKind::Interval(lo, hi) => vec![(*lo, *hi)],
            ConstraintKind::AnyOf(v) => v.clone(),
        }
    }

    /// The scale on which violations are measured when the preference distribution weighs them:
    /// the largest threshold magnitude, or 1 when every threshold is (nearly) 0.
    pub fn scale(&self) -> f32 {
        let largest = match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => b.abs(),
            ConstraintKind::Interval(lo, hi) => lo.abs().max(hi.abs()),
            ConstraintKind::AnyOf(v) => v.iter().map(|(l, h)| l.abs().max(h.abs())).fold(0.0, f32::max),
        };
        if largest > 1e-6 {
            largest
        } else {
            1.0
        }
    }

    /// The threshold reported next to a result (the bound, or the interval's nearest end).
    pub fn threshold(&self) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => *b,
            ConstraintKind::Interval(lo, _) => *lo,
            ConstraintKind::AnyOf(v) => v.first().map(|p| p.0).unwrap_or(0.0),
        }
    }
}

fn interval_fitness(q: f32, lo: f32, hi: f32) -> f32 {
    -(lo - q).max(0.0) - (q - hi).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form() {
        let c: Constraint = "r2>=-0.5".parse().unwrap();
        assert_eq!(c.kind, ConstraintKind::AtLeast(-0.5));
        assert_eq!(c.objective, "r2");
        assert_eq!(
            "cost<=3".parse::<Constraint>().unwrap().kind,
            ConstraintKind::AtMost(3.0)
        );
        assert_eq!(
            "r2==1e-1".parse::<Constraint>().unwrap().kind,
            ConstraintKind::Equal(0.1)
        );
        assert_eq!(
            "r2 in [-0.6,-0.4]".parse::<Constraint>().unwrap().kind,
            ConstraintKind::Interval(-0.6, -0.4)
        );
        assert_eq!(
            "r2 in [-3,-2]|[-1,0]".parse::<Constraint>().unwrap().kind,
            ConstraintKind::AnyOf(vec![(-3.0, -2.0), (-1.0, 0.0)])
        );
        let round_trip = "r2 in [-3,-2]|[-1,0]".parse::<Constraint>().unwrap().to_string();
        assert_eq!(round_trip, "r2 in [-3,-2]|[-1,0]");
    }

    #[test]
    fn rejects_bad_text_with_a_reason() {
        for bad in [
            "r2>",
            "r2>=abc",
            "r2 in [1,0]",
            "r2 in 1,2",
            ">=3",
            "r-2>=1",
            "r2>=inf",
            "r2",
        ] {
            assert!(bad.parse::<Constraint>().is_err(), "{bad} was accepted");
        }
        let e = "r2 in [1,0]".parse::<Constraint>().unwrap_err();
        assert_eq!(e.why, "interval has lo > hi");
    }

    #[test]
    fn fitness_functions_have_known_values() {
        let at_least = ConstraintKind::AtLeast(-0.5);
        assert_eq!(at_least.fitness(-0.2), 0.0);
        assert_eq!(at_least.fitness(-0.75), -0.25);
        assert_eq!(ConstraintKind::AtMost(1.0).fitness(1.5), -0.5);
        assert_eq!(ConstraintKind::Equal(2.0).fitness(1.5), -0.5);
        assert_eq!(ConstraintKind::Equal(2.0).fitness(2.5), -0.5);
        let interval = ConstraintKind::Interval(-1.0, 1.0);
        assert_eq!(interval.fitness(0.3), 0.0);
        assert_eq!(interval.fitness(-1.5), -0.5);
        assert_eq!(interval.fitness(3.0), -2.0);
        let union = ConstraintKind::AnyOf(vec![(-3.0, -2.0), (1.0, 2.0)]);
        assert_eq!(union.fitness(0.0), -1.0);
        assert_eq!(union.fitness(-2.5), 0.0);
        assert_eq!(union.signed_gap(0.2), -0.8);
        assert_eq!(interval.signed_gap(0.0), 0.0);
        assert_eq!(at_least.signed_gap(-0.75), -0.25);
        assert_eq!(at_least.scale(), 0.5);
        assert_eq!(interval.scale(), 1.0);
        assert_eq!(ConstraintKind::AtLeast(0.0).scale(), 1.0);
        assert_eq!(at_least.satisfying_ranges(), vec![(-0.5, f32::INFINITY)]);
        assert_eq!(
            ConstraintKind::AtMost(1.0).satisfying_ranges(),
            vec![(f32::NEG_INFINITY, 1.0)]
        );
        assert_eq!(
            ConstraintKind::Equal(-100.0).satisfying_ranges(),
            vec![(-102.0, -98.0)]
        );
        assert_eq!(ConstraintKind::Equal(0.5).satisfying_ranges(), vec![(0.48, 0.52)]);
    }

    #[test]
    fn episode_thresholds_convert_to_q_units() {
        assert_eq!(episode_to_q(-0.5, 1, 0.99), -0.5);
        // 1000 steps of -0.1 per step with γ = 0.99: -0.1 (1 - 0.99^1000) / 0.01 ≈ -10.
        let q = episode_to_q(-100.0, 1000, 0.99);
        assert!((q + 10.0).abs() < 1e-3, "{q}");
    }
}
