//! `cargo xtask lock [CPU ...]`: the behaviour lock (`lp3-train/tests/behaviour_lock.rs`) on
//! this machine, then on this machine with every learner kernel forced to its baseline version
//! (the code a CPU without AVX2 or FMA runs; about 40 times slower than the vector kernels, so
//! not in `cargo xtask test`), then under `qemu-x86_64 -cpu CPU` for each CPU model named
//! (default `Haswell`, AVX2 and FMA without AVX-512, and `Nehalem`, SSE4.2 without AVX). The
//! learner's results must not depend on the vector extensions; each line gives the check, the
//! verdict and the wall time. The test binary is built without lp3-train's `mujoco` feature:
//! MuJoCo's library is built with AVX, and a binary that links it does not start on a CPU
//! without AVX (`docs/runs/behaviour-lock-cpus/nehalem.txt`); the lock's toy runs do not use it.

use crate::cmd::{self, Error, Result};
use std::process::Command;
use std::time::Instant;

/// The lock's test, and its run on the baseline kernels (ignored by a plain `cargo test`).
const LOCK: &str = "toy_runs_give_the_recorded_bytes";
const BASELINE: &str = "toy_runs_give_the_recorded_bytes_on_the_baseline_kernels";

/// The CPU models checked when none is named.
const DEFAULT_CPUS: [&str; 2] = ["Haswell", "Nehalem"];

pub fn run(args: &[String]) -> Result {
    let cpus: Vec<&str> = if args.is_empty() {
        DEFAULT_CPUS.to_vec()
    } else {
        args.iter().map(String::as_str).collect()
    };
    if !cmd::have("qemu-x86_64") {
        return Err(Error::Check(
            "qemu-x86_64 not found: `cargo xtask setup` installs qemu-user".into(),
        ));
    }
    let exe = lock_test_binary()?;
    let mut failed = Vec::new();
    let checks = [("native", LOCK), ("native, baseline kernels", BASELINE)]
        .into_iter()
        .chain(cpus.iter().map(|cpu| (*cpu, LOCK)));
    for (cpu, test) in checks {
        let mut c = if cpu.starts_with("native") {
            Command::new(&exe)
        } else {
            let mut q = Command::new("qemu-x86_64");
            q.args(["-cpu", cpu]).arg(&exe);
            q
        };
        c.current_dir(cmd::root().join("lp3-train"))
            .args(["--exact", test, "--include-ignored"]);
        let start = Instant::now();
        eprintln!("$ {cpu}: {exe}");
        let out = c
            .output()
            .map_err(|e| Error::Command(format!("cannot start the lock's test binary: {e}")))?;
        let passed = out.status.success();
        if !passed {
            // qemu names each CPUID feature TCG lacks at every thread start: not the failure.
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .filter(|l| !l.contains("TCG doesn't support requested feature"))
                .for_each(|l| eprintln!("{l}"));
            eprintln!("{}", String::from_utf8_lossy(&out.stdout));
        }
        let verdict = if passed { "passed" } else { "FAILED" };
        println!(
            "behaviour lock on {cpu}: {verdict} in {:.1} s",
            start.elapsed().as_secs_f64()
        );
        if !passed {
            failed.push(cpu);
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::Check(format!(
            "the behaviour lock failed on {}",
            failed.join(", ")
        )))
    }
}

/// Builds the lock's test binary, without MuJoCo, and returns its path (cargo names it on
/// stderr).
fn lock_test_binary() -> Result<String> {
    let out = cmd::cargo()
        .args([
            "test",
            "-p",
            "lp3-train",
            "--no-default-features",
            "--test",
            "behaviour_lock",
            "--no-run",
        ])
        .output()
        .map_err(|e| Error::Command(format!("cargo test --no-run: {e}")))?;
    let text = String::from_utf8_lossy(&out.stderr);
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("Executable tests/behaviour_lock.rs ("))
        .filter_map(|l| l.strip_suffix(')'))
        .map(|p| cmd::root().join(p).to_string_lossy().into_owned())
        .next()
        .ok_or_else(|| Error::Command(format!("no behaviour_lock binary in cargo's output:\n{text}")))
}
