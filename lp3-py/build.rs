//! Bakes the digest of the wheel's sources into the module (`lp3.__source_digest__`), so the
//! Python package's test can refuse a wheel built from other sources than the tree's.

include!("source_digest.rs");

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for part in SOURCE_PARTS {
        println!("cargo:rerun-if-changed=../{part}/src");
        println!("cargo:rerun-if-changed=../{part}/Cargo.toml");
    }
    for file in PACKAGE_FILES {
        println!("cargo:rerun-if-changed={file}");
    }
    println!("cargo:rustc-env=LP3_SOURCE_DIGEST={}", source_digest(&root));
}
