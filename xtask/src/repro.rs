//! `cargo xtask repro toy|cartpole|walker|quadruped`: the paper's Fig. 2 on the toy domains and the
//! MO-MPO-D set of policies, or its Table 1 rows for cartpole-swingup and walker-walk (runs
//! `lp3 repro …`, release build; report in `runs/repro-<what>/report.md`).

use crate::cmd::{self, Error, Result};

pub fn run(args: &[String]) -> Result {
    match args.first().map(String::as_str) {
        Some(what @ ("cartpole" | "walker" | "quadruped")) => {
            crate::setup::run()?;
            let mut c = cmd::release_bin("lp3-train", "lp3");
            c.args(["repro", what]);
            // lp3's defaults (100,000 learner steps; cartpole 3 seeds, walker 1); flags after
            // the name override them.
            if !args[1..].iter().any(|a| a == "--out") {
                c.args(["--out", &format!("runs/repro-{what}")]);
            }
            cmd::run(c.args(&args[1..]))
        }
        Some("toy") => cmd::run(
            cmd::release_bin("lp3-train", "lp3")
                .args(["repro", "toy"])
                .args(&args[1..]),
        ),
        _ => Err(Error::Usage(
            "usage: cargo xtask repro toy|cartpole|walker|quadruped [--steps N] [--seeds S] [--jobs J] [--out DIR]"
                .into(),
        )),
    }
}
