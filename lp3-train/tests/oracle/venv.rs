//! The test venv's interpreter (made by `cargo xtask setup`), shared by the tests that check
//! lp3 against Python implementations (`#[path]`-included, so it is not a test of its own).

use std::path::PathBuf;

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
