//! `cargo xtask repro toy`: the paper's Fig. 2 on the toy domains and the MO-MPO-D set of
//! policies (runs `lp3 repro toy`, release build; report in `runs/repro-toy/report.md`).

use crate::cmd::{self, Error, Result};

pub fn run(args: &[String]) -> Result {
    match args.first().map(String::as_str) {
        Some("toy") => cmd::run(
            cmd::release_bin("lp3-train", "lp3")
                .args(["repro", "toy"])
                .args(&args[1..]),
        ),
        _ => Err(Error::Usage(
            "usage: cargo xtask repro toy [--steps N] [--seeds S] [--jobs J] [--out DIR]".into(),
        )),
    }
}
