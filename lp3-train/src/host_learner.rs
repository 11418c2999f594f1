//! The online networks on the host (`host_learner`, the default): the policy, the critic, the
//! duals and their three Adam states, stepped with the gradients of [`crate::host_backward`]
//! (networks), [`crate::distributional::cross_entropy`] (the critic's loss) and
//! [`crate::mompo_host`] (Module 1). [`crate::learner::Learner`] wires batches, target networks
//! and Module 2 to it as it does for the burn modules; the burn modules are then only the
//! shapes that export and checkpoints read, written from here when asked.

use crate::action_penalty::ActionPenalty;
use crate::adam::{Adam, Clip};
use crate::config::{GradClipScope, TrainConfig};
use crate::distributional::cross_entropy;
use crate::host_forward::{HostCritic, HostPolicy};
use crate::mompo::{Duals, ImprovementStats};
use crate::mompo_host::{self, EStepValues, GaussianValues, RawDuals, TrustRegion};
use crate::networks::{CriticNet, PolicyNet};
use serde::{Deserialize, Serialize};

/// The online networks, duals and optimizer states.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HostLearner {
    /// π(a|s,ε).
    pub policy: HostPolicy,
    /// Q_k(s,a,ε).
    pub critic: HostCritic,
    /// Module 1's duals.
    pub duals: RawDuals,
    adam_policy: Adam,
    adam_critic: Adam,
    adam_duals: Adam,
}

/// What one policy-improvement step needs besides the learner.
pub struct ImprovementInput<'a> {
    /// The E-step's Q values, preferences and temperature columns.
    pub e_step: EStepValues<'a>,
    /// Policy input rows `[B, O + P]`.
    pub rows: &'a [f32],
    /// The sampled actions `[N, B, A]` (unclipped).
    pub samples: &'a [f32],
    /// The action box, lower and upper bounds `[A]` each (for the action penalty).
    pub action_box: (&'a [f32], &'a [f32]),
    /// The target policy at `rows`.
    pub target: GaussianValues<'a>,
}

/// How a network's gradients are clipped under `cfg.grad_clip_scope`.
fn network_clip(cfg: &TrainConfig) -> Clip {
    match cfg.grad_clip_scope {
        GradClipScope::Parameter => Clip::EachParameter,
        GradClipScope::Global => Clip::Global,
    }
}

/// How the duals' gradients are clipped: per parameter as the networks are, or not at all
/// under Acme's global rule (Acme clips only the networks).
fn dual_clip(cfg: &TrainConfig) -> Clip {
    match cfg.grad_clip_scope {
        GradClipScope::Parameter => Clip::EachParameter,
        GradClipScope::Global => Clip::Off,
    }
}

fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data().as_slice::<f32>().expect("f32 tensors").to_vec()
}

impl HostLearner {
    /// Host copies of freshly built burn networks and duals, with zero Adam moments.
    pub fn from_burn(policy: &PolicyNet, critic: HostCritic, duals: &Duals, cfg: &TrainConfig) -> Self {
        let policy = HostPolicy::from_burn(policy);
        let support = duals.temperature.val().dims()[1];
        let duals = RawDuals {
            temperature: host(duals.temperature.val()),
            alpha_mean: host(duals.alpha_mean.val()),
            alpha_stddev: host(duals.alpha_stddev.val()),
            support,
        };
        let adam = |sizes: Vec<usize>| Adam::new(&sizes, cfg.adam_epsilon, cfg.grad_clip);
        HostLearner {
            adam_policy: adam(policy.sizes()),
            adam_critic: adam(critic.sizes()),
            adam_duals: adam(duals.sizes()),
            policy,
            critic,
            duals,
        }
    }

    /// Whether this state fits networks and duals of the sizes of `other` (a checkpoint's
    /// state against the run's configuration).
    pub fn fits(&self, other: &HostLearner) -> bool {
        self.policy.sizes() == other.policy.sizes()
            && self.critic.sizes() == other.critic.sizes()
            && self.duals.sizes() == other.duals.sizes()
            && self.adam_policy.fits(&other.policy.sizes())
            && self.adam_critic.fits(&other.critic.sizes())
            && self.adam_duals.fits(&other.duals.sizes())
    }

    /// One Adam step of the critic (at `cfg.lr_critic`, clipped by `cfg.grad_clip_scope`) on
    /// the cross-entropy between its distributions at the critic input `rows` (`b` of them) and
    /// the projected TD `targets` `[B, K, Z]`; returns the loss. The products split over
    /// `threads` (same bits for any count).
    pub fn critic_step(
        &mut self,
        rows: &[f32],
        targets: &[f32],
        b: usize,
        cfg: &TrainConfig,
        threads: usize,
    ) -> f32 {
        let z = self.critic.atoms[0].len();
        let (logits, tape) = self.critic.logits_taped(rows, b, threads);
        let (loss, d_logits) = cross_entropy(&logits, targets, z);
        let mut grads = self.critic.backward(&tape, &d_logits, threads);
        self.adam_critic.step(
            cfg.lr_critic,
            network_clip(cfg),
            self.critic.parameters(),
            &mut grads,
        );
        loss
    }

    /// One step of Module 1's policy improvement: the E-step on the input's Q values (and,
    /// with `penalty`, the action penalty's E-step, its weights added), the M-step's gradients
    /// at the online policy, then Adam steps of the policy and the duals.
    pub fn improvement_step(
        &mut self,
        input: ImprovementInput,
        bounds: TrustRegion,
        penalty: Option<&mut ActionPenalty>,
        cfg: &TrainConfig,
    ) -> ImprovementStats {
        let b = input.target.mean.len() / self.policy.action_dim;
        let mut e = mompo_host::e_step(input.e_step, &self.duals);
        let (low, high) = input.action_box;
        let penalty_e = penalty
            .as_ref()
            .map(|p| p.e_step(input.samples, input.e_step.shape[0], low, high));
        if let Some(pe) = &penalty_e {
            e.weights.iter_mut().zip(&pe.weights).for_each(|(w, p)| *w += p);
            e.temperature_loss += pe.loss;
        }
        let (mean, stddev, tape) = self.policy.forward_taped(input.rows, b);
        let online = GaussianValues {
            mean: &mean,
            stddev: &stddev,
        };
        let m = mompo_host::m_step(
            &e.weights,
            input.samples,
            input.target,
            online,
            &self.duals,
            bounds,
        );
        let mut stats = mompo_host::stats(&e, &m, &self.duals);
        let mut grads = self.policy.backward(&tape, &m.d_mean, &m.d_stddev);
        self.adam_policy.step(
            cfg.lr_policy,
            network_clip(cfg),
            self.policy.parameters(),
            &mut grads,
        );
        let mut dual_grads = vec![e.temperature_grad, m.d_alpha_mean, m.d_alpha_stddev];
        self.adam_duals.step(
            cfg.lr_dual,
            dual_clip(cfg),
            self.duals.parameters(),
            &mut dual_grads,
        );
        if let (Some(p), Some(pe)) = (penalty, &penalty_e) {
            stats.penalty_temperature = Some(p.temperature());
            p.step(pe, cfg.lr_dual, dual_clip(cfg));
        }
        stats
    }

    /// The online policy as a burn module of `template`'s shapes.
    pub fn policy_net(&self, template: &PolicyNet) -> PolicyNet {
        let mut p = template.clone();
        self.policy.write_to(&mut p);
        p
    }

    /// The online critic as a burn module of `template`'s shapes.
    pub fn critic_net(&self, template: &CriticNet) -> CriticNet {
        let mut c = template.clone();
        self.critic.write_to(&mut c);
        c
    }
}
