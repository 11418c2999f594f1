//! The Python package (`lp3-py`, installed into the test venv by `cargo xtask setup`) against
//! lp3-runtime: writes the three reference shapes (64 stress golden cases each), the trained
//! cartpole policy and three hostile files into a folder, and runs `lp3-py/tests/test_lp3.py`
//! with the venv's pytest on them: bit-identical actions (single and batched), percentiles,
//! errors as exceptions.

use lp3_tests::golden::reference_file;
use lp3_tests::reference::Shape;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

mod digest {
    include!("../../lp3-py/source_digest.rs");
}

#[test]
fn the_python_package_agrees_with_the_runtime() {
    let python = root().join("target/deps/venv/bin/python");
    assert!(
        python.exists(),
        "the test venv is missing at {}: run `cargo xtask setup`",
        python.display()
    );
    // The installed wheel must be built from these sources, or this test would check old code.
    let out = Command::new(&python)
        .args(["-c", "import lp3; print(lp3.__source_digest__)"])
        .output()
        .unwrap();
    let installed = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    assert_eq!(
        installed,
        digest::source_digest(&root()),
        "the venv's lp3 wheel was built from other sources than lp3-py, lp3-runtime and \
         lp3-model-format have now: run `cargo xtask setup` ({})",
        String::from_utf8_lossy(&out.stderr)
    );
    let dir = root().join("target/lp3-python");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("hostile")).unwrap();
    for shape in Shape::ALL {
        write(
            &dir.join(format!("{}.lp3", shape.name())),
            &reference_file(shape, 11, 64),
        );
    }
    let trained = std::fs::read(root().join("policies/cartpole-swingup-mpo.lp3")).unwrap();
    write(&dir.join("cartpole-swingup-mpo.lp3"), &trained);
    let tiny = reference_file(Shape::Tiny, 11, 4);
    let mut flipped = tiny.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x10;
    let hostile = [
        ("truncated", tiny[..tiny.len() / 2].to_vec()),
        ("flipped", flipped),
        ("not-lp3", b"this is not a policy file, just text".to_vec()),
    ];
    for (name, bytes) in hostile {
        assert!(
            lp3_runtime::Policy::from_bytes(&bytes).is_err(),
            "{name} must be refused"
        );
        write(&dir.join(format!("hostile/{name}.bin")), &bytes);
    }
    let status = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(root().join("lp3-py/tests/test_lp3.py"))
        .env("LP3_TEST_MODELS", &dir)
        .status()
        .unwrap();
    assert!(status.success(), "pytest failed on lp3-py/tests/test_lp3.py");
}
