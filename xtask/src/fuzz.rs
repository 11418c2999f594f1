//! `cargo xtask fuzz [--seconds N]`: runs the decoder fuzz target (`lp3-model-format/fuzz`)
//! with cargo-fuzz (installed on first use). cargo-fuzz needs nightly flags; the stable
//! toolchain accepts them with `RUSTC_BOOTSTRAP=1`, which is set for this command only.

use crate::cmd::{self, have, root, Error, Result};
use std::process::Command;

pub fn run(args: &[String]) -> Result {
    let seconds = match args {
        [] => 60,
        [flag, n] if flag == "--seconds" => n
            .parse::<u64>()
            .map_err(|_| Error::Usage(format!("--seconds takes a whole number, not {n:?}")))?,
        _ => return Err(Error::Usage("usage: cargo xtask fuzz [--seconds N]".into())),
    };
    if !have("cargo-fuzz") {
        cmd::run(cmd::cargo().args(["install", "cargo-fuzz", "--locked"]))?;
    }
    let dir = root().join("lp3-model-format");
    let corpus = dir.join("fuzz/corpus/decode");
    std::fs::create_dir_all(&corpus).map_err(|e| Error::Check(format!("{}: {e}", corpus.display())))?;
    // Seed the corpus with real model files so the fuzzer starts past the CRC check.
    for shape in ["tiny", "cartpole"] {
        let model = crate::firmware::reference_model(shape, 4)?;
        let _ = std::fs::copy(&model, corpus.join(format!("{shape}.lp3")));
    }
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(&dir).env("RUSTC_BOOTSTRAP", "1").args([
        "fuzz",
        "run",
        "decode",
        "--",
        &format!("-max_total_time={seconds}"),
    ]);
    cmd::run(&mut c)
}
