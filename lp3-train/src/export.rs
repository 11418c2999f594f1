//! Export: the learner's policy network → an `lp3-model-format` file, with golden cases
//! computed by `lp3-runtime` (the code the robot runs), so a target can prove it reproduces the
//! workstation bit for bit.

use crate::config::Algorithm;
use crate::judge::certify::{judged_by, Rule};
use crate::learner::networks::{Linear, MIN_SCALE};
use crate::learner::preference::PreferenceModule;
use crate::learner::Learner;
use lp3_model_format as fmt;
use lp3_model_format::{f32_bytes, F32s};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Why a policy could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The model failed validation (a bug, or non-finite weights after divergence).
    #[error("the exported model is invalid: {0}")]
    Invalid(#[from] fmt::FormatError),
    /// A golden case could not be evaluated.
    #[error("golden case could not be evaluated: {0}")]
    Golden(String),
    /// A weight is too large for binary16 (it would round to infinity).
    #[error(
        "layer {layer} weight {index} is {value}, beyond binary16's range (|w| < 65520); keep this policy's weights f32"
    )]
    F16Range {
        /// Layer index.
        layer: usize,
        /// Weight index within the layer.
        index: usize,
        /// The weight.
        value: f32,
    },
}

/// What [`with_f16_weights`] changed.
#[derive(Debug, Clone, PartialEq)]
pub struct F16Report {
    /// The new file.
    pub bytes: Vec<u8>,
    /// Weights rounded to binary16.
    pub weights: usize,
    /// The largest |w − f16(w)| over them.
    pub max_error: f32,
}

/// The policy file `file` with every linear layer's weights stored as binary16 (format
/// version 3): each weight rounded to the nearest half (ties to even), biases and everything
/// else unchanged, and the golden cases' actions recomputed by lp3-runtime on the rounded model
/// (same inputs), so the file's self-test holds on every target. Refused, naming the weight,
/// when a weight would round to infinity.
pub fn with_f16_weights(file: &[u8]) -> Result<F16Report, ExportError> {
    let model = fmt::decode(file)?;
    let mut halves: Vec<Option<Vec<u8>>> = Vec::new();
    let (mut weights, mut max_error) = (0usize, 0.0f32);
    for (layer, l) in model.network.layers.iter().enumerate() {
        let fmt::Layer::Linear { weights: w, .. } = l else {
            halves.push(None);
            continue;
        };
        let mut bytes = Vec::with_capacity(w.len() * 2);
        for (index, value) in w.iter().enumerate() {
            let h = fmt::half::f32_to_f16(value);
            let wide = fmt::half::f16_to_f32(h);
            if wide.is_infinite() {
                return Err(ExportError::F16Range { layer, index, value });
            }
            max_error = max_error.max((wide - value).abs());
            bytes.extend_from_slice(&h.to_le_bytes());
        }
        weights += w.len();
        halves.push(Some(bytes));
    }
    let mut rounded = model.clone();
    for (l, half) in rounded.network.layers.iter_mut().zip(&halves) {
        if let (
            fmt::Layer::Linear {
                input, output, bias, ..
            },
            Some(bytes),
        ) = (*l, half)
        {
            *l = fmt::Layer::LinearF16 {
                input,
                output,
                weights: fmt::F16s::from_le_bytes(bytes),
                bias,
            };
        }
    }
    let stale = fmt::encode(&rounded)?;
    let golden = recomputed_golden(&stale)?;
    let mut recorded = rounded.clone();
    recorded.golden.cases = F32s::from_le_bytes(&golden);
    Ok(F16Report {
        bytes: fmt::encode(&recorded)?,
        weights,
        max_error,
    })
}

/// The golden records of `file` with each case's expected action re-evaluated by lp3-runtime.
fn recomputed_golden(file: &[u8]) -> Result<Vec<u8>, ExportError> {
    let policy = lp3_runtime::Policy::from_bytes(file)?;
    let (obs_dim, action_dim) = (policy.observation_dim(), policy.action_dim());
    let k = policy.model().objectives.len();
    let record = obs_dim + k + action_dim;
    let words: Vec<f32> = policy.model().golden.cases.iter().collect();
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; action_dim];
    let mut records = Vec::with_capacity(words.len() * 4);
    for case in words.chunks_exact(record) {
        let (obs, eps) = (&case[..obs_dim], &case[obs_dim..obs_dim + k]);
        let pref = policy
            .preference(eps)
            .map_err(|e| ExportError::Golden(e.to_string()))?;
        policy
            .act(obs, &pref, &mut scratch, &mut out)
            .map_err(|e| ExportError::Golden(e.to_string()))?;
        for v in obs.iter().chain(eps).chain(&out) {
            records.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(records)
}

/// Owned arrays of a model being built.
struct Arrays {
    obs_offset: Vec<u8>,
    obs_scale: Vec<u8>,
    base: Vec<u8>,
    dists: Vec<(u8, Vec<u8>, Vec<u8>)>,
    layers: Vec<OwnedLayer>,
    low: Vec<u8>,
    high: Vec<u8>,
    golden: Vec<u8>,
    golden_count: u32,
}

/// A layer's kind, its two parameter arrays (weights/scale, bias/offset) and its widths.
type OwnedLayer = (Kind, Vec<u8>, Vec<u8>, u16, u16);

#[derive(Clone, Copy)]
enum Kind {
    Linear,
    Norm,
    Tanh,
    Elu,
}

fn linear_arrays(l: &Linear) -> (Vec<u8>, Vec<u8>, u16, u16) {
    // The weights are `[input, output]`, row-major: exactly the format's input-major layout.
    (
        f32_bytes(&l.weights),
        f32_bytes(&l.bias),
        l.input as u16,
        l.output as u16,
    )
}

/// Builds the model file for the learner's current policy. `task` is the task spec the policy
/// was trained on (`lp3 eval` rebuilds the environment from it); `provenance_steps` is the
/// number of environment steps trained; `golden_cases` how many self-test cases to record.
pub fn export(
    learner: &Learner,
    task: &str,
    provenance_steps: u64,
    golden_cases: usize,
) -> Result<Vec<u8>, ExportError> {
    export_with(
        learner,
        task,
        provenance_steps,
        golden_cases,
        distributions(learner),
        &[],
        fmt::Certification::NotChecked,
    )
}

/// A checked export: each learned p(ε) replaced by `probabilities` (one vector per
/// distribution, over the same support, in the learner's order), the constraints the dial was
/// checked against, `certified_for` (none: the run's), recorded as the objectives'
/// constraints, and what the check found, `certification` ([`crate::judge::certify`]).
pub fn export_certified(
    learner: &Learner,
    task: &str,
    provenance_steps: u64,
    probabilities: &[Vec<f32>],
    certified_for: &[Rule],
    certification: fmt::Certification,
) -> Result<Vec<u8>, ExportError> {
    let dists = distributions(learner)
        .into_iter()
        .zip(probabilities)
        .map(|((objective, support, _), p)| (objective, support, f32_bytes(&normalized(p))))
        .collect();
    export_with(
        learner,
        task,
        provenance_steps,
        16,
        dists,
        certified_for,
        certification,
    )
}

fn export_with(
    learner: &Learner,
    task: &str,
    provenance_steps: u64,
    golden_cases: usize,
    dists: Vec<(u8, Vec<u8>, Vec<u8>)>,
    certified_for: &[Rule],
    certification: fmt::Certification,
) -> Result<Vec<u8>, ExportError> {
    let spec = learner.spec();
    let current = learner.current_preference();
    let parts = Parts {
        learner,
        task,
        provenance_steps,
        objectives: objectives(learner, certified_for),
        inputs: preference_inputs(learner),
        certification,
    };
    let mut arrays = Arrays {
        obs_offset: f32_bytes(&vec![0.0; spec.obs_dim]),
        obs_scale: f32_bytes(&vec![1.0; spec.obs_dim]),
        base: f32_bytes(&current.eps),
        dists,
        layers: policy_layers(learner),
        low: f32_bytes(&spec.action_low),
        high: f32_bytes(&spec.action_high),
        golden: Vec::new(),
        golden_count: 0,
    };
    // The golden cases are evaluated by lp3-runtime on the file without them, then recorded.
    let plain = parts.encode(&arrays)?;
    arrays.golden = golden_records(learner, &plain, &current.eps, golden_cases)?;
    arrays.golden_count = golden_cases as u32;
    parts.encode(&arrays)
}

/// Each objective's name and role (task, or constrained with its per-episode relation).
fn objectives(learner: &Learner, certified_for: &[Rule]) -> Vec<(String, fmt::Role)> {
    learner
        .problem()
        .objectives
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let role = match judged_by(learner.problem(), k, certified_for) {
                None => fmt::Role::Task,
                Some(kind) => fmt::Role::Constrained(fmt::Constraint {
                    kind: kind.clone(),
                    unit: fmt::ReturnUnit::EpisodeReturn,
                }),
            };
            (o.name.clone(), role)
        })
        .collect()
}

/// The policy network as the format's layers: Linear, LayerNorm, tanh, then Linear + ELU per
/// further hidden layer, then the head.
fn policy_layers(learner: &Learner) -> Vec<OwnedLayer> {
    let policy = learner.policy();
    let mut layers = Vec::new();
    let (w, b, i, o) = linear_arrays(&policy.torso.first);
    layers.push((Kind::Linear, w, b, i, o));
    let norm = &policy.torso;
    layers.push((
        Kind::Norm,
        f32_bytes(&norm.gamma),
        f32_bytes(&norm.beta),
        norm.gamma.len() as u16,
        0,
    ));
    layers.push((Kind::Tanh, vec![], vec![], 0, 0));
    for l in &policy.torso.rest {
        let (w, b, i, o) = linear_arrays(l);
        layers.push((Kind::Linear, w, b, i, o));
        layers.push((Kind::Elu, vec![], vec![], 0, 0));
    }
    let (w, b, i, o) = linear_arrays(&policy.head);
    layers.push((Kind::Linear, w, b, i, o));
    layers
}

/// Each learned p(ε): objective, support, probabilities (normalized to sum to 1 in f32).
fn distributions(learner: &Learner) -> Vec<(u8, Vec<u8>, Vec<u8>)> {
    match learner.preference() {
        PreferenceModule::Distribution(ds) => ds
            .iter()
            .map(|d| {
                (
                    d.objective as u8,
                    f32_bytes(&d.support),
                    f32_bytes(&normalized(&d.probabilities())),
                )
            })
            .collect(),
        PreferenceModule::Single(_) => Vec::new(),
    }
}

/// How each ε feature enters the network (`docs/algorithms.md` §5).
fn preference_inputs(learner: &Learner) -> Vec<fmt::PreferenceInput> {
    let f = learner.features();
    f.objectives
        .iter()
        .zip(f.centre.iter().zip(&f.half_range))
        .map(|(o, (c, h))| fmt::PreferenceInput {
            objective: *o as u8,
            encoding: fmt::PreferenceEncoding::Log,
            offset: *c,
            scale: 1.0 / h,
        })
        .collect()
}

/// Golden cases: observations drawn from a seeded generator (the toy tasks' one state among
/// them) and preferences at support points, evaluated by lp3-runtime on `plain` (the file
/// without cases); the records as the format lays them out.
fn golden_records(
    learner: &Learner,
    plain: &[u8],
    base: &[f32],
    cases: usize,
) -> Result<Vec<u8>, ExportError> {
    let spec = learner.spec();
    let policy = lp3_runtime::Policy::from_bytes(plain)?;
    let mut rng = StdRng::seed_from_u64(learner.cfg().seed ^ 0x601d);
    let mut scratch = vec![0.0; policy.scratch_len()];
    let mut out = vec![0.0; spec.action_dim];
    let mut records = Vec::new();
    for case in 0..cases {
        let obs: Vec<f32> = (0..spec.obs_dim)
            .map(|_| {
                if case == 0 {
                    1.0
                } else {
                    rng.random_range(-2.0..2.0)
                }
            })
            .collect();
        let mut eps = base.to_vec();
        if let PreferenceModule::Distribution(ds) = learner.preference() {
            for d in ds {
                eps[d.objective] = d.support[rng.random_range(0..d.support.len())];
            }
        }
        let pref = policy
            .preference(&eps)
            .map_err(|e| ExportError::Golden(e.to_string()))?;
        policy
            .act(&obs, &pref, &mut scratch, &mut out)
            .map_err(|e| ExportError::Golden(e.to_string()))?;
        for v in obs.iter().chain(&eps).chain(&out) {
            records.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(records)
}

/// What the file says besides its arrays.
struct Parts<'l> {
    learner: &'l Learner,
    task: &'l str,
    provenance_steps: u64,
    objectives: Vec<(String, fmt::Role)>,
    inputs: Vec<fmt::PreferenceInput>,
    certification: fmt::Certification,
}

impl Parts<'_> {
    /// The encoded file for these parts and `arrays`.
    fn encode(&self, arrays: &Arrays) -> Result<Vec<u8>, ExportError> {
        let (spec, cfg) = (self.learner.spec(), self.learner.cfg());
        let kind = if cfg.algo == Algorithm::Ls {
            fmt::PreferenceKind::ScalarizationWeights
        } else {
            fmt::PreferenceKind::KlBounds
        };
        let model = fmt::Model {
            objectives: self
                .objectives
                .iter()
                .map(|(n, r)| fmt::Objective {
                    name: n,
                    role: r.clone(),
                })
                .collect(),
            observation: fmt::ObservationSpec {
                dim: spec.obs_dim as u16,
                names: "",
                offset: F32s::from_le_bytes(&arrays.obs_offset),
                scale: F32s::from_le_bytes(&arrays.obs_scale),
            },
            preference: fmt::PreferenceSpec {
                kind,
                base: F32s::from_le_bytes(&arrays.base),
                distributions: arrays
                    .dists
                    .iter()
                    .map(|(o, s, p)| fmt::PreferenceDistribution {
                        objective: *o,
                        support: F32s::from_le_bytes(s),
                        probabilities: F32s::from_le_bytes(p),
                    })
                    .collect(),
                inputs: self.inputs.iter().copied().collect(),
            },
            network: fmt::Network {
                layers: arrays.layers.iter().map(format_layer).collect(),
            },
            head: fmt::GaussianHead::StateDependentScale {
                init_scale: cfg.init_scale,
                min_scale: MIN_SCALE,
            },
            action: fmt::ActionSpec {
                dim: spec.action_dim as u16,
                low: F32s::from_le_bytes(&arrays.low),
                high: F32s::from_le_bytes(&arrays.high),
                clip: fmt::ClipRule::Clamp,
            },
            golden: fmt::GoldenCases {
                count: arrays.golden_count,
                cases: F32s::from_le_bytes(&arrays.golden),
            },
            provenance: fmt::Provenance {
                task: self.task,
                algorithm: cfg.algo.name(),
                seed: cfg.seed,
                training_steps: self.provenance_steps,
                trainer_version: env!("CARGO_PKG_VERSION"),
            },
            certification: self.certification,
        };
        Ok(fmt::encode(&model)?)
    }
}

/// A built layer as the format's layer, borrowing its arrays.
fn format_layer((kind, w, b, i, o): &OwnedLayer) -> fmt::Layer<'_> {
    match kind {
        Kind::Linear => fmt::Layer::Linear {
            input: *i,
            output: *o,
            weights: F32s::from_le_bytes(w),
            bias: F32s::from_le_bytes(b),
        },
        Kind::Norm => fmt::Layer::LayerNorm {
            dim: *i,
            epsilon: 1e-5,
            scale: F32s::from_le_bytes(w),
            offset: F32s::from_le_bytes(b),
        },
        Kind::Tanh => fmt::Layer::Tanh,
        Kind::Elu => fmt::Layer::Elu,
    }
}

/// Probabilities re-normalized in f32 so the file's sum is as close to 1 as f32 allows.
fn normalized(p: &[f32]) -> Vec<f32> {
    let total: f32 = p.iter().sum();
    p.iter().map(|x| x / total).collect()
}
