//! The online networks with their duals and optimizer states: the policy, the critic, Module
//! 1's duals and their three Adam states, stepped with the gradients of
//! [`crate::learner::networks::backward`] (networks), [`crate::learner::distributional`] (the
//! critic's loss) and [`crate::learner::loss`] (Module 1).

use crate::config::TrainConfig;
use crate::learner::adam::Adam;
use crate::learner::distributional::cross_entropy;
use crate::learner::loss::{self, Duals, EStepValues, GaussianValues, ImprovementStats, TrustRegion};
use crate::learner::networks::{Critic, Policy};
use serde::{Deserialize, Serialize};

/// The online networks, duals and optimizer states.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Online {
    /// π(a|s,ε).
    pub policy: Policy,
    /// Q_k(s,a,ε).
    pub critic: Critic,
    /// Module 1's duals.
    pub duals: Duals,
    adam_policy: Adam,
    adam_critic: Adam,
    adam_duals: Adam,
}

/// What the optimizer takes from a run's configuration ([`OptimizerConfig::of`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimizerConfig {
    /// The policy's Adam step size (`lr_policy`).
    pub lr_policy: f64,
    /// The critic's (`lr_critic`).
    pub lr_critic: f64,
    /// Module 1's duals' (`lr_dual`).
    pub lr_dual: f64,
    /// Adam's ε (`adam_epsilon`).
    pub adam_epsilon: f32,
    /// Each parameter's gradient is scaled to at most this 2-norm (`grad_clip`).
    pub grad_clip: f32,
}

impl OptimizerConfig {
    /// The optimizer's part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        OptimizerConfig {
            lr_policy: cfg.lr_policy,
            lr_critic: cfg.lr_critic,
            lr_dual: cfg.lr_dual,
            adam_epsilon: cfg.adam_epsilon,
            grad_clip: cfg.grad_clip,
        }
    }
}

/// What one policy-improvement step needs besides the learner.
pub struct ImprovementInput<'a> {
    /// The E-step's Q values, preferences and temperature columns.
    pub e_step: EStepValues<'a>,
    /// Policy input rows `[B, O + P]`.
    pub rows: &'a [f32],
    /// The sampled actions `[N, B, A]` (unclipped).
    pub samples: &'a [f32],
    /// The target policy at `rows`.
    pub target: GaussianValues<'a>,
}

impl Online {
    /// These networks and duals with zero Adam moments.
    pub fn new(policy: Policy, critic: Critic, duals: Duals, cfg: &OptimizerConfig) -> Self {
        let adam = |sizes: Vec<usize>| Adam::new(&sizes, cfg.adam_epsilon, cfg.grad_clip);
        Online {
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
    pub fn fits(&self, other: &Online) -> bool {
        self.policy.sizes() == other.policy.sizes()
            && self.critic.sizes() == other.critic.sizes()
            && self.duals.sizes() == other.duals.sizes()
            && self.adam_policy.fits(&other.policy.sizes())
            && self.adam_critic.fits(&other.critic.sizes())
            && self.adam_duals.fits(&other.duals.sizes())
    }

    /// One Adam step of the critic (at `cfg.lr_critic`) on the cross-entropy between its
    /// distributions at the critic input `rows` (`b` of them) and the projected TD `targets`
    /// `[B, K, Z]`; returns the loss. The products split over `threads` (same bits for any
    /// count).
    pub fn critic_step(
        &mut self,
        rows: &[f32],
        targets: &[f32],
        b: usize,
        cfg: &OptimizerConfig,
        threads: usize,
    ) -> f32 {
        let z = self.critic.atoms[0].len();
        let (logits, tape) = self.critic.logits_taped(rows, b, threads);
        let (loss, d_logits) = cross_entropy(&logits, targets, z);
        let mut grads = self.critic.backward(&tape, &d_logits, threads);
        self.adam_critic
            .step(cfg.lr_critic, self.critic.parameters(), &mut grads);
        loss
    }

    /// One step of Module 1's policy improvement: the E-step on the input's Q values, the
    /// M-step's gradients at the online policy, then Adam steps of the policy and the duals.
    pub fn improvement_step(
        &mut self,
        input: ImprovementInput,
        bounds: TrustRegion,
        cfg: &OptimizerConfig,
    ) -> ImprovementStats {
        let b = input.target.mean.len() / self.policy.action_dim;
        let e = loss::e_step(input.e_step, &self.duals);
        let (mean, stddev, tape) = self.policy.forward_taped(input.rows, b);
        let online = GaussianValues {
            mean: &mean,
            stddev: &stddev,
        };
        let m = loss::m_step(
            &e.weights,
            input.samples,
            input.target,
            online,
            &self.duals,
            bounds,
        );
        let stats = loss::stats(&e, &m, &self.duals);
        let mut grads = self.policy.backward(&tape, &m.d_mean, &m.d_stddev);
        self.adam_policy
            .step(cfg.lr_policy, self.policy.parameters(), &mut grads);
        let mut dual_grads = vec![e.temperature_grad, m.d_alpha_mean, m.d_alpha_stddev];
        self.adam_duals
            .step(cfg.lr_dual, self.duals.parameters(), &mut dual_grads);
        stats
    }
}
