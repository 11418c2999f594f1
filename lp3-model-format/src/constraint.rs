//! Constraints on an objective's expected return: the relation, its fitness, its satisfaction
//! test and its text form. The trainer learns with these definitions and the file stores them,
//! so a deployed policy carries exactly the constraint it was trained for.

use crate::MAX_INTERVALS;
use core::fmt;
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// A constraint on an objective's expected return `J`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Constraint {
    /// The relation `J` must satisfy.
    pub kind: ConstraintKind,
    /// The unit the thresholds are expressed in.
    pub unit: ReturnUnit,
}

/// The unit of a return or threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ReturnUnit {
    /// Undiscounted sum of rewards over one episode.
    EpisodeReturn,
    /// Discounted sum of rewards with the given discount factor.
    DiscountedReturn {
        /// Discount factor γ.
        gamma: f32,
    },
}

/// A closed interval `[lo, hi]` of returns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Lower end.
    pub lo: f32,
    /// Upper end.
    pub hi: f32,
}

/// The relation a constrained objective's return must satisfy.
///
/// Variants keep their order across versions (postcard stores the variant index): `AnyOf` was
/// added in format version 2 and is refused in a version-1 file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ConstraintKind {
    /// `J ≥ threshold`.
    AtLeast(f32),
    /// `J ≤ threshold`.
    AtMost(f32),
    /// `J = threshold`.
    Equal(f32),
    /// `lo ≤ J ≤ hi`.
    Interval {
        /// Lower bound.
        lo: f32,
        /// Upper bound.
        hi: f32,
    },
    /// `J` in any of two to [`MAX_INTERVALS`] intervals (format version 2).
    AnyOf(Vec<Bounds, MAX_INTERVALS>),
}

/// `|x|`, exactly (the sign bit cleared), without `std` or `libm`.
fn abs(x: f32) -> f32 {
    f32::from_bits(x.to_bits() & 0x7fff_ffff)
}

fn interval_fitness(q: f32, lo: f32, hi: f32) -> f32 {
    -(lo - q).max(0.0) - (q - hi).max(0.0)
}

impl ConstraintKind {
    /// The fitness of a return `q`: 0 when the relation holds, negative by the amount of
    /// violation otherwise. `≥` is the LP3 paper's eq. (9), `=` its eq. (8); an interval
    /// penalizes the distance to it, a union takes its best interval.
    pub fn fitness(&self, q: f32) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) => (q - b).min(0.0),
            ConstraintKind::AtMost(b) => (b - q).min(0.0),
            ConstraintKind::Equal(b) => -abs(q - b),
            ConstraintKind::Interval { lo, hi } => interval_fitness(q, *lo, *hi),
            ConstraintKind::AnyOf(v) => v
                .iter()
                .map(|i| interval_fitness(q, i.lo, i.hi))
                .fold(f32::NEG_INFINITY, f32::max),
        }
    }

    /// The signed gap `q − target(q)` a single learned preference descends on: negative when
    /// the objective needs more weight, positive when it has more than it needs, 0 inside an
    /// interval. `≤` and `=` use the sign of `≥`: raising a preference raises its return.
    pub fn signed_gap(&self, q: f32) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => q - b,
            ConstraintKind::Interval { lo, hi } => q - q.clamp(*lo, *hi),
            ConstraintKind::AnyOf(v) => {
                let nearest = v
                    .iter()
                    .map(|i| q.clamp(i.lo, i.hi))
                    .min_by(|a, b| abs(a - q).total_cmp(&abs(b - q)))
                    .unwrap_or(q);
                q - nearest
            }
        }
    }

    /// Whether `value` satisfies the relation, allowing a violation of up to `tolerance`.
    pub fn is_satisfied(&self, value: f32, tolerance: f32) -> bool {
        self.fitness(value) >= -tolerance
    }

    /// The tolerance an evaluation allows an equality (2 % of the threshold's magnitude, at
    /// least 0.02); 0 for every other relation.
    pub fn equality_tolerance(&self) -> f32 {
        match self {
            ConstraintKind::Equal(b) => (0.02 * abs(*b)).max(0.02),
            _ => 0.0,
        }
    }

    /// The same relation with every threshold mapped by `f` (a change of units).
    pub fn map(&self, f: impl Fn(f32) -> f32) -> ConstraintKind {
        match self {
            ConstraintKind::AtLeast(b) => ConstraintKind::AtLeast(f(*b)),
            ConstraintKind::AtMost(b) => ConstraintKind::AtMost(f(*b)),
            ConstraintKind::Equal(b) => ConstraintKind::Equal(f(*b)),
            ConstraintKind::Interval { lo, hi } => ConstraintKind::Interval {
                lo: f(*lo),
                hi: f(*hi),
            },
            ConstraintKind::AnyOf(v) => ConstraintKind::AnyOf(
                v.iter()
                    .map(|i| Bounds {
                        lo: f(i.lo),
                        hi: f(i.hi),
                    })
                    .collect(),
            ),
        }
    }

    /// The values that satisfy the relation, as closed ranges (±∞ for open ends; an equality
    /// within [`ConstraintKind::equality_tolerance`]).
    pub fn satisfying_ranges(&self) -> Vec<Bounds, MAX_INTERVALS> {
        let one = |lo, hi| Vec::from_iter([Bounds { lo, hi }]);
        match self {
            ConstraintKind::AtLeast(b) => one(*b, f32::INFINITY),
            ConstraintKind::AtMost(b) => one(f32::NEG_INFINITY, *b),
            ConstraintKind::Equal(b) => {
                let t = self.equality_tolerance();
                one(b - t, b + t)
            }
            ConstraintKind::Interval { lo, hi } => one(*lo, *hi),
            ConstraintKind::AnyOf(v) => v.clone(),
        }
    }

    /// Whether `value` meets the relation as an evaluation judges it: inside one of
    /// [`ConstraintKind::satisfying_ranges`] (an equality within its tolerance). `lp3 eval`,
    /// the progress line and the plots' shading all judge by these ranges.
    pub fn meets(&self, value: f32) -> bool {
        self.satisfying_ranges()
            .iter()
            .any(|b| b.lo <= value && value <= b.hi)
    }

    /// The scale violations are measured on: the largest threshold magnitude, or 1 when every
    /// threshold is (nearly) 0.
    pub fn scale(&self) -> f32 {
        let largest = match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => abs(*b),
            ConstraintKind::Interval { lo, hi } => abs(*lo).max(abs(*hi)),
            ConstraintKind::AnyOf(v) => v.iter().map(|i| abs(i.lo).max(abs(i.hi))).fold(0.0, f32::max),
        };
        if largest > 1e-6 {
            largest
        } else {
            1.0
        }
    }

    /// The threshold reported next to a result: the bound, or the (first) interval's lower end.
    pub fn threshold(&self) -> f32 {
        match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => *b,
            ConstraintKind::Interval { lo, .. } => *lo,
            ConstraintKind::AnyOf(v) => v.first().map_or(0.0, |i| i.lo),
        }
    }

    /// Whether the thresholds are finite and every interval has `lo ≤ hi` (a union: 2 to
    /// [`MAX_INTERVALS`] of them).
    pub fn is_well_formed(&self) -> bool {
        let interval = |lo: f32, hi: f32| lo.is_finite() && hi.is_finite() && lo <= hi;
        match self {
            ConstraintKind::AtLeast(b) | ConstraintKind::AtMost(b) | ConstraintKind::Equal(b) => {
                b.is_finite()
            }
            ConstraintKind::Interval { lo, hi } => interval(*lo, *hi),
            ConstraintKind::AnyOf(v) => v.len() >= 2 && v.iter().all(|i| interval(i.lo, i.hi)),
        }
    }
}

/// The relation as the trainer's command line writes it after the objective's name:
/// `>=-0.5`, `<=3`, `==1`, ` in [-1,1]`, ` in [-3,-2]|[-1,0]`.
impl fmt::Display for ConstraintKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConstraintKind::AtLeast(b) => write!(f, ">={b}"),
            ConstraintKind::AtMost(b) => write!(f, "<={b}"),
            ConstraintKind::Equal(b) => write!(f, "=={b}"),
            ConstraintKind::Interval { lo, hi } => write!(f, " in [{lo},{hi}]"),
            ConstraintKind::AnyOf(v) => {
                write!(f, " in ")?;
                for (i, b) in v.iter().enumerate() {
                    if i > 0 {
                        write!(f, "|")?;
                    }
                    write!(f, "[{},{}]", b.lo, b.hi)?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn union(v: &[(f32, f32)]) -> ConstraintKind {
        ConstraintKind::AnyOf(v.iter().map(|&(lo, hi)| Bounds { lo, hi }).collect())
    }

    #[test]
    fn fitness_functions_have_known_values() {
        let at_least = ConstraintKind::AtLeast(-0.5);
        assert_eq!(at_least.fitness(-0.2), 0.0);
        assert_eq!(at_least.fitness(-0.75), -0.25);
        assert_eq!(ConstraintKind::AtMost(1.0).fitness(1.5), -0.5);
        assert_eq!(ConstraintKind::Equal(2.0).fitness(1.5), -0.5);
        assert_eq!(ConstraintKind::Equal(2.0).fitness(2.5), -0.5);
        let interval = ConstraintKind::Interval { lo: -1.0, hi: 1.0 };
        assert_eq!(interval.fitness(0.3), 0.0);
        assert_eq!(interval.fitness(-1.5), -0.5);
        assert_eq!(interval.fitness(3.0), -2.0);
        let two = union(&[(-3.0, -2.0), (1.0, 2.0)]);
        assert_eq!(two.fitness(0.0), -1.0);
        assert_eq!(two.fitness(-2.5), 0.0);
        assert_eq!(two.signed_gap(0.2), -0.8);
        assert_eq!(interval.signed_gap(0.0), 0.0);
        assert_eq!(at_least.signed_gap(-0.75), -0.25);
    }

    #[test]
    fn satisfaction_scale_and_ranges_follow_the_relation() {
        let at_least = ConstraintKind::AtLeast(-0.5);
        assert!(at_least.is_satisfied(-0.5, 0.0) && !at_least.is_satisfied(-0.51, 0.0));
        assert!(at_least.is_satisfied(-0.51, 0.02));
        let eq = ConstraintKind::Equal(-100.0);
        assert_eq!(eq.equality_tolerance(), 2.0);
        assert!(eq.is_satisfied(-101.5, eq.equality_tolerance()) && !eq.is_satisfied(-97.0, 2.0));
        assert_eq!(at_least.scale(), 0.5);
        assert_eq!(ConstraintKind::Interval { lo: -1.0, hi: 0.5 }.scale(), 1.0);
        assert_eq!(ConstraintKind::AtLeast(0.0).scale(), 1.0);
        assert_eq!(union(&[(-3.0, -2.0), (1.0, 4.0)]).scale(), 4.0);
        assert_eq!(
            at_least.satisfying_ranges()[0],
            Bounds {
                lo: -0.5,
                hi: f32::INFINITY
            }
        );
        assert_eq!(
            eq.satisfying_ranges()[0],
            Bounds {
                lo: -102.0,
                hi: -98.0
            }
        );
        assert_eq!(union(&[(-3.0, -2.0), (1.0, 4.0)]).satisfying_ranges().len(), 2);
        assert_eq!(union(&[(-3.0, -2.0), (1.0, 4.0)]).threshold(), -3.0);
    }

    /// `meets` is membership of the satisfying ranges: each relation's edges included, an
    /// equality within its tolerance, a union in any piece.
    #[test]
    fn a_value_meets_a_relation_inside_its_satisfying_ranges() {
        let at_least = ConstraintKind::AtLeast(-0.5);
        assert!(at_least.meets(-0.5) && at_least.meets(3.0) && !at_least.meets(-0.51));
        let at_most = ConstraintKind::AtMost(-0.5);
        assert!(at_most.meets(-0.5) && at_most.meets(-9.0) && !at_most.meets(-0.49));
        let eq = ConstraintKind::Equal(-100.0);
        assert!(eq.meets(-102.0) && eq.meets(-98.0) && !eq.meets(-97.9) && !eq.meets(-102.1));
        let interval = ConstraintKind::Interval { lo: -1.0, hi: 1.0 };
        assert!(interval.meets(-1.0) && interval.meets(1.0) && !interval.meets(1.01));
        let two = union(&[(-3.0, -2.0), (1.0, 2.0)]);
        assert!(two.meets(-2.5) && two.meets(1.0) && !two.meets(0.0) && !two.meets(2.5));
    }

    #[test]
    fn well_formed_relations_and_their_text() {
        assert!(union(&[(-3.0, -2.0), (1.0, 4.0)]).is_well_formed());
        assert!(
            !union(&[(-3.0, -2.0)]).is_well_formed(),
            "a union of one is an interval"
        );
        assert!(!union(&[(1.0, 0.0), (2.0, 3.0)]).is_well_formed());
        assert!(!ConstraintKind::AtLeast(f32::NAN).is_well_formed());
        extern crate std;
        use std::string::ToString;
        assert_eq!(
            union(&[(-3.0, -2.0), (-1.0, 0.0)]).to_string(),
            " in [-3,-2]|[-1,0]"
        );
        assert_eq!(ConstraintKind::AtLeast(-0.5).to_string(), ">=-0.5");
        assert_eq!(
            ConstraintKind::Interval { lo: -1.0, hi: 1.0 }.to_string(),
            " in [-1,1]"
        );
        let mapped = union(&[(-3.0, -2.0), (1.0, 4.0)]).map(|b| 2.0 * b);
        assert_eq!(mapped, union(&[(-6.0, -4.0), (2.0, 8.0)]));
    }
}
