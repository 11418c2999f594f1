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
    /// Hidden layers.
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
    /// Hidden layers.
    pub torso: Torso,
    /// Head: `objectives × atoms` logits.
    pub head: Linear,
    /// Number of objectives (critic heads).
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

    /// The critic on N sampled actions per state without repeating the states: the state part
    /// of the first layer (`obs · W_obs + enc(ε) · W_enc + b`, input order `[obs, action,
    /// enc(ε)]`) is computed once per state and added to each sample's `action · W_act`.
    /// `state_in` is `[B, O + P]` (the policy input), `actions` `[N, B, A]`; returns
    /// `[N·B, K, Z]` in the order of `forward` on the repeated input. Equal to it up to the
    /// order of the first layer's float additions.
    pub fn forward_samples(&self, state_in: Tensor<2>, actions: Tensor<3>, obs_dim: usize) -> Tensor<3> {
        let [n, b, a] = actions.dims();
        let [_, d] = state_in.dims();
        let w = self.torso.first.weight.val();
        let h = w.dims()[1];
        let mut state = state_in
            .clone()
            .slice([0..b, 0..obs_dim])
            .matmul(w.clone().slice([0..obs_dim, 0..h]));
        if d > obs_dim {
            let enc = state_in.slice([0..b, obs_dim..d]);
            state = state + enc.matmul(w.clone().slice([obs_dim + a..d + a, 0..h]));
        }
        if let Some(bias) = &self.torso.first.bias {
            state = state + bias.val().unsqueeze_dim::<2>(0);
        }
        let per_sample = actions
            .reshape([n * b, a])
            .matmul(w.slice([obs_dim..obs_dim + a, 0..h]))
            .reshape([n, b, h]);
        let first = (per_sample + state.unsqueeze_dim::<3>(0)).reshape([n * b, h]);
        let mut x = tanh(self.torso.norm.forward(first));
        for l in &self.torso.rest {
            x = elu(l.forward(x), 1.0);
        }
        self.head.forward(x).reshape([n * b, self.objectives, self.atoms])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn the_shared_state_e_step_equals_the_repeated_input() {
        let device = Device::flex();
        let (o, a, p, n, b) = (5, 3, 2, 4, 6);
        let critic = CriticNet::new(o + a + p, &[16, 8], 2, 11, &device);
        let values = |len: usize, seed: u32| -> Vec<f32> {
            (0..len)
                .map(|i| ((i as u32).wrapping_mul(2654435761) ^ seed) % 1000)
                .map(|v| v as f32 / 500.0 - 1.0)
                .collect()
        };
        let state = Tensor::<2>::from_data(TensorData::new(values(b * (o + p), 1), [b, o + p]), &device);
        let actions = Tensor::<3>::from_data(TensorData::new(values(n * b * a, 2), [n, b, a]), &device);
        let shared = critic.forward_samples(state.clone(), actions.clone(), o);
        // The repeated input, row n·B + i = [obs_i, action_{n,i}, enc_i].
        let rep = state
            .unsqueeze_dim::<3>(0)
            .repeat_dim(0, n)
            .reshape([n * b, o + p]);
        let input = Tensor::cat(
            vec![
                rep.clone().slice([0..n * b, 0..o]),
                actions.reshape([n * b, a]),
                rep.slice([0..n * b, o..o + p]),
            ],
            1,
        );
        let plain = critic.forward(input);
        let (x, y) = (shared.into_data(), plain.into_data());
        let (x, y) = (x.as_slice::<f32>().unwrap(), y.as_slice::<f32>().unwrap());
        assert_eq!(x.len(), y.len());
        let worst = x.iter().zip(y).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "largest difference {worst}");
    }
}

#[cfg(test)]
mod forward_only_tests {
    use super::*;
    use burn::tensor::TensorData;

    fn values(len: usize, seed: f32) -> Vec<f32> {
        (0..len).map(|i| (i as f32 * seed).sin() * 1.5).collect()
    }

    fn worst<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        let (a, b) = (a.into_data(), b.into_data());
        let (a, b) = (a.as_slice::<f32>().unwrap(), b.as_slice::<f32>().unwrap());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
            .fold(0.0, f32::max)
    }

    /// The forward-only passes (`plain_forward`) run the same networks on the backend without
    /// autodiff. burn's autodiff wrapper computes layer norm and softmax from primitive ops,
    /// the plain backend with its own kernels, so the values agree to rounding, not to the bit.
    #[test]
    fn the_plain_forward_agrees_with_the_autodiff_forward() {
        let device = Device::flex().autodiff();
        let plain = device.clone().inner();
        let policy = PolicyNet::new(3, &[32, 32], 2, 0.7, &device).train();
        let critic = CriticNet::new(5, &[32, 32], 2, 11, &device).train();
        let x = |d: &Device, n: usize, w: usize, seed: f32| {
            Tensor::<2>::from_data(TensorData::new(values(n * w, seed), [n, w]), d)
        };
        let (ma, sa) = policy.forward(x(&device, 64, 3, 0.37));
        let (mp, sp) = policy.valid().forward(x(&plain, 64, 3, 0.37));
        assert!(mp.device() == plain, "the valid module runs on the plain device");
        let logits_a = critic.forward(x(&device, 64, 5, 0.29));
        let logits_p = critic.valid().forward(x(&plain, 64, 5, 0.29));
        let errors = [worst(ma, mp), worst(sa, sp), worst(logits_a, logits_p)];
        assert!(
            errors.iter().all(|e| *e < 1e-5),
            "relative differences {errors:?}"
        );
    }
}
