//! The validation rules: after [`validate`] succeeds, evaluation cannot fail for shape reasons.

use crate::array::F32s;
use crate::error::{Field, FormatError};
use crate::schema::*;
use crate::{ReturnUnit, MAX_WIDTH, PROBABILITY_TOLERANCE};

/// Checks every rule of the specification; the first broken rule is returned.
pub fn validate(model: &Model<'_>) -> Result<(), FormatError> {
    let objectives = model.objectives.len();
    validate_objectives(model)?;
    let obs = &model.observation;
    let obs_dim = dim("observation.dim", obs.dim)?;
    floats(obs.offset, Field::ObservationOffset, obs_dim)?;
    floats(obs.scale, Field::ObservationScale, obs_dim)?;
    if !obs.names.is_empty() {
        let found = obs.names.lines().count();
        if found != obs_dim {
            return Err(FormatError::BadObservationNames { found });
        }
    }
    validate_preference(&model.preference, objectives)?;
    validate_certification(&model.certification, &model.preference)?;
    let action_dim = dim("action.dim", model.action.dim)?;
    let net_in = obs_dim + model.preference.inputs.len();
    let net_out = validate_network(&model.network, net_in)?;
    let head_out = match model.head {
        GaussianHead::FixedLogStd { log_std } => {
            floats(log_std, Field::LogStd, action_dim)?;
            action_dim
        }
        GaussianHead::StateDependentScale {
            init_scale,
            min_scale,
        } => {
            if !(init_scale.is_finite() && init_scale > 0.0 && min_scale.is_finite() && min_scale >= 0.0) {
                return Err(FormatError::BadLayerParameter {
                    layer: model.network.layers.len() as u8,
                });
            }
            2 * action_dim
        }
    };
    if net_out != head_out {
        return Err(FormatError::HeadDimMismatch {
            expected: head_out,
            found: net_out,
        });
    }
    floats(model.action.low, Field::ActionLow, action_dim)?;
    floats(model.action.high, Field::ActionHigh, action_dim)?;
    for (index, (lo, hi)) in model.action.low.iter().zip(model.action.high.iter()).enumerate() {
        if lo > hi {
            return Err(FormatError::BadActionBounds { index });
        }
    }
    let record = obs_dim + objectives + action_dim;
    let golden = model.golden;
    let expected = (golden.count as usize).saturating_mul(record);
    floats(golden.cases, Field::GoldenCases, expected)?;
    Ok(())
}

fn validate_objectives(model: &Model<'_>) -> Result<(), FormatError> {
    let count = model.objectives.len();
    if count == 0 {
        return Err(FormatError::BadObjectiveCount { count });
    }
    let mut has_task = false;
    for (i, objective) in model.objectives.iter().enumerate() {
        match &objective.role {
            Role::Task => has_task = true,
            Role::Constrained(c) => {
                let ok = c.kind.is_well_formed();
                let unit_ok = match c.unit {
                    ReturnUnit::EpisodeReturn => true,
                    ReturnUnit::DiscountedReturn { gamma } => gamma > 0.0 && gamma <= 1.0,
                };
                if !(ok && unit_ok) {
                    return Err(FormatError::BadConstraint { objective: i as u8 });
                }
            }
        }
    }
    if !has_task {
        return Err(FormatError::NoTaskObjective);
    }
    Ok(())
}

fn validate_certification(cert: &Certification, pref: &PreferenceSpec<'_>) -> Result<(), FormatError> {
    let Some(check) = cert.check() else {
        return Ok(());
    };
    let points: usize = pref.distributions.iter().map(|d| d.support.len()).sum();
    let consistent = !pref.distributions.is_empty()
        && usize::from(check.points) == points
        && check.points_held <= check.points
        && (check.points_held > 0 || !cert.certified())
        && check.episodes > 0
        && check.confidence.is_finite()
        && check.confidence >= 0.0;
    if consistent {
        Ok(())
    } else {
        Err(FormatError::BadCertification)
    }
}

fn validate_preference(pref: &PreferenceSpec<'_>, objectives: usize) -> Result<(), FormatError> {
    floats(pref.base, Field::PreferenceBase, objectives)?;
    let mut seen = 0u32;
    for (i, d) in pref.distributions.iter().enumerate() {
        let k = objective_index(d.objective, objectives)?;
        if seen & (1 << k) != 0 {
            return Err(FormatError::DuplicateObjective { index: d.objective });
        }
        seen |= 1 << k;
        let n = d.support.len();
        floats(d.support, Field::PreferenceSupport(i as u8), n)?;
        floats(d.probabilities, Field::PreferenceProbabilities(i as u8), n)?;
        let bad = FormatError::BadDistribution {
            objective: d.objective,
        };
        if n == 0 {
            return Err(bad);
        }
        let mut previous = f32::NEG_INFINITY;
        for s in d.support.iter() {
            if s <= previous {
                return Err(bad);
            }
            previous = s;
        }
        let mut sum = 0.0f32;
        for p in d.probabilities.iter() {
            if p < 0.0 {
                return Err(bad);
            }
            sum += p;
        }
        if (sum - 1.0).abs() > PROBABILITY_TOLERANCE {
            return Err(bad);
        }
    }
    let mut seen_inputs = 0u32;
    for input in pref.inputs.iter() {
        let k = objective_index(input.objective, objectives)?;
        if seen_inputs & (1 << k) != 0 {
            return Err(FormatError::DuplicateObjective {
                index: input.objective,
            });
        }
        seen_inputs |= 1 << k;
        if !(input.offset.is_finite() && input.scale.is_finite()) {
            return Err(FormatError::BadPreference {
                objective: input.objective,
            });
        }
        if input.encoding == PreferenceEncoding::Log {
            let base_ok = pref.base.get(k).is_some_and(|v| v > 0.0);
            let support_ok = pref
                .distributions
                .iter()
                .filter(|d| d.objective == input.objective)
                .all(|d| d.support.iter().all(|s| s > 0.0));
            if !(base_ok && support_ok) {
                return Err(FormatError::BadPreference {
                    objective: input.objective,
                });
            }
        }
    }
    Ok(())
}

/// Validates the layers and returns the output width.
fn validate_network(net: &Network<'_>, input: usize) -> Result<usize, FormatError> {
    if net.layers.is_empty() {
        return Err(FormatError::EmptyNetwork);
    }
    let mut width = dim_usize("network input width", input)?;
    for (i, layer) in net.layers.iter().enumerate() {
        let li = i as u8;
        match *layer {
            Layer::Linear { .. } | Layer::LinearF16 { .. } => {
                let Some(linear) = layer.linear() else { continue };
                width = validate_linear(li, width, linear)?;
            }
            Layer::LayerNorm {
                dim: d,
                epsilon,
                scale,
                offset,
            } => {
                if d as usize != width {
                    return Err(FormatError::LayerDimMismatch {
                        layer: li,
                        expected: width,
                        found: d as usize,
                    });
                }
                if !(epsilon.is_finite() && epsilon > 0.0) {
                    return Err(FormatError::BadLayerParameter { layer: li });
                }
                lengths(scale, Field::NormScale(li), width)?;
                lengths(offset, Field::NormOffset(li), width)?;
                for (index, w) in scale.iter().chain(offset.iter()).enumerate() {
                    if !w.is_finite() {
                        return Err(FormatError::NonFiniteWeight { layer: li, index });
                    }
                }
            }
            Layer::Tanh | Layer::Elu | Layer::Relu => {}
        }
    }
    Ok(width)
}

/// Validates linear layer `li` of either weight precision against the width before it and
/// returns its output width.
fn validate_linear(li: u8, width: usize, linear: LinearView<'_>) -> Result<usize, FormatError> {
    if linear.input as usize != width {
        return Err(FormatError::LayerDimMismatch {
            layer: li,
            expected: width,
            found: linear.input as usize,
        });
    }
    let out = dim("layer output width", linear.output)?;
    match linear.weights {
        Weights::F32(weights) => lengths(weights, Field::Weights(li), width * out)?,
        Weights::F16(weights) => {
            if weights.len() * 2 != weights.as_bytes().len() || weights.len() != width * out {
                return Err(FormatError::LengthMismatch {
                    field: Field::HalfWeights(li),
                    expected: width * out,
                    found: weights.len(),
                });
            }
        }
    }
    lengths(linear.bias, Field::Bias(li), out)?;
    for (index, w) in linear.weights.iter().chain(linear.bias.iter()).enumerate() {
        if !w.is_finite() {
            return Err(FormatError::NonFiniteWeight { layer: li, index });
        }
    }
    Ok(out)
}

fn objective_index(index: u8, objectives: usize) -> Result<usize, FormatError> {
    if (index as usize) < objectives {
        Ok(index as usize)
    } else {
        Err(FormatError::BadObjectiveIndex { index })
    }
}

fn dim(what: &'static str, value: u16) -> Result<usize, FormatError> {
    dim_usize(what, value as usize)
}

fn dim_usize(what: &'static str, value: usize) -> Result<usize, FormatError> {
    if value == 0 || value > MAX_WIDTH {
        Err(FormatError::BadDimension { what, value })
    } else {
        Ok(value)
    }
}

fn lengths(array: F32s<'_>, field: Field, expected: usize) -> Result<(), FormatError> {
    if !array.is_aligned() {
        return Err(FormatError::MisalignedArray { field });
    }
    if array.len() != expected {
        return Err(FormatError::LengthMismatch {
            field,
            expected,
            found: array.len(),
        });
    }
    Ok(())
}

/// Length check plus finiteness of every element.
fn floats(array: F32s<'_>, field: Field, expected: usize) -> Result<(), FormatError> {
    lengths(array, field, expected)?;
    match array.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(FormatError::NonFinite { field, index }),
        None => Ok(()),
    }
}
