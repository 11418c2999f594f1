//! The test venv's interpreter (made by `cargo xtask setup`) and the JSON-in, JSON-out call of
//! an oracle script, shared by the tests that check lp3 against Python implementations
//! (`#[path]`-included, so it is not a test of its own).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// `target/deps/venv/bin/python`, or a panic that says how to make it.
pub fn python() -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/deps/venv/bin/python");
    assert!(
        venv.exists(),
        "the test venv is missing at {}: run `cargo xtask setup`",
        venv.display()
    );
    venv
}

/// Runs `tests/oracle/SCRIPT` with `request` as JSON on its stdin; returns its stdout's JSON.
pub fn run_oracle(script: &str, request: &serde_json::Value) -> serde_json::Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/oracle")
        .join(script);
    run_script(&path, request)
}

/// Runs the Python script at `path` (any folder) as [`run_oracle`] runs an oracle.
pub fn run_script(path: &std::path::Path, request: &serde_json::Value) -> serde_json::Value {
    let script = path.display().to_string();
    let mut child = Command::new(python())
        .arg(path)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{script} failed");
    serde_json::from_slice(&out.stdout).unwrap()
}
