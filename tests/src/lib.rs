//! # lp3-tests
//!
//! The crate that holds the lp3 crates together: reference policies with deterministic
//! pseudo-random weights, golden-case generation through `lp3-runtime`, and the end-to-end
//! tests in `tests/` (bit equality across targets, hostile files, the README's example).
#![doc = ""]
#![doc = include_str!("../../README.md")]

pub mod golden;
pub mod pil_firmware;
pub mod redis_server;
pub mod reference;
pub mod rng;

/// For the small host tools: reads the model file named by the first argument and validates
/// it, or prints a one-line error (usage, unreadable, invalid) and gives exit status 2.
pub fn model_from_args(usage: &str) -> Result<Vec<u8>, std::process::ExitCode> {
    let fail = |message: String| {
        eprintln!("{message}");
        std::process::ExitCode::from(2)
    };
    let path = std::env::args()
        .nth(1)
        .ok_or_else(|| fail(format!("usage: {usage}")))?;
    let bytes = std::fs::read(&path).map_err(|e| fail(format!("cannot read {path}: {e}")))?;
    lp3_runtime::Policy::from_bytes(&bytes).map_err(|e| fail(format!("{path}: {e}")))?;
    Ok(bytes)
}
