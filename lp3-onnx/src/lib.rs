//! lp3 policies as ONNX graphs.
//!
//! [`to_onnx`] turns a validated `.lp3` policy into an ONNX model (IR version 8, default
//! operator set 17) that onnxruntime, TensorRT and the ONNX converters read. The graph computes
//! what `lp3_runtime::Policy` computes, with the inference engine's own kernels: values agree
//! to float rounding, not bit for bit (lp3-runtime is the bit-exact reference).
//!
//! Inputs, each with a free batch dimension `batch`:
//! - `obs` `[batch, obs_dim]`: the raw observation; the graph normalizes it.
//! - `preference` `[batch, objectives]`: ε, one value per objective in the file's objective
//!   order (the raw KL bounds or weights, as `lp3 eval` prints them); the graph encodes the
//!   components the network takes. Single-preference policies ignore it; pass the file's base
//!   preference (`lp3.preference` metadata).
//!
//! Outputs, `[batch, action_dim]` each:
//! - `mean`: the Gaussian mean, unclipped;
//! - `std`: the Gaussian standard deviation;
//! - `action`: the deterministic action, the mean mapped into the action bounds by the file's
//!   clip rule (what `Policy::act` returns).
//!
//! Metadata (`metadata_props`, JSON values): `lp3.objectives` (names, roles, constraints),
//! `lp3.preference` (kind, base ε, each learned p(ε)'s support and probabilities, the network's
//! preference inputs), `lp3.action` (bounds, clip rule), `lp3.certification` (whether the
//! learned p(ε) held its certificate: `held`, `failed` or `not_checked`), `lp3.observation_names` and
//! `lp3.provenance` (task, algorithm, seed, training steps, trainer version).

#![warn(missing_docs)]

mod graph;
mod metadata;
pub mod proto;

use graph::{batch_value, Attr, Builder};
use lp3_model_format::{ClipRule, GaussianHead, Layer, Model, PreferenceEncoding};
use lp3_runtime::Policy;
use prost::Message;
use proto::{GraphProto, ModelProto, OperatorSetIdProto};

/// ONNX IR version of the files written.
pub const IR_VERSION: i64 = 8;
/// Version of the default operator set the graph uses (LayerNormalization needs 17).
pub const OPSET: i64 = 17;

/// The ONNX model of `policy`, encoded.
pub fn to_onnx(policy: &Policy<'_>) -> Vec<u8> {
    model_proto(policy).encode_to_vec()
}

/// The ONNX model of `policy`, as messages.
pub fn model_proto(policy: &Policy<'_>) -> ModelProto {
    let model = policy.model();
    let a = model.action.dim as usize;
    let mut g = Builder::default();
    let features = input_features(&mut g, model);
    let raw = network(&mut g, model, features);
    let mean = head_mean(&mut g, model, &raw);
    head_std(&mut g, model, &raw, &mean);
    action(&mut g, model, &mean);
    let graph = GraphProto {
        node: g.nodes,
        name: "lp3_policy".to_owned(),
        initializer: g.initializers,
        doc_string: "π(a | s, ε) of an lp3 policy file".to_owned(),
        input: vec![
            batch_value("obs", policy.observation_dim(), "raw observation"),
            batch_value(
                "preference",
                policy.objective_count(),
                "ε per objective, in file order",
            ),
        ],
        output: vec![
            batch_value("mean", a, "Gaussian mean, unclipped"),
            batch_value("std", a, "Gaussian standard deviation"),
            batch_value("action", a, "deterministic action within the bounds"),
        ],
    };
    ModelProto {
        ir_version: IR_VERSION,
        producer_name: "lp3".to_owned(),
        producer_version: env!("CARGO_PKG_VERSION").to_owned(),
        domain: "lp3".to_owned(),
        model_version: 1,
        doc_string: "lp3 policy: inputs obs [batch, obs_dim] and preference [batch, objectives]; \
                     outputs mean, std and action [batch, action_dim]"
            .to_owned(),
        graph: Some(graph),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        metadata_props: metadata::props(model),
    }
}

/// The network's input: `(obs − offset) · scale`, then each encoded preference input
/// `(g(ε_k) − offset) · scale`, concatenated.
fn input_features(g: &mut Builder, model: &Model<'_>) -> String {
    let spec = &model.observation;
    let dim = spec.dim as usize;
    let offset = g.floats("obs_offset", &[dim], spec.offset.iter().collect());
    let scale = g.floats("obs_scale", &[dim], spec.scale.iter().collect());
    let centred = g.node("Sub", &["obs", &offset], &[], None);
    let mut parts = vec![g.node("Mul", &[&centred, &scale], &[], None)];
    for input in model.preference.inputs.iter() {
        let index = g.ints("objective", &[input.objective as i64]);
        let eps = g.node("Gather", &["preference", &index], &[("axis", Attr::Int(1))], None);
        let encoded = match input.encoding {
            PreferenceEncoding::Linear => eps,
            PreferenceEncoding::Log => g.node("Log", &[&eps], &[], None),
        };
        let offset = g.floats("preference_offset", &[1], vec![input.offset]);
        let scale = g.floats("preference_scale", &[1], vec![input.scale]);
        let centred = g.node("Sub", &[&encoded, &offset], &[], None);
        parts.push(g.node("Mul", &[&centred, &scale], &[], None));
    }
    if parts.len() == 1 {
        return parts.remove(0);
    }
    let names: Vec<&str> = parts.iter().map(String::as_str).collect();
    g.node("Concat", &names, &[("axis", Attr::Int(1))], None)
}

/// The layers in file order; returns the raw output's name.
fn network(g: &mut Builder, model: &Model<'_>, mut x: String) -> String {
    for layer in model.network.layers.iter() {
        x = match *layer {
            // binary16 weights enter the graph widened (exactly) to f32, the values the runtime
            // multiplies by.
            Layer::Linear { .. } | Layer::LinearF16 { .. } => {
                let Some(linear) = layer.linear() else { continue };
                let (input, output) = (linear.input as usize, linear.output as usize);
                let w = g.floats("weights", &[input, output], linear.weights.iter().collect());
                let b = g.floats("bias", &[output], linear.bias.iter().collect());
                let product = g.node("MatMul", &[&x, &w], &[], None);
                g.node("Add", &[&product, &b], &[], None)
            }
            Layer::LayerNorm {
                dim,
                epsilon,
                scale,
                offset,
            } => {
                let s = g.floats("norm_scale", &[dim as usize], scale.iter().collect());
                let b = g.floats("norm_offset", &[dim as usize], offset.iter().collect());
                let attributes = [("axis", Attr::Int(-1)), ("epsilon", Attr::Float(epsilon))];
                g.node("LayerNormalization", &[&x, &s, &b], &attributes, None)
            }
            Layer::Tanh => g.node("Tanh", &[&x], &[], None),
            Layer::Elu => g.node("Elu", &[&x], &[("alpha", Attr::Float(1.0))], None),
            Layer::Relu => g.node("Relu", &[&x], &[], None),
        };
    }
    x
}

/// Columns `[from, to)` of a `[batch, n]` value.
fn columns(g: &mut Builder, x: &str, from: usize, to: usize, output: Option<&str>) -> String {
    let starts = g.ints("starts", &[from as i64]);
    let ends = g.ints("ends", &[to as i64]);
    let axes = g.ints("axes", &[1]);
    g.node("Slice", &[x, &starts, &ends, &axes], &[], output)
}

/// The `mean` output: the first `action_dim` raw outputs.
fn head_mean(g: &mut Builder, model: &Model<'_>, raw: &str) -> String {
    columns(g, raw, 0, model.action.dim as usize, Some("mean"))
}

/// The `std` output, by the file's head.
fn head_std(g: &mut Builder, model: &Model<'_>, raw: &str, mean: &str) {
    let a = model.action.dim as usize;
    match model.head {
        GaussianHead::FixedLogStd { log_std } => {
            // The runtime's exp of each log std, computed here the same way, broadcast over rows.
            let std: Vec<f32> = log_std.iter().map(libm::expf).collect();
            let values = g.floats("std", &[1, a], std);
            let shape = g.node("Shape", &[mean], &[], None);
            g.node("Expand", &[&values, &shape], &[], Some("std"));
        }
        GaussianHead::StateDependentScale {
            init_scale,
            min_scale,
        } => {
            let s = columns(g, raw, a, 2 * a, None);
            let softplus = g.node("Softplus", &[&s], &[], None);
            let unit = g.floats(
                "unit",
                &[1],
                vec![init_scale / lp3_runtime::kernels::softplus(0.0)],
            );
            let min = g.floats("min_scale", &[1], vec![min_scale]);
            let scaled = g.node("Mul", &[&softplus, &unit], &[], None);
            g.node("Add", &[&scaled, &min], &[], Some("std"));
        }
    }
}

/// The `action` output: the mean through the clip rule, then clamped to the bounds.
fn action(g: &mut Builder, model: &Model<'_>, mean: &str) {
    let spec = &model.action;
    let a = spec.dim as usize;
    let low: Vec<f32> = spec.low.iter().collect();
    let high: Vec<f32> = spec.high.iter().collect();
    let low_name = g.floats("action_low", &[a], low.clone());
    let high_name = g.floats("action_high", &[a], high.clone());
    let mapped = match spec.clip {
        ClipRule::Clamp => mean.to_owned(),
        ClipRule::TanhRescale => {
            let range: Vec<f32> = high.iter().zip(&low).map(|(h, l)| h - l).collect();
            let range = g.floats("action_range", &[a], range);
            let one = g.floats("one", &[1], vec![1.0]);
            let half = g.floats("half", &[1], vec![0.5]);
            let t = g.node("Tanh", &[mean], &[], None);
            let shifted = g.node("Add", &[&t, &one], &[], None);
            let unit = g.node("Mul", &[&shifted, &half], &[], None);
            let span = g.node("Mul", &[&unit, &range], &[], None);
            g.node("Add", &[&low_name, &span], &[], None)
        }
    };
    let above = g.node("Max", &[&mapped, &low_name], &[], None);
    g.node("Min", &[&above, &high_name], &[], Some("action"));
}
