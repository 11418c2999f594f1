//! `cargo xtask firmware [--model FILE]`: builds the firmware around a model, runs it under
//! QEMU (`mps2-an386`), checks the MCU's action bits against the host's, and reports sizes,
//! stack and instruction counts.

use crate::cmd::{self, root, Error, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What a firmware run measured.
pub struct Report {
    /// Lines the conformance image printed.
    pub conformance: Vec<String>,
    /// The controller's summary line, when the model has the plant's shape.
    pub controller_summary: Option<String>,
}

pub fn run(args: &[String]) -> Result<Report> {
    let model = match args {
        [] => reference_model("tiny", 16)?,
        [flag, path] if flag == "--model" => PathBuf::from(path),
        _ => {
            return Err(Error::Usage(
                "usage: cargo xtask firmware [--model FILE.lp3]".into(),
            ))
        }
    };
    let model =
        std::fs::canonicalize(&model).map_err(|e| Error::Check(format!("model {}: {e}", model.display())))?;
    run_model(&model)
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

/// Runs both images for `model` and checks everything the firmware promises.
pub fn run_model(model: &Path) -> Result<Report> {
    cmd::run(firmware_cargo(model).args(["build", "--release"]))?;
    let conformance =
        cmd::output(firmware_cargo(model).args(["run", "-q", "--release", "--bin", "conformance"]))?;
    let conformance: Vec<String> = conformance.lines().map(str::to_owned).collect();
    for l in &conformance {
        println!("mcu conformance | {l}");
    }
    // The host replay exits 3 for a model without the plant's shape (2 observations, 2
    // actions); any other failure stops the task rather than skipping the comparison.
    cmd::build_bin(
        "lp3-tests",
        "lp3-controller-trace",
        false,
        "the host replay of the controller loop, to compare with the MCU's",
    )?;
    let trace = cmd::output_with_status(
        cmd::cargo()
            .args(["run", "-q", "-p", "lp3-tests", "--bin", "lp3-controller-trace"])
            .arg(model),
    )?;
    let controller_summary = match trace {
        (Some(0), host_trace) => Some(run_controller(model, &host_trace)?),
        (Some(3), _) => {
            println!(
                "controller skipped: the model does not have the plant's shape (2 observations, 2 actions)"
            );
            None
        }
        (status, out) => {
            return Err(cmd::Error::Command(format!(
                "the host replay of the control loop failed (exit status {status:?}), so host and MCU \
                 cannot be compared; its output:\n{out}"
            )))
        }
    };
    size_report()?;
    Ok(Report {
        conformance,
        controller_summary,
    })
}

fn run_controller(model: &Path, host_trace: &str) -> Result<String> {
    let out = cmd::output(firmware_cargo(model).args(["run", "-q", "--release", "--bin", "controller"]))?;
    let mcu_steps: Vec<&str> = out.lines().filter(|l| l.starts_with("step ")).collect();
    let host_steps: Vec<&str> = host_trace.lines().collect();
    for (i, l) in out.lines().enumerate() {
        let step_line = l.starts_with("step ");
        if !step_line || i < 6 || l.contains(" 199 ") || l.contains(" 200 ") {
            println!("mcu controller | {l}");
        }
    }
    if mcu_steps != host_steps {
        let first = mcu_steps
            .iter()
            .zip(&host_steps)
            .position(|(a, b)| a != b)
            .unwrap_or(mcu_steps.len().min(host_steps.len()));
        return Err(Error::Check(format!(
            "MCU and host traces differ at step {first} ({} MCU lines, {} host lines)",
            mcu_steps.len(),
            host_steps.len()
        )));
    }
    println!(
        "host and MCU agree: all {} control steps have identical action bits",
        mcu_steps.len()
    );
    let summary = out
        .lines()
        .find(|l| l.starts_with("summary:"))
        .ok_or_else(|| Error::Check("controller printed no summary".into()))?;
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
