//! `cargo xtask fuzz [--runs N] [--seconds S]`: runs the decoder fuzz target
//! (`lp3-model-format/fuzz`) under libFuzzer for `N` inputs (default 10 million), stopping at
//! `S` seconds (default 900) if it has not finished, then prints the inputs run, execs/s and the
//! crash files found, and fails on any crash or a short run. `cargo xtask test` runs it for
//! [`SHORT_SECONDS`] seconds ([`short`]).
//!
//! The target is built as cargo-fuzz builds it (the same coverage instrumentation, so libFuzzer
//! is guided by the branches it reaches), without needing cargo-fuzz: `cargo build` with the
//! `RUSTFLAGS` below, for the host target named explicitly so that build scripts stay
//! uninstrumented. The stable toolchain accepts these flags; libfuzzer-sys links libFuzzer.
//!
//! Depth at speed: the corpus starts from small files only (the tiny reference shape, about
//! 2 KB, with one and with four golden cases, and with binary16 weights), inputs are capped at
//! 4 KiB, and each input is decoded raw and with its CRC repaired, then evaluated when it
//! decodes (the target's comment). No sanitizer: on the host the model format and the runtime
//! contain no `unsafe` code (the runtime's one assembly kernel is built for bare-metal Arm
//! only), and the build keeps debug assertions and overflow checks; ASan would halve the rate
//! without checking anything safe Rust does not already.

use crate::cmd::{self, root, Error, Result};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// How long `cargo xtask test` fuzzes.
pub const SHORT_SECONDS: u64 = 30;

/// The fewest inputs a [`short`] run must execute: a target that stopped early or ran a
/// fraction of its usual rate (tens of thousands per second) fails the test.
const SHORT_MIN_INPUTS: u64 = 100_000;

/// What cargo-fuzz passes to rustc (`--sanitizer none`): libFuzzer's coverage feedback, with
/// debug assertions and overflow checks on in the release build.
const INSTRUMENT: &str = "--cfg fuzzing -Cpasses=sancov-module \
    -Cllvm-args=-sanitizer-coverage-level=4 \
    -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
    -Cllvm-args=-sanitizer-coverage-pc-table \
    -Cllvm-args=-sanitizer-coverage-trace-compares \
    -Cdebug-assertions -Coverflow-checks";

const HOST: &str = "x86_64-unknown-linux-gnu";

pub fn run(args: &[String]) -> Result {
    let (mut runs, mut seconds) = (10_000_000u64, 900u64);
    let mut rest = args.iter();
    while let Some(flag) = rest.next() {
        let value = rest.next().ok_or_else(usage)?;
        let n = value
            .parse::<u64>()
            .map_err(|_| Error::Usage(format!("{flag} takes a whole number, not {value:?}")))?;
        match flag.as_str() {
            "--runs" => runs = n,
            "--seconds" => seconds = n,
            _ => return Err(usage()),
        }
    }
    let done = fuzz(Some(runs), seconds, true)?;
    if done < runs {
        return Err(Error::Check(format!(
            "{done} of {runs} inputs ran in the {seconds} s allowed"
        )));
    }
    Ok(())
}

/// `cargo xtask test`'s fuzzing: [`SHORT_SECONDS`] seconds, failing on a crash or on fewer than
/// [`SHORT_MIN_INPUTS`] inputs. Returns the inputs run.
pub fn short() -> Result<u64> {
    let done = fuzz(None, SHORT_SECONDS, false)?;
    if done < SHORT_MIN_INPUTS {
        return Err(Error::Check(format!(
            "the fuzzer ran {done} inputs in {SHORT_SECONDS} s, fewer than {SHORT_MIN_INPUTS}"
        )));
    }
    Ok(done)
}

fn usage() -> Error {
    Error::Usage("usage: cargo xtask fuzz [--runs N] [--seconds S]".into())
}

/// Builds the target, fuzzes for `runs` inputs (unbounded if `None`) or `seconds`, prints the
/// figures, and fails on a crash. libFuzzer's progress lines are echoed if `echo`, else only its
/// last lines when it fails. Returns the inputs run.
fn fuzz(runs: Option<u64>, seconds: u64, echo: bool) -> Result<u64> {
    let dir = root().join("lp3-model-format/fuzz");
    let binary = build(&dir)?;
    let corpus = dir.join("corpus/decode");
    seed_corpus(&corpus)?;
    let artifacts = dir.join("artifacts/decode");
    std::fs::create_dir_all(&artifacts).map_err(|e| Error::Check(format!("{}: {e}", artifacts.display())))?;
    let crashes_before = count_files(&artifacts);
    let start = Instant::now();
    let stats = run_fuzzer(&binary, &corpus, &artifacts, runs, seconds, echo)?;
    let wall = start.elapsed().as_secs_f64();
    let crashes = count_files(&artifacts).saturating_sub(crashes_before);
    let done = stats.executed.unwrap_or(0);
    println!(
        "fuzz: {done} inputs in {wall:.0} s ({} execs/s as libFuzzer counts them), {crashes} new crash files in {}",
        stats.per_second.unwrap_or(0),
        artifacts.display()
    );
    if crashes > 0 || !stats.success {
        return Err(Error::Check("the fuzzer found a crash".into()));
    }
    Ok(done)
}

/// `cargo build --release` of the target with libFuzzer's instrumentation; returns the binary.
fn build(dir: &Path) -> Result<PathBuf> {
    let target_dir = dir.join("target");
    cmd::run(
        cmd::cargo()
            .env("RUSTFLAGS", INSTRUMENT)
            .env_remove("CARGO_TARGET_DIR")
            .args([
                "build",
                "--release",
                "--bin",
                "decode",
                "--target",
                HOST,
                "--manifest-path",
            ])
            .arg(dir.join("Cargo.toml"))
            .arg("--target-dir")
            .arg(&target_dir),
    )?;
    Ok(target_dir.join(HOST).join("release/decode"))
}

/// Starts the corpus over from the small seed files (the fuzzer's own additions from earlier
/// runs, which grow with them, are dropped).
fn seed_corpus(corpus: &Path) -> Result {
    let _ = std::fs::remove_dir_all(corpus);
    std::fs::create_dir_all(corpus).map_err(|e| Error::Check(format!("{}: {e}", corpus.display())))?;
    for (cases, weights) in [(1, "f32"), (4, "f32"), (4, "f16")] {
        let model = crate::firmware::reference_model_with("tiny", cases, weights)?;
        let seed = corpus.join(format!("tiny-{cases}-{weights}.lp3"));
        std::fs::copy(&model, &seed).map_err(|e| Error::Check(format!("{}: {e}", seed.display())))?;
    }
    Ok(())
}

fn count_files(dir: &Path) -> usize {
    std::fs::read_dir(dir).map(|d| d.count()).unwrap_or(0)
}

/// What libFuzzer reported.
struct Stats {
    success: bool,
    executed: Option<u64>,
    per_second: Option<u64>,
}

/// Runs the built target on `corpus`, echoing libFuzzer's output and reading its final
/// statistics; crash inputs are written to `artifacts`.
fn run_fuzzer(
    binary: &Path,
    corpus: &Path,
    artifacts: &Path,
    runs: Option<u64>,
    seconds: u64,
    echo: bool,
) -> Result<Stats> {
    // libFuzzer's -runs=-1 is "no limit".
    let runs = runs.map_or_else(|| "-1".to_string(), |n| n.to_string());
    let args = [
        format!("-runs={runs}"),
        format!("-max_total_time={seconds}"),
        "-max_len=4096".to_string(),
        "-print_final_stats=1".to_string(),
        format!("-artifact_prefix={}/", artifacts.display()),
    ];
    eprintln!("$ {} {} {}", binary.display(), corpus.display(), args.join(" "));
    let mut child = Command::new(binary)
        .arg(corpus)
        .args(&args)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::Command(format!("cannot start {}: {e}", binary.display())))?;
    let mut stats = Stats {
        success: false,
        executed: None,
        per_second: None,
    };
    let mut last = std::collections::VecDeque::new();
    if let Some(err) = child.stderr.take() {
        for line in BufReader::new(err).lines().map_while(std::result::Result::ok) {
            if echo {
                eprintln!("{line}");
            } else {
                last.push_back(line.clone());
                if last.len() > 40 {
                    last.pop_front();
                }
            }
            let value = |key: &str| line.strip_prefix(key).and_then(|v| v.trim().parse().ok());
            stats.executed = stats.executed.or(value("stat::number_of_executed_units:"));
            stats.per_second = stats.per_second.or(value("stat::average_exec_per_sec:"));
        }
    }
    let status = child
        .wait()
        .map_err(|e| Error::Command(format!("{}: {e}", binary.display())))?;
    stats.success = status.success();
    if !stats.success {
        last.iter().for_each(|l| eprintln!("{l}"));
    }
    Ok(stats)
}
