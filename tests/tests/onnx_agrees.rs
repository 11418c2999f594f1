//! `lp3 export --onnx` against lp3-runtime: each reference shape's golden cases (zeros, large
//! magnitudes, subnormals, actions at the bounds) and the committed trained cartpole policy,
//! exported to ONNX, checked by onnx's full checker and run by onnxruntime (`tests/onnx/
//! run_onnx.py`, in the venv `cargo xtask setup` makes). The mean, standard deviation and
//! action agree with the runtime's within 5e-6 (relative to the value where it exceeds 1), and
//! onnxruntime's lie within 5e-6 of the same graph evaluated in float64 by onnx's reference
//! evaluator. Measured: lp3-runtime itself lies up to 3.0e-6 from the float64 values, so two
//! float32 implementations are not held to 1e-6 of each other; lp3-runtime stays the bit-exact
//! reference across targets.

use lp3_runtime::Policy;
use lp3_tests::golden::{reference_file, reference_file_f16};
use lp3_tests::reference::Shape;
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Both float32 implementations round: on these cases lp3-runtime itself lies up to 3e-6 from
/// the float64 value (humanoid shape), so two of them cannot be held to 1e-6 of each other.
const TOLERANCE: f64 = 5e-6;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn python() -> PathBuf {
    let venv = root().join("target/deps/venv/bin/python");
    assert!(
        venv.exists(),
        "the test venv is missing at {}: run `cargo xtask setup`",
        venv.display()
    );
    venv
}

/// Runtime outputs for each case: (mean, std, action).
type Outputs = Vec<(Vec<f32>, Vec<f32>, Vec<f32>)>;

/// The inputs of `policy`'s golden cases and the runtime's outputs on them.
fn runtime_outputs(policy: &Policy<'_>) -> (Vec<Vec<f32>>, Vec<Vec<f32>>, Outputs) {
    let (o, k, a) = (
        policy.observation_dim(),
        policy.objective_count(),
        policy.action_dim(),
    );
    let golden = policy.model().golden;
    let mut scratch = vec![0.0; policy.scratch_len()];
    let (mut obs, mut prefs, mut outputs) = (Vec::new(), Vec::new(), Vec::new());
    for row in golden.cases.rows(o + k + a).take(golden.count as usize) {
        let values: Vec<f32> = row.iter().collect();
        let (x, eps) = (values[..o].to_vec(), values[o..o + k].to_vec());
        let pref = policy.preference(&eps).unwrap();
        let (mut mean, mut std, mut action) = (vec![0.0; a], vec![0.0; a], vec![0.0; a]);
        policy
            .gaussian(&x, &pref, &mut scratch, &mut mean, &mut std)
            .unwrap();
        policy.act(&x, &pref, &mut scratch, &mut action).unwrap();
        obs.push(x);
        prefs.push(eps);
        outputs.push((mean, std, action));
    }
    (obs, prefs, outputs)
}

fn onnxruntime(model: &Path, obs: &[Vec<f32>], prefs: &[Vec<f32>]) -> Value {
    let mut child = Command::new(python())
        .arg(root().join("tests/onnx/run_onnx.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let request = json!({ "model": model, "obs": obs, "preference": prefs });
    child
        .stdin
        .take()
        .unwrap()
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "run_onnx.py failed on {}", model.display());
    serde_json::from_slice(&out.stdout).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

/// The largest differences found, relative to the value where it exceeds 1: onnxruntime
/// against lp3-runtime, and each against the same graph evaluated in float64.
#[derive(Debug, Default)]
struct Differences {
    onnxruntime_vs_runtime: f64,
    runtime_vs_float64: f64,
    onnxruntime_vs_float64: f64,
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1.0)
}

/// Exports `bytes`, runs it in onnxruntime on the golden cases and compares each output value
/// with the runtime's and with the float64 evaluation; returns the differences and onnxruntime's
/// answer.
fn check(name: &str, bytes: &[u8]) -> (Differences, Value) {
    let policy = Policy::from_bytes(bytes).unwrap();
    let dir = root().join("target/lp3-onnx");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.onnx"));
    std::fs::write(&path, lp3_onnx::to_onnx(&policy)).unwrap();
    let (obs, prefs, expected) = runtime_outputs(&policy);
    assert!(!obs.is_empty(), "{name}: no golden cases");
    let got = onnxruntime(&path, &obs, &prefs);
    let mut d = Differences::default();
    for (case, (mean, std, action)) in expected.iter().enumerate() {
        for (output, want) in [("mean", mean), ("std", std), ("action", action)] {
            let found = floats(&got[output][case]);
            let exact = floats64(&got["float64"][output][case]);
            assert_eq!(found.len(), want.len(), "{name} case {case}: {output} width");
            for (i, ((f, w), x)) in found.iter().zip(want.iter()).zip(&exact).enumerate() {
                let (f, w) = (*f as f64, *w as f64);
                let diff = relative(f, w);
                assert!(
                    diff <= TOLERANCE,
                    "{name} case {case}: {output}[{i}] onnxruntime {f}, lp3-runtime {w} (difference {diff:e})"
                );
                d.onnxruntime_vs_runtime = d.onnxruntime_vs_runtime.max(diff);
                d.runtime_vs_float64 = d.runtime_vs_float64.max(relative(w, *x));
                d.onnxruntime_vs_float64 = d.onnxruntime_vs_float64.max(relative(f, *x));
            }
        }
    }
    assert!(
        d.onnxruntime_vs_float64 <= TOLERANCE && d.runtime_vs_float64 <= TOLERANCE,
        "{name}: onnxruntime or lp3-runtime against float64: {d:?}"
    );
    println!("{name}: {} cases, {d:?}", expected.len());
    (d, got)
}

fn floats64(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn reference_shapes_agree_with_the_runtime() {
    for shape in Shape::ALL {
        let (_, got) = check(shape.name(), &reference_file(shape, 7, 64));
        assert_eq!(got["inputs"], json!(["obs", "preference"]));
        assert_eq!(got["outputs"], json!(["mean", "std", "action"]));
        assert_eq!(got["opset"], json!(lp3_onnx::OPSET));
    }
}

/// Binary16 weights enter the graph widened to the f32 values the runtime multiplies by.
#[test]
fn f16_weights_agree_with_the_runtime() {
    for shape in Shape::ALL {
        check(
            &format!("{}-f16", shape.name()),
            &reference_file_f16(shape, 7, 64),
        );
    }
}

#[test]
fn a_trained_policy_agrees_and_carries_its_metadata() {
    let bytes = std::fs::read(root().join("policies/cartpole-swingup-mpo.lp3")).unwrap();
    let (_, got) = check("cartpole-swingup-mpo", &bytes);
    let metadata = &got["metadata"];
    assert_eq!(
        metadata["lp3.provenance"]["task"],
        json!("cartpole-swingup,objectives=task")
    );
    assert_eq!(metadata["lp3.objectives"][0]["name"], json!("task"));
    assert_eq!(metadata["lp3.action"]["clip"], json!("clamp"));
    assert_eq!(metadata["lp3.action"]["low"], json!([-1.0]));
}

#[test]
fn distributions_appear_in_the_metadata() {
    let bytes = reference_file(Shape::Tiny, 3, 4);
    let policy = Policy::from_bytes(&bytes).unwrap();
    let model = lp3_onnx::model_proto(&policy);
    let entry = model
        .metadata_props
        .iter()
        .find(|p| p.key == "lp3.preference")
        .unwrap();
    let value: Value = serde_json::from_str(&entry.value).unwrap();
    let dists = policy.model().preference.distributions.len();
    assert!(dists > 0, "the tiny reference has a p(ε)");
    assert_eq!(value["distributions"].as_array().unwrap().len(), dists);
    let support: Vec<f32> = policy.model().preference.distributions[0]
        .support
        .iter()
        .collect();
    assert_eq!(floats(&value["distributions"][0]["support"]), support);
    assert_eq!(value["inputs"][0]["encoding"], json!("log"));
}
