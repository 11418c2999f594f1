//! Bit equality across targets: the three reference shapes, each with `f32` weights and with
//! binary16 weights, 256 golden cases each (zeros, large magnitudes, subnormals, actions at the
//! bounds), written by this (debug) build of the runtime and re-evaluated by
//! * this process (debug build),
//! * `lp3-conformance` built in release, and in release with `-C target-cpu=native`,
//! * `lp3-conformance` built for aarch64-unknown-linux-gnu, run under `qemu-aarch64`,
//! * the `conformance` firmware for thumbv7em-none-eabihf under QEMU `mps2-an386` (Cortex-M4F)
//!   and for thumbv7m-none-eabi (soft float) under `mps2-an385`.
//!
//! Each build runs the golden self-test, which compares every action bit. The tools come from
//! `cargo xtask setup`.

use lp3_runtime::Policy;
use lp3_tests::golden::{reference_file, reference_file_f16};
use lp3_tests::reference::Shape;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

const CASES: usize = 256;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn work_dir() -> PathBuf {
    root().join("target/lp3-cross")
}

/// The six model files (each shape with `f32` and with binary16 weights) and their names,
/// written once per test run.
fn models() -> &'static Vec<(String, PathBuf)> {
    static MODELS: OnceLock<Vec<(String, PathBuf)>> = OnceLock::new();
    MODELS.get_or_init(|| {
        std::fs::create_dir_all(work_dir()).unwrap();
        let mut files = Vec::new();
        for &shape in Shape::ALL.iter() {
            for (suffix, bytes) in [
                ("", reference_file(shape, 2024, CASES)),
                ("-f16", reference_file_f16(shape, 2024, CASES)),
            ] {
                let name = format!("{}{suffix}", shape.name());
                let path = work_dir().join(format!("{name}.lp3"));
                std::fs::write(&path, bytes).unwrap();
                files.push((name, path));
            }
        }
        files
    })
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(root())
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS");
    c
}

fn run(c: &mut Command) -> String {
    let out = c
        .output()
        .unwrap_or_else(|e| panic!("cannot start {c:?}: {e} (run `cargo xtask setup`)"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{c:?} failed with {}:\n{text}", out.status);
    text
}

/// Builds `lp3-conformance` into its own target dir and returns the binary.
fn host_conformance(dir: &str, target: Option<&str>, rustflags: Option<&str>) -> PathBuf {
    let target_dir = work_dir().join(dir);
    let mut c = cargo();
    c.args([
        "build",
        "--release",
        "-q",
        "-p",
        "lp3-tests",
        "--bin",
        "lp3-conformance",
    ])
    .arg("--target-dir")
    .arg(&target_dir);
    if let Some(t) = target {
        c.args(["--target", t]);
    }
    if let Some(f) = rustflags {
        c.env("RUSTFLAGS", f);
    }
    run(&mut c);
    let mut bin = target_dir;
    if let Some(t) = target {
        bin.push(t);
    }
    bin.join("release/lp3-conformance")
}

fn assert_bit_exact(output: &str, name: &str, target: &str) {
    let expected = format!("self-test: {CASES} cases bit-exact");
    assert!(output.contains(&expected), "{name} on {target}: {output}");
}

#[test]
fn debug_build_in_process() {
    for (name, path) in models() {
        let bytes = std::fs::read(path).unwrap();
        let policy = Policy::from_bytes(&bytes).unwrap();
        let mut scratch = vec![0.0; policy.scratch_len()];
        let mut out = vec![0.0; policy.action_dim()];
        assert_eq!(policy.self_test(&mut scratch, &mut out), Ok(CASES), "{name}");
    }
}

#[test]
fn x86_64_release_and_target_cpu_native() {
    for (dir, flags) in [("release", None), ("native", Some("-C target-cpu=native"))] {
        let bin = host_conformance(dir, None, flags);
        for (name, path) in models() {
            let out = run(Command::new(&bin).arg(path));
            assert_bit_exact(&out, name, dir);
        }
    }
}

#[test]
fn aarch64_linux_under_qemu_user() {
    let bin = host_conformance("aarch64", Some("aarch64-unknown-linux-gnu"), None);
    for (name, path) in models() {
        let out = run(Command::new("qemu-aarch64")
            .args(["-L", "/usr/aarch64-linux-gnu"])
            .arg(&bin)
            .arg(path));
        assert_bit_exact(&out, name, "aarch64");
        assert!(out.contains("aarch64"), "{out}");
    }
}

/// The firmware's target dir is shared: one firmware build-and-run at a time.
static FIRMWARE: Mutex<()> = Mutex::new(());

fn firmware(target: &str, machine: &str, cpu: &str) {
    let _guard = FIRMWARE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = root().join("firmware-example");
    for (name, path) in models() {
        let mut build = cargo();
        build.current_dir(&dir).env("LP3_MODEL", path).args([
            "build",
            "--release",
            "-q",
            "--bin",
            "conformance",
            "--target",
            target,
        ]);
        run(&mut build);
        let elf = dir.join("target").join(target).join("release/conformance");
        let out = run(Command::new("qemu-system-arm")
            .args([
                "-cpu",
                cpu,
                "-machine",
                machine,
                "-nographic",
                "-semihosting-config",
                "enable=on,target=native",
                "-icount",
                "shift=0,align=off,sleep=off",
                "-kernel",
            ])
            .arg(&elf));
        assert_bit_exact(&out, name, target);
    }
}

#[test]
fn cortex_m4f_hard_float_under_qemu_mps2_an386() {
    firmware("thumbv7em-none-eabihf", "mps2-an386", "cortex-m4");
}

#[test]
fn cortex_m3_soft_float_under_qemu_mps2_an385() {
    firmware("thumbv7m-none-eabi", "mps2-an385", "cortex-m3");
}
