//! Why an evaluation or a preference was refused.

use core::fmt;

/// Why [`crate::Policy::act`] refused to produce an action.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum ActError {
    /// The observation slice has the wrong length.
    ObservationLength {
        /// The model's observation dimension.
        expected: usize,
        /// The slice's length.
        found: usize,
    },
    /// An observation value is NaN or infinite.
    NonFiniteObservation {
        /// Its index.
        index: usize,
    },
    /// The preference was built for a model with another number of objectives.
    PreferenceLength {
        /// The model's objective count.
        expected: usize,
        /// The preference's length.
        found: usize,
    },
    /// The caller's scratch buffer is smaller than [`crate::Policy::scratch_len`].
    ScratchTooSmall {
        /// Values needed.
        needed: usize,
        /// Values given.
        found: usize,
    },
    /// An output slice has the wrong length.
    OutputLength {
        /// The model's action dimension.
        expected: usize,
        /// The slice's length.
        found: usize,
    },
    /// The network produced NaN for this input (e.g. overflow from extreme observations);
    /// no action is written.
    NonFiniteNetworkOutput {
        /// Output index.
        index: usize,
    },
}

impl fmt::Display for ActError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ActError::ObservationLength { expected, found } => {
                write!(f, "observation has {found} values, the model needs {expected}")
            }
            ActError::NonFiniteObservation { index } => {
                write!(f, "observation[{index}] is not finite")
            }
            ActError::PreferenceLength { expected, found } => write!(
                f,
                "preference has {found} values, the model has {expected} objectives"
            ),
            ActError::ScratchTooSmall { needed, found } => {
                write!(f, "scratch has {found} values, evaluation needs {needed}")
            }
            ActError::OutputLength { expected, found } => {
                write!(f, "output has {found} slots, the action has {expected} values")
            }
            ActError::NonFiniteNetworkOutput { index } => {
                write!(f, "network output {index} is NaN for this input")
            }
        }
    }
}

/// Why a preference ε, or a percentile choice, was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum PreferenceError {
    /// The ε slice does not have one value per objective.
    Length {
        /// Objectives.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// An ε value is NaN or infinite.
    NonFinite {
        /// Objective index.
        objective: usize,
    },
    /// An ε value lies outside its learned distribution's support range.
    OutOfSupport {
        /// Objective index.
        objective: usize,
        /// The value.
        value: f32,
        /// Smallest support point.
        min: f32,
        /// Largest support point.
        max: f32,
    },
    /// A log-encoded ε value is not positive.
    NotPositive {
        /// Objective index.
        objective: usize,
    },
    /// A percentile is outside `[0, 1]` or NaN.
    BadPercentile {
        /// Objective index.
        objective: usize,
    },
    /// The objective has no learned distribution to take a percentile of.
    NoDistribution {
        /// Objective index.
        objective: usize,
    },
    /// No objective has this name.
    UnknownObjective,
}

impl fmt::Display for PreferenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PreferenceError::Length { expected, found } => write!(
                f,
                "preference has {found} values, the model has {expected} objectives"
            ),
            PreferenceError::NonFinite { objective } => {
                write!(f, "preference for objective {objective} is not finite")
            }
            PreferenceError::OutOfSupport {
                objective,
                value,
                min,
                max,
            } => write!(
                f,
                "preference {value} for objective {objective} is outside the learned support [{min}, {max}]"
            ),
            PreferenceError::NotPositive { objective } => write!(
                f,
                "preference for objective {objective} must be positive (log-encoded)"
            ),
            PreferenceError::BadPercentile { objective } => {
                write!(f, "percentile for objective {objective} must lie in [0, 1]")
            }
            PreferenceError::NoDistribution { objective } => {
                write!(f, "objective {objective} has no learned preference distribution")
            }
            PreferenceError::UnknownObjective => f.write_str("no objective has that name"),
        }
    }
}

/// Why [`crate::Policy::self_test`] failed.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SelfTestError {
    /// A golden case's stored preference was refused.
    Preference {
        /// Case index.
        case: usize,
        /// The reason.
        error: PreferenceError,
    },
    /// A golden case could not be evaluated.
    Act {
        /// Case index.
        case: usize,
        /// The reason.
        error: ActError,
    },
    /// A golden case produced different bits.
    Mismatch {
        /// Case index.
        case: usize,
        /// Action index.
        index: usize,
        /// Bits stored in the file.
        expected: u32,
        /// Bits computed here.
        found: u32,
    },
}

impl fmt::Display for SelfTestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SelfTestError::Preference { case, error } => {
                write!(f, "golden case {case}: preference refused: {error}")
            }
            SelfTestError::Act { case, error } => write!(f, "golden case {case}: {error}"),
            SelfTestError::Mismatch {
                case,
                index,
                expected,
                found,
            } => write!(
                f,
                "golden case {case}: action[{index}] is {found:#010x}, the file expects {expected:#010x}"
            ),
        }
    }
}

impl core::error::Error for ActError {}
impl core::error::Error for PreferenceError {}
impl core::error::Error for SelfTestError {}
