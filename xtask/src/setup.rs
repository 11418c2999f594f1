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
const PACKAGES: [(&str, &str); 7] = [
    ("qemu-system-arm", "qemu-system-arm"),
    ("binutils-arm-none-eabi", "arm-none-eabi-size"),
    ("qemu-user", "qemu-aarch64"),
    ("gcc-aarch64-linux-gnu", "aarch64-linux-gnu-gcc"),
    ("libc6-dev-arm64-cross", "/usr/aarch64-linux-gnu/lib/libc.so.6"),
    // The broker of distributed runs; the tests start their own server on a free port.
    ("redis-server", "redis-server"),
    // Makes the certificates of the broker's TLS test.
    ("openssl", "openssl"),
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
    python_deps()?;
    eprintln!(
        "setup: targets {}, QEMU, binutils, aarch64 cross tools, Redis, MuJoCo {MUJOCO}, dm_control {DM_CONTROL} and its venv (with onnx {ONNX}, onnxruntime {ONNXRUNTIME}, the lp3 Python package) present; the Safety-Gymnasium and Meta-World venvs where they could be built",
        TARGETS.join(", ")
    );
    Ok(())
}

/// MuJoCo release (the PyPI wheel ships `libmujoco.so` and headers; mujoco-rs 7.0.0 wraps it).
pub const MUJOCO: &str = "3.17.0";
/// dm_control release: the Control Suite's models, and the reference the parity tests use.
pub const DM_CONTROL: &str = "1.0.50";
/// onnx release whose checker the ONNX export test runs.
pub const ONNX: &str = "1.23.2";
/// onnxruntime release that runs the exported graphs in the ONNX export test.
pub const ONNXRUNTIME: &str = "1.31.1";
/// maturin release that builds the Python package's wheel.
pub const MATURIN: &str = "1.16.0";
/// pytest release that runs the Python package's tests.
pub const PYTEST: &str = "9.2.0";
/// gymnasium release of the Python package's example loop.
pub const GYMNASIUM: &str = "1.4.0";
/// pymoo release whose hypervolume checks `lp3 front`'s.
pub const PYMOO: &str = "0.6.2";
/// imageio, which Gymnasium's MuJoCo environments import (the `gym:` bridge's benchmark).
pub const IMAGEIO: &str = "2.38.1";
/// MO-Gymnasium, whose vector rewards the `gym:` bridge reads (its tests).
pub const MO_GYMNASIUM: &str = "1.3.2";
/// TensorBoard, whose own event reader checks the event files a run writes.
pub const TENSORBOARD: &str = "2.21.0";
/// Safety-Gymnasium, in a venv of its own: it pins gymnasium 0.28.1, mujoco 2.3.3 and pygame
/// 2.1.0, and needs CPython 3.10 (pygame 2.1.0 has no 3.11 wheel, and its geometry classes
/// are dataclasses with array defaults, which 3.11 refuses).
pub const SAFETY_GYMNASIUM: &str = "1.0.0";
/// Meta-World, in a venv of its own: 3.1.1 pins mujoco 3.3.0, and its Sawyer envs do not build
/// on the project's mujoco 3.17.0 (their mocap welds' `eq_data` has 11 values, 3.17's 12).
pub const METAWORLD: &str = "3.1.1";
/// packaging, which Gymnasium's MuJoCo renderer imports without declaring it (Meta-World's venv).
pub const PACKAGING: &str = "26.4";

/// A CPython 3.10 interpreter: `python3.10` on the PATH, else pyenv's.
pub fn python310() -> Option<std::path::PathBuf> {
    let works = |p: &std::path::Path| {
        Command::new(p)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let on_path = std::path::PathBuf::from("python3.10");
    if works(&on_path) {
        return Some(on_path);
    }
    let root = Command::new("pyenv").arg("root").output().ok()?;
    let versions = std::path::PathBuf::from(String::from_utf8_lossy(&root.stdout).trim()).join("versions");
    let mut found: Vec<_> = std::fs::read_dir(versions)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("3.10"))
        })
        .map(|p| p.join("bin/python3.10"))
        .filter(|p| works(p))
        .collect();
    found.sort();
    found.pop()
}

/// The Safety-Gymnasium venv (`target/deps/safety-venv`), when a CPython 3.10 is here.
fn safety_venv() -> Result {
    let marker = format!(".lp3-safety-gymnasium-{SAFETY_GYMNASIUM}");
    optional_venv("safety-venv", &marker, |venv| {
        let Some(python) = python310() else {
            return Err(
                "no CPython 3.10 here (python3.10, or pyenv's): the Safety-Gymnasium venv is not built"
                    .into(),
            );
        };
        cmd::run(Command::new(&python).args(["-m", "venv"]).arg(venv))
            .and_then(|()| {
                cmd::run(
                    pip(venv.join("bin/python"))
                        .arg("--only-binary=:all:")
                        .arg(format!("safety-gymnasium=={SAFETY_GYMNASIUM}")),
                )
            })
            .map_err(|e| {
                format!(
                    "the Safety-Gymnasium venv could not be built with {}: {e}",
                    python.display()
                )
            })
    })
}

/// A venv the rest of the project does not need (`target/deps/NAME`), built by `build` once per
/// `marker`. Where it cannot be built, `NAME.absent` holds `build`'s reason, setup says it and
/// goes on, and the venv's test is counted skipped with that reason.
fn optional_venv(
    name: &str,
    marker: &str,
    build: impl FnOnce(&std::path::Path) -> std::result::Result<(), String>,
) -> Result {
    let venv = deps_dir().join(name);
    let marker = venv.join(marker);
    if marker.exists() {
        return Ok(());
    }
    let absent = deps_dir().join(format!("{name}.absent"));
    let _ = std::fs::remove_file(&absent);
    if let Err(why) = build(&venv) {
        println!("setup: {why}");
        let _ = std::fs::remove_dir_all(&venv);
        return std::fs::write(&absent, why).map_err(|e| Error::Check(format!("{}: {e}", absent.display())));
    }
    std::fs::write(&marker, b"").map_err(|e| Error::Check(format!("{}: {e}", marker.display())))
}

/// The ignored folder the Python-side dependencies go into.
pub fn deps_dir() -> std::path::PathBuf {
    cmd::root().join("target/deps")
}

/// `PYTHON -m pip install -q` without pip's version check and root warning.
fn pip(python: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut c = Command::new(python);
    c.args([
        "-m",
        "pip",
        "install",
        "-q",
        "--disable-pip-version-check",
        "--root-user-action=ignore",
    ]);
    c
}

fn pip_target(package: &str, dir: &std::path::Path) -> Result {
    cmd::run(
        pip("python3")
            .args(["--no-deps", "--target"])
            .arg(dir)
            .arg(package),
    )
}

/// MuJoCo's shared library for mujoco-rs to link (`.cargo/config.toml` names the folder), the
/// dm_control files for lp3-env to load, and a venv with dm_control for the parity tests.
fn python_deps() -> Result {
    let deps = deps_dir();
    let lib = deps.join("mujoco/mujoco").join(format!("libmujoco.so.{MUJOCO}"));
    if !lib.exists() {
        pip_target(&format!("mujoco=={MUJOCO}"), &deps.join("mujoco"))?;
    }
    if !lib.exists() {
        return Err(Error::Check(format!(
            "the mujoco wheel did not provide {}",
            lib.display()
        )));
    }
    let link_dir = deps.join("mujoco/lib");
    std::fs::create_dir_all(&link_dir).map_err(|e| Error::Check(format!("{}: {e}", link_dir.display())))?;
    for name in ["libmujoco.so".to_string(), format!("libmujoco.so.{MUJOCO}")] {
        let link = link_dir.join(&name);
        if std::fs::symlink_metadata(&link).is_err() {
            std::os::unix::fs::symlink(format!("../mujoco/libmujoco.so.{MUJOCO}"), &link)
                .map_err(|e| Error::Check(format!("{}: {e}", link.display())))?;
        }
    }
    let suite = deps.join("dm_control/dm_control/suite");
    if !suite.join("cartpole.xml").exists() {
        pip_target(&format!("dm-control=={DM_CONTROL}"), &deps.join("dm_control"))?;
    }
    let venv = deps.join("venv");
    let marker = venv.join(format!(".lp3-mujoco-{MUJOCO}-dm-control-{DM_CONTROL}"));
    if !marker.exists() {
        cmd::run(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
        cmd::run(
            pip(venv.join("bin/python"))
                .arg(format!("mujoco=={MUJOCO}"))
                .arg(format!("dm-control=={DM_CONTROL}")),
        )?;
        cmd::run(
            Command::new(venv.join("bin/python"))
                .env("MUJOCO_GL", "disable")
                .args([
                    "-c",
                    "from dm_control import suite; suite.load('cartpole', 'swingup')",
                ]),
        )?;
        std::fs::write(&marker, b"").map_err(|e| Error::Check(format!("{}: {e}", marker.display())))?;
    }
    venv_extras(&venv)?;
    safety_venv()?;
    metaworld_venv()
}

/// The Meta-World venv (`target/deps/metaworld-venv`): `push-wall-v3` with the user's own cost
/// wrapper is the guide's robot-arm example (`docs/your-own-env.md`). Optional, as the
/// Safety-Gymnasium venv.
fn metaworld_venv() -> Result {
    let marker = format!(".lp3-metaworld-{METAWORLD}-gymnasium-{GYMNASIUM}-packaging-{PACKAGING}");
    optional_venv("metaworld-venv", &marker, |venv| {
        let _ = std::fs::remove_dir_all(venv);
        let python = venv.join("bin/python");
        cmd::run(Command::new("python3").args([
            "-c",
            "import sys; v = sys.version_info[:2]; sys.exit(f'Meta-World 3.1.1 needs CPython 3.10 to 3.13, python3 is {v}' if not (3, 10) <= v < (3, 14) else 0)",
        ]))
        .and_then(|()| cmd::run(Command::new("python3").args(["-m", "venv"]).arg(venv)))
        .and_then(|()| {
            cmd::run(
                pip(&python)
                    .arg(format!("metaworld=={METAWORLD}"))
                    .arg(format!("gymnasium=={GYMNASIUM}"))
                    .arg(format!("packaging=={PACKAGING}")),
            )
        })
        .and_then(|()| {
            cmd::run(Command::new(&python).env("MUJOCO_GL", "disable").args([
                "-c",
                "import gymnasium, metaworld; gymnasium.make('Meta-World/MT1', env_name='push-wall-v3').reset(seed=0)",
            ]))
        })
        .map_err(|e| format!("the Meta-World venv could not be built: {e}"))
    })
}

/// The venv's packages for the ONNX tests (onnx's checker and onnxruntime) and the Python
/// package (maturin, pytest, gymnasium for its example and the `gym:` tasks), pymoo (the
/// front's hypervolume), imageio (Gymnasium's MuJoCo envs), MO-Gymnasium and TensorBoard (its
/// event reader checks a run's event files), installed once per set of versions.
fn venv_extras(venv: &std::path::Path) -> Result {
    let marker = venv.join(format!(
        ".lp3-onnx-{ONNX}-onnxruntime-{ONNXRUNTIME}-maturin-{MATURIN}-pytest-{PYTEST}-gymnasium-{GYMNASIUM}-pymoo-{PYMOO}-imageio-{IMAGEIO}-mo-gymnasium-{MO_GYMNASIUM}-tensorboard-{TENSORBOARD}"
    ));
    if !marker.exists() {
        cmd::run(
            pip(venv.join("bin/python"))
                .arg(format!("onnx=={ONNX}"))
                .arg(format!("onnxruntime=={ONNXRUNTIME}"))
                .arg(format!("maturin=={MATURIN}"))
                .arg(format!("pytest=={PYTEST}"))
                .arg(format!("gymnasium=={GYMNASIUM}"))
                .arg(format!("pymoo=={PYMOO}"))
                .arg(format!("imageio=={IMAGEIO}"))
                .arg(format!("mo-gymnasium=={MO_GYMNASIUM}"))
                .arg(format!("tensorboard=={TENSORBOARD}")),
        )?;
        std::fs::write(&marker, b"").map_err(|e| Error::Check(format!("{}: {e}", marker.display())))?;
    }
    python_package(venv)
}

/// The Python package (`lp3-py`) built by maturin into a wheel and installed into the venv.
/// cargo rebuilds only what changed, so this is quick when nothing did.
fn python_package(venv: &std::path::Path) -> Result {
    let python = venv.join("bin/python");
    let wheels = cmd::root().join("target/wheels");
    let _ = std::fs::remove_dir_all(&wheels);
    cmd::run(
        Command::new(venv.join("bin/maturin"))
            .args(["build", "--release", "--quiet", "--manifest-path"])
            .arg(cmd::root().join("lp3-py/Cargo.toml"))
            .arg("--interpreter")
            .arg(&python)
            .arg("--out")
            .arg(&wheels),
    )?;
    let wheel = std::fs::read_dir(&wheels)
        .map_err(|e| Error::Check(format!("{}: {e}", wheels.display())))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "whl"))
        .ok_or_else(|| Error::Check(format!("maturin wrote no wheel into {}", wheels.display())))?;
    cmd::run(pip(&python).args(["--force-reinstall", "--no-deps"]).arg(&wheel))
}
