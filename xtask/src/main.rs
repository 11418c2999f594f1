//! Repository automation, run as `cargo xtask <task>` (alias in `.cargo/config.toml`).
//!
//! Tasks:
//! * `setup`     install what the project needs (rustup targets and components, Debian packages)
//! * `test`      setup, then fmt check, clippy (-D warnings), host tests, firmware under QEMU
//! * `demo`      the main job: build a policy, inspect it, run it on the host and on the MCU
//! * `firmware`  build the firmware for a model, run it under QEMU, report sizes and counts
//! * `bench`     benchmarks: `bench runtime`, `bench learner`, `bench env`, `bench train [STEPS]`
//! * `repro`     reproduce the paper: `repro toy|cartpole|walker`
//! * `fuzz`      fuzz the model decoder and the evaluation: `fuzz [--runs N] [--seconds S]`
//! * `lock`      the behaviour lock natively, as a CPU without AVX, under `qemu-x86_64 -cpu CPU`

mod bench;
mod cmd;
mod demo;
mod firmware;
mod fuzz;
mod lock;
mod repro;
mod setup;
mod test;

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rest = args.get(1..).unwrap_or(&[]);
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup::run(),
        Some("test") => test::run(),
        Some("demo") => demo::run(rest),
        Some("firmware") => firmware::run(rest).map(|_| ()),
        Some("bench") => bench::run(rest),
        Some("fuzz") => fuzz::run(rest),
        Some("lock") => lock::run(rest),
        Some("repro") => repro::run(rest),
        _ => Err(cmd::Error::Usage(
            "usage: cargo xtask <setup|test|demo|firmware [--model FILE]|bench runtime|learner|env|train|repro toy|cartpole|walker|fuzz [--runs N] [--seconds S]|lock [--no-qemu | [--full] CPU ...]>"
                .into(),
        )),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::from(match e {
                cmd::Error::Usage(_) => 2,
                _ => 1,
            })
        }
    }
}
