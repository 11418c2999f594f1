//! `cargo xtask test`: the project's test command (README; `.ci/run` calls it).

use crate::cmd::{self, root, Result};
use crate::firmware;
use std::process::Command;

pub fn run() -> Result {
    crate::setup::run()?;
    cmd::run(cmd::cargo().args(["fmt", "--all", "--check"]))?;
    for manifest in [
        "firmware-example/Cargo.toml",
        "bench/Cargo.toml",
        "lp3-py/Cargo.toml",
    ] {
        cmd::run(cmd::cargo().args(["fmt", "--check", "--manifest-path", manifest]))?;
    }
    cmd::run(cmd::cargo().args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]))?;
    // The Python package, against the venv's interpreter (as maturin builds it).
    cmd::run(
        cmd::cargo()
            .env("PYO3_PYTHON", crate::setup::deps_dir().join("venv/bin/python"))
            .args([
                "clippy",
                "--release",
                "--manifest-path",
                "lp3-py/Cargo.toml",
                "--",
                "-D",
                "warnings",
            ]),
    )?;
    let model = firmware::reference_model("tiny", 16)?;
    let mut clippy = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    clippy
        .current_dir(root().join("firmware-example"))
        .env("LP3_MODEL", &model)
        .args(["clippy", "--release", "--", "-D", "warnings"]);
    cmd::run(&mut clippy)?;
    let (passed, failed) = cmd::run_counting_tests(cmd::cargo().args(["test", "--workspace"]))?;
    firmware::run(&[])?;
    println!("xtask test: fmt, clippy, host tests and the firmware under QEMU all passed");
    // One closing line for CI: the cargo tests counted, plus the firmware run as one more test.
    println!("{} passed, {failed} failed", passed + 1);
    Ok(())
}
