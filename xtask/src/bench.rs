//! `cargo xtask bench runtime|learner|env`. runtime: per-inference latency of lp3-runtime beside candle, a plain
//! nalgebra version, and two physical bounds measured on this machine (see `bench/`).
//! learner: updates/s and the E-step FLOP rate (see `lp3-train/benches/learner.rs`).
//! env: Control Suite steps/s beside a raw `mj_step` loop and dm_control (`lp3-env/benches/env.rs`).

use crate::cmd::{self, Error, Result};

pub fn run(args: &[String]) -> Result {
    match args.first().map(String::as_str) {
        Some("runtime") => cmd::run(cmd::cargo().env("RAYON_NUM_THREADS", "1").args([
            "bench",
            "--manifest-path",
            "bench/Cargo.toml",
            "--bench",
            "runtime",
        ])),
        Some("learner") => cmd::run(cmd::cargo().args(["bench", "-p", "lp3-train", "--bench", "learner"])),
        Some("env") => {
            crate::setup::run()?;
            cmd::run(cmd::cargo().args(["bench", "-p", "lp3-env", "--bench", "env"]))
        }
        _ => Err(Error::Usage(
            "usage: cargo xtask bench runtime|learner|env".into(),
        )),
    }
}
