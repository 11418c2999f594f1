//! Why a model file was refused.

use core::fmt;

/// Which part of a model a [`FormatError`] is about.
///
/// Used by errors that can arise in several places, so that the message names the field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Field {
    /// `observation.offset`
    ObservationOffset,
    /// `observation.scale`
    ObservationScale,
    /// `preference.base`
    PreferenceBase,
    /// `preference.distributions[i].support`
    PreferenceSupport(u8),
    /// `preference.distributions[i].probabilities`
    PreferenceProbabilities(u8),
    /// `network.layers[i]` weights
    Weights(u8),
    /// `network.layers[i]` bias
    Bias(u8),
    /// `network.layers[i]` binary16 weights (a `LinearF16` layer)
    HalfWeights(u8),
    /// `network.layers[i]` layer-norm scale
    NormScale(u8),
    /// `network.layers[i]` layer-norm offset
    NormOffset(u8),
    /// `head.log_std`
    LogStd,
    /// `action.low`
    ActionLow,
    /// `action.high`
    ActionHigh,
    /// `golden.cases`
    GoldenCases,
}

impl Field {
    /// Bytes per element of the array this field names: 2 for binary16 weights, 4 otherwise.
    pub const fn element_bytes(self) -> usize {
        match self {
            Field::HalfWeights(_) => 2,
            _ => 4,
        }
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Field::ObservationOffset => f.write_str("observation.offset"),
            Field::ObservationScale => f.write_str("observation.scale"),
            Field::PreferenceBase => f.write_str("preference.base"),
            Field::PreferenceSupport(i) => write!(f, "preference.distributions[{i}].support"),
            Field::PreferenceProbabilities(i) => {
                write!(f, "preference.distributions[{i}].probabilities")
            }
            Field::Weights(i) => write!(f, "network.layers[{i}].weights"),
            Field::Bias(i) => write!(f, "network.layers[{i}].bias"),
            Field::HalfWeights(i) => write!(f, "network.layers[{i}].weights (f16)"),
            Field::NormScale(i) => write!(f, "network.layers[{i}].scale"),
            Field::NormOffset(i) => write!(f, "network.layers[{i}].offset"),
            Field::LogStd => f.write_str("head.log_std"),
            Field::ActionLow => f.write_str("action.low"),
            Field::ActionHigh => f.write_str("action.high"),
            Field::GoldenCases => f.write_str("golden.cases"),
        }
    }
}

/// Every reason a model file can be refused, by phase: framing, then parsing, then validation.
///
/// A file that decodes without one of these errors can be evaluated by `lp3-runtime` without any
/// shape error.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum FormatError {
    /// The file is shorter than the fixed header and CRC trailer (16 bytes).
    Truncated {
        /// Bytes present.
        len: usize,
    },
    /// The first four bytes are not `LP3M`.
    BadMagic {
        /// The four bytes found.
        found: [u8; 4],
    },
    /// The format version is not one this reader understands.
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
        /// The newest version this reader supports (it reads every version from
        /// [`crate::OLDEST_VERSION`] to this one).
        supported: u16,
    },
    /// Header flags must be zero in this version.
    UnknownFlags {
        /// Flags found.
        found: u16,
    },
    /// The CRC-32 trailer does not match the file's contents.
    BadCrc {
        /// CRC stored in the file.
        stored: u32,
        /// CRC computed over the file.
        computed: u32,
    },
    /// The postcard body could not be parsed (truncated, bad varint, bad enum tag, bad UTF-8,
    /// or a list longer than this reader's fixed capacity).
    BadBody,
    /// The header's body length points past the end of the file.
    BadBodyLength {
        /// Body length in the header.
        body_len: usize,
    },
    /// The padding between body and data section is not all zero.
    BadPadding,
    /// An array's span lies outside the data section.
    ArrayOutOfBounds {
        /// Which array.
        field: Field,
    },
    /// The model is too large to encode (a length over 4 GiB).
    TooLarge,
    /// The certification record contradicts the model: a record without distributions, a
    /// point count other than the supports' total, more points held than checked, a held
    /// certificate with no point held, no episodes, or a margin that is negative or not finite.
    BadCertification,
    /// The postcard body parsed but bytes remain after it.
    TrailingBytes {
        /// Number of bytes left over.
        count: usize,
    },
    /// A float array's byte length is not a multiple of its element size (4, or 2 for binary16
    /// weights), or its offset is not a multiple of
    /// [`crate::DATA_ALIGN`].
    MisalignedArray {
        /// Which array.
        field: Field,
    },
    /// An array has the wrong number of elements.
    LengthMismatch {
        /// Which array.
        field: Field,
        /// Elements required.
        expected: usize,
        /// Elements found.
        found: usize,
    },
    /// A value that must be finite is NaN or infinite.
    NonFinite {
        /// Which array.
        field: Field,
        /// Element index.
        index: usize,
    },
    /// A network weight or bias is NaN or infinite.
    NonFiniteWeight {
        /// Layer index.
        layer: u8,
        /// Element index within the layer's weights (then bias).
        index: usize,
    },
    /// A layer's input width does not match the previous layer's output width.
    LayerDimMismatch {
        /// Layer index.
        layer: u8,
        /// Width the layer must accept.
        expected: usize,
        /// Width the layer declares.
        found: usize,
    },
    /// A dimension is zero or larger than [`crate::MAX_WIDTH`].
    BadDimension {
        /// What the dimension is of.
        what: &'static str,
        /// The dimension.
        value: usize,
    },
    /// The network has no layers.
    EmptyNetwork,
    /// The network's output width does not match what the Gaussian head needs.
    HeadDimMismatch {
        /// Width required (action dim, or twice that for a state-dependent scale).
        expected: usize,
        /// Network output width.
        found: usize,
    },
    /// No objective, or more than [`crate::MAX_OBJECTIVES`].
    BadObjectiveCount {
        /// Count found.
        count: usize,
    },
    /// No objective has the `Task` role.
    NoTaskObjective,
    /// A constraint's thresholds are not finite, or an interval has `lo > hi`.
    BadConstraint {
        /// Objective index.
        objective: u8,
    },
    /// An objective index points past the objective list.
    BadObjectiveIndex {
        /// The index.
        index: u8,
    },
    /// Two preference distributions (or two preference inputs) name the same objective.
    DuplicateObjective {
        /// The objective index.
        index: u8,
    },
    /// A preference distribution is invalid: empty support, unsorted support, negative
    /// probability, or probabilities that do not sum to 1 within [`crate::PROBABILITY_TOLERANCE`].
    BadDistribution {
        /// Objective index of the distribution.
        objective: u8,
    },
    /// A preference value is out of range (non-positive where a log encoding is used).
    BadPreference {
        /// Objective index.
        objective: u8,
    },
    /// An action bound has `low > high`.
    BadActionBounds {
        /// Action dimension.
        index: usize,
    },
    /// A layer kind that the file's format version does not have (binary16 weights in a file
    /// older than version 3).
    LayerNeedsNewerVersion {
        /// Layer index.
        layer: u8,
        /// The file's version.
        version: u16,
        /// The first version with this layer kind.
        needs: u16,
    },
    /// A layer parameter is out of range (e.g. a layer-norm epsilon that is not positive).
    BadLayerParameter {
        /// Layer index.
        layer: u8,
    },
    /// Observation names are given but their count is not the observation dimension.
    BadObservationNames {
        /// Names found.
        found: usize,
    },
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use FormatError::*;
        match *self {
            Truncated { len } => write!(f, "file truncated: {len} bytes, need at least 16"),
            BadBodyLength { body_len } => {
                write!(f, "header says the body is {body_len} bytes, past the end of the file")
            }
            BadPadding => f.write_str("padding before the data section is not zero"),
            ArrayOutOfBounds { field } => write!(f, "{field}: span lies outside the data section"),
            TooLarge => f.write_str("model too large to encode (over 4 GiB)"),
            BadMagic { found } => write!(f, "bad magic {found:02x?}: not an lp3 model file"),
            UnsupportedVersion { found, supported } => write!(
                f,
                "unsupported format version {found} (this reader supports versions {} to {supported})",
                crate::OLDEST_VERSION
            ),
            UnknownFlags { found } => write!(f, "unknown header flags {found:#06x}"),
            BadCrc { stored, computed } => write!(
                f,
                "CRC mismatch: file says {stored:#010x}, contents give {computed:#010x} (corrupted file)"
            ),
            BadBody => f.write_str("model body could not be parsed (truncated or malformed)"),
            BadCertification => f.write_str("certification record does not match the model's distributions"),
            TrailingBytes { count } => write!(f, "{count} unexpected bytes after the model body"),
            MisalignedArray { field } => {
                write!(f, "{field}: offset or byte length is not aligned")
            }
            LengthMismatch {
                field,
                expected,
                found,
            } => write!(f, "{field}: expected {expected} values, found {found}"),
            NonFinite { field, index } => write!(f, "{field}[{index}] is not finite"),
            NonFiniteWeight { layer, index } => {
                write!(f, "layer {layer}: parameter {index} is not finite")
            }
            LayerDimMismatch {
                layer,
                expected,
                found,
            } => write!(
                f,
                "layer {layer}: input width {found} does not match the previous width {expected}"
            ),
            BadDimension { what, value } => write!(
                f,
                "{what} is {value}; it must be between 1 and {}",
                crate::MAX_WIDTH
            ),
            EmptyNetwork => f.write_str("network has no layers"),
            HeadDimMismatch { expected, found } => write!(
                f,
                "network outputs {found} values but the Gaussian head needs {expected}"
            ),
            BadObjectiveCount { count } => write!(
                f,
                "{count} objectives; a model needs between 1 and {}",
                crate::MAX_OBJECTIVES
            ),
            NoTaskObjective => f.write_str("no objective has the task role"),
            BadConstraint { objective } => {
                write!(f, "objective {objective}: constraint thresholds are invalid")
            }
            BadObjectiveIndex { index } => write!(f, "objective index {index} out of range"),
            DuplicateObjective { index } => {
                write!(f, "objective {index} is named twice in the preference spec")
            }
            BadDistribution { objective } => write!(
                f,
                "objective {objective}: preference distribution is invalid (empty or unsorted support, or probabilities not non-negative summing to 1)"
            ),
            BadPreference { objective } => {
                write!(f, "objective {objective}: preference value out of range")
            }
            BadActionBounds { index } => write!(f, "action dimension {index}: low > high"),
            BadLayerParameter { layer } => write!(f, "layer {layer}: parameter out of range"),
            LayerNeedsNewerVersion {
                layer,
                version,
                needs,
            } => write!(
                f,
                "layer {layer} has binary16 weights, which need format version {needs}; the file says {version}"
            ),
            BadObservationNames { found } => write!(
                f,
                "{found} observation names given, which is not the observation dimension"
            ),
        }
    }
}

impl core::error::Error for FormatError {}
