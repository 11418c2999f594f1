//! `cargo xtask lock [--no-qemu | CPU ...]`: the behaviour lock
//! (`lp3-train/tests/behaviour_lock.rs`) on this machine; then on this machine as a CPU without
//! AVX runs it: every learner kernel forced to its baseline version, and the C library told
//! (`GLIBC_TUNABLES`) to pick the variants of `expf`, `logf`, … that it picks on a CPU without
//! AVX, AVX2 and FMA; then under `qemu-x86_64 -cpu CPU` for each CPU model named (default
//! `Haswell`, AVX2 and FMA without AVX-512, and `Nehalem`, SSE4.2 without AVX; `--no-qemu`:
//! none), first `f32::mul_add` on fixed inputs (seconds: on Nehalem, compiler-builtins'
//! software `fmaf`, the one piece of a CPU without FMA the native checks cannot run), then the
//! lock. The learner's results must not depend on the vector extensions; each line gives the
//! check, the verdict and the wall time. The second check takes minutes (scalar products), so
//! it is not in `cargo xtask test`. The test binary is built
//! without lp3-train's `mujoco` feature: MuJoCo's library is built with AVX, and a binary that
//! links it does not start on a CPU without AVX (`docs/runs/behaviour-lock-cpus/nehalem.txt`);
//! the lock's toy runs do not use it.

use crate::cmd::{self, Error, Result};
use std::process::Command;
use std::time::Instant;

/// The lock's test, and its run on the baseline kernels (ignored by a plain `cargo test`).
const LOCK: &str = "toy_runs_give_the_recorded_bytes";
const BASELINE: &str = "toy_runs_give_the_recorded_bytes_on_the_baseline_kernels";
/// `f32::mul_add` against the bits of a CPU with FMA.
const MUL_ADD: &str = "mul_add_gives_the_recorded_bits";

/// The CPU models checked when none is named.
const DEFAULT_CPUS: [&str; 2] = ["Haswell", "Nehalem"];

/// The C library's CPU features masked for the check as a CPU without AVX (the extensions
/// Nehalem lacks that glibc 2.36 selects its string and maths variants by).
const WITHOUT_AVX: &str =
    "glibc.cpu.hwcaps=-AVX,-AVX2,-FMA,-FMA4,-F16C,-AVX512F,-AVX512DQ,-AVX512BW,-AVX512VL";

pub fn run(args: &[String]) -> Result {
    let cpus: Vec<&str> = match args {
        [] => DEFAULT_CPUS.to_vec(),
        [flag] if flag == "--no-qemu" => Vec::new(),
        _ => args.iter().map(String::as_str).collect(),
    };
    if !cpus.is_empty() && !cmd::have("qemu-x86_64") {
        return Err(Error::Check(
            "qemu-x86_64 not found: `cargo xtask setup` installs qemu-user".into(),
        ));
    }
    let exe = lock_test_binary()?;
    let mut failed = Vec::new();
    let native = [
        ("native", LOCK, None),
        (
            "native as a CPU without AVX (baseline kernels, glibc's non-AVX variants)",
            BASELINE,
            Some(WITHOUT_AVX),
        ),
    ];
    let checks = native.into_iter().chain(
        cpus.iter()
            .flat_map(|cpu| [(*cpu, MUL_ADD, None), (*cpu, LOCK, None)]),
    );
    for (cpu, test, tunables) in checks {
        let mut c = if cpu.starts_with("native") {
            Command::new(&exe)
        } else {
            let mut q = Command::new("qemu-x86_64");
            q.args(["-cpu", cpu]).arg(&exe);
            q
        };
        if let Some(t) = tunables {
            c.env("GLIBC_TUNABLES", t);
        }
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
        let what = if test == MUL_ADD {
            "f32::mul_add's bits"
        } else {
            "behaviour lock"
        };
        println!(
            "{what} on {cpu}: {verdict} in {:.1} s",
            start.elapsed().as_secs_f64()
        );
        if !passed {
            failed.push(format!("{what} on {cpu}"));
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::Check(format!("failed: {}", failed.join(", "))))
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
