//! The model's fields, in file order. See the crate documentation for the specification.

use crate::array::{F16s, F32s};
use crate::constraint::Constraint;
use crate::error::Field;
use crate::{MAX_LAYERS, MAX_OBJECTIVES};
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// A whole policy artifact, borrowed from the file's bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model<'a> {
    /// The objectives, task ones and constrained ones, in the order every per-objective array
    /// (preferences, returns) uses.
    #[serde(borrow)]
    pub objectives: Vec<Objective<'a>, MAX_OBJECTIVES>,
    /// What the policy observes and how observations are normalized.
    #[serde(borrow)]
    pub observation: ObservationSpec<'a>,
    /// What the preference means, what was learned, and how it enters the network.
    #[serde(borrow)]
    pub preference: PreferenceSpec<'a>,
    /// The feed-forward network from input features to head parameters.
    #[serde(borrow)]
    pub network: Network<'a>,
    /// How the network's outputs define the Gaussian policy.
    #[serde(borrow)]
    pub head: GaussianHead<'a>,
    /// Action dimension, bounds and clipping rule.
    #[serde(borrow)]
    pub action: ActionSpec<'a>,
    /// Cases computed by the reference runtime at export, for bit-exact self-tests.
    #[serde(borrow)]
    pub golden: GoldenCases<'a>,
    /// Where the policy came from.
    #[serde(borrow)]
    pub provenance: Provenance<'a>,
    /// What certifying the learned distributions found (version 4). Written after the body's
    /// other fields, only in version-4 files; a file of an earlier version reads as
    /// [`Certification::NotChecked`].
    #[serde(skip)]
    pub certification: Certification,
}

/// One named objective.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Objective<'a> {
    /// Name, as the task declares it (e.g. `task`, `balance_velocity`, `r2`).
    pub name: &'a str,
    /// Task objective or constrained objective.
    pub role: Role,
}

/// The role of an objective in the constrained multi-objective problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Role {
    /// Maximized.
    Task,
    /// Carries a constraint on its expected return.
    Constrained(Constraint),
}

/// The observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObservationSpec<'a> {
    /// Number of observation values.
    pub dim: u16,
    /// One name per line, in order; empty when unknown.
    pub names: &'a str,
    /// Per-dimension offset subtracted before scaling.
    #[serde(borrow)]
    pub offset: F32s<'a>,
    /// Per-dimension scale applied after the offset: `x = (obs - offset) * scale`.
    #[serde(borrow)]
    pub scale: F32s<'a>,
}

/// What the preference ε means for this policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PreferenceKind {
    /// Linear-scalarization weights: the policy maximizes `Σ ε_k Q_k` (LP3[LS]).
    ScalarizationWeights,
    /// MO-MPO KL bounds: larger `ε_k` gives objective `k` more influence (LP3[MO-MPO(-D)]).
    KlBounds,
}

/// The preference part of the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreferenceSpec<'a> {
    /// What ε means.
    pub kind: PreferenceKind,
    /// One ε per objective: the learned preference for single-preference policies, and the value
    /// used for objectives without a distribution otherwise.
    #[serde(borrow)]
    pub base: F32s<'a>,
    /// Learned distributions p(ε_k), at most one per objective; empty for single-preference
    /// policies.
    #[serde(borrow)]
    pub distributions: Vec<PreferenceDistribution<'a>, MAX_OBJECTIVES>,
    /// The ε components the network takes as input, in input order after the observation.
    pub inputs: Vec<PreferenceInput, MAX_OBJECTIVES>,
}

/// A learned categorical distribution over one objective's preference value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PreferenceDistribution<'a> {
    /// Index of the objective this distribution is over.
    pub objective: u8,
    /// Support points, strictly increasing.
    #[serde(borrow)]
    pub support: F32s<'a>,
    /// Probability of each support point; non-negative, summing to 1.
    #[serde(borrow)]
    pub probabilities: F32s<'a>,
}

/// How one ε component is turned into a network input feature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PreferenceInput {
    /// Index of the objective whose ε this is.
    pub objective: u8,
    /// Transform applied first.
    pub encoding: PreferenceEncoding,
    /// Subtracted after the transform.
    pub offset: f32,
    /// Multiplied after the offset: `feature = (g(ε) - offset) * scale`.
    pub scale: f32,
}

/// The transform `g` of a preference input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PreferenceEncoding {
    /// `g(ε) = ε`.
    Linear,
    /// `g(ε) = ln ε` (`libm::logf`); requires ε > 0.
    Log,
}

/// A feed-forward network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Network<'a> {
    /// Layers applied in order to the input features.
    #[serde(borrow)]
    pub layers: Vec<Layer<'a>, MAX_LAYERS>,
}

/// One layer of the network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Layer<'a> {
    /// `y_j = b_j + Σ_i x_i W[i][j]`, summed for `i` ascending, starting from the bias.
    Linear {
        /// Input width.
        input: u16,
        /// Output width.
        output: u16,
        /// `input × output` values, input-major: `W[i][j]` at `i * output + j`.
        #[serde(borrow)]
        weights: F32s<'a>,
        /// `output` values.
        #[serde(borrow)]
        bias: F32s<'a>,
    },
    /// Layer normalization over the whole vector, then an elementwise affine map.
    LayerNorm {
        /// Width.
        dim: u16,
        /// Added to the variance before the square root; must be positive.
        epsilon: f32,
        /// `dim` values.
        #[serde(borrow)]
        scale: F32s<'a>,
        /// `dim` values.
        #[serde(borrow)]
        offset: F32s<'a>,
    },
    /// `libm::tanhf` elementwise.
    Tanh,
    /// `x > 0 ? x : libm::expm1f(x)` elementwise.
    Elu,
    /// `x > 0 ? x : 0` elementwise.
    Relu,
    /// [`Layer::Linear`] with its weights stored as IEEE 754 binary16 (format version 3): each
    /// weight is widened exactly to `f32` before its multiply, so the evaluation order and
    /// arithmetic are those of `Linear` on the widened weights.
    LinearF16 {
        /// Input width.
        input: u16,
        /// Output width.
        output: u16,
        /// `input × output` binary16 values, input-major: `W[i][j]` at `i * output + j`.
        #[serde(borrow)]
        weights: F16s<'a>,
        /// `output` values (`f32`).
        #[serde(borrow)]
        bias: F32s<'a>,
    },
}

/// A linear layer of either weight precision ([`Layer::Linear`] or [`Layer::LinearF16`]),
/// borrowed from the file like the layer itself: `y_j = b_j + Σ_i x_i W[i][j]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearView<'a> {
    /// Input width.
    pub input: u16,
    /// Output width.
    pub output: u16,
    /// `input × output` values, input-major: `W[i][j]` at `i * output + j`.
    pub weights: Weights<'a>,
    /// `output` values.
    pub bias: F32s<'a>,
}

/// A linear layer's weights, in the precision the file stores them in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Weights<'a> {
    /// `f32` weights ([`Layer::Linear`]).
    F32(F32s<'a>),
    /// binary16 weights ([`Layer::LinearF16`]).
    F16(F16s<'a>),
}

impl<'a> Weights<'a> {
    /// Iterates over the weights in order as `f32`, binary16 ones widened exactly: the values
    /// of [`F32s::iter`] or [`F16s::iter`].
    #[inline]
    pub fn iter(&self) -> WeightIter<'a> {
        match *self {
            Weights::F32(w) => WeightIter {
                rest: w.as_bytes(),
                half: false,
            },
            Weights::F16(w) => WeightIter {
                rest: w.as_bytes(),
                half: true,
            },
        }
    }
}

/// Iterator over the values of a [`Weights`], as `f32`.
#[derive(Debug, Clone)]
pub struct WeightIter<'a> {
    rest: &'a [u8],
    half: bool,
}

impl Iterator for WeightIter<'_> {
    type Item = f32;
    #[inline]
    fn next(&mut self) -> Option<f32> {
        if self.half {
            let (bits, rest) = self.rest.split_first_chunk::<2>()?;
            self.rest = rest;
            Some(crate::half::f16_to_f32(u16::from_le_bytes(*bits)))
        } else {
            let (word, rest) = self.rest.split_first_chunk::<4>()?;
            self.rest = rest;
            Some(f32::from_le_bytes(*word))
        }
    }

    #[inline]
    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.rest.len() / if self.half { 2 } else { 4 };
        (n, Some(n))
    }
}

impl ExactSizeIterator for WeightIter<'_> {}

impl<'a> Layer<'a> {
    /// The layer as a [`LinearView`] when it is linear, whatever its weights' precision;
    /// `None` for normalization and activation layers.
    #[inline]
    pub const fn linear(&self) -> Option<LinearView<'a>> {
        let (input, output, weights, bias) = match *self {
            Layer::Linear {
                input,
                output,
                weights,
                bias,
            } => (input, output, Weights::F32(weights), bias),
            Layer::LinearF16 {
                input,
                output,
                weights,
                bias,
            } => (input, output, Weights::F16(weights), bias),
            Layer::LayerNorm { .. } | Layer::Tanh | Layer::Elu | Layer::Relu => return None,
        };
        Some(LinearView {
            input,
            output,
            weights,
            bias,
        })
    }
}

/// The Gaussian policy head.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GaussianHead<'a> {
    /// The network outputs `action_dim` means; the standard deviation is `exp(log_std)`,
    /// independent of the state.
    FixedLogStd {
        /// `action_dim` values.
        #[serde(borrow)]
        log_std: F32s<'a>,
    },
    /// The network outputs `2 × action_dim` values: means, then raw scales `s` with
    /// `std = softplus(s) * init_scale / softplus(0) + min_scale` (Acme's head).
    StateDependentScale {
        /// Standard deviation at `s = 0`, minus `min_scale`.
        init_scale: f32,
        /// Lower bound of the standard deviation.
        min_scale: f32,
    },
}

/// The action vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionSpec<'a> {
    /// Number of action values.
    pub dim: u16,
    /// Per-dimension lower bound.
    #[serde(borrow)]
    pub low: F32s<'a>,
    /// Per-dimension upper bound.
    #[serde(borrow)]
    pub high: F32s<'a>,
    /// How the Gaussian mean becomes an action within the bounds.
    pub clip: ClipRule,
}

/// How a mean becomes a bounded action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClipRule {
    /// `a = min(max(mean, low), high)`.
    Clamp,
    /// `a = low + (tanh(mean) + 1) * 0.5 * (high - low)`, then clamped against rounding.
    TanhRescale,
}

/// Golden cases: inputs and the exact expected action bits.
///
/// `cases` holds `count` records of `obs_dim + objectives + action_dim` little-endian 32-bit
/// words: the observation (f32), the full preference ε (f32, one per objective), and the
/// expected action as raw `f32` bit patterns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GoldenCases<'a> {
    /// Number of records.
    pub count: u32,
    /// The records.
    #[serde(borrow)]
    pub cases: F32s<'a>,
}

/// Where a policy came from. No wall-clock time, so one training gives one byte string.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Provenance<'a> {
    /// Task name.
    pub task: &'a str,
    /// Algorithm name (`ls`, `mo-mpo`, `mo-mpo-d`, or `reference` for synthetic policies).
    pub algorithm: &'a str,
    /// Training seed.
    pub seed: u64,
    /// Environment steps trained.
    pub training_steps: u64,
    /// Version of the program that wrote the file.
    pub trainer_version: &'a str,
}

/// Whether the learned distributions were checked before export, and what was found: each
/// support point's policy run for some episodes, and only the points whose constraints held
/// by a margin of `confidence` standard errors of those episodes keep their probability.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum Certification {
    /// Not checked: a single-preference policy, a run with certification off, or a file written
    /// before version 4.
    #[default]
    NotChecked,
    /// Every distribution's probability sits on support points that held the margin: every
    /// percentile of the dial selects such a point.
    Held(CertificationCheck),
    /// Some distribution had no point with learned probability that held the margin: the file
    /// carries its p(ε) as learned, and the dial is not certified.
    Failed(CertificationCheck),
}

/// The check behind a [`Certification`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CertificationCheck {
    /// Episodes run at each support point (at least 1).
    pub episodes: u16,
    /// The margin, in standard errors of those episodes' mean (0: on the mean; finite, ≥ 0).
    pub confidence: f32,
    /// Support points, over all distributions, whose constraints held by the margin.
    pub points_held: u16,
    /// Support points checked: every point of every distribution.
    pub points: u16,
}

impl Certification {
    /// True when the margin held ([`Certification::Held`]).
    pub const fn certified(&self) -> bool {
        matches!(self, Certification::Held(_))
    }

    /// The name lp3's tools print for it: `not_checked`, `held` or `failed`.
    pub const fn name(&self) -> &'static str {
        match self {
            Certification::NotChecked => "not_checked",
            Certification::Held(_) => "held",
            Certification::Failed(_) => "failed",
        }
    }

    /// The check, when there was one.
    pub const fn check(&self) -> Option<&CertificationCheck> {
        match self {
            Certification::NotChecked => None,
            Certification::Held(c) | Certification::Failed(c) => Some(c),
        }
    }
}

impl PreferenceKind {
    /// The name lp3's tools print for it (ONNX metadata, the Python package).
    pub const fn name(self) -> &'static str {
        match self {
            PreferenceKind::ScalarizationWeights => "scalarization_weights",
            PreferenceKind::KlBounds => "kl_bounds",
        }
    }
}

impl PreferenceEncoding {
    /// The name lp3's tools print for it.
    pub const fn name(self) -> &'static str {
        match self {
            PreferenceEncoding::Linear => "linear",
            PreferenceEncoding::Log => "log",
        }
    }
}

impl GaussianHead<'_> {
    /// The name lp3's tools print for the head's kind.
    pub const fn name(&self) -> &'static str {
        match self {
            GaussianHead::FixedLogStd { .. } => "fixed_log_std",
            GaussianHead::StateDependentScale { .. } => "state_dependent_scale",
        }
    }
}

impl ClipRule {
    /// The name lp3's tools print for it.
    pub const fn name(self) -> &'static str {
        match self {
            ClipRule::Clamp => "clamp",
            ClipRule::TanhRescale => "tanh_rescale",
        }
    }
}

impl<'a> Model<'a> {
    /// The oldest format version that holds this model: 4 with a certification record, 3 with
    /// binary16 weights, else 2.
    pub fn needed_version(&self) -> u16 {
        if self.certification != Certification::NotChecked {
            4
        } else if self.has_f16_weights() {
            3
        } else {
            2
        }
    }

    /// True when a layer stores binary16 weights (which needs format version 3).
    pub fn has_f16_weights(&self) -> bool {
        self.network
            .layers
            .iter()
            .any(|l| matches!(l, Layer::LinearF16 { .. }))
    }

    /// Visits every float array in file order, naming each one. Decoding uses it to bind the
    /// arrays to the data section; encoding uses it to lay the data section out.
    pub fn for_each_array_mut<E>(
        &mut self,
        mut f: impl FnMut(Field, &mut F32s<'a>) -> Result<(), E>,
    ) -> Result<(), E> {
        f(Field::ObservationOffset, &mut self.observation.offset)?;
        f(Field::ObservationScale, &mut self.observation.scale)?;
        f(Field::PreferenceBase, &mut self.preference.base)?;
        for (i, d) in self.preference.distributions.iter_mut().enumerate() {
            f(Field::PreferenceSupport(i as u8), &mut d.support)?;
            f(Field::PreferenceProbabilities(i as u8), &mut d.probabilities)?;
        }
        for (i, layer) in self.network.layers.iter_mut().enumerate() {
            let i = i as u8;
            match layer {
                Layer::Linear { weights, bias, .. } => {
                    f(Field::Weights(i), weights)?;
                    f(Field::Bias(i), bias)?;
                }
                Layer::LinearF16 { weights, bias, .. } => {
                    f(Field::HalfWeights(i), weights.raw_mut())?;
                    f(Field::Bias(i), bias)?;
                }
                Layer::LayerNorm { scale, offset, .. } => {
                    f(Field::NormScale(i), scale)?;
                    f(Field::NormOffset(i), offset)?;
                }
                Layer::Tanh | Layer::Elu | Layer::Relu => {}
            }
        }
        if let GaussianHead::FixedLogStd { log_std } = &mut self.head {
            f(Field::LogStd, log_std)?;
        }
        f(Field::ActionLow, &mut self.action.low)?;
        f(Field::ActionHigh, &mut self.action.high)?;
        f(Field::GoldenCases, &mut self.golden.cases)
    }
}
