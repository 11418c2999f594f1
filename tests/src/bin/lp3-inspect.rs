//! `lp3-inspect MODEL.lp3`: prints what a model file holds and runs its golden self-test.
//! A bad file gets a one-line error and exit status 2.

use lp3_runtime::Policy;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: lp3-inspect MODEL.lp3");
        return ExitCode::from(2);
    };
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: cannot read {path}: {e}");
            return ExitCode::from(2);
        }
    };
    let policy = match Policy::from_bytes(&bytes) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {path}: {e}");
            return ExitCode::from(2);
        }
    };
    println!("file          {path} ({} bytes)", bytes.len());
    println!("{}", policy.summary());
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; policy.action_dim()];
    match policy.self_test(&mut scratch, &mut out) {
        Ok(n) => {
            println!("self-test     {n} golden cases bit-exact");
            ExitCode::SUCCESS
        }
        Err(e) => {
            println!("self-test     FAILED: {e}");
            ExitCode::from(1)
        }
    }
}
