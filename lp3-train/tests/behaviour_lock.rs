//! The trainer's behaviour, locked byte for byte: short `actors = 0` runs of LS, MO-MPO and
//! MO-MPO-D on both toy tasks with fixed seeds must give the `policy.lp3` bytes and the
//! non-timing `metrics.csv` columns whose digests are recorded in `behaviour-lock.txt`.
//!
//! A refactor leaves every digest unchanged. A change that alters results on purpose records
//! the new digests (`LP3_BLESS=1 cargo test -p lp3-train --test behaviour_lock`) in a commit of
//! its own that says what changed and why.
//!
//! The digests hold on any x86-64 CPU: the learner's matrix products are fused multiply-adds in
//! a fixed order whatever the vector extensions (`learner::gemm::kernel`), its element-wise
//! kernels give the same bits with and without AVX2 (`learner::simd`). The build settings must
//! be the repository's. A second test runs them on the baseline kernels (the code a CPU without
//! AVX2 or FMA runs) on this CPU. Emulated without FMA (Nehalem) every product is a software
//! `fmaf` and the six runs take hours, so the lock file also records three short runs (one per
//! algorithm, a few updates each). `cargo xtask lock` runs the six natively and on the baseline
//! kernels, then the short ones under `qemu-x86_64 -cpu Haswell` and `-cpu Nehalem` (no AVX) in
//! minutes (`--full`: the six as well), with this test built without lp3-train's `mujoco`
//! feature: MuJoCo's library is built with AVX, and the toy runs do not use it.

use lp3_train::config::{Algorithm, TrainConfig};
use std::path::{Path, PathBuf};

const LOCK_FILE: &str = "tests/behaviour-lock.txt";
const CRC64: crc::Crc<u64> = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);

/// A locked run: (name, task, algorithm, constraint, seed).
type Run = (&'static str, &'static str, Algorithm, &'static str, u64);

/// The locked runs, [`STEPS`] learner steps each.
const RUNS: [Run; 6] = [
    ("schaffer-ls", "toy-schaffer", Algorithm::Ls, "r2>=-2", 3),
    ("schaffer-mo-mpo", "toy-schaffer", Algorithm::MoMpo, "r2>=-2", 3),
    (
        "schaffer-mo-mpo-d",
        "toy-schaffer",
        Algorithm::MoMpoD,
        "r2>=-2",
        3,
    ),
    (
        "fonseca-fleming-ls",
        "toy-fonseca-fleming",
        Algorithm::Ls,
        "r2>=-0.7",
        5,
    ),
    (
        "fonseca-fleming-mo-mpo",
        "toy-fonseca-fleming",
        Algorithm::MoMpo,
        "r2>=-0.7",
        5,
    ),
    (
        "fonseca-fleming-mo-mpo-d",
        "toy-fonseca-fleming",
        Algorithm::MoMpoD,
        "r2>=-0.7",
        5,
    ),
];

/// The short locked runs, [`SHORT_STEPS`] learner steps each: every algorithm, both tasks.
const SHORT_RUNS: [Run; 3] = [
    ("short-schaffer-ls", "toy-schaffer", Algorithm::Ls, "r2>=-2", 3),
    (
        "short-schaffer-mo-mpo-d",
        "toy-schaffer",
        Algorithm::MoMpoD,
        "r2>=-2",
        3,
    ),
    (
        "short-fonseca-fleming-mo-mpo",
        "toy-fonseca-fleming",
        Algorithm::MoMpo,
        "r2>=-0.7",
        5,
    ),
];

/// Learner steps of a locked run, and of a short one.
const STEPS: usize = 120;
const SHORT_STEPS: usize = 6;

/// `metrics.csv` without the columns that measure time (`charts/SPS`, `time/*`).
fn non_timing_columns(csv: &str) -> String {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let keep: Vec<bool> = header
        .iter()
        .map(|h| *h != "charts/SPS" && !h.starts_with("time/"))
        .collect();
    let select = |line: &str| {
        line.split(',')
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(f, _)| f)
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut out = select(&header.join(","));
    for line in lines {
        out.push('\n');
        out.push_str(&select(line));
    }
    out
}

fn run_and_digest(run: &Run, steps: usize) -> String {
    let (name, task, algo, constraint, seed) = *run;
    let mut cfg = TrainConfig::for_task(task, algo);
    cfg.constraints = vec![constraint.to_owned()];
    cfg.steps = steps;
    cfg.log_every = (steps / 6).max(1);
    cfg.eval_episodes = 2;
    cfg.seed = seed;
    assert_eq!(
        cfg.actors, 0,
        "the toy tasks act inline, the only bit-reproducible mode"
    );
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("lock-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    lp3_train::run::train(&cfg, &dir, true).unwrap();
    let policy = std::fs::read(dir.join("policy.lp3")).unwrap();
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let metrics = non_timing_columns(&metrics);
    format!(
        "{name} policy={:016x} metrics={:016x}",
        CRC64.checksum(&policy),
        CRC64.checksum(metrics.as_bytes())
    )
}

#[test]
fn timing_columns_are_the_only_ones_dropped() {
    let csv = "steps,env_steps,losses/critic,charts/SPS,time/actor_ms\n20,40,0.5,99.0,1.2\n";
    assert_eq!(
        non_timing_columns(csv),
        "steps,env_steps,losses/critic\n20,40,0.5"
    );
}

/// Serializes the two tests that train: [`lp3_train::learner::simd::baseline_only`] is
/// process-wide.
static KERNELS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The baseline kernels while it lives: [`lp3_train::learner::simd::baseline_only`] on, and
/// off again when it is dropped, a panic included.
struct Baseline;

impl Baseline {
    fn on() -> Self {
        lp3_train::learner::simd::baseline_only(true);
        Baseline
    }
}

impl Drop for Baseline {
    fn drop(&mut self) {
        lp3_train::learner::simd::baseline_only(false);
    }
}

/// The digest line of each of `runs`, `steps` learner steps each.
fn digests(runs: &[Run], steps: usize) -> Vec<String> {
    runs.iter().map(|run| run_and_digest(run, steps)).collect()
}

/// The lock file.
fn lock_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(LOCK_FILE)
}

/// The runs whose digests `lines` gives differently from the lock file.
fn changed_runs(lines: &[String]) -> Vec<String> {
    let expected = std::fs::read_to_string(lock_path()).unwrap();
    lines
        .iter()
        .filter(|l| !expected.lines().any(|e| e == l.as_str()))
        .cloned()
        .collect()
}

#[test]
fn toy_runs_give_the_recorded_bytes() {
    let _kernels = KERNELS.lock().unwrap_or_else(|e| e.into_inner());
    lp3_train::learner::simd::baseline_only(false);
    let lines = digests(&RUNS, STEPS);
    if std::env::var("LP3_BLESS").as_deref() == Ok("1") {
        let short = digests(&SHORT_RUNS, SHORT_STEPS);
        let all = [lines, short].concat();
        std::fs::write(lock_path(), all.join("\n") + "\n").unwrap();
        return;
    }
    let changed = changed_runs(&lines);
    assert!(
        changed.is_empty(),
        "behaviour changed; these runs now give other bytes than {LOCK_FILE} records:\n{}\n\
         (a deliberate change records them with LP3_BLESS=1, in a commit that says why)",
        changed.join("\n")
    );
}

/// The same runs with every learner kernel on its baseline version, the code a CPU without
/// AVX2 or FMA runs (scalar `f32::mul_add` products), here on this CPU: the recorded bytes must
/// not depend on the vector path taken. `cargo xtask lock` runs it with the C library told to
/// pick the maths variants (`expf`, `logf`) it picks on a CPU without AVX and FMA.
/// About 40 times the vector kernels' time: `cargo xtask lock` runs it, `cargo test` skips it;
/// the suite's `simd_agrees` compares the two paths on a shorter run.
#[test]
#[ignore = "minutes: `cargo xtask lock` runs it"]
fn toy_runs_give_the_recorded_bytes_on_the_baseline_kernels() {
    let _kernels = KERNELS.lock().unwrap_or_else(|e| e.into_inner());
    let _baseline = Baseline::on();
    let active = (
        lp3_train::learner::simd::active(),
        lp3_train::learner::gemm::kernel::active(),
    );
    assert_eq!(
        active,
        ("baseline", "baseline"),
        "the baseline kernels were not forced"
    );
    let lines = digests(&RUNS, STEPS);
    let changed = changed_runs(&lines);
    assert!(
        changed.is_empty(),
        "on the baseline kernels these runs give other bytes than {LOCK_FILE} records:\n{}",
        changed.join("\n")
    );
}

/// The short runs ([`SHORT_RUNS`]) against their recorded bytes: what `cargo xtask lock` runs
/// under an emulated CPU, where the six full runs would take hours without FMA.
#[test]
fn short_toy_runs_give_the_recorded_bytes() {
    let _kernels = KERNELS.lock().unwrap_or_else(|e| e.into_inner());
    lp3_train::learner::simd::baseline_only(false);
    let changed = changed_runs(&digests(&SHORT_RUNS, SHORT_STEPS));
    assert!(
        changed.is_empty(),
        "behaviour changed; these short runs now give other bytes than {LOCK_FILE} records:\n{}\n\
         (a deliberate change records them with LP3_BLESS=1 on the full lock's test)",
        changed.join("\n")
    );
}

/// The digest of [`mul_add_bits`], recorded on a CPU with FMA (where `f32::mul_add`, a call of
/// compiler-builtins' `fmaf` in a crate built for baseline x86-64, runs the FMA instruction).
const MUL_ADD_DIGEST: u64 = 0x6834_7cd7_bc97_fdd3;

/// A fixed stream of 32-bit patterns (SplitMix64's output, high half dropped).
struct Bits(u64);

impl Bits {
    fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z ^ (z >> 31)) as u32
    }

    /// The next pattern that is a finite float.
    fn finite(&mut self) -> f32 {
        loop {
            let x = f32::from_bits(self.next());
            if x.is_finite() {
                return x;
            }
        }
    }
}

/// `f32::mul_add` of 4,000,000 fixed triples, as bytes: floats of every magnitude (infinities
/// and subnormal results included); floats in [−2, 2), the learner's scale; cancellations
/// `a · b − round(a · b)`, whose result is the product's rounding error and exact only if the
/// product is not rounded first; and products exactly halfway between two floats plus a `c`
/// too small for f64 to keep, the double rounding a software `fmaf` must get right.
fn mul_add_bits() -> Vec<u8> {
    let mut bits = Bits(0x9e37_79b9_7f4a_7c15);
    // A float in [1, 2) with the mantissa of `x`.
    let unit = |x: f32| f32::from_bits(x.to_bits() & 0x007f_ffff | 0x3f80_0000);
    let mut bytes = Vec::with_capacity(16_000_000);
    // A float in [1, 2) with 13 significant bits, the last one set: the product of two has
    // 25 or 26 significant bits, and with 25 it lies exactly halfway between two floats.
    let odd13 = |x: f32| f32::from_bits(x.to_bits() & 0x007f_f000 | 0x3f80_0800);
    for i in 0..4_000_000u32 {
        let (a, b, c) = match i % 4 {
            0 => (bits.finite(), bits.finite(), bits.finite()),
            1 => {
                let [a, b, c] = [(); 3].map(|_| unit(bits.finite()) * 4.0 - 6.0);
                (a, b, c)
            }
            2 => {
                let (a, b) = (unit(bits.finite()), unit(bits.finite()));
                (a, b, -(a * b))
            }
            _ => {
                // A halfway product and ±2^-55 … 2^-94: below half an f64 ulp of the product,
                // so a sum in f64 rounded to f32 lands on the tie, while the fused result
                // rounds towards c.
                let (a, b, r) = (odd13(bits.finite()), odd13(bits.finite()), bits.next());
                let c = f32::from_bits((127 - 55 - (r % 40)) << 23 | (r & 0x8000_0000));
                (a, b, c)
            }
        };
        bytes.extend_from_slice(&a.mul_add(b, c).to_bits().to_le_bytes());
    }
    bytes
}

/// The learner's products are scalar `f32::mul_add` on a CPU without FMA: there it runs
/// compiler-builtins' software `fmaf`, which must give the FMA instruction's bits.
/// `cargo xtask lock` runs this under each `qemu-x86_64 -cpu` model, Nehalem's software path
/// included, in seconds, before the lock's runs.
#[test]
fn mul_add_gives_the_recorded_bits() {
    let digest = CRC64.checksum(&mul_add_bits());
    assert_eq!(
        digest, MUL_ADD_DIGEST,
        "f32::mul_add gave other bits ({digest:#018x}) than a CPU with FMA"
    );
}
