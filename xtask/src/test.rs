//! `cargo xtask test`: the project's test command (README; `.ci/run` calls it).

use crate::cmd::{self, root, Error, Result};
use crate::firmware::{self, Report};
use std::process::Command;

/// The decoder's fuzz target (outside the workspace).
const FUZZ_MANIFEST: &str = "lp3-model-format/fuzz/Cargo.toml";

pub fn run() -> Result {
    crate::setup::run()?;
    cmd::run(cmd::cargo().args(["fmt", "--all", "--check"]))?;
    for manifest in [
        "firmware-example/Cargo.toml",
        "bench/Cargo.toml",
        "lp3-py/Cargo.toml",
        FUZZ_MANIFEST,
    ] {
        cmd::run(cmd::cargo().args(["fmt", "--check", "--manifest-path", manifest]))?;
    }
    cmd::run(cmd::cargo().args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]))?;
    // lp3 without MuJoCo (`cargo xtask lock` runs the behaviour lock so on a CPU without AVX).
    cmd::run(cmd::cargo().args([
        "clippy",
        "-p",
        "lp3-train",
        "--no-default-features",
        "--",
        "-D",
        "warnings",
    ]))?;
    // The fuzz target is its own workspace: linted here, and fuzzed for a short time below
    // (`cargo xtask fuzz` runs it for long).
    cmd::run(cmd::cargo().args([
        "clippy",
        "--manifest-path",
        FUZZ_MANIFEST,
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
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
    let model = firmware::reference_model("tiny", firmware::REFERENCE_CASES)?;
    let mut clippy = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    clippy
        .current_dir(root().join("firmware-example"))
        .env("LP3_MODEL", &model)
        .args(["clippy", "--release", "--", "-D", "warnings"]);
    cmd::run(&mut clippy)?;
    // Where the integration tests' CARGO_TARGET_TMPDIR is: TARGET/tmp.
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root().join("target"), |d| root().join(d));
    let skip_dir = target.join("tmp/skipped");
    let _ = std::fs::remove_dir_all(&skip_dir);
    let (passed, failed) = cmd::run_counting_tests(cmd::cargo().args(["test", "--workspace"]))?;
    let skipped = skips(&skip_dir)?;
    for (name, why) in &skipped {
        println!("skipped: {name}: {why}");
    }
    let report = firmware::run(&[])?;
    let summary = firmware_checked(&report)?;
    println!(
        "firmware: {} golden cases bit-exact on the MCU; controller {summary}",
        report.golden_cases
    );
    crate::fuzz::short()?;
    println!("xtask test: fmt, clippy, host tests, the firmware under QEMU and the fuzzer all passed");
    // One closing line for CI: the cargo tests counted, plus the firmware run and the fuzz run
    // as one more test each; a test that returned early without checking (a skip it recorded)
    // is not a pass.
    let passed = (passed + 2).saturating_sub(skipped.len());
    println!("{passed} passed, {failed} failed, {} skipped", skipped.len());
    Ok(())
}

/// The tests that recorded a skip in `dir` (one file per test, holding why), sorted by name.
fn skips(dir: &std::path::Path) -> Result<Vec<(String, String)>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut found = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| Error::Check(format!("{}: {e}", dir.display())))?
            .path();
        let why =
            std::fs::read_to_string(&path).map_err(|e| Error::Check(format!("{}: {e}", path.display())))?;
        let name = path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        found.push((name, why.trim().to_owned()));
    }
    found.sort();
    Ok(found)
}

/// Checks that the firmware run in `report` checked everything `cargo xtask test` needs: all
/// of the reference policy's golden cases, and the controller loop compared with the host
/// replay; returns the controller's summary line.
fn firmware_checked(report: &Report) -> Result<&str> {
    if report.golden_cases != firmware::REFERENCE_CASES {
        return Err(Error::Check(format!(
            "the firmware run checked {} golden cases; the reference policy carries {}",
            report.golden_cases,
            firmware::REFERENCE_CASES
        )));
    }
    report.controller_summary.as_deref().ok_or_else(|| {
        Error::Check(
            "the firmware run did not compare the MCU's controller loop with the host replay, \
             so it has no controller summary"
                .into(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(golden_cases: usize, summary: Option<&str>) -> Report {
        Report {
            conformance: Vec::new(),
            golden_cases,
            controller_summary: summary.map(str::to_owned),
        }
    }

    #[test]
    fn each_recorded_skip_is_counted_with_its_reason() {
        let dir = std::env::temp_dir().join(format!("lp3-xtask-skips-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(skips(&dir).unwrap().is_empty(), "no folder: nothing skipped");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("b_test"), "no venv\n").unwrap();
        std::fs::write(dir.join("a_test"), "no CPU feature").unwrap();
        let found = skips(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(
            found,
            [
                ("a_test".to_owned(), "no CPU feature".to_owned()),
                ("b_test".to_owned(), "no venv".to_owned())
            ]
        );
    }

    #[test]
    fn a_complete_firmware_run_passes() {
        let r = report(firmware::REFERENCE_CASES, Some("summary: steps 400 OK"));
        assert_eq!(firmware_checked(&r).unwrap(), "summary: steps 400 OK");
    }

    #[test]
    fn a_run_without_the_controller_comparison_fails() {
        let r = report(firmware::REFERENCE_CASES, None);
        let e = firmware_checked(&r).unwrap_err();
        assert!(
            matches!(&e, Error::Check(m) if m.contains("did not compare")),
            "{e:?}"
        );
    }

    #[test]
    fn a_run_with_too_few_golden_cases_fails() {
        let r = report(0, Some("summary: steps 400 OK"));
        let e = firmware_checked(&r).unwrap_err();
        assert!(
            matches!(&e, Error::Check(m) if m.contains("checked 0 golden cases")),
            "{e:?}"
        );
    }
}
