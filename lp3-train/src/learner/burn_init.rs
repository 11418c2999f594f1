//! The networks' first values as burn 0.22 drew them (its default linear initializer, from its
//! process-wide generator seeded from the run's): kept for one commit so that removing the
//! burn learner provably leaves every result unchanged.

use crate::config::TrainConfig;
use crate::env::EnvSpec;
use crate::learner::networks::{Critic, Linear, Policy, Torso};
use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear as BurnLinear, LinearConfig};
use burn::tensor::{Device, Tensor};

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().as_slice::<f32>().expect("f32 tensors").to_vec()
}

struct BurnTorso {
    first: BurnLinear,
    norm: LayerNorm,
    rest: Vec<BurnLinear>,
}

fn torso(input: usize, hidden: &[usize], device: &Device) -> BurnTorso {
    let first = LinearConfig::new(input, hidden[0]).init(device).train();
    let norm = LayerNormConfig::new(hidden[0]).init(device).train();
    let rest = hidden
        .windows(2)
        .map(|w| LinearConfig::new(w[0], w[1]).init(device).train())
        .collect();
    BurnTorso { first, norm, rest }
}

fn linear(l: &BurnLinear) -> Linear {
    let w = l.weight.val();
    let [input, output] = w.dims();
    let bias = l
        .bias
        .as_ref()
        .map_or_else(|| vec![0.0; output], |b| host(b.val()));
    Linear {
        input,
        output,
        weights: host(w),
        bias,
    }
}

fn host_torso(t: &BurnTorso) -> Torso {
    let gamma = host(t.norm.gamma.val());
    let beta = t
        .norm
        .beta
        .as_ref()
        .map_or_else(|| vec![0.0; gamma.len()], |b| host(b.val()));
    Torso {
        first: linear(&t.first),
        gamma,
        beta,
        rest: t.rest.iter().map(linear).collect(),
    }
}

/// The policy and the critic for `spec` with `p` preference features, as burn drew them.
pub(crate) fn networks(
    cfg: &TrainConfig,
    spec: &EnvSpec,
    p: usize,
    atoms: Vec<Vec<f32>>,
    seed: u64,
) -> (Policy, Critic) {
    static BACKEND_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let backend_rng = BACKEND_RNG
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let device = Device::flex().autodiff();
    device.seed(seed);
    let (o, a, k) = (spec.obs_dim, spec.action_dim, spec.objectives.len());
    let policy_torso = torso(o + p, &cfg.policy_hidden, &device);
    let policy_head = LinearConfig::new(*cfg.policy_hidden.last().unwrap(), 2 * a)
        .init(&device)
        .train();
    let critic_torso = torso(o + a + p, &cfg.critic_hidden, &device);
    let critic_head = LinearConfig::new(*cfg.critic_hidden.last().unwrap(), k * cfg.atoms)
        .init(&device)
        .train();
    drop(backend_rng);
    let ct = host_torso(&critic_torso);
    let critic = Critic::new(ct, linear(&critic_head), [o, a], k, atoms);
    let policy = Policy {
        torso: host_torso(&policy_torso),
        head: linear(&policy_head),
        action_dim: a,
        unit: cfg.init_scale / std::f32::consts::LN_2,
    };
    (policy, critic)
}
