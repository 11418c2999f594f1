//! Reference policies: real model files with deterministic pseudo-random weights, in the three
//! shapes the tests and benchmarks use.

use crate::rng::SplitMix64;
use lp3_model_format::{
    f16_bytes, f32_bytes, ActionSpec, Certification, ClipRule, Constraint, ConstraintKind, F16s, F32s,
    GaussianHead, GoldenCases, Layer, Model, Network, Objective, ObservationSpec, PreferenceDistribution,
    PreferenceEncoding, PreferenceInput, PreferenceKind, PreferenceSpec, Provenance, ReturnUnit, Role,
};

/// The three reference shapes (network input = observation + one ε input per objective).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// 4→16→16→2: observation 2, objectives 2, action 2; ReLU then tanh.
    Tiny,
    /// 7→256→256→1: observation 5, objectives 2, action 1; Acme's torso (LayerNorm + tanh,
    /// then ELU).
    Cartpole,
    /// 71→256→256→256→21: observation 67, objectives 4, action 21; LayerNorm + tanh, then ELU.
    Humanoid,
}

impl Shape {
    /// All shapes, smallest first.
    pub const ALL: [Shape; 3] = [Shape::Tiny, Shape::Cartpole, Shape::Humanoid];

    /// Lower-case name used in file names and reports.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Tiny => "tiny",
            Shape::Cartpole => "cartpole",
            Shape::Humanoid => "humanoid",
        }
    }

    /// Parses [`Shape::name`].
    pub fn from_name(name: &str) -> Option<Shape> {
        Shape::ALL.into_iter().find(|s| s.name() == name)
    }

    /// (observation dim, objective names, hidden widths, action dim).
    fn dims(self) -> (usize, &'static [&'static str], &'static [usize], usize) {
        match self {
            Shape::Tiny => (2, &["r1", "r2"], &[16, 16], 2),
            Shape::Cartpole => (5, &["task", "balance_velocity"], &[256, 256], 1),
            Shape::Humanoid => (
                67,
                &["task", "joint_angle", "joint_velocity", "upright"],
                &[256, 256, 256],
                21,
            ),
        }
    }

    /// Multiply-accumulates of one evaluation (linear layers only).
    pub fn macs(self) -> usize {
        let (obs, objectives, hidden, action) = self.dims();
        let mut width = obs + objectives.len();
        let mut macs = 0;
        for &h in hidden.iter().chain(core::iter::once(&action)) {
            macs += width * h;
            width = h;
        }
        macs
    }
}

/// The preference support every reference distribution uses: 8 log-spaced KL bounds.
pub const SUPPORT: [f32; 8] = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2];

/// Owned storage for a model's arrays; [`OwnedModel::model`] borrows them as a [`Model`].
#[derive(Debug, Clone)]
pub struct OwnedModel {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Objective names; objective 0 is the task, the others are `≥` constraints.
    pub objectives: Vec<(String, Role)>,
    /// `(offset, scale)` per observation dimension, as bytes.
    pub obs_offset: Vec<u8>,
    /// Observation scales.
    pub obs_scale: Vec<u8>,
    /// Base ε, one per objective.
    pub base: Vec<u8>,
    /// `(objective, support, probabilities)` per learned distribution.
    pub distributions: Vec<(u8, Vec<u8>, Vec<u8>)>,
    /// One log-encoded input per objective, in objective order.
    pub inputs: Vec<PreferenceInput>,
    /// Layers: linear `(input, output, weights, bias)`, or a marker.
    pub layers: Vec<OwnedLayer>,
    /// Fixed log standard deviation per action dimension.
    pub log_std: Vec<u8>,
    /// Action dimension.
    pub action_dim: usize,
    /// Action lower bounds.
    pub low: Vec<u8>,
    /// Action upper bounds.
    pub high: Vec<u8>,
    /// Golden-case records (see the format specification).
    pub golden: Vec<u8>,
    /// Number of golden records.
    pub golden_count: u32,
    /// Provenance task name.
    pub task: String,
    /// Provenance seed.
    pub seed: u64,
    /// The certification record (other than `NotChecked` only with distributions).
    pub certification: Certification,
}

/// A layer with owned parameters.
#[derive(Debug, Clone)]
pub enum OwnedLayer {
    /// Linear layer: input width, output width, input-major weights, bias.
    Linear(u16, u16, Vec<u8>, Vec<u8>),
    /// Linear layer with binary16 weights: input width, output width, input-major binary16
    /// weights, `f32` bias.
    LinearF16(u16, u16, Vec<u8>, Vec<u8>),
    /// Layer norm: width, epsilon, scale, offset.
    LayerNorm(u16, f32, Vec<u8>, Vec<u8>),
    /// tanh.
    Tanh,
    /// ELU.
    Elu,
    /// ReLU.
    Relu,
}

impl OwnedModel {
    /// Borrows the arrays as a [`Model`] (which `encode` validates).
    pub fn model(&self) -> Model<'_> {
        let b = F32s::from_le_bytes;
        Model {
            objectives: self
                .objectives
                .iter()
                .map(|(name, role)| Objective {
                    name,
                    role: role.clone(),
                })
                .collect(),
            observation: ObservationSpec {
                dim: self.obs_dim as u16,
                names: "",
                offset: b(&self.obs_offset),
                scale: b(&self.obs_scale),
            },
            preference: PreferenceSpec {
                kind: PreferenceKind::KlBounds,
                base: b(&self.base),
                distributions: self
                    .distributions
                    .iter()
                    .map(|(objective, support, probabilities)| PreferenceDistribution {
                        objective: *objective,
                        support: b(support),
                        probabilities: b(probabilities),
                    })
                    .collect(),
                inputs: self.inputs.iter().copied().collect(),
            },
            network: Network {
                layers: self
                    .layers
                    .iter()
                    .map(|l| match l {
                        OwnedLayer::Linear(i, o, w, bias) => Layer::Linear {
                            input: *i,
                            output: *o,
                            weights: b(w),
                            bias: b(bias),
                        },
                        OwnedLayer::LinearF16(i, o, w, bias) => Layer::LinearF16 {
                            input: *i,
                            output: *o,
                            weights: F16s::from_le_bytes(w),
                            bias: b(bias),
                        },
                        OwnedLayer::LayerNorm(d, e, s, o) => Layer::LayerNorm {
                            dim: *d,
                            epsilon: *e,
                            scale: b(s),
                            offset: b(o),
                        },
                        OwnedLayer::Tanh => Layer::Tanh,
                        OwnedLayer::Elu => Layer::Elu,
                        OwnedLayer::Relu => Layer::Relu,
                    })
                    .collect(),
            },
            head: GaussianHead::FixedLogStd {
                log_std: b(&self.log_std),
            },
            action: ActionSpec {
                dim: self.action_dim as u16,
                low: b(&self.low),
                high: b(&self.high),
                clip: ClipRule::Clamp,
            },
            golden: GoldenCases {
                count: self.golden_count,
                cases: b(&self.golden),
            },
            provenance: Provenance {
                task: &self.task,
                algorithm: "reference",
                seed: self.seed,
                training_steps: 0,
                trainer_version: env!("CARGO_PKG_VERSION"),
            },
            certification: self.certification,
        }
    }

    /// The same model with every linear layer's weights rounded to binary16 (golden cases,
    /// if any, are then stale: recompute them).
    pub fn with_f16_weights(mut self) -> OwnedModel {
        for layer in &mut self.layers {
            if let OwnedLayer::Linear(i, o, w, b) = layer {
                let values: Vec<f32> = F32s::from_le_bytes(w).iter().collect();
                *layer = OwnedLayer::LinearF16(*i, *o, f16_bytes(&values), std::mem::take(b));
            }
        }
        self
    }

    /// The encoded file.
    pub fn encode(&self) -> Vec<u8> {
        lp3_model_format::encode(&self.model()).expect("reference models are valid by construction")
    }
}

/// Builds a reference model of `shape` with weights drawn from `seed`, without golden cases.
pub fn reference_model(shape: Shape, seed: u64) -> OwnedModel {
    let (obs_dim, names, hidden, action_dim) = shape.dims();
    let mut rng = SplitMix64::new(seed ^ (shape as u64) << 56);
    let k = names.len();
    let objectives = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let role = if i == 0 {
                Role::Task
            } else {
                Role::Constrained(Constraint {
                    kind: ConstraintKind::AtLeast(-50.0),
                    unit: ReturnUnit::EpisodeReturn,
                })
            };
            (n.to_string(), role)
        })
        .collect();
    let offset: Vec<f32> = (0..obs_dim).map(|_| rng.uniform(-0.1, 0.1)).collect();
    let scale: Vec<f32> = (0..obs_dim).map(|_| rng.uniform(0.5, 2.0)).collect();
    let distributions = (1..k)
        .map(|objective| {
            let raw: Vec<f32> = SUPPORT.iter().map(|_| rng.uniform(0.05, 1.0)).collect();
            let total: f32 = raw.iter().sum();
            let probs: Vec<f32> = raw.iter().map(|p| p / total).collect();
            (objective as u8, f32_bytes(&SUPPORT), f32_bytes(&probs))
        })
        .collect();
    // ln ε spans about [-7, -1.6]; centre and scale it to roughly [-1, 1].
    let inputs = (0..k)
        .map(|objective| PreferenceInput {
            objective: objective as u8,
            encoding: PreferenceEncoding::Log,
            offset: -4.3,
            scale: 0.37,
        })
        .collect();
    let mut layers = Vec::new();
    let mut width = obs_dim + k;
    let acme_torso = shape != Shape::Tiny;
    for (n, &h) in hidden.iter().enumerate() {
        layers.push(linear(&mut rng, width, h));
        width = h;
        match (acme_torso, n) {
            (true, 0) => {
                let s: Vec<f32> = (0..h).map(|_| rng.uniform(0.8, 1.2)).collect();
                let o: Vec<f32> = (0..h).map(|_| rng.uniform(-0.1, 0.1)).collect();
                layers.push(OwnedLayer::LayerNorm(
                    h as u16,
                    1e-5,
                    f32_bytes(&s),
                    f32_bytes(&o),
                ));
                layers.push(OwnedLayer::Tanh);
            }
            (true, _) => layers.push(OwnedLayer::Elu),
            (false, 0) => layers.push(OwnedLayer::Relu),
            (false, _) => layers.push(OwnedLayer::Tanh),
        }
    }
    layers.push(linear(&mut rng, width, action_dim));
    OwnedModel {
        obs_dim,
        objectives,
        obs_offset: f32_bytes(&offset),
        obs_scale: f32_bytes(&scale),
        base: f32_bytes(&vec![0.1; k]),
        distributions,
        inputs,
        layers,
        log_std: f32_bytes(&vec![-0.5; action_dim]),
        action_dim,
        low: f32_bytes(&vec![-1.0; action_dim]),
        high: f32_bytes(&vec![1.0; action_dim]),
        golden: Vec::new(),
        golden_count: 0,
        task: format!("reference-{}", shape.name()),
        seed,
        certification: Certification::NotChecked,
    }
}

/// A linear layer with weights uniform in ±sqrt(6 / (in + out)) · 1.5 (Glorot, a little hot so
/// that actions reach the bounds) and small biases.
fn linear(rng: &mut SplitMix64, input: usize, output: usize) -> OwnedLayer {
    let limit = 1.5 * (6.0 / (input + output) as f32).sqrt();
    let w: Vec<f32> = (0..input * output).map(|_| rng.uniform(-limit, limit)).collect();
    let b: Vec<f32> = (0..output).map(|_| rng.uniform(-0.05, 0.05)).collect();
    OwnedLayer::Linear(input as u16, output as u16, f32_bytes(&w), f32_bytes(&b))
}
