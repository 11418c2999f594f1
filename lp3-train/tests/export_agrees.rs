//! The exported file computes the learner's policy: on sampled states and preferences,
//! lp3-runtime's action from `export`'s bytes equals the learner's own clipped mean action
//! (the learner's matrix products fuse multiply-adds and use approximated activations, the
//! runtime adds in its own documented order with libm's, hence a
//! tolerance rather than bit equality).

use lp3_train::config::{Algorithm, TrainConfig};
use lp3_train::learner::{Learner, LearnerConfig};
use lp3_train::problem::Problem;
use lp3_train::replay::Transition;
use rand::{Rng, SeedableRng};

fn check(task: &str, algo: Algorithm, constraint: &str) {
    let cfg = TrainConfig::for_task(task, algo);
    let spec = lp3_train::env::make(task).unwrap().spec().clone();
    let problem = Problem::new(&spec, &[constraint.parse().unwrap()], cfg.gamma).unwrap();
    let mut learner = Learner::new(&LearnerConfig::of(&cfg), spec.clone(), problem);
    let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(5);
    let mut values = |n: usize, scale: f32| -> Vec<f32> {
        (0..n)
            .map(|_| scale * (rng.random::<f32>() * 2.0 - 1.0))
            .collect()
    };
    let k = spec.objectives.len();
    let batch: Vec<Transition> = (0..64)
        .map(|_| Transition {
            obs: values(spec.obs_dim, 1.5),
            action: values(spec.action_dim, 1.0),
            rewards: values(k, 0.5),
            discount: 0.9,
            next_obs: values(spec.obs_dim, 1.5),
        })
        .collect();
    let refs: Vec<&Transition> = batch.iter().collect();
    // A few learning steps, so the weights are no longer their initial draws.
    for _ in 0..5 {
        learner.step(&refs);
    }
    let bytes = lp3_train::export::export(&learner, task, 0, 16).unwrap();
    let policy = lp3_runtime::Policy::from_bytes(&bytes).unwrap();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut action = vec![0.0; spec.action_dim];
    let mut worst = 0.0f32;
    for t in &batch {
        let pref = learner.draw_preference();
        let expected = learner.act_mean(&[t.obs.as_slice()], std::slice::from_ref(&pref));
        let eps = policy.preference(&pref.eps).unwrap();
        policy.act(&t.obs, &eps, &mut scratch, &mut action).unwrap();
        for (a, e) in action.iter().zip(&expected) {
            worst = worst.max((a - e).abs() / e.abs().max(1.0));
        }
    }
    assert!(worst < 1e-5, "{task} {algo:?}: largest difference {worst}");
}

#[test]
fn the_runtime_acts_like_the_learner_on_the_toy_task() {
    check("toy-fonseca-fleming", Algorithm::Ls, "r2>=-0.7");
    check("toy-fonseca-fleming", Algorithm::MoMpoD, "r2>=-0.7");
}

#[test]
fn the_runtime_acts_like_the_learner_on_cartpole() {
    check("cartpole-swingup", Algorithm::MoMpoD, "balance_velocity>=-100");
}

/// `lp3 export --weights f16`: the committed cartpole policy rounded to binary16 keeps its golden
/// inputs, recomputes their actions (the self-test holds) and acts within rounding of the f32
/// file; a weight beyond binary16's range is refused, naming it, with exit code 2.
#[test]
fn f16_export_recomputes_the_golden_cases_and_refuses_out_of_range_weights() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let original = std::fs::read(root.join("policies/cartpole-swingup-mpo.lp3")).unwrap();
    let report = lp3_train::export::with_f16_weights(&original).unwrap();
    assert_eq!(u16::from_le_bytes([report.bytes[4], report.bytes[5]]), 3);
    assert!(report.weights > 4000 && report.max_error > 0.0 && report.max_error < 1e-3);
    let (f32_policy, f16_policy) = (
        lp3_runtime::Policy::from_bytes(&original).unwrap(),
        lp3_runtime::Policy::from_bytes(&report.bytes).unwrap(),
    );
    let mut scratch = vec![0.0; f16_policy.scratch_len()];
    let mut out = vec![0.0; f16_policy.action_dim()];
    assert_eq!(f16_policy.self_test(&mut scratch, &mut out), Ok(16));
    let (a, b) = (f32_policy.model().golden.cases, f16_policy.model().golden.cases);
    let record = f32_policy.observation_dim() + f32_policy.model().objectives.len() + 1;
    for (ra, rb) in a
        .iter()
        .collect::<Vec<_>>()
        .chunks(record)
        .zip(b.iter().collect::<Vec<_>>().chunks(record))
    {
        assert_eq!(ra[..record - 1], rb[..record - 1], "the inputs are kept");
        assert!((ra[record - 1] - rb[record - 1]).abs() < 1e-2, "{ra:?} {rb:?}");
    }

    // A weight of 1e5 in layer 0 (index 7) does not fit binary16.
    let model = lp3_model_format::decode(&original).unwrap();
    let lp3_model_format::Layer::Linear { weights, .. } = model.network.layers[0] else {
        panic!("the policy starts with a linear layer");
    };
    let at = weights.as_bytes().as_ptr() as usize - original.as_ptr() as usize + 7 * 4;
    let mut hot = original.clone();
    hot[at..at + 4].copy_from_slice(&1e5f32.to_le_bytes());
    let n = hot.len() - lp3_model_format::CRC_LEN;
    let crc = lp3_model_format::CRC.checksum(&hot[..n]);
    hot[n..].copy_from_slice(&crc.to_le_bytes());
    match lp3_train::export::with_f16_weights(&hot) {
        Err(lp3_train::export::ExportError::F16Range {
            layer: 0,
            index: 7,
            value,
        }) => assert_eq!(value, 1e5),
        other => panic!("expected a range error, got {other:?}"),
    }
    let dir = std::env::temp_dir().join(format!("lp3-f16-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (hot_file, out_file) = (dir.join("hot.lp3"), dir.join("out.lp3"));
    std::fs::write(&hot_file, &hot).unwrap();
    let lp3 = |args: &[&std::ffi::OsStr]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_lp3"))
            .args(args)
            .output()
            .unwrap()
    };
    let refused = lp3(&[
        "export".as_ref(),
        hot_file.as_os_str(),
        "--weights".as_ref(),
        "f16".as_ref(),
        "-o".as_ref(),
        out_file.as_os_str(),
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("layer 0 weight 7"),
        "{refused:?}"
    );
    assert!(!out_file.exists());
    let policy_file = root.join("policies/cartpole-swingup-mpo.lp3");
    let written = lp3(&[
        "export".as_ref(),
        policy_file.as_os_str(),
        "--weights".as_ref(),
        "f16".as_ref(),
        "-o".as_ref(),
        out_file.as_os_str(),
    ]);
    assert!(written.status.success(), "{written:?}");
    assert_eq!(std::fs::read(&out_file).unwrap(), report.bytes);
    std::fs::remove_dir_all(&dir).ok();
}
