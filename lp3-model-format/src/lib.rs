#![doc = include_str!("../FORMAT.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod array;
pub mod constraint;
pub mod container;
pub mod error;
pub mod half;
pub mod schema;
pub mod validate;

#[cfg(feature = "alloc")]
pub use array::{f16_bytes, f32_bytes};
pub use array::{F16s, F32s};
pub use constraint::{Bounds, Constraint, ConstraintKind, ReturnUnit};
#[cfg(feature = "alloc")]
pub use container::encode;
pub use container::{decode, CRC, CRC_LEN, DATA_ALIGN, FORMAT_VERSION, HEADER_LEN, MAGIC, OLDEST_VERSION};
pub use error::{Field, FormatError};
pub use schema::*;
pub use validate::validate;

/// Most objectives a model can have (task and constrained together).
pub const MAX_OBJECTIVES: usize = 8;
/// Most intervals a union-of-intervals constraint can have.
pub const MAX_INTERVALS: usize = 4;
/// Most layers a network can have (linear, norm and activation layers each count).
pub const MAX_LAYERS: usize = 16;
/// Largest width of any vector: observation, action, or a layer's output.
pub const MAX_WIDTH: usize = 4096;
/// How far the probabilities of a preference distribution may sum away from 1.
pub const PROBABILITY_TOLERANCE: f32 = 1e-4;
