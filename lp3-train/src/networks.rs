//! The policy and the critic as burn modules (Acme's shapes: LayerNorm + tanh first, then ELU).

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{elu, softplus, tanh};
use burn::tensor::{Device, Tensor};

/// A feed-forward torso: `tanh(LayerNorm(W₀x + b₀))`, then `elu(Wᵢx + bᵢ)` for the rest.
#[derive(Module, Debug)]
pub struct Torso {
    /// First linear layer.
    pub first: Linear,
    /// Its layer norm.
    pub norm: LayerNorm,
    /// The ELU layers.
    pub rest: Vec<Linear>,
}

impl Torso {
    /// A torso from `input` through `hidden` widths.
    pub fn new(input: usize, hidden: &[usize], device: &Device) -> Self {
        let first = LinearConfig::new(input, hidden[0]).init(device);
        let norm = LayerNormConfig::new(hidden[0]).init(device);
        let rest = hidden
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        Torso { first, norm, rest }
    }

    /// The forward pass.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = tanh(self.norm.forward(self.first.forward(x)));
        for l in &self.rest {
            h = elu(l.forward(h), 1.0);
        }
        h
    }
}

/// π(a|s,ε): a Gaussian with mean and state-dependent scale (Acme's head:
/// `std = softplus(s) · init_scale / softplus(0) + 1e-6`).
#[derive(Module, Debug)]
pub struct PolicyNet {
    /// Torso.
    pub torso: Torso,
    /// Head: `2 × action_dim` outputs, means then raw scales.
    pub head: Linear,
    /// Action dimension.
    pub action_dim: usize,
    /// `init_scale` of the head.
    pub init_scale: f32,
}

/// Smallest standard deviation of the policy.
pub const MIN_SCALE: f32 = 1e-6;

impl PolicyNet {
    /// A policy taking `input` features.
    pub fn new(input: usize, hidden: &[usize], action_dim: usize, init_scale: f32, device: &Device) -> Self {
        PolicyNet {
            torso: Torso::new(input, hidden, device),
            head: LinearConfig::new(*hidden.last().expect("validated non-empty"), 2 * action_dim)
                .init(device),
            action_dim,
            init_scale,
        }
    }

    /// `(mean, std)`, each `[batch, action_dim]`.
    pub fn forward(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let out = self.head.forward(self.torso.forward(x));
        let [b, _] = out.dims();
        let a = self.action_dim;
        let mean = out.clone().slice([0..b, 0..a]);
        let raw = out.slice([0..b, a..2 * a]);
        let unit = self.init_scale / std::f32::consts::LN_2;
        let std = softplus(raw, 1.0).mul_scalar(unit).add_scalar(MIN_SCALE);
        (mean, std)
    }
}

/// Q_k(s,a,ε) for every objective k: one categorical distribution over atoms each.
#[derive(Module, Debug)]
pub struct CriticNet {
    /// Torso.
    pub torso: Torso,
    /// Head: `objectives × atoms` logits.
    pub head: Linear,
    /// Objectives.
    pub objectives: usize,
    /// Atoms per objective.
    pub atoms: usize,
}

impl CriticNet {
    /// A critic taking `input` features (observation, action, preference encoding).
    pub fn new(input: usize, hidden: &[usize], objectives: usize, atoms: usize, device: &Device) -> Self {
        CriticNet {
            torso: Torso::new(input, hidden, device),
            head: LinearConfig::new(*hidden.last().expect("validated non-empty"), objectives * atoms)
                .init(device),
            objectives,
            atoms,
        }
    }

    /// Logits `[batch, objectives, atoms]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<3> {
        let out = self.head.forward(self.torso.forward(x));
        let [b, _] = out.dims();
        out.reshape([b, self.objectives, self.atoms])
    }
}
