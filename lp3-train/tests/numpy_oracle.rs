//! lp3's learner against independent float64 numpy oracles written from the definitions, with
//! gradients by central finite differences (no derived formulas), on fixed inputs:
//!
//! * `tests/oracle/mpo.py`, the losses (`learner::loss`, `learner::distributional`): for MO-MPO
//!   and for LS, the E-step's weights, the temperature dual, the M-step's loss, the mean's KL,
//!   and the gradients in the online mean and standard deviation, the temperatures and the
//!   trust-region multipliers; the categorical projection; the critic's cross-entropy and its
//!   gradient.
//! * `tests/oracle/networks.py`, the networks and the optimizer (`learner::networks`,
//!   `learner::adam`): a seeded policy's means and standard deviations (plain and taped forward)
//!   and the gradient of `Σ d_mean·mean + Σ d_std·std` in every parameter (`Policy::backward`);
//!   a seeded critic's logits, probabilities and expected Q over two objectives' distinct atoms,
//!   and the gradient of `Σ d_logits·logits` in every parameter (`Critic::backward`); four Adam
//!   steps, with a gradient above the maximum norm and one where ε matters, against textbook
//!   Adam: the clipped gradients and each parameter's displacement.
//!
//! Each component is compared on its own ([`close`]): within a relative tolerance plus an
//! absolute floor set by the quantity's scale.

use lp3_train::learner::adam::Adam;
use lp3_train::learner::distributional::{cross_entropy, project, Support};
use lp3_train::learner::loss::{
    e_step, m_step, Duals, EStep, EStepValues, GaussianValues, MStepGrads, TrustRegion,
};
use lp3_train::learner::networks::{Critic, Policy};
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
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

fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap()],
        _ => panic!("not numbers: {v}"),
    }
}

/// Every comparison is per component: `|ours − oracle| ≤ RTOL·|oracle| + atol`. lp3 computes in
/// f32 (2⁻²⁴ ≈ 6e-8 relative per rounding) with polynomial exp, tanh and ELU (exp within 3 ulp,
/// tanh and ELU within 3e-7 absolute); the oracle in float64, its finite differences within
/// about 1e-9 of the scalar they differentiate. A component of about its quantity's size is off
/// by some 1e-6 of itself (here at most 6e-6, in Adam's displacements, which carry the rounding
/// of the parameters themselves): RTOL holds it to 1e-4.
const RTOL: f64 = 1e-4;

/// The absolute floor of [`close`], as a fraction of the quantity's largest magnitude, for the
/// components that are small because their terms cancel (a gradient summed over the batch, a
/// logit near zero): their error is that of their terms, sums of a few dozen values of about
/// the quantity's scale, so a few f32 roundings of that scale plus the activations' 3e-7 (here
/// at most 5.5e-7 of the largest magnitude, in the networks' gradients), held to 1e-5 of it.
const FLOOR: f64 = 1e-5;

/// The largest magnitude among the oracle's values `v`.
fn scale(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// [`close_within`] with the floor `FLOOR` times the oracle's largest magnitude.
fn close(what: &str, ours: &[f32], oracle: &Value) {
    close_within(what, ours, oracle, FLOOR * scale(&flat(oracle)));
}

/// Each component of `ours` within `RTOL · |oracle| + atol` of the oracle's.
fn close_within(what: &str, ours: &[f32], oracle: &Value, atol: f64) {
    let oracle = flat(oracle);
    assert_eq!(ours.len(), oracle.len(), "{what}: sizes");
    let off: Vec<String> = ours
        .iter()
        .zip(&oracle)
        .enumerate()
        .filter(|(_, (a, b))| (**a as f64 - **b).abs() > RTOL * b.abs() + atol)
        .map(|(i, (a, b))| format!("[{i}] {a} against {b}"))
        .collect();
    assert!(
        off.is_empty(),
        "{what}: {} of {} components beyond {RTOL}·|oracle| + {atol:e}: {}",
        off.len(),
        ours.len(),
        off.join(", ")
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

/// Each parameter's values, in the networks' order.
fn owned(list: Vec<&mut [f32]>) -> Vec<Vec<f32>> {
    list.into_iter().map(|p| p.to_vec()).collect()
}

/// Moves the layer norm's γ and β (parameters 2 and 3) off their initial 1 and 0, so that the
/// affine map is exercised.
fn shift_affine(list: Vec<&mut [f32]>) {
    for (i, p) in list.into_iter().enumerate().skip(2).take(2) {
        let shift = values(p.len(), 0.83 + i as f32, 0.3, 0.0);
        p.iter_mut().zip(shift).for_each(|(v, d)| *v += d);
    }
}

/// lp3's policy on fixed inputs: the oracle's request, and lp3's values.
struct PolicyValues {
    mean: Vec<f32>,
    std: Vec<f32>,
    taped: (Vec<f32>, Vec<f32>),
    grads: Vec<Vec<f32>>,
}

fn policy_case(rng: &mut ChaCha12Rng) -> (Value, PolicyValues) {
    let (d, hidden, a, init_scale, b) = (6, [24, 16, 8], 2, 0.7, 32);
    let mut policy = Policy::init(d, &hidden, a, init_scale, rng);
    shift_affine(policy.parameters());
    let x = values(b * d, 0.37, 1.5, 0.1);
    let (mean, std) = policy.forward(&x, b);
    let (taped_mean, taped_std, tape) = policy.forward_taped(&x, b);
    let (d_mean, d_std) = (values(b * a, 0.53, 1.0, 0.0), values(b * a, 0.29, 1.0, 0.2));
    let grads = policy.backward(&tape, &d_mean, &d_std);
    let input = json!({
        "params": owned(policy.parameters()),
        "hidden": hidden,
        "action_dim": a,
        "init_scale": init_scale,
        "x": rows(&x, d),
        "d_mean": rows(&d_mean, a),
        "d_std": rows(&d_std, a),
    });
    let ours = PolicyValues {
        mean,
        std,
        taped: (taped_mean, taped_std),
        grads,
    };
    (input, ours)
}

/// lp3's critic on fixed inputs.
struct CriticNetwork {
    logits: Vec<f32>,
    probabilities: Vec<f32>,
    expected_q: Vec<f32>,
    grads: Vec<Vec<f32>>,
}

fn critic_network_case(rng: &mut ChaCha12Rng) -> (Value, CriticNetwork) {
    // Inputs [obs (4), action (2), features (1)].
    let (d, hidden, b, z) = (7, [16, 12], 16, 11);
    let atoms = vec![
        (0..z).map(|i| i as f32 - 5.0).collect::<Vec<_>>(),
        (0..z).map(|i| 0.3 * i as f32 - 1.0).collect(),
    ];
    let k = atoms.len();
    let mut critic = Critic::init(d, &hidden, [4, 2], atoms.clone(), rng);
    shift_affine(critic.parameters());
    // The head's weights ×4, for logits a few units apart (softmaxes far from uniform).
    let mut list = critic.parameters();
    let n = list.len();
    list[n - 2].iter_mut().for_each(|w| *w *= 4.0);
    let x = values(b * d, 0.41, 1.2, -0.1);
    let (logits, tape) = critic.logits_taped(&x, b, 1);
    let d_logits = values(b * k * z, 0.23, 1.0, 0.0);
    let grads = critic.backward(&tape, &d_logits, 1);
    let ours = CriticNetwork {
        logits,
        probabilities: critic.probabilities(&x, b),
        expected_q: critic.expected_q(&x, b, 1),
        grads,
    };
    let input = json!({
        "params": owned(critic.parameters()),
        "hidden": hidden,
        "atoms": atoms,
        "x": rows(&x, d),
        "d_logits": rows(&d_logits, k * z),
    });
    (input, ours)
}

/// One of lp3's Adam steps: the gradients as clipped, and how far each parameter has moved
/// from its start.
struct AdamStep {
    clipped: Vec<Vec<f32>>,
    moved: Vec<Vec<f32>>,
}

/// lp3's Adam over four steps on fixed gradients: the request, and lp3's steps.
fn adam_case() -> (Value, Vec<AdamStep>) {
    let (lr, epsilon, max_norm) = (0.01, 1e-3, 1.0);
    let sizes = [5, 3, 4];
    let start: Vec<Vec<f32>> = sizes
        .iter()
        .enumerate()
        .map(|(i, n)| values(*n, 0.9 + i as f32, 1.0, 0.2))
        .collect();
    // Per parameter: a gradient of norm 0.84 to 0.90 (under the maximum 1) with a zero first
    // component, one of norm 5.3 to 5.7 (clipped to 1), one of components about 1e-3, where
    // ε = 1e-3 matters.
    let grads: Vec<Vec<Vec<f32>>> = (0..4)
        .map(|t| {
            let at = |i: usize| 0.7 + 0.3 * i as f32 + 0.1 * t as f32;
            vec![
                values(sizes[0], at(0), 0.6, 0.0),
                values(sizes[1], at(1), 2.0, 2.0),
                values(sizes[2], at(2), 1e-3, 5e-4),
            ]
        })
        .collect();
    let mut adam = Adam::new(&sizes, epsilon, max_norm);
    let mut params = start.clone();
    let mut steps = Vec::new();
    for g in &grads {
        let mut g = g.clone();
        adam.step(lr, params.iter_mut().map(|p| &mut p[..]).collect(), &mut g);
        let moved = params
            .iter()
            .zip(&start)
            .map(|(p, s)| p.iter().zip(s).map(|(p, s)| p - s).collect())
            .collect();
        steps.push(AdamStep { clipped: g, moved });
    }
    let input = json!({
        "lr": lr, "epsilon": epsilon, "max_norm": max_norm, "params": start, "grads": grads,
    });
    (input, steps)
}

#[test]
fn the_networks_and_adam_agree_with_the_numpy_oracle() {
    let mut rng = ChaCha12Rng::seed_from_u64(5);
    let (policy_input, policy) = policy_case(&mut rng);
    let (critic_input, critic) = critic_network_case(&mut rng);
    let (adam_input, adam) = adam_case();
    let o = run_oracle(
        "networks.py",
        &json!({"policy": policy_input, "critic": critic_input, "adam": adam_input}),
    );
    let (p, c) = (&o["policy"], &o["critic"]);
    close("policy mean", &policy.mean, &p["mean"]);
    close("policy std", &policy.std, &p["std"]);
    close("taped policy mean", &policy.taped.0, &p["mean"]);
    close("taped policy std", &policy.taped.1, &p["std"]);
    for (i, g) in policy.grads.iter().enumerate() {
        close(&format!("policy gradient {i}"), g, &p["grads"][i]);
    }
    close("critic logits", &critic.logits, &c["logits"]);
    close("critic probabilities", &critic.probabilities, &c["probabilities"]);
    close("critic expected q", &critic.expected_q, &c["expected_q"]);
    for (i, g) in critic.grads.iter().enumerate() {
        close(&format!("critic gradient {i}"), g, &c["grads"][i]);
    }
    // A parameter's displacement carries the roundings of the parameter itself (|p| < 2, half
    // an ulp, 1.2e-7, per step), not of the displacement's size: four steps' worth.
    let moved_atol = 4.0 * 1.2e-7;
    for (t, ours) in adam.iter().enumerate() {
        let step = &o["adam"][t];
        for (i, (g, m)) in ours.clipped.iter().zip(&ours.moved).enumerate() {
            close(
                &format!("adam step {t}: clipped gradient {i}"),
                g,
                &step["clipped"][i],
            );
            let what = format!("adam step {t}: parameter {i} moved");
            close_within(&what, m, &step["moved"][i], moved_atol);
        }
    }
}
