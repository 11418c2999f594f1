//! `cargo xtask demo`: the main job. Trains LP3[MO-MPO-D] on the toy Fonseca-Fleming task with
//! the constraint `r2 >= -0.7`, exports the policy, inspects it, evaluates the percentile
//! policies of its learned p(ε) through lp3-runtime, then runs the same file on the emulated
//! Cortex-M4F and shows that its golden cases reproduce bit for bit. The reference-policy
//! firmware controller loop runs too (the plant needs a 2-observation, 2-action policy), and
//! last a processor-in-the-loop episode: the committed Table 1 cartpole policy (LP3[MO-MPO-D],
//! `balance_velocity >= -100`) on the emulated MCU balancing MuJoCo's cartpole, its dial moved
//! half-way through (`lp3 pil`).

use crate::cmd::{self, root, Error, Result};
use crate::firmware;

pub fn run(args: &[String]) -> Result {
    if !args.is_empty() {
        return Err(Error::Usage("usage: cargo xtask demo".into()));
    }
    crate::setup::run()?;
    cmd::build_bin(
        "lp3-train",
        "lp3",
        true,
        "the trainer and the CLI; several minutes on a fresh clone, seconds afterwards",
    )?;
    let run_dir = root().join("runs/demo");
    // The demo's own directory: `lp3 train` refuses to train a fresh run over an old one.
    let _ = std::fs::remove_dir_all(&run_dir);
    let lp3 = |args: &[&str]| {
        let mut c = cmd::release_bin("lp3-train", "lp3");
        c.args(args);
        c
    };
    let dir = run_dir.to_str().unwrap_or_default().to_owned();
    cmd::run(&mut lp3(&[
        "train",
        "--task",
        "toy-fonseca-fleming",
        "--algo",
        "mo-mpo-d",
        "--constraint",
        "r2>=-0.7",
        "--steps",
        "1500",
        "--seed",
        "0",
        "--out",
        &dir,
        "--quiet",
    ]))?;
    let model = run_dir.join("exported.lp3");
    let model_path = model.to_str().unwrap_or_default().to_owned();
    cmd::run(&mut lp3(&["export", &dir, "-o", &model_path]))?;
    cmd::run(&mut lp3(&["inspect", &model_path]))?;
    cmd::run(&mut lp3(&[
        "eval",
        &model_path,
        "--episodes",
        "1",
        "--percentiles",
        "0.1,0.3,0.5,0.7,0.9",
    ]))?;
    let trained = firmware::run_model(&model)?;
    let mcu_ok = trained
        .conformance
        .iter()
        .any(|l| l.starts_with("self-test:") && l.contains("bit-exact"));
    if !mcu_ok {
        return Err(Error::Check(
            "the MCU did not reproduce the trained policy's golden cases".into(),
        ));
    }
    let reference = firmware::reference_model("tiny", 64)?;
    let report = firmware::run_model(&reference)?;
    if let Some(summary) = &report.controller_summary {
        println!("controller summary | {summary}");
    }
    // Processor in the loop: the constrained cartpole policy on the emulated MCU, MuJoCo here,
    // the dial moved from the median of the learned p(ε) to its 90th percentile at step 500,
    // and one corrupted frame, which the controller answers with its safe action. `lp3 pil`
    // ends with one line: task return, cost and its verdict, what became of the dial.
    let pil_policy = root().join("policies/cartpole-swingup-lp3-mo-mpo-d.lp3");
    let pil_firmware = root().join("firmware-example/target/thumbv7em-none-eabihf/release/pil");
    cmd::run(&mut lp3(&[
        "pil",
        "--task",
        "cartpole-swingup,safety_coeff=0.3",
        "--policy",
        pil_policy.to_str().unwrap_or_default(),
        "--switch",
        "500:0.9",
        "--inject",
        "250:corrupt",
        "--firmware",
        pil_firmware.to_str().unwrap_or_default(),
    ]))?;
    println!(
        "demo: trained {} -> {} ({} bytes); its golden cases are bit-identical on x86_64 and on the emulated Cortex-M4F",
        dir,
        model.display(),
        std::fs::metadata(&model).map(|m| m.len()).unwrap_or(0)
    );
    Ok(())
}
