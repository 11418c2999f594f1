//! `cargo xtask lock [--no-qemu | [--full] CPU ...]`: the behaviour lock
//! (`lp3-train/tests/behaviour_lock.rs`) on this machine; then on this machine with every
//! learner kernel forced to its baseline version (the code a CPU without AVX2 or FMA runs) and
//! the C library told (`GLIBC_TUNABLES`) to pick the maths variants (`expf`, `logf`, …) it picks
//! on a CPU without AVX, AVX2 and FMA; then under `qemu-x86_64 -cpu CPU` for each CPU model
//! named (default `Haswell`, AVX2 and FMA without AVX-512, and `Nehalem`, SSE4.2 without AVX;
//! `--no-qemu`: none), first `f32::mul_add` on fixed inputs (seconds; on Nehalem,
//! compiler-builtins' software `fmaf`, which no native check runs), then the lock's three
//! short runs (minutes), and with `--full` its six runs too (Haswell: about 15 minutes;
//! Nehalem: hours, every product a software `fmaf`). The learner's results must not depend on
//! the vector extensions; each line gives the check, the verdict and the wall time. The second
//! check takes minutes (scalar products), so it is not in `cargo xtask test`. The test binary
//! is built without lp3-train's `mujoco` feature: MuJoCo's library is built with AVX, and a
//! binary that links it does not start on a CPU without AVX
//! (`docs/runs/behaviour-lock-cpus/nehalem.txt`); the lock's toy runs do not use it.

use crate::cmd::{self, Error, Result};
use std::process::Command;
use std::time::Instant;

/// The lock's test, its short runs, and its run on the baseline kernels (ignored by a plain
/// `cargo test`).
const LOCK: &str = "toy_runs_give_the_recorded_bytes";
const SHORT: &str = "short_toy_runs_give_the_recorded_bytes";
const BASELINE: &str = "toy_runs_give_the_recorded_bytes_on_the_baseline_kernels";
/// `f32::mul_add` against the bits of a CPU with FMA.
const MUL_ADD: &str = "mul_add_gives_the_recorded_bits";

/// The CPU models checked when none is named.
const DEFAULT_CPUS: [&str; 2] = ["Haswell", "Nehalem"];

/// The C library's CPU features masked for the native check of a CPU without AVX: those
/// glibc 2.36 picks its maths variants (`expf`, `logf`, …) by; its string variants that need
/// more (BMI2, …) need AVX2 as well. compiler-builtins' `fmaf` reads CPUID itself and still
/// takes the FMA instruction there: the qemu checks cover its software version.
const WITHOUT_AVX: &str =
    "glibc.cpu.hwcaps=-AVX,-AVX2,-FMA,-FMA4,-F16C,-AVX512F,-AVX512DQ,-AVX512BW,-AVX512VL";

/// One check: what it is called, the qemu CPU model it runs under (`None`: natively), the test,
/// and the `GLIBC_TUNABLES` it runs with.
struct Check<'a> {
    name: &'a str,
    qemu: Option<&'a str>,
    test: &'a str,
    tunables: Option<&'a str>,
}

pub fn run(args: &[String]) -> Result {
    let full = args.first().is_some_and(|a| a == "--full");
    let rest = &args[usize::from(full)..];
    let cpus: Vec<&str> = match rest {
        [] => DEFAULT_CPUS.to_vec(),
        [flag] if flag == "--no-qemu" && !full => Vec::new(),
        _ => match rest.iter().find(|a| a.starts_with('-') || *a == "help") {
            Some(a) => {
                return Err(Error::Usage(format!(
                    "cargo xtask lock: `{a}` is not a CPU model; usage: cargo xtask lock \
                     [--no-qemu | [--full] CPU ...] (CPU: a `qemu-x86_64 -cpu` model, e.g. \
                     Haswell)"
                )))
            }
            None => rest.iter().map(String::as_str).collect(),
        },
    };
    if !cpus.is_empty() && !cmd::have("qemu-x86_64") {
        return Err(Error::Check(
            "qemu-x86_64 not found: `cargo xtask setup` installs qemu-user".into(),
        ));
    }
    let exe = lock_test_binary()?;
    let native = [
        Check {
            name: "behaviour lock, native",
            qemu: None,
            test: LOCK,
            tunables: None,
        },
        Check {
            name: "behaviour lock, native, baseline kernels and glibc's non-AVX maths",
            qemu: None,
            test: BASELINE,
            tunables: Some(WITHOUT_AVX),
        },
    ];
    let emulated = cpus.iter().flat_map(|cpu| {
        let mut checks = vec![
            ("f32::mul_add's bits", MUL_ADD),
            ("behaviour lock, short runs", SHORT),
        ];
        if full {
            checks.push(("behaviour lock", LOCK));
        }
        checks.into_iter().map(move |(name, test)| Check {
            name,
            qemu: Some(cpu),
            test,
            tunables: None,
        })
    });
    let mut failed = Vec::new();
    for check in native.into_iter().chain(emulated) {
        let label = match check.qemu {
            Some(cpu) => format!("{} on {cpu}", check.name),
            None => check.name.to_owned(),
        };
        let start = Instant::now();
        let passed = run_check(&exe, &check)?;
        let verdict = if passed { "passed" } else { "FAILED" };
        println!("{label}: {verdict} in {:.1} s", start.elapsed().as_secs_f64());
        if !passed {
            failed.push(label);
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::Check(format!("failed: {}", failed.join(", "))))
    }
}

/// Runs one check's test from the lock's test binary `exe`; it passes only if the test ran and
/// passed (libtest also exits 0 when `--exact` matches nothing).
fn run_check(exe: &str, check: &Check) -> Result<bool> {
    let mut c = match check.qemu {
        None => Command::new(exe),
        Some(cpu) => {
            let mut q = Command::new("qemu-x86_64");
            q.args(["-cpu", cpu]).arg(exe);
            q
        }
    };
    if let Some(t) = check.tunables {
        c.env("GLIBC_TUNABLES", t);
    }
    c.current_dir(cmd::root().join("lp3-train"))
        .args(["--exact", check.test, "--include-ignored"]);
    eprintln!(
        "$ {}{exe} --exact {}",
        check
            .qemu
            .map_or(String::new(), |q| format!("qemu-x86_64 -cpu {q} ")),
        check.test
    );
    let out = c
        .output()
        .map_err(|e| Error::Command(format!("cannot start the lock's test binary: {e}")))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let passed = out.status.success() && stdout.contains("test result: ok. 1 passed;");
    if !passed {
        // qemu names each CPUID feature TCG lacks at every thread start: not the failure.
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| !l.contains("TCG doesn't support requested feature"))
            .for_each(|l| eprintln!("{l}"));
        eprintln!("{stdout}");
    }
    Ok(passed)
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
