//! The `pil` firmware image for processor-in-the-loop tests, built once per test binary.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The repository's root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The `pil` image for thumbv7em-none-eabihf (release), built on first use. Every image of the
/// firmware crate embeds a model at build time; `pil` reads its own from where `lp3 pil` loads
/// it, so the embedded one is the committed cartpole policy.
pub fn image() -> &'static PathBuf {
    static ELF: OnceLock<PathBuf> = OnceLock::new();
    ELF.get_or_init(|| {
        let dir = root().join("firmware-example");
        let status = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
            .current_dir(&dir)
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .env("LP3_MODEL", root().join("policies/cartpole-swingup-mpo.lp3"))
            .args([
                "build",
                "--release",
                "-q",
                "--bin",
                "pil",
                "--target",
                "thumbv7em-none-eabihf",
            ])
            .status()
            .expect("cargo starts");
        assert!(status.success(), "the pil firmware builds");
        dir.join("target/thumbv7em-none-eabihf/release/pil")
    })
}
