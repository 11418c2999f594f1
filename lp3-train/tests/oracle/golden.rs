//! The golden cases of a model file checked against an independent float64 evaluation of the
//! file's network (`tests/oracle/policy_file.py`, numpy), not against lp3-runtime, which
//! computed them at export (`#[path]`-included beside `venv.rs`).

use lp3_model_format::{ClipRule, Layer, PreferenceEncoding};

/// For each file of `files` (name, bytes): its name, how many golden cases it has, how many
/// of them lie strictly inside the action bounds, and how far (largest absolute difference)
/// its golden actions lie from the numpy evaluation.
pub fn golden_vs_numpy(files: &[(&str, &[u8])]) -> Vec<(String, usize, usize, f64)> {
    let request: Vec<serde_json::Value> = files.iter().map(|(name, bytes)| file_json(name, bytes)).collect();
    let answer = super::venv::run_oracle("policy_file.py", &serde_json::json!({ "files": request }));
    answer["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["name"].as_str().unwrap().to_owned(),
                f["cases"].as_u64().unwrap() as usize,
                f["interior"].as_u64().unwrap() as usize,
                f["max_abs_diff"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Asserts that every golden case of each file lies within `tolerance` of the numpy
/// evaluation, and that each file has some inside the action bounds (where a wrong network
/// would show).
pub fn assert_golden_independent(files: &[(&str, &[u8])], tolerance: f64) {
    for (name, cases, interior, diff) in golden_vs_numpy(files) {
        assert!(
            interior > 0,
            "{name}: none of its {cases} golden cases lies inside the action bounds"
        );
        assert!(
            diff <= tolerance,
            "{name}: a golden action lies {diff:e} from the independent evaluation (allowed {tolerance:e})"
        );
    }
}

fn file_json(name: &str, bytes: &[u8]) -> serde_json::Value {
    let policy = lp3_runtime::Policy::from_bytes(bytes).unwrap();
    let model = policy.model();
    let values = |v: lp3_model_format::F32s<'_>| v.iter().collect::<Vec<f32>>();
    let layers: Vec<serde_json::Value> = model
        .network
        .layers
        .iter()
        .map(|layer| match (layer, layer.linear()) {
            (_, Some(l)) => serde_json::json!({
                "kind": "linear", "input": l.input, "output": l.output,
                "weights": l.weights.iter().collect::<Vec<f32>>(), "bias": values(l.bias),
            }),
            (
                Layer::LayerNorm {
                    epsilon,
                    scale,
                    offset,
                    ..
                },
                None,
            ) => serde_json::json!({
                "kind": "layer_norm", "epsilon": epsilon, "scale": values(*scale), "offset": values(*offset),
            }),
            (Layer::Tanh, None) => serde_json::json!({ "kind": "tanh" }),
            (Layer::Elu, None) => serde_json::json!({ "kind": "elu" }),
            (Layer::Relu, None) => serde_json::json!({ "kind": "relu" }),
            (other, None) => panic!("{name}: a layer the oracle does not know: {other:?}"),
        })
        .collect();
    let inputs: Vec<serde_json::Value> = model
        .preference
        .inputs
        .iter()
        .map(|p| {
            let encoding = match p.encoding {
                PreferenceEncoding::Linear => "linear",
                PreferenceEncoding::Log => "log",
            };
            serde_json::json!({ "objective": p.objective, "encoding": encoding, "offset": p.offset, "scale": p.scale })
        })
        .collect();
    let (obs_dim, k, action_dim) = (
        policy.observation_dim(),
        policy.objective_count(),
        policy.action_dim(),
    );
    let record = obs_dim + k + action_dim;
    let cases: Vec<serde_json::Value> = model
        .golden
        .cases
        .rows(record)
        .take(model.golden.count as usize)
        .map(|r| {
            let r = values(r);
            serde_json::json!({ "obs": &r[..obs_dim], "eps": &r[obs_dim..obs_dim + k], "action": &r[obs_dim + k..] })
        })
        .collect();
    let clip = match model.action.clip {
        ClipRule::Clamp => "clamp",
        ClipRule::TanhRescale => "tanh_rescale",
    };
    serde_json::json!({
        "name": name,
        "observation": { "offset": values(model.observation.offset), "scale": values(model.observation.scale) },
        "preference_inputs": inputs,
        "layers": layers,
        "action": { "low": values(model.action.low), "high": values(model.action.high), "clip": clip },
        "action_dim": action_dim,
        "cases": cases,
    })
}
