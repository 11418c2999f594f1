//! # lp3-tests
//!
//! The crate that holds the lp3 crates together: reference policies with deterministic
//! pseudo-random weights, golden-case generation through `lp3-runtime`, and the end-to-end
//! tests in `tests/` (bit equality across targets, hostile files, the README's example).
#![doc = ""]
#![doc = include_str!("../../README.md")]

pub mod golden;
pub mod reference;
pub mod rng;
