//! Host conformance runner: `lp3-conformance MODEL.lp3`. Validates the model, runs its golden
//! self-test and prints `self-test: N cases bit-exact` (exit 0) or the first mismatch (exit 1).
//! The same check as the firmware's, built for x86_64 and aarch64 by the cross-target tests.

use lp3_runtime::Policy;
use std::process::ExitCode;

fn main() -> ExitCode {
    let bytes = match lp3_tests::model_from_args("lp3-conformance MODEL.lp3") {
        Ok(b) => b,
        Err(code) => return code,
    };
    let policy = Policy::from_bytes(&bytes).expect("validated by model_from_args");
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    match policy.self_test(&mut scratch, &mut out) {
        Ok(n) => {
            println!("self-test: {n} cases bit-exact on {}", std::env::consts::ARCH);
            ExitCode::SUCCESS
        }
        Err(e) => {
            println!("self-test FAILED: {e}");
            ExitCode::from(1)
        }
    }
}
