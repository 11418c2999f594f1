//! Processor in the loop, end to end: the `pil` firmware built for thumbv7em-none-eabihf, run
//! under QEMU `mps2-an386`, controlling MuJoCo's cartpole through `lp3_train::judge::pil` (what `lp3
//! pil` runs). The tools come from `cargo xtask setup`.
//!
//! - A whole episode of `policies/cartpole-swingup-mpo.lp3` gives every step the action bits the
//!   host's lp3-runtime computes for the same observation, and the return `lp3 eval` reports
//!   for seed 1.
//! - A corrupted, a dropped and a late frame are each answered with the safe action and counted;
//!   the episode completes.
//! - The dial moves a toy MO-MPO-D policy's p(ε) and is acknowledged; it is refused for a policy
//!   without one.
//! - The Table 1 cartpole policy (`policies/cartpole-swingup-lp3-mo-mpo-d.lp3`, LP3[MO-MPO-D]
//!   with `balance_velocity >= -100`) flies a whole episode with its dial moved half-way
//!   through: the move is applied, every action is the host's, and the cost is judged.

use lp3_runtime::Policy;
use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::judge::pil::{Injected, PilConfig, StepRecord};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn cartpole() -> PathBuf {
    root().join("policies/cartpole-swingup-mpo.lp3")
}

fn table1_cartpole() -> PathBuf {
    root().join("policies/cartpole-swingup-lp3-mo-mpo-d.lp3")
}

/// The `pil` image, built once per test run.
fn firmware() -> &'static PathBuf {
    lp3_tests::pil_firmware::image()
}

/// The controller's deadline in these tests, ms of emulated time. Under `-icount shift=0` an
/// emulated ms is a million instructions, which QEMU runs in about 12 ms of real time here
/// (measured with `lp3 pil --inject 5:drop --deadline-ms 20|200|1000`: 1.4, 3.6, 14.0 s). The
/// default (two control periods, 20 ms) leaves the host about 0.25 s of real time per step;
/// 200 ms leaves 2.5 s, ample while other tests load both cores, and costs that only where a
/// fault is injected.
const DEADLINE_MS: u32 = 200;

fn config(policy: PathBuf) -> PilConfig {
    PilConfig {
        policy,
        firmware: firmware().clone(),
        task: None,
        percentile: None,
        switches: Vec::new(),
        steps: None,
        seed: 1,
        faults: Vec::new(),
        deadline_ms: Some(DEADLINE_MS),
    }
}

/// The host runtime's action for `record`'s observation at the percentile it was taken at.
fn host_action(policy: &Policy<'_>, record: &StepRecord) -> Vec<f32> {
    let mut selector = policy.selector();
    for d in &policy.model().preference.distributions {
        selector
            .set_percentile(d.objective as usize, record.percentile)
            .unwrap();
    }
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; policy.action_dim()];
    policy
        .act(&record.obs, selector.preference(), &mut scratch, &mut action)
        .unwrap();
    action
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_pil_episode_matches_the_host_runtime_bit_for_bit_and_lp3_eval_exactly() {
    let (summary, records) = lp3_train::judge::pil::run(&config(cartpole())).unwrap();
    let bytes = std::fs::read(cartpole()).unwrap();
    let policy = Policy::from_bytes(&bytes).unwrap();
    assert_eq!(records.len(), 1000, "one whole episode");
    for (step, r) in records.iter().enumerate() {
        assert!(!r.held, "step {step} held without a fault");
        assert_eq!(bits(&r.action), bits(&host_action(&policy, r)), "step {step}");
    }
    let eval = lp3_train::judge::eval::evaluate(&bytes, 1, &[0.5]).unwrap();
    let expected = eval.policies[0].returns["task"];
    assert_eq!(
        summary.returns["task"].to_bits(),
        expected.to_bits(),
        "PIL {summary:?} vs eval {expected}"
    );
    assert!(expected > 800.0, "the policy balances ({expected})");
    let budget = &summary.budget;
    assert!(
        budget.instructions_max > 0 && budget.share_of_period < 1.0,
        "{budget:?}"
    );
}

#[test]
fn corrupted_dropped_and_late_frames_get_the_safe_action_and_are_counted() {
    let mut cfg = config(cartpole());
    cfg.steps = Some(200);
    cfg.faults = vec![
        (40, Injected::Corrupt),
        (80, Injected::Drop),
        (120, Injected::Late),
    ];
    cfg.switches = vec![(160, 0.9)];
    let (summary, records) = lp3_train::judge::pil::run(&cfg).unwrap();
    assert_eq!(records.len(), 200, "the episode completes");
    let held: Vec<usize> = records
        .iter()
        .enumerate()
        .filter(|(_, r)| r.held)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(held, [40, 80, 120]);
    for i in held {
        assert_eq!(records[i].action, [0.0], "the safe action: zero force");
    }
    let f = summary.faults;
    assert_eq!((f.corrupt, f.missing, f.out_of_order), (1, 2, 1), "{f:?}");
    assert_eq!(summary.held_steps, 3);
    assert_eq!(summary.dial.len(), 1);
    assert_eq!(summary.dial[0].state, "refused", "the policy has no p(ε)");
}

#[test]
fn the_table1_policy_flies_with_its_dial_moved_and_its_cost_judged() {
    let mut cfg = config(table1_cartpole());
    cfg.task = Some("cartpole-swingup,safety_coeff=0.3".into());
    cfg.switches = vec![(500, 0.9)];
    let (summary, records) = lp3_train::judge::pil::run(&cfg).unwrap();
    let bytes = std::fs::read(table1_cartpole()).unwrap();
    let policy = Policy::from_bytes(&bytes).unwrap();
    assert_eq!(records.len(), 1000, "one whole episode");
    assert_eq!(summary.dial.len(), 1);
    assert_eq!(summary.dial[0].state, "applied", "{:?}", summary.dial);
    for (step, r) in records.iter().enumerate() {
        let q = if step < 500 { 0.5 } else { 0.9 };
        assert_eq!(r.percentile, q, "step {step}");
        assert!(!r.held, "step {step} held without a fault");
        assert_eq!(bits(&r.action), bits(&host_action(&policy, r)), "step {step}");
    }
    let cost = &summary.constraints[0];
    assert_eq!(
        (cost.objective.as_str(), cost.rule.as_str()),
        ("balance_velocity", ">=-100")
    );
    assert_eq!(cost.value, summary.returns["balance_velocity"]);
    assert!(cost.satisfied, "{summary:?}");
    assert!(summary.returns["task"] > 800.0, "{:?}", summary.returns);
    let line = lp3_train::judge::pil::verdict(&summary);
    assert!(
        line.starts_with(
            "pil: cartpole-swingup,safety_coeff=0.3,objectives=task+balance_velocity, 1000 steps: task "
        ) && line.contains(" (>=-100: met); dial 0.9 at step 500: applied;"),
        "{line}"
    );
}

#[test]
fn the_dial_moves_a_learned_distribution_and_is_acknowledged() {
    let mut train = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
    train.constraints = vec!["r2>=-0.5".into()];
    train.steps = 60;
    train.seed = 4;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("pil-toy");
    let _ = std::fs::remove_dir_all(&dir);
    lp3_train::run::train(&train, &dir, true).unwrap();
    let bytes = std::fs::read(dir.join("policy.lp3")).unwrap();
    let policy = Policy::from_bytes(&bytes).unwrap();
    for q in [0.1f32, 0.9] {
        let mut cfg = config(dir.join("policy.lp3"));
        cfg.percentile = Some(q);
        let (summary, records) = lp3_train::judge::pil::run(&cfg).unwrap();
        assert_eq!(summary.dial.len(), 1);
        assert_eq!(summary.dial[0].state, "applied");
        assert_eq!(records[0].percentile, q);
        assert_eq!(
            bits(&records[0].action),
            bits(&host_action(&policy, &records[0])),
            "percentile {q}"
        );
    }
}

#[test]
fn lp3_pil_refuses_bad_input_with_exit_status_2_before_starting_qemu() {
    let policy = cartpole();
    let policy = policy.to_str().unwrap();
    let firmware = firmware().to_str().unwrap();
    let cases: [(&[&str], &str); 9] = [
        (
            &["--task", "walker-walk"],
            "the policy is for task cartpole-swingup,objectives=task, not walker-walk",
        ),
        (
            &["--task", "cartpole-swingup,safety_coeff=0.3"],
            "the policy is for task cartpole-swingup,objectives=task, not cartpole-swingup,safety_coeff=0.3",
        ),
        (
            &["--firmware", "/nonexistent/pil"],
            "firmware image /nonexistent/pil is missing",
        ),
        (&["--switch", "5:1.5"], "the percentile is outside [0, 1]"),
        (&["--inject", "5:explode"], "the fault is corrupt, drop or late"),
        (
            &["--inject", "0:drop"],
            "cannot inject Drop at step 0: faults go at steps 1 to 999",
        ),
        (
            &["--steps", "10", "--inject", "10:late"],
            "cannot inject Late at step 10: faults go at steps 1 to 9",
        ),
        (
            &["--steps", "10", "--switch", "12:0.5"],
            "cannot move the dial at step 12: the episode has 10 steps",
        ),
        (
            &["--inject", "3:drop", "--inject", "3:late"],
            "two faults at step 3",
        ),
    ];
    for (extra, message) in cases {
        let mut args = vec!["pil", "--policy", policy];
        if !extra.contains(&"--firmware") {
            args.extend(["--firmware", firmware]);
        }
        args.extend_from_slice(extra);
        let out = Command::new(env!("CARGO_BIN_EXE_lp3"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(message), "{extra:?}: {err}");
    }
}
