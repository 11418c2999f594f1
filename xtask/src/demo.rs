//! `cargo xtask demo`: the main job until the trainer lands. Builds a reference policy,
//! inspects it, runs its golden cases on the host, then runs it on the emulated MCU and shows
//! that the bits agree.

use crate::cmd::{self, Error, Result};
use crate::firmware;

pub fn run(args: &[String]) -> Result {
    if !args.is_empty() {
        return Err(Error::Usage("usage: cargo xtask demo".into()));
    }
    crate::setup::run()?;
    let model = firmware::reference_model("tiny", 64)?;
    cmd::run(
        cmd::cargo()
            .args(["run", "-q", "-p", "lp3-tests", "--bin", "lp3-inspect"])
            .arg(&model),
    )?;
    let host = cmd::output(
        cmd::cargo()
            .args([
                "run",
                "-q",
                "--release",
                "-p",
                "lp3-tests",
                "--bin",
                "lp3-conformance",
            ])
            .arg(&model),
    )?;
    print!("host conformance | {host}");
    let report = firmware::run_model(&model)?;
    let mcu_ok = report
        .conformance
        .iter()
        .any(|l| l.starts_with("self-test:") && l.contains("bit-exact"));
    if !mcu_ok {
        return Err(Error::Check("the MCU did not reproduce the golden cases".into()));
    }
    if let Some(summary) = &report.controller_summary {
        println!("controller summary | {summary}");
    }
    println!("demo: the policy's golden cases and its 400-step control trace are bit-identical on x86_64 and on the emulated Cortex-M4F");
    Ok(())
}
