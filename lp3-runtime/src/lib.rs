//! # lp3-runtime
//!
//! Evaluates a policy π(a|s,ε) stored in an [`lp3_model_format`] file: deterministically,
//! bit for bit the same on every target, with no heap and no panic path.
//!
//! * [`Policy`] wraps a validated model that borrows the file's bytes (weights are read in
//!   place, e.g. from flash). After [`Policy::from_bytes`] succeeds, evaluation cannot fail for
//!   a shape reason: only bad *inputs* (wrong length, NaN) are refused, with an [`ActError`].
//! * [`Policy::act`] writes the deterministic action: the Gaussian mean, brought within the
//!   action bounds by the model's clip rule. Scratch space is the caller's
//!   ([`Policy::scratch_len`] values), so nothing is allocated.
//! * [`Preference`] is a validated ε; [`PreferenceSelector`] picks ε from percentiles of the
//!   learned p(ε) and can be moved between two control steps.
//! * [`Policy::self_test`] re-evaluates the golden cases written at export and reports the
//!   first bit that differs.
//! * With the `nalgebra` feature, `nalgebra::SizedPolicy` takes `SVector` observations and
//!   gives `SVector` actions, their sizes checked against the file when it is made.
//!
//! The operation order of every kernel is part of the format specification (see
//! `lp3_model_format`, section "Evaluation"). `tanh`, `expm1`, `exp`, `log`, `sqrt` come from
//! the pure-Rust `libm` crate; no `f64` and no fused multiply-add is used.
//!
//! ```
//! use lp3_runtime::{ActError, Policy};
//!
//! /// One control step: 90th-percentile preference on objective 1, action into `action`.
//! fn control_step(model: &Policy<'_>, obs: &[f32], action: &mut [f32]) -> Result<(), ActError> {
//!     let mut scratch = [0.0f32; 1024];                 // >= model.scratch_len(), checked
//!     let mut selector = model.selector();              // medians of the learned p(ε)
//!     selector.set_percentile(1, 0.9).ok();             // move objective 1 to its 90th percentile
//!     model.act(obs, selector.preference(), &mut scratch, action)
//! }
//! ```
#![cfg_attr(not(test), no_std)]
// No `unsafe` on any target but bare-metal hard-float Arm, where one assembly kernel
// (`kernels/m4f.rs`) is the only exception.
#![cfg_attr(
    not(all(
        target_arch = "arm",
        target_abi = "eabihf",
        target_os = "none",
        not(feature = "portable-kernels")
    )),
    forbid(unsafe_code)
)]
#![cfg_attr(
    all(
        target_arch = "arm",
        target_abi = "eabihf",
        target_os = "none",
        not(feature = "portable-kernels")
    ),
    deny(unsafe_code)
)]
#![warn(missing_docs)]

pub mod error;
pub mod kernels;
#[cfg(feature = "nalgebra")]
pub mod nalgebra;
pub mod policy;
pub mod preference;
pub mod summary;

pub use error::{ActError, PreferenceError, SelfTestError};
pub use lp3_model_format as format;
pub use policy::Policy;
pub use preference::{percentile_index, percentile_point, Preference, PreferenceSelector};
