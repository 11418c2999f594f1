//! `cargo xtask firmware [--model FILE]`: builds the firmware around a model, runs it under
//! QEMU (`mps2-an386`), checks the MCU's action bits against the host's, and reports sizes,
//! stack and instruction counts.
//!
//! Every check counts what it checked: the golden cases the MCU reproduced must be the number
//! the model carries, and the MCU's control trace must have [`CONTROL_STEPS`] steps, each equal
//! to the host replay's. Without `--model` (the run `cargo xtask test` makes) the controller
//! comparison is required too; with `--model` it is skipped, with a printed line, only for a
//! model that does not have the plant's shape.

use crate::cmd::{self, root, Error, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Golden cases in the reference policy that `cargo xtask firmware` embeds without `--model`.
pub const REFERENCE_CASES: usize = 16;

/// Control steps the firmware's controller loop runs: `firmware_example::control::STEPS`
/// (a unit test below keeps the two equal).
pub const CONTROL_STEPS: usize = 400;

/// Exit status of the host replay (`lp3-controller-trace`) for a model that does not have the
/// plant's shape (2 observations, 2 actions); it then prints no trace.
const NOT_PLANT_SHAPED: i32 = 3;

/// What a firmware run measured.
pub struct Report {
    /// Lines the conformance image printed.
    pub conformance: Vec<String>,
    /// Golden cases the conformance image reproduced bit for bit (all the model carries).
    pub golden_cases: usize,
    /// The controller's summary line, when the model has the plant's shape.
    pub controller_summary: Option<String>,
}

/// Whether a run must compare the controller loop on the MCU with the host replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Controller {
    /// The comparison must run; a model without the plant's shape is an error.
    Required,
    /// The comparison runs when the model has the plant's shape and is skipped otherwise.
    IfPlantShaped,
}

/// What a run of [`run_model_with`] must find.
#[derive(Debug, Clone, Copy)]
pub struct Expect {
    /// Golden cases the model carries; `None` asks the host's conformance runner to count them.
    pub golden_cases: Option<usize>,
    /// Whether the controller comparison may be skipped.
    pub controller: Controller,
}

pub fn run(args: &[String]) -> Result<Report> {
    let (model, expect) = match args {
        [] => (
            reference_model("tiny", REFERENCE_CASES)?,
            Expect {
                golden_cases: Some(REFERENCE_CASES),
                controller: Controller::Required,
            },
        ),
        [flag, path] if flag == "--model" => (
            PathBuf::from(path),
            Expect {
                golden_cases: None,
                controller: Controller::IfPlantShaped,
            },
        ),
        _ => {
            return Err(Error::Usage(
                "usage: cargo xtask firmware [--model FILE.lp3]".into(),
            ))
        }
    };
    let model =
        std::fs::canonicalize(&model).map_err(|e| Error::Check(format!("model {}: {e}", model.display())))?;
    run_model_with(&model, expect)
}

/// Writes a reference policy of `shape` with `cases` golden cases under `target/lp3-firmware/`.
pub fn reference_model(shape: &str, cases: usize) -> Result<PathBuf> {
    reference_model_with(shape, cases, "f32")
}

/// [`reference_model`] with its weights stored as `weights` (`f32` or `f16`).
pub fn reference_model_with(shape: &str, cases: usize, weights: &str) -> Result<PathBuf> {
    let dir = root().join("target/lp3-firmware");
    std::fs::create_dir_all(&dir).map_err(|e| Error::Check(format!("{}: {e}", dir.display())))?;
    let suffix = if weights == "f32" {
        String::new()
    } else {
        format!("-{weights}")
    };
    let path = dir.join(format!("reference-{shape}{suffix}.lp3"));
    cmd::build_bin(
        "lp3-tests",
        "lp3-reference",
        true,
        "writes the reference policy file",
    )?;
    cmd::run(cmd::release_bin("lp3-tests", "lp3-reference").args([
        shape,
        path.to_str().unwrap_or_default(),
        "--cases",
        &cases.to_string(),
        "--weights",
        weights,
    ]))?;
    Ok(path)
}

pub fn firmware_cargo(model: &Path) -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(root().join("firmware-example"))
        .env("LP3_MODEL", model);
    c
}

/// Runs both images for `model` and checks everything the firmware promises; the golden cases
/// are counted by the host, and the controller comparison is skipped for a model without the
/// plant's shape.
pub fn run_model(model: &Path) -> Result<Report> {
    run_model_with(
        model,
        Expect {
            golden_cases: None,
            controller: Controller::IfPlantShaped,
        },
    )
}

/// Runs both images for `model` and checks them against `expect`.
pub fn run_model_with(model: &Path, expect: Expect) -> Result<Report> {
    let expected_cases = match expect.golden_cases {
        Some(n) => n,
        None => host_golden_cases(model)?,
    };
    cmd::run(firmware_cargo(model).args(["build", "--release"]))?;
    let conformance =
        cmd::output(firmware_cargo(model).args(["run", "-q", "--release", "--bin", "conformance"]))?;
    for l in conformance.lines() {
        println!("mcu conformance | {l}");
    }
    let golden_cases = check_golden_cases("conformance", &conformance, expected_cases)?;
    println!("mcu conformance: {golden_cases} of {expected_cases} golden cases bit-exact");
    let controller_summary = match host_replay(model, expect.controller)? {
        Some(host_trace) => Some(run_controller(model, &host_trace, expected_cases)?),
        None => None,
    };
    size_report()?;
    Ok(Report {
        conformance: conformance.lines().map(str::to_owned).collect(),
        golden_cases,
        controller_summary,
    })
}

/// Golden cases in `model`, as the host's conformance runner (`lp3-conformance`) counts them
/// while checking each: the runner checks every record the file's golden section holds.
fn host_golden_cases(model: &Path) -> Result<usize> {
    cmd::build_bin(
        "lp3-tests",
        "lp3-conformance",
        false,
        "the host's golden self-test, which counts the model's golden cases",
    )?;
    let out = cmd::output(
        cmd::cargo()
            .args(["run", "-q", "-p", "lp3-tests", "--bin", "lp3-conformance"])
            .arg(model),
    )?;
    self_test_count("host conformance", &out)
}

/// The count `N` of the first `self-test: N cases bit-exact` (or `N golden cases bit-exact`)
/// line in `output`, which the program `what` printed.
pub fn self_test_count(what: &str, output: &str) -> Result<usize> {
    let line = output
        .lines()
        .find_map(|l| l.trim().strip_prefix("self-test: "))
        .ok_or_else(|| {
            Error::Check(format!(
                "the {what} run printed no `self-test: N cases bit-exact` line; its output:\n{output}"
            ))
        })?;
    let mut words = line.split_whitespace();
    let count = words.next().and_then(|n| n.parse::<usize>().ok());
    let rest: Vec<&str> = words.collect();
    match (count, rest.as_slice()) {
        (Some(n), ["cases", "bit-exact", ..] | ["golden", "cases", "bit-exact", ..]) => Ok(n),
        _ => Err(Error::Check(format!(
            "the {what} run's self-test line `self-test: {line}` is not `self-test: N cases bit-exact`"
        ))),
    }
}

/// Checks that the `image` run's `output` reports `expected` golden cases bit-exact, and that
/// `expected` is not zero (a self-test of no case checks nothing); returns the count.
pub fn check_golden_cases(image: &str, output: &str, expected: usize) -> Result<usize> {
    if expected == 0 {
        return Err(Error::Check(format!(
            "the model carries no golden cases, so the {image} image's self-test checks nothing"
        )));
    }
    let passed = self_test_count(image, output)?;
    if passed != expected {
        return Err(Error::Check(format!(
            "the {image} image's self-test reproduced {passed} golden cases bit for bit; the model \
             carries {expected}"
        )));
    }
    Ok(passed)
}

/// Runs the host replay of the controller loop for `model` and returns its trace, or `None`
/// when `controller` allows a skip and the model does not have the plant's shape.
fn host_replay(model: &Path, controller: Controller) -> Result<Option<String>> {
    cmd::build_bin(
        "lp3-tests",
        "lp3-controller-trace",
        false,
        "the host replay of the controller loop, to compare with the MCU's",
    )?;
    let (status, out) = cmd::output_with_status(
        cmd::cargo()
            .args(["run", "-q", "-p", "lp3-tests", "--bin", "lp3-controller-trace"])
            .arg(model),
    )?;
    let trace = replay_outcome(status, &out, controller)?.map(str::to_owned);
    if trace.is_none() {
        println!("controller skipped: the model does not have the plant's shape (2 observations, 2 actions)");
    }
    Ok(trace)
}

/// What the host replay's exit `status` and stdout `out` mean: its trace (`Some`), a model
/// without the plant's shape that `controller` allows to skip (`None`), or an error naming
/// the comparison that cannot run and why.
pub fn replay_outcome(status: Option<i32>, out: &str, controller: Controller) -> Result<Option<&str>> {
    match (status, controller) {
        (Some(0), _) => Ok(Some(out)),
        (Some(NOT_PLANT_SHAPED), Controller::IfPlantShaped) => Ok(None),
        (Some(NOT_PLANT_SHAPED), Controller::Required) => Err(Error::Check(format!(
            "the controller comparison (MCU control loop against the host replay) did not run: \
             the host replay exited with status {NOT_PLANT_SHAPED}, the model does not have the \
             plant's shape (2 observations, 2 actions), and this run requires the comparison"
        ))),
        (status, _) => Err(Error::Command(format!(
            "the host replay of the control loop failed (exit status {status:?}), so host and MCU \
             cannot be compared; its output:\n{out}"
        ))),
    }
}

/// Runs the controller image, checks its self-test count, its trace against `host_trace` and
/// its summary; returns the summary line.
fn run_controller(model: &Path, host_trace: &str, golden_cases: usize) -> Result<String> {
    let out = cmd::output(firmware_cargo(model).args(["run", "-q", "--release", "--bin", "controller"]))?;
    print_controller(&out);
    check_golden_cases("controller", &out, golden_cases)?;
    let steps = compare_traces(&out, host_trace, CONTROL_STEPS)?;
    println!("host and MCU agree: all {steps} control steps have identical action bits");
    controller_summary(&out, CONTROL_STEPS)
}

/// Prints the controller's output, its step lines cut to the first few and those around the
/// preference switch.
fn print_controller(out: &str) {
    let switch = [
        format!("step {} ", CONTROL_STEPS / 2 - 1),
        format!("step {} ", CONTROL_STEPS / 2),
    ];
    for (i, l) in out.lines().enumerate() {
        let step_line = l.starts_with("step ");
        if !step_line || i < 6 || switch.iter().any(|s| l.starts_with(s.as_str())) {
            println!("mcu controller | {l}");
        }
    }
}

/// The `step …` lines of a controller trace.
fn step_lines(trace: &str) -> Vec<&str> {
    trace.lines().filter(|l| l.starts_with("step ")).collect()
}

/// Checks that the MCU's output `mcu` and the host replay `host` each hold `expected` step
/// lines numbered 0, 1, … in order, and that they are identical line by line; returns the
/// number of steps compared.
pub fn compare_traces(mcu: &str, host: &str, expected: usize) -> Result<usize> {
    let (mcu_steps, host_steps) = (step_lines(mcu), step_lines(host));
    if mcu_steps.len() != expected || host_steps.len() != expected {
        return Err(Error::Check(format!(
            "the controller loop runs {expected} steps, but the MCU printed {} step lines and the \
             host replay {}",
            mcu_steps.len(),
            host_steps.len()
        )));
    }
    for (i, (m, h)) in mcu_steps.iter().zip(&host_steps).enumerate() {
        if !m.starts_with(&format!("step {i} ")) {
            return Err(Error::Check(format!(
                "MCU step line {i} is numbered out of order: `{m}`"
            )));
        }
        if m != h {
            return Err(Error::Check(format!(
                "MCU and host traces differ at step {i}: MCU `{m}`, host `{h}`"
            )));
        }
    }
    Ok(expected)
}

/// The controller's `summary: steps N … OK` line from `out`, checked to report `expected`
/// steps and to end in `OK`.
pub fn controller_summary(out: &str, expected: usize) -> Result<String> {
    let summary = out
        .lines()
        .find(|l| l.starts_with("summary:"))
        .ok_or_else(|| Error::Check("the controller printed no `summary:` line".into()))?;
    let words: Vec<&str> = summary.split_whitespace().collect();
    let steps = words
        .windows(2)
        .find(|w| w[0] == "steps")
        .and_then(|w| w[1].parse::<usize>().ok());
    if steps != Some(expected) || words.last() != Some(&"OK") {
        return Err(Error::Check(format!(
            "the controller's summary should report {expected} steps and end in OK: `{summary}`"
        )));
    }
    Ok(summary.to_owned())
}

fn size_report() -> Result {
    let elf = root().join("firmware-example/target/thumbv7em-none-eabihf/release/controller");
    let out = cmd::output(Command::new("arm-none-eabi-size").arg("-A").arg(&elf))?;
    let mut sizes = Vec::new();
    for section in [".vector_table", ".text", ".rodata", ".data", ".bss", ".uninit"] {
        if let Some(l) = out.lines().find(|l| l.split_whitespace().next() == Some(section)) {
            let bytes = l.split_whitespace().nth(1).unwrap_or("?");
            sizes.push(format!("{section} {bytes}"));
        }
    }
    println!("controller image sizes (bytes): {}", sizes.join(", "));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trace of `n` step lines, as the controller prints them (action bits made up).
    fn trace(n: usize) -> String {
        (0..n)
            .map(|i| format!("step {i} eps 3dcccccd act {:08x} 00000000\n", i * 7))
            .collect()
    }

    fn check_message(r: Result<impl std::fmt::Debug>) -> String {
        match r {
            Err(Error::Check(m)) => m,
            other => panic!("expected Error::Check, got {other:?}"),
        }
    }

    #[test]
    fn control_steps_match_the_firmware_loop() {
        let path = root().join("firmware-example/src/control.rs");
        let source = std::fs::read_to_string(&path).expect("the firmware's control loop source");
        let line = format!("pub const STEPS: usize = {CONTROL_STEPS};");
        assert!(
            source.lines().any(|l| l.trim() == line),
            "{} does not define `{line}`",
            path.display()
        );
    }

    #[test]
    fn golden_cases_pass_when_all_are_reproduced() {
        let out = "self-test: 16 cases bit-exact\ninstructions-per-inference 900\n";
        assert_eq!(check_golden_cases("conformance", out, 16).unwrap(), 16);
        let controller = "fpu: round-to-nearest\nself-test: 16 golden cases bit-exact\n";
        assert_eq!(check_golden_cases("controller", controller, 16).unwrap(), 16);
        let host = "self-test: 64 cases bit-exact on x86_64\n";
        assert_eq!(self_test_count("host conformance", host).unwrap(), 64);
    }

    #[test]
    fn golden_cases_fail_when_zero_or_fewer_pass() {
        let zero = check_message(check_golden_cases(
            "conformance",
            "self-test: 0 cases bit-exact\n",
            16,
        ));
        assert!(
            zero.contains("reproduced 0") && zero.contains("carries 16"),
            "{zero}"
        );
        let fewer = check_golden_cases("conformance", "self-test: 15 cases bit-exact\n", 16);
        assert!(check_message(fewer).contains("reproduced 15"));
    }

    #[test]
    fn golden_cases_fail_without_a_self_test_line() {
        for out in [
            "",
            "instructions-per-inference 900\n",
            "self-test FAILED: case 3\n",
        ] {
            let m = check_message(check_golden_cases("conformance", out, 16));
            assert!(m.contains("no `self-test"), "{m}");
        }
        let garbled = check_golden_cases("conformance", "self-test: many cases bit-exact\n", 16);
        assert!(check_message(garbled).contains("is not"));
    }

    #[test]
    fn golden_cases_fail_for_a_model_without_any() {
        let m = check_message(check_golden_cases(
            "conformance",
            "self-test: 0 cases bit-exact\n",
            0,
        ));
        assert!(m.contains("no golden cases"), "{m}");
    }

    #[test]
    fn traces_pass_when_equal_and_complete() {
        let host = trace(CONTROL_STEPS);
        let mcu = format!("fpu: ok\nself-test: 16 golden cases bit-exact\n{host}summary: steps 400 OK\n");
        assert_eq!(compare_traces(&mcu, &host, CONTROL_STEPS).unwrap(), CONTROL_STEPS);
    }

    #[test]
    fn empty_traces_fail_naming_the_counts() {
        let m = check_message(compare_traces("", "", CONTROL_STEPS));
        assert!(m.contains("runs 400 steps") && m.contains("MCU printed 0"), "{m}");
        let host_only = check_message(compare_traces(&trace(400), "", CONTROL_STEPS));
        assert!(host_only.contains("host replay 0"), "{host_only}");
    }

    #[test]
    fn short_traces_fail_even_when_equal() {
        let short = trace(CONTROL_STEPS - 1);
        let m = check_message(compare_traces(&short, &short, CONTROL_STEPS));
        assert!(m.contains("MCU printed 399"), "{m}");
    }

    #[test]
    fn differing_or_misnumbered_traces_fail() {
        let host = trace(CONTROL_STEPS);
        let mcu = host.replacen("act 00000023", "act 00000024", 1);
        let m = check_message(compare_traces(&mcu, &host, CONTROL_STEPS));
        assert!(m.contains("differ at step 5"), "{m}");
        let shuffled = host.replacen("step 0 ", "step 1 ", 1);
        let m = check_message(compare_traces(&shuffled, &shuffled, CONTROL_STEPS));
        assert!(m.contains("out of order"), "{m}");
    }

    #[test]
    fn replay_exit_3_fails_where_the_comparison_is_required() {
        let m = check_message(replay_outcome(Some(3), "", Controller::Required));
        assert!(m.contains("did not run") && m.contains("plant's shape"), "{m}");
        assert_eq!(
            replay_outcome(Some(3), "", Controller::IfPlantShaped).unwrap(),
            None
        );
    }

    #[test]
    fn replay_success_gives_the_trace_and_failures_are_errors() {
        let t = trace(2);
        assert_eq!(
            replay_outcome(Some(0), &t, Controller::Required).unwrap(),
            Some(t.as_str())
        );
        for status in [Some(1), Some(101), None] {
            for controller in [Controller::Required, Controller::IfPlantShaped] {
                let r = replay_outcome(status, "", controller);
                assert!(matches!(r, Err(Error::Command(_))), "{status:?}: {r:?}");
            }
        }
    }

    #[test]
    fn summary_must_report_every_step_and_ok() {
        let good = "step 399 x\nsummary: steps 400 missed-ticks 0 final-position 3f000000 OK\n";
        assert!(controller_summary(good, 400)
            .unwrap()
            .starts_with("summary: steps 400"));
        for bad in [
            "",
            "summary: steps 0 missed-ticks 0 OK\n",
            "summary: steps 400 missed-ticks 2 FAIL\n",
            "FAIL control loop stopped early\n",
        ] {
            check_message(controller_summary(bad, 400));
        }
    }
}
