//! Replays the firmware's control loop on the host: `lp3-controller-trace MODEL.lp3` prints the
//! same `step …` lines the `controller` image prints under QEMU, so the two can be compared.

use firmware_example::control::{run, step_line};
use firmware_example::text::Line;
use lp3_runtime::Policy;
use std::process::ExitCode;

fn main() -> ExitCode {
    let bytes = match lp3_tests::model_from_args("lp3-controller-trace MODEL.lp3") {
        Ok(b) => b,
        Err(code) => return code,
    };
    let policy = Policy::from_bytes(&bytes).expect("validated by model_from_args");
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut line = Line::default();
    let result = run(
        &policy,
        &mut scratch,
        || {},
        |step| {
            step_line(step, &mut line);
            println!("{}", String::from_utf8_lossy(line.as_bytes()));
        },
    );
    match result {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("control loop stopped: {e:?}");
            ExitCode::from(1)
        }
    }
}
