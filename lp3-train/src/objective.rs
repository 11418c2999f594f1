//! The constraints a user attaches to named objectives, parsed from text
//! (`docs/algorithms.md` §1). The relation itself, with its fitness and satisfaction test, is
//! [`lp3_model_format::ConstraintKind`], the type the model file stores.
//!
//! Thresholds are given in per-episode undiscounted units (what users think in); the learner
//! works in discounted Q units. [`episode_to_q`] converts explicitly (the problem does it once,
//! [`crate::problem::Problem::new`]), and both forms are logged.

use std::fmt;
use std::str::FromStr;

pub use lp3_model_format::{Bounds, ConstraintKind, MAX_INTERVALS};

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
#[error("bad constraint {text:?}: {why} (forms: \"r2>=-0.5\", \"r2<=x\", \"r2==x\", \"r2 in [lo,hi]\", \"r2 in [a,b]|[c,d]\" with at most {MAX_INTERVALS} intervals)")]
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
        // Letters, digits, '_', and ':' of a gym: task's `info:KEY` objectives (a leading '-'
        // negates one: `-info:KEY`).
        let name_ok = |n: &str| {
            let body = n.strip_prefix('-').unwrap_or(n);
            !body.is_empty()
                && body
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':')
        };
        for (op, make) in [
            (">=", ConstraintKind::AtLeast as fn(f32) -> ConstraintKind),
            ("<=", ConstraintKind::AtMost),
            ("==", ConstraintKind::Equal),
        ] {
            if let Some((name, value)) = text.split_once(op) {
                let name = name.trim();
                if !name_ok(name) {
                    return Err(err(
                        "objective name must be letters, digits, '_' or ':' (after an optional '-')",
                    ));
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
                return Err(err(
                    "objective name must be letters, digits, '_' or ':' (after an optional '-')",
                ));
            }
            let mut intervals = heapless::Vec::<Bounds, MAX_INTERVALS>::new();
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
                intervals
                    .push(Bounds { lo, hi })
                    .map_err(|_| err("a union has too many intervals"))?;
            }
            let kind = match intervals.as_slice() {
                [one] => ConstraintKind::Interval {
                    lo: one.lo,
                    hi: one.hi,
                },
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
        write!(f, "{}{}", self.objective, self.kind)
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
            ConstraintKind::Interval { lo: -0.6, hi: -0.4 }
        );
        let two = [Bounds { lo: -3.0, hi: -2.0 }, Bounds { lo: -1.0, hi: 0.0 }];
        assert_eq!(
            "r2 in [-3,-2]|[-1,0]".parse::<Constraint>().unwrap().kind,
            ConstraintKind::AnyOf(heapless::Vec::from_iter(two))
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
            "r2 in [0,1]|[2,3]|[4,5]|[6,7]|[8,9]",
        ] {
            assert!(bad.parse::<Constraint>().is_err(), "{bad} was accepted");
        }
        let e = "r2 in [1,0]".parse::<Constraint>().unwrap_err();
        assert_eq!(e.why, "interval has lo > hi");
    }

    #[test]
    fn episode_thresholds_convert_to_q_units() {
        assert_eq!(episode_to_q(-0.5, 1, 0.99), -0.5);
        // 1000 steps of -0.1 per step with γ = 0.99: -0.1 (1 - 0.99^1000) / 0.01 ≈ -10.
        let q = episode_to_q(-100.0, 1000, 0.99);
        assert!((q + 10.0).abs() < 1e-3, "{q}");
    }
}
