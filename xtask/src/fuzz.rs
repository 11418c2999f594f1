//! `cargo xtask fuzz [--runs N] [--seconds S]`: runs the decoder fuzz target
//! (`lp3-model-format/fuzz`) with cargo-fuzz (installed on first use) for `N` inputs (default
//! 10 million), stopping at `S` seconds (default 900) if it has not finished, then prints the
//! inputs run, execs/s and the crash files found, and fails on any crash or a short run.
//! cargo-fuzz needs nightly flags; the stable toolchain accepts them with `RUSTC_BOOTSTRAP=1`,
//! which is set for this command only.
//!
//! Depth at speed: the corpus starts from small files only (the tiny reference shape, about
//! 2 KB, with one and with four golden cases, and with binary16 weights), inputs are capped at
//! 4 KiB, and each input is decoded raw and with its CRC repaired, then evaluated when it
//! decodes (the target's comment). No sanitizer: on the host the model format and the runtime
//! contain no `unsafe` code (the runtime's one assembly kernel is built for bare-metal Arm
//! only), and the build keeps debug assertions and overflow checks; ASan would halve the rate
//! without checking anything safe Rust does not already.

use crate::cmd::{self, have, root, Error, Result};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Instant;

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
    if !have("cargo-fuzz") {
        cmd::run(cmd::cargo().args(["install", "cargo-fuzz", "--locked"]))?;
    }
    let dir = root().join("lp3-model-format/fuzz");
    let corpus = dir.join("corpus/decode");
    seed_corpus(&corpus)?;
    let artifacts = dir.join("artifacts/decode");
    let crashes_before = count_files(&artifacts);
    let start = Instant::now();
    let stats = run_fuzzer(&dir, runs, seconds)?;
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
    if done < runs {
        return Err(Error::Check(format!(
            "{done} of {runs} inputs ran in the {seconds} s allowed"
        )));
    }
    Ok(())
}

fn usage() -> Error {
    Error::Usage("usage: cargo xtask fuzz [--runs N] [--seconds S]".into())
}

/// Starts the corpus over from the small seed files (the fuzzer's own additions from earlier
/// runs, which grow with them, are dropped).
fn seed_corpus(corpus: &std::path::Path) -> Result {
    let _ = std::fs::remove_dir_all(corpus);
    std::fs::create_dir_all(corpus).map_err(|e| Error::Check(format!("{}: {e}", corpus.display())))?;
    for (cases, weights) in [(1, "f32"), (4, "f32"), (4, "f16")] {
        let model = crate::firmware::reference_model_with("tiny", cases, weights)?;
        let seed = corpus.join(format!("tiny-{cases}-{weights}.lp3"));
        std::fs::copy(&model, &seed).map_err(|e| Error::Check(format!("{}: {e}", seed.display())))?;
    }
    Ok(())
}

fn count_files(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir).map(|d| d.count()).unwrap_or(0)
}

/// What libFuzzer reported.
struct Stats {
    success: bool,
    executed: Option<u64>,
    per_second: Option<u64>,
}

/// Runs the target, echoing libFuzzer's output and reading its final statistics.
fn run_fuzzer(dir: &std::path::Path, runs: u64, seconds: u64) -> Result<Stats> {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(dir).env("RUSTC_BOOTSTRAP", "1").args([
        "fuzz",
        "run",
        "--sanitizer",
        "none",
        "decode",
        "--",
        &format!("-runs={runs}"),
        &format!("-max_total_time={seconds}"),
        "-max_len=4096",
        "-print_final_stats=1",
    ]);
    eprintln!(
        "$ cargo fuzz run --sanitizer none decode -- -runs={runs} -max_total_time={seconds} -max_len=4096"
    );
    let mut child = c
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::Command(format!("cannot start cargo fuzz: {e}")))?;
    let mut stats = Stats {
        success: false,
        executed: None,
        per_second: None,
    };
    if let Some(err) = child.stderr.take() {
        for line in BufReader::new(err).lines().map_while(std::result::Result::ok) {
            eprintln!("{line}");
            let value = |key: &str| line.strip_prefix(key).and_then(|v| v.trim().parse().ok());
            stats.executed = stats.executed.or(value("stat::number_of_executed_units:"));
            stats.per_second = stats.per_second.or(value("stat::average_exec_per_sec:"));
        }
    }
    let status = child
        .wait()
        .map_err(|e| Error::Command(format!("cargo fuzz: {e}")))?;
    stats.success = status.success();
    Ok(stats)
}
