//! `cargo xtask bench runtime|learner|env`. runtime: per-inference latency of lp3-runtime beside candle, a plain
//! nalgebra version, and two physical bounds measured on this machine (see `bench/`).
//! learner: updates/s and the E-step FLOP rate (see `lp3-train/benches/learner.rs`).
//! env: Control Suite steps/s beside a raw `mj_step` loop and dm_control (`lp3-env/benches/env.rs`),
//! and a Gymnasium env through the `gym:` bridge beside a plain Python loop (`benches/gym_bridge.rs`).
//! broker: transitions/s through Redis beside an in-process actor thread, and the learner's
//! updates/s with 0, 1 and 2 actor processes (`lp3-train/benches/broker.rs`).
//! mcu: instructions per inference and per multiply-accumulate on the emulated Cortex-M4F,
//! the assembly kernels beside the portable ones, for each reference shape with f32 and with
//! binary16 weights, and the flash each file takes.

use crate::cmd::{self, Error, Result};

pub fn run(args: &[String]) -> Result {
    match args.first().map(String::as_str) {
        Some("runtime") => cmd::run(cmd::cargo().env("RAYON_NUM_THREADS", "1").args([
            "bench",
            "--manifest-path",
            "bench/Cargo.toml",
            "--bench",
            "runtime",
        ])),
        Some("learner") => cmd::run(cmd::cargo().args(["bench", "-p", "lp3-train", "--bench", "learner"])),
        Some("env") => {
            crate::setup::run()?;
            cmd::run(cmd::cargo().args(["bench", "-p", "lp3-env", "--bench", "env"]))?;
            cmd::run(cmd::cargo().args(["bench", "-p", "lp3-env", "--bench", "gym_bridge"]))
        }
        Some("broker") => {
            crate::setup::run()?;
            cmd::build_bin(
                "lp3-train",
                "lp3",
                true,
                "the broker bench spawns learners and actors",
            )?;
            cmd::run(cmd::cargo().args(["bench", "-p", "lp3-train", "--bench", "broker"]))
        }
        Some("train") => train(args.get(1).and_then(|s| s.parse().ok()).unwrap_or(200)),
        Some("mcu") => mcu(),
        _ => Err(Error::Usage(
            "usage: cargo xtask bench runtime|learner|env|broker|mcu|train [STEPS]".into(),
        )),
    }
}

/// `bench train [STEPS]`: one LP3[MO-MPO-D] run of STEPS learner steps (default 200) on
/// cartpole-swingup and on walker-walk with the task defaults (`TrainConfig::for_task`), and
/// the throughput each phase reached, from the runs' own timing in `summary.json`.
fn train(steps: usize) -> Result {
    crate::setup::run()?;
    let out = cmd::root().join("target/bench-train");
    let mut rows = Vec::new();
    for (task, constraint) in [
        ("cartpole-swingup", "balance_velocity>=-100"),
        ("walker-walk", "joint_velocity>=-100"),
    ] {
        let dir = out.join(task);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&out).map_err(|e| Error::Check(format!("{}: {e}", out.display())))?;
        let config = out.join(format!("{task}.toml"));
        std::fs::write(
            &config,
            format!(
                "task = \"{task}\"\nalgo = \"mo-mpo-d\"\nconstraints = [\"{constraint}\"]\nsteps = {steps}\n\
                 eval_episodes = 1\nlog_every = {steps}\n"
            ),
        )
        .map_err(|e| Error::Check(format!("{}: {e}", config.display())))?;
        let start = std::time::Instant::now();
        cmd::run(
            cmd::release_bin("lp3-train", "lp3")
                .args(["train", "--quiet", "--config"])
                .arg(&config)
                .arg("--out")
                .arg(&dir),
        )?;
        let wall = start.elapsed().as_secs_f64();
        let text = std::fs::read_to_string(dir.join("summary.json"))
            .map_err(|e| Error::Check(format!("{}: {e}", dir.display())))?;
        let field = |key: &str| -> f64 {
            let at = text.find(&format!("\"{key}\":")).map(|i| i + key.len() + 3);
            at.and_then(|i| {
                text[i..]
                    .trim_start()
                    .split([',', '\n', '}'])
                    .next()?
                    .trim()
                    .parse()
                    .ok()
            })
            .unwrap_or(f64::NAN)
        };
        rows.push((
            task,
            field("loop_env_steps"),
            field("actor_seconds"),
            field("learner_seconds"),
            field("episodes_seconds"),
            wall,
        ));
    }
    println!("LP3[MO-MPO-D], {steps} learner steps, task defaults (TrainConfig::for_task: actor threads beside the learner)");
    println!(
        "{:<18} {:>10} {:>14} {:>16} {:>12} {:>14}",
        "task", "env steps", "env steps/s", "updates/s", "loop s", "command s"
    );
    for (task, env_steps, actor_s, learner_s, episodes_s, wall) in rows {
        // A summary from before the episodes had a phase of their own has none: in the learner's.
        let episodes_s = if episodes_s.is_nan() { 0.0 } else { episodes_s };
        let loop_s = actor_s + learner_s + episodes_s;
        println!(
            "{task:<18} {env_steps:>10.0} {:>14.0} {:>16.2} {loop_s:>12.1} {wall:>14.1}",
            env_steps / loop_s,
            steps as f64 / learner_s,
        );
    }
    println!("env steps/s: environment steps over the training loop's wall time; updates/s: over the learner phase;");
    println!(
        "loop s: acting, learning and the deterministic policy's episodes; command s: the whole `lp3 train` \
         (build check, replay warm-up, export, evaluation)"
    );
    Ok(())
}

/// What one conformance run printed.
struct McuRun {
    instructions: u64,
    model_bytes: u64,
    /// `(layer, "INxOUT", instructions per MAC)` per linear layer.
    layers: Vec<(String, String)>,
}

/// Runs the `conformance` image for `model`, with the assembly kernels or the portable ones.
fn conformance(model: &std::path::Path, portable: bool) -> Result<McuRun> {
    let mut c = crate::firmware::firmware_cargo(model);
    c.args(["run", "-q", "--release", "--bin", "conformance"]);
    if portable {
        c.args(["--features", "portable-kernels"]);
    }
    let out = cmd::output(&mut c)?;
    if !out.contains("cases bit-exact") {
        return Err(Error::Check(format!("the MCU's self-test failed:\n{out}")));
    }
    let number = |key: &str| -> u64 {
        out.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    let layers = out
        .lines()
        .filter(|l| l.starts_with("layer "))
        .map(|l| {
            let shape = l.split(['(', ')']).nth(1).unwrap_or("?").to_owned();
            let per_mac = l
                .split(", ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .unwrap_or("?");
            (shape, per_mac.to_owned())
        })
        .collect();
    Ok(McuRun {
        instructions: number("instructions-per-inference "),
        model_bytes: number("model-bytes "),
        layers,
    })
}

/// `bench mcu`: the table of `docs/benchmarks.md`'s MCU section.
fn mcu() -> Result {
    crate::setup::run()?;
    let mut rows = Vec::new();
    for shape in ["tiny", "cartpole", "humanoid"] {
        for weights in ["f32", "f16"] {
            let model = crate::firmware::reference_model_with(shape, 4, weights)?;
            rows.push((
                shape,
                weights,
                conformance(&model, false)?,
                conformance(&model, true)?,
            ));
        }
    }
    println!();
    println!(
        "{:<9} {:>7} {:>11} {:>12} {:>12} {:>8}  instructions per MAC by layer (asm / portable)",
        "shape", "weights", "file bytes", "asm instr", "portable", "ratio"
    );
    for (shape, weights, asm, portable) in &rows {
        let layers: Vec<String> = asm
            .layers
            .iter()
            .zip(&portable.layers)
            .map(|((shape, a), (_, p))| format!("{shape} {a}/{p}"))
            .collect();
        println!(
            "{:<9} {:>7} {:>11} {:>12} {:>12} {:>7.2}x  {}",
            shape,
            weights,
            asm.model_bytes,
            asm.instructions,
            portable.instructions,
            portable.instructions as f64 / asm.instructions.max(1) as f64,
            layers.join(", ")
        );
    }
    println!("(QEMU mps2-an386, -icount shift=0; counts resolve to 40 instructions; golden cases bit-exact in every run)");
    Ok(())
}
