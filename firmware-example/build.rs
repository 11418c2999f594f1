//! Puts `memory.x` on the linker path and locates the model to embed.
//!
//! The model comes from `LP3_MODEL` (a path); `cargo xtask firmware` writes one and sets it.

use std::env;
use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is in the package");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=LP3_MODEL");
    let target = env::var("TARGET").unwrap_or_default();
    if !target.starts_with("thumb") {
        return;
    }
    let model = match env::var("LP3_MODEL") {
        Ok(path) => PathBuf::from(path),
        Err(_) => panic!(
            "LP3_MODEL is not set: it must name the .lp3 file to embed. \
             Run `cargo xtask firmware` from the repository root, which builds one."
        ),
    };
    let model =
        std::fs::canonicalize(&model).unwrap_or_else(|e| panic!("LP3_MODEL={}: {e}", model.display()));
    println!("cargo:rerun-if-changed={}", model.display());
    println!("cargo:rustc-env=LP3_MODEL_PATH={}", model.display());
}
