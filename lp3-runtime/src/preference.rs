//! Preferences ε: validated values, and the percentile selector over the learned p(ε).

use crate::error::PreferenceError;
use lp3_model_format::{Model, PreferenceDistribution, PreferenceEncoding, MAX_OBJECTIVES};

/// A validated preference: one ε value per objective of one model.
///
/// Built by [`crate::Policy::preference`] (a direct ε) or by a [`PreferenceSelector`]
/// (percentiles of the learned distributions). Plain data: copy it freely.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preference {
    values: [f32; MAX_OBJECTIVES],
    len: u8,
}

impl Preference {
    /// The ε values, one per objective.
    pub fn values(&self) -> &[f32] {
        self.values.get(..self.len as usize).unwrap_or(&[])
    }

    /// Checks a direct ε against `model`: one finite value per objective, inside the support
    /// range `[min, max]` of the objective's learned distribution (if any), and positive where
    /// the network takes `ln ε`.
    pub fn new(model: &Model<'_>, eps: &[f32]) -> Result<Self, PreferenceError> {
        Self::from_iter(model, eps.iter().copied(), eps.len())
    }

    pub(crate) fn from_iter(
        model: &Model<'_>,
        eps: impl Iterator<Item = f32>,
        found: usize,
    ) -> Result<Self, PreferenceError> {
        let expected = model.objectives.len();
        if found != expected {
            return Err(PreferenceError::Length { expected, found });
        }
        let mut values = [0.0f32; MAX_OBJECTIVES];
        for (objective, (slot, value)) in values.iter_mut().zip(eps).enumerate() {
            if !value.is_finite() {
                return Err(PreferenceError::NonFinite { objective });
            }
            if let Some(d) = distribution_of(model, objective) {
                let (min, max) = support_range(d);
                if value < min || value > max {
                    return Err(PreferenceError::OutOfSupport {
                        objective,
                        value,
                        min,
                        max,
                    });
                }
            }
            let log_encoded = model
                .preference
                .inputs
                .iter()
                .any(|i| i.objective as usize == objective && i.encoding == PreferenceEncoding::Log);
            if log_encoded && value <= 0.0 {
                return Err(PreferenceError::NotPositive { objective });
            }
            *slot = value;
        }
        Ok(Preference {
            values,
            len: expected as u8,
        })
    }
}

fn distribution_of<'m, 'a>(model: &'m Model<'a>, objective: usize) -> Option<&'m PreferenceDistribution<'a>> {
    model
        .preference
        .distributions
        .iter()
        .find(|d| d.objective as usize == objective)
}

fn support_range(d: &PreferenceDistribution<'_>) -> (f32, f32) {
    let min = d.support.get(0).unwrap_or(0.0);
    let max = d.support.get(d.support.len().wrapping_sub(1)).unwrap_or(min);
    (min, max)
}

/// The support point of `d` at percentile `q`.
///
/// The rule: the first support point, in increasing order, that has a positive probability and
/// at which the cumulative probability (summed in index order) reaches `q`. When rounding keeps
/// the cumulative sum below `q` (for `q` near 1), the last support point with positive
/// probability is taken. So `q = 0` gives the smallest point the distribution can produce,
/// `q = 1` the largest, and `q = 0.5` the median.
pub fn percentile_point(d: &PreferenceDistribution<'_>, q: f32) -> f32 {
    d.support
        .get(percentile_index(d.probabilities.iter(), q))
        .unwrap_or(0.0)
}

/// The index [`percentile_point`]'s rule picks among `probabilities`, in support order (0 when
/// none is positive). The trainer takes its median preference by this same function.
pub fn percentile_index(probabilities: impl IntoIterator<Item = f32>, q: f32) -> usize {
    let mut cdf = 0.0f32;
    let mut last_positive = 0;
    for (i, p) in probabilities.into_iter().enumerate() {
        if p > 0.0 {
            cdf += p;
            last_positive = i;
            if cdf >= q {
                return i;
            }
        }
    }
    last_positive
}

/// Chooses ε from percentiles of the learned distributions p(ε), for moving a running policy
/// along its learned trade-off.
///
/// Every objective with a learned distribution starts at its median (`q = 0.5`); the others
/// keep the model's `preference.base` value. [`set_percentile`](Self::set_percentile) costs
/// one pass over that objective's support points and allocates nothing, so it can run between
/// two control steps.
#[derive(Debug, Clone)]
pub struct PreferenceSelector<'m, 'a> {
    model: &'m Model<'a>,
    current: Preference,
}

impl<'m, 'a> PreferenceSelector<'m, 'a> {
    /// A selector with every learned distribution at its median.
    pub fn new(model: &'m Model<'a>) -> Self {
        let k = model.objectives.len();
        let mut values = [0.0f32; MAX_OBJECTIVES];
        for (slot, base) in values.iter_mut().zip(model.preference.base.iter()) {
            *slot = base;
        }
        for d in model.preference.distributions.iter() {
            if let Some(slot) = values.get_mut(d.objective as usize) {
                *slot = percentile_point(d, 0.5);
            }
        }
        PreferenceSelector {
            model,
            current: Preference { values, len: k as u8 },
        }
    }

    /// Sets objective `objective` to the support point at percentile `q ∈ [0, 1]`.
    pub fn set_percentile(&mut self, objective: usize, q: f32) -> Result<(), PreferenceError> {
        if !(0.0..=1.0).contains(&q) {
            return Err(PreferenceError::BadPercentile { objective });
        }
        let d =
            distribution_of(self.model, objective).ok_or(PreferenceError::NoDistribution { objective })?;
        let point = percentile_point(d, q);
        match self.current.values.get_mut(objective) {
            Some(slot) => *slot = point,
            None => return Err(PreferenceError::NoDistribution { objective }),
        }
        Ok(())
    }

    /// Like [`set_percentile`](Self::set_percentile), naming the objective.
    pub fn set_percentile_by_name(&mut self, name: &str, q: f32) -> Result<(), PreferenceError> {
        let objective = self
            .model
            .objectives
            .iter()
            .position(|o| o.name == name)
            .ok_or(PreferenceError::UnknownObjective)?;
        self.set_percentile(objective, q)
    }

    /// The preference selected now.
    pub fn preference(&self) -> &Preference {
        &self.current
    }
}
