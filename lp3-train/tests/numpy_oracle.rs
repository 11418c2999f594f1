//! lp3's learning losses against an independent oracle: `tests/oracle/mpo.py`, a float64 numpy
//! implementation written from the losses' definitions, with gradients by finite differences
//! (no derived formulas). On fixed inputs, for MO-MPO and for LS: the E-step's weights, the
//! temperature dual, the M-step's loss, the mean's KL, and the gradients in the online mean and
//! standard deviation, the temperatures and the trust-region multipliers (the learner's
//! `learner::loss`); the categorical projection; the critic's cross-entropy and its gradient.

use lp3_train::learner::distributional::{cross_entropy, project, Support};
use lp3_train::learner::loss::{
    e_step, m_step, Duals, EStep, EStepValues, GaussianValues, MStepGrads, TrustRegion,
};
use serde_json::{json, Value};

#[path = "oracle/venv.rs"]
mod venv;
use venv::run_oracle;

fn values(len: usize, seed: f32, scale: f32, offset: f32) -> Vec<f32> {
    (0..len)
        .map(|i| (i as f32 * seed).sin() * scale + offset)
        .collect()
}

fn rows<T: Clone>(v: &[T], width: usize) -> Vec<Vec<T>> {
    v.chunks(width).map(|r| r.to_vec()).collect()
}

fn cube(v: &[f32], a: usize, b: usize) -> Vec<Vec<Vec<f32>>> {
    v.chunks(a * b).map(|m| rows(m, b)).collect()
}

fn flat(v: &Value) -> Vec<f32> {
    match v {
        Value::Array(items) => items.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap() as f32],
        _ => panic!("not numbers: {v}"),
    }
}

fn close(what: &str, ours: &[f32], oracle: &Value) {
    let oracle = flat(oracle);
    assert_eq!(ours.len(), oracle.len(), "{what}: sizes");
    let scale = oracle.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
    let worst = ours
        .iter()
        .zip(&oracle)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        worst / scale < 1e-4,
        "{what}: off by {worst} (largest {scale}): {ours:?} against {oracle:?}"
    );
}

struct Case {
    n: usize,
    b: usize,
    k: usize,
    a: usize,
    j: usize,
    scalarized: Option<f32>,
}

/// Module 1 on fixed inputs of the case's shape: the oracle's input fields, and lp3's values.
fn mpo_case(c: &Case) -> (Value, EStep, MStepGrads) {
    let kt = if c.scalarized.is_some() { 1 } else { c.k };
    let q = values(c.n * c.b * c.k, 0.7, 3.0, 0.0);
    let preference = values(c.b * c.k, 1.3, 0.04, 0.06);
    let columns: Vec<usize> = (0..c.b * kt).map(|i| (i * 7) % c.j).collect();
    let duals = Duals {
        temperature: values(kt * c.j, 0.9, 0.5, 0.2),
        alpha_mean: values(c.a, 0.3, 0.4, -0.5),
        alpha_stddev: values(c.a, 0.5, 0.4, 1.2),
        support: c.j,
    };
    let samples = values(c.n * c.b * c.a, 0.31, 1.0, 0.1);
    let (mu_t, sd_t) = (
        values(c.b * c.a, 0.43, 0.5, 0.0),
        values(c.b * c.a, 0.17, 0.2, 0.6),
    );
    let (mu, sd) = (
        values(c.b * c.a, 0.47, 0.5, 0.05),
        values(c.b * c.a, 0.19, 0.2, 0.55),
    );
    let bounds = TrustRegion {
        epsilon_mean: 0.01,
        epsilon_stddev: 1e-4,
    };
    let e = e_step(
        EStepValues {
            q: &q,
            preference: &preference,
            temperature_column: &columns,
            shape: [c.n, c.b, c.k],
            scalarized_bound: c.scalarized,
        },
        &duals,
    );
    let target = GaussianValues {
        mean: &mu_t,
        stddev: &sd_t,
    };
    let online = GaussianValues {
        mean: &mu,
        stddev: &sd,
    };
    let m = m_step(&e.weights, &samples, target, online, &duals, bounds);
    let input = json!({
        "q": cube(&q, c.b, c.k),
        "preference": rows(&preference, c.k),
        "columns": rows(&columns, kt),
        "scalarized": c.scalarized,
        "raw_temperature": rows(&duals.temperature, c.j),
        "raw_alpha_mean": duals.alpha_mean,
        "raw_alpha_std": duals.alpha_stddev,
        "samples": cube(&samples, c.b, c.a),
        "target_mean": rows(&mu_t, c.a),
        "target_std": rows(&sd_t, c.a),
        "online_mean": rows(&mu, c.a),
        "online_std": rows(&sd, c.a),
        "epsilon_mean": bounds.epsilon_mean,
        "epsilon_stddev": bounds.epsilon_stddev,
    });
    (input, e, m)
}

/// lp3's categorical projection and critic loss on fixed inputs.
struct CriticValues {
    projected: Vec<f32>,
    loss: f32,
    grad: Vec<f32>,
}

/// The critic's side on fixed inputs: the oracle's input fields, and lp3's values.
fn critic_case() -> (Value, CriticValues) {
    let (z, reward, discount) = (11, 0.7, 0.9);
    let support = Support::new(-5.0, 5.0, z);
    let probs = {
        let p = values(z, 0.61, 0.5, 0.6);
        let total: f32 = p.iter().sum();
        p.iter().map(|v| v / total).collect::<Vec<_>>()
    };
    let mut projected = vec![0.0; z];
    project(&support, &probs, reward, discount, &mut projected);
    let logits = values(3 * z, 0.37, 3.0, 0.0);
    let targets: Vec<f32> = (0..3).flat_map(|_| projected.clone()).collect();
    let (loss, grad) = cross_entropy(&logits, &targets, z);
    let input = json!({
        "projection": {"vmin": -5.0, "vmax": 5.0, "probs": probs, "reward": reward, "discount": discount},
        "logits": logits,
        "targets": targets,
        "atoms": z,
    });
    (
        input,
        CriticValues {
            projected,
            loss,
            grad,
        },
    )
}

/// The oracle's outputs for `inputs`, one per case.
fn oracle(inputs: &[Value]) -> Vec<Value> {
    serde_json::from_value(run_oracle("mpo.py", &Value::Array(inputs.to_vec()))).unwrap()
}

#[test]
fn the_losses_and_gradients_agree_with_the_numpy_oracle() {
    let cases = [
        Case {
            n: 6,
            b: 4,
            k: 2,
            a: 2,
            j: 3,
            scalarized: None,
        },
        Case {
            n: 5,
            b: 3,
            k: 3,
            a: 1,
            j: 1,
            scalarized: Some(0.1),
        },
    ];
    let (critic_input, critic) = critic_case();
    let mut inputs = Vec::new();
    let mut ours = Vec::new();
    for c in &cases {
        let (mut input, e, m) = mpo_case(c);
        let fields = input.as_object_mut().unwrap();
        fields.extend(critic_input.as_object().unwrap().clone());
        inputs.push(input);
        ours.push((e, m));
    }
    for (i, ((e, m), o)) in ours.iter().zip(&oracle(&inputs)).enumerate() {
        let at = |what: &str| format!("case {i}: {what}");
        close(&at("weights"), &e.weights, &o["weights"]);
        close(
            &at("temperature loss"),
            &[e.temperature_loss],
            &o["temperature_loss"],
        );
        close(&at("policy loss"), &[m.policy_loss], &o["policy_loss"]);
        close(&at("kl mean"), &[m.kl_mean], &o["kl_mean"]);
        close(&at("d mean"), &m.d_mean, &o["d_mean"]);
        close(&at("d stddev"), &m.d_stddev, &o["d_std"]);
        close(&at("d temperature"), &e.temperature_grad, &o["d_temperature"]);
        close(&at("d alpha mean"), &m.d_alpha_mean, &o["d_alpha_mean"]);
        close(&at("d alpha stddev"), &m.d_alpha_stddev, &o["d_alpha_std"]);
        close(&at("projection"), &critic.projected, &o["projected"]);
        close(&at("cross-entropy"), &[critic.loss], &o["ce_loss"]);
        close(&at("cross-entropy gradient"), &critic.grad, &o["ce_grad"]);
    }
}
