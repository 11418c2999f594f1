//! Replays the firmware's control loop on the host: `lp3-controller-trace MODEL.lp3` prints the
//! same `step …` lines the `controller` image prints under QEMU, so the two can be compared.
//! Exit status 3 (and nothing on stdout) when the model does not have the plant's shape
//! (`NOT_PLANT_SHAPED`): `cargo xtask firmware` then skips the controller; any other failure is
//! an error.

use firmware_example::control::{run, step_line};
use firmware_example::text::Line;
use lp3_runtime::Policy;
use std::process::ExitCode;

/// Exit status of a model that does not have the plant's shape.
const NOT_PLANT_SHAPED: u8 = 3;

fn main() -> ExitCode {
    let bytes = match lp3_tests::model_from_args("lp3-controller-trace MODEL.lp3") {
        Ok(b) => b,
        Err(code) => return code,
    };
    let policy = Policy::from_bytes(&bytes).expect("validated by model_from_args");
    if (policy.observation_dim(), policy.action_dim()) != (2, 2) {
        eprintln!(
            "the model has {} observations and {} actions; the plant has 2 and 2",
            policy.observation_dim(),
            policy.action_dim()
        );
        return ExitCode::from(NOT_PLANT_SHAPED);
    }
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
