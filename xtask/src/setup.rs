//! `cargo xtask setup`: installs what the project needs; does nothing for what is there.

use crate::cmd::{self, have, Error, Result};
use std::process::Command;

/// Rust targets: the MCU (hard and soft float) and aarch64 Linux for the cross-target tests.
pub const TARGETS: [&str; 3] = [
    "thumbv7em-none-eabihf",
    "thumbv7m-none-eabi",
    "aarch64-unknown-linux-gnu",
];

/// Debian packages, each with a program that shows it is installed.
const PACKAGES: [(&str, &str); 5] = [
    ("qemu-system-arm", "qemu-system-arm"),
    ("binutils-arm-none-eabi", "arm-none-eabi-size"),
    ("qemu-user", "qemu-aarch64"),
    ("gcc-aarch64-linux-gnu", "aarch64-linux-gnu-gcc"),
    ("libc6-dev-arm64-cross", "/usr/aarch64-linux-gnu/lib/libc.so.6"),
];

pub fn run() -> Result {
    let installed = cmd::output(Command::new("rustup").args(["target", "list", "--installed"]))?;
    let missing: Vec<&str> = TARGETS
        .iter()
        .copied()
        .filter(|t| !installed.lines().any(|l| l.trim() == *t))
        .collect();
    if !missing.is_empty() {
        cmd::run(Command::new("rustup").args(["target", "add"]).args(&missing))?;
    }
    for component in ["rustfmt", "clippy"] {
        let probe = if component == "rustfmt" {
            "rustfmt"
        } else {
            "cargo-clippy"
        };
        if !have(probe) {
            cmd::run(Command::new("rustup").args(["component", "add", component]))?;
        }
    }
    let missing: Vec<&str> = PACKAGES
        .iter()
        .filter(|(_, probe)| {
            if probe.starts_with('/') {
                !std::path::Path::new(probe).exists()
            } else {
                !have(probe)
            }
        })
        .map(|(package, _)| *package)
        .collect();
    if !missing.is_empty() {
        let root = Command::new("id")
            .arg("-u")
            .output()
            .map(|o| o.stdout == b"0\n")
            .unwrap_or(false);
        let apt = |args: &[&str]| {
            let mut c = if root {
                Command::new("apt-get")
            } else {
                Command::new("sudo")
            };
            if !root {
                c.arg("apt-get");
            }
            c.env("DEBIAN_FRONTEND", "noninteractive").args(args);
            cmd::run(&mut c)
        };
        apt(&["update", "-q"])?;
        let mut install = vec!["install", "-y", "-q", "--no-install-recommends"];
        install.extend(&missing);
        apt(&install)?;
    }
    for (package, probe) in PACKAGES {
        let ok = if probe.starts_with('/') {
            std::path::Path::new(probe).exists()
        } else {
            have(probe)
        };
        if !ok {
            return Err(Error::Check(format!(
                "{package} is still missing after installing it"
            )));
        }
    }
    eprintln!(
        "setup: targets {} and QEMU, binutils, aarch64 cross tools present",
        TARGETS.join(", ")
    );
    Ok(())
}
