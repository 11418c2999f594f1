//! The LP3 learner: one step of policy evaluation, policy improvement (Module 1: LS or MO-MPO)
//! and preference learning (Module 2) at a time, in alternation (paper §4.2).
//!
//! Shapes: B states, N sampled actions, K objectives, A action dims, Z atoms, J support points.
//! Random numbers come from the run's seeded host RNG and are uploaded, so a run is
//! reproducible whatever the backend does with its own generator.

use crate::config::{Algorithm, TrainConfig};
use crate::distributional::{project, Support};
use crate::env::EnvSpec;
use crate::networks::{CriticNet, PolicyNet};
use crate::preference::{LearnedDistribution, LearnedPreference};
use crate::problem::Problem;
use crate::replay::Transition;
use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{softmax, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;

/// The dual variables of MO-MPO: temperatures η (one per objective and preference support point)
/// and the M-step multipliers α (one per action dimension, for the mean and the stddev).
#[derive(Module, Debug)]
pub struct Duals {
    /// Raw temperatures `[Kt, J]`; η = softplus(·) + 1e-8.
    pub temperature: Param<Tensor<2>>,
    /// Raw α of the mean KL `[A]`.
    pub alpha_mean: Param<Tensor<1>>,
    /// Raw α of the stddev KL `[A]`.
    pub alpha_stddev: Param<Tensor<1>>,
}

/// The learner's record of one step, for `metrics.csv`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepStats {
    /// Critic cross-entropy.
    pub critic_loss: f32,
    /// Policy loss (weighted log-likelihood part).
    pub policy_loss: f32,
    /// Temperature dual loss.
    pub temperature_loss: f32,
    /// Mean temperature per E-step objective.
    pub temperatures: Vec<f32>,
    /// Mean M-step KL of the mean.
    pub kl_mean: f32,
    /// Q̄_k at the policy mean, per objective (Q units), at the current preference.
    pub q_bar: Vec<f32>,
    /// Seconds in each part of the update (wall clock at the boundaries; the Flex backend
    /// executes eagerly): [policy evaluation (critic forward, backward, Adam), E-step forward
    /// (sampling, target critic, temperatures), M-step (policy and dual losses, their backward
    /// and Adam), Module 2 (preference)].
    pub phase_seconds: [f64; 4],
}

/// How a preference enters the networks: `(ln ε − centre) / half_range` per distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceEncoding {
    /// Objective of each input.
    pub objectives: Vec<usize>,
    /// Centre of ln ε per input.
    pub centre: Vec<f32>,
    /// Half range of ln ε per input.
    pub half_range: Vec<f32>,
}

impl PreferenceEncoding {
    /// Encodes a full ε vector.
    pub fn encode(&self, eps: &[f32]) -> Vec<f32> {
        self.objectives
            .iter()
            .zip(self.centre.iter().zip(&self.half_range))
            .map(|(k, (c, h))| (eps[*k].ln() - c) * (1.0 / h))
            .collect()
    }
}

/// Module 2's state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum PreferenceModule {
    /// One learned preference (LP3[LS], LP3[MO-MPO]).
    Single(LearnedPreference),
    /// Learned distributions p(ε_k) (LP3[MO-MPO-D]).
    Distribution(Vec<LearnedDistribution>),
}

/// One preference drawn for a transition or an episode: ε per objective and the support index of
/// each distribution (0 for single preferences).
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnPreference {
    /// ε (KL bounds, or LS weights) per objective.
    pub eps: Vec<f32>,
    /// Support index per distribution.
    pub index: Vec<usize>,
}

/// The learner.
pub struct Learner {
    /// Configuration.
    pub cfg: TrainConfig,
    /// Task spec.
    pub spec: EnvSpec,
    /// Objectives and constraints.
    pub problem: Problem,
    /// Device.
    pub device: Device,
    /// Online policy.
    pub policy: PolicyNet,
    target_policy: PolicyNet,
    /// Online critic.
    pub critic: CriticNet,
    target_critic: CriticNet,
    duals: Duals,
    opt_policy: ModuleOptimizer,
    opt_critic: ModuleOptimizer,
    opt_duals: ModuleOptimizer,
    /// Atoms per objective.
    pub supports: Vec<Support>,
    /// Module 2.
    pub preference: PreferenceModule,
    /// Network input encoding of ε (empty for single preferences).
    pub encoding: PreferenceEncoding,
    rng: ChaCha12Rng,
    /// Learner steps taken.
    pub steps: usize,
}

/// Why a checkpoint could not be written or read back into the learner.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// burn refused a record.
    #[error("{part}: {reason}")]
    Record {
        /// Which part.
        part: &'static str,
        /// burn's message.
        reason: String,
    },
    /// A part is missing from the checkpoint.
    #[error("checkpoint has no part {0:?}")]
    Missing(&'static str),
    /// The host-side state does not parse.
    #[error("learner state: {0}")]
    Json(#[from] serde_json::Error),
}

/// The host-side part of the learner's state.
#[derive(serde::Serialize, serde::Deserialize)]
struct HostState {
    preference: PreferenceModule,
    rng: ChaCha12Rng,
    steps: usize,
}

fn tensor2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn tensor3(values: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Values of a tensor on the host.
pub fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().as_slice::<f32>().expect("f32 tensors").to_vec()
}

impl Learner {
    /// Everything the learner needs to continue exactly where it is, as named byte parts:
    /// online and target networks, duals, the three Adam states, Module 2, the RNG, the step.
    pub fn save_state(&self) -> Result<Vec<(&'static str, Vec<u8>)>, StateError> {
        fn module<M: Module>(part: &'static str, m: &M) -> Result<(&'static str, Vec<u8>), StateError> {
            let bytes = m
                .clone()
                .into_record()
                .into_bytes()
                .map_err(|e| StateError::Record {
                    part,
                    reason: e.to_string(),
                })?;
            Ok((part, bytes.to_vec()))
        }
        fn optimizer(part: &'static str, o: &ModuleOptimizer) -> Result<(&'static str, Vec<u8>), StateError> {
            let bytes = o.into_bytes().map_err(|e| StateError::Record {
                part,
                reason: e.to_string(),
            })?;
            Ok((part, bytes.to_vec()))
        }
        let host = HostState {
            preference: self.preference.clone(),
            rng: self.rng.clone(),
            steps: self.steps,
        };
        Ok(vec![
            module("policy", &self.policy)?,
            module("target_policy", &self.target_policy)?,
            module("critic", &self.critic)?,
            module("target_critic", &self.target_critic)?,
            module("duals", &self.duals)?,
            optimizer("opt_policy", &self.opt_policy)?,
            optimizer("opt_critic", &self.opt_critic)?,
            optimizer("opt_duals", &self.opt_duals)?,
            ("host", serde_json::to_vec(&host)?),
        ])
    }

    /// Restores what [`Learner::save_state`] wrote (into a learner built with the same config).
    pub fn load_state(&mut self, parts: &[(String, Vec<u8>)]) -> Result<(), StateError> {
        let get = |part: &'static str| {
            parts
                .iter()
                .find(|(n, _)| n == part)
                .map(|(_, b)| burn::tensor::Bytes::from_bytes_vec(b.clone()))
                .ok_or(StateError::Missing(part))
        };
        fn module<M: Module>(part: &'static str, m: M, bytes: burn::tensor::Bytes) -> Result<M, StateError> {
            let record = burn::store::ModuleRecord::from_bytes(bytes).map_err(|e| StateError::Record {
                part,
                reason: e.to_string(),
            })?;
            m.try_load_record(record).map_err(|e| StateError::Record {
                part,
                reason: e.to_string(),
            })
        }
        fn optimizer(
            part: &'static str,
            o: ModuleOptimizer,
            bytes: burn::tensor::Bytes,
        ) -> Result<ModuleOptimizer, StateError> {
            o.from_bytes(bytes).map_err(|e| StateError::Record {
                part,
                reason: e.to_string(),
            })
        }
        self.policy = module("policy", self.policy.clone(), get("policy")?)?;
        self.target_policy = module("target_policy", self.target_policy.clone(), get("target_policy")?)?;
        self.critic = module("critic", self.critic.clone(), get("critic")?)?;
        self.target_critic = module("target_critic", self.target_critic.clone(), get("target_critic")?)?;
        self.duals = module("duals", self.duals.clone(), get("duals")?)?;
        let fresh = || {
            AdamConfig::new()
                .with_epsilon(self.cfg.adam_epsilon)
                .with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(
                    self.cfg.grad_clip,
                )))
                .init()
        };
        self.opt_policy = optimizer("opt_policy", fresh(), get("opt_policy")?)?;
        self.opt_critic = optimizer("opt_critic", fresh(), get("opt_critic")?)?;
        self.opt_duals = optimizer("opt_duals", fresh(), get("opt_duals")?)?;
        let host: HostState = serde_json::from_slice(&get("host")?)?;
        self.preference = host.preference;
        self.rng = host.rng;
        self.steps = host.steps;
        Ok(())
    }

    /// A learner for `problem` on `spec` with `cfg`.
    pub fn new(cfg: TrainConfig, spec: EnvSpec, problem: Problem, device: Device) -> Self {
        let mut rng = ChaCha12Rng::seed_from_u64(cfg.seed);
        // burn's initializers draw from its own generator, one for the whole process: seed it
        // from ours and hold it until both networks are drawn, so that learners built at the
        // same time on other threads (`lp3 repro --jobs`) cannot take draws from the middle
        // of this one's sequence (measured: they did; tests/toy_training.rs).
        static BACKEND_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let backend_rng = BACKEND_RNG
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        device.seed(rng.random());
        let k = spec.objectives.len();
        let constrained = problem.constrained();
        let (preference, encoding) = match cfg.algo {
            Algorithm::MoMpoD => {
                let dists: Vec<LearnedDistribution> = constrained
                    .iter()
                    .map(|&o| {
                        let scale = problem.objectives[o]
                            .constraint_q
                            .as_ref()
                            .map_or(1.0, |c| c.scale());
                        LearnedDistribution::uniform(
                            o,
                            cfg.preference_support.clone(),
                            cfg.lr_preference,
                            cfg.preference_temperature,
                            scale,
                            cfg.preference_explore,
                        )
                    })
                    .collect();
                let lo = cfg.preference_support[0].ln();
                let hi = cfg.preference_support[cfg.preference_support.len() - 1].ln();
                let centre = 0.5 * (lo + hi);
                let half = (0.5 * (hi - lo)).max(0.5);
                let encoding = PreferenceEncoding {
                    objectives: constrained.clone(),
                    centre: vec![centre; constrained.len()],
                    half_range: vec![half; constrained.len()],
                };
                (PreferenceModule::Distribution(dists), encoding)
            }
            algo => (
                PreferenceModule::Single(LearnedPreference::new(
                    constrained.clone(),
                    cfg.preference_init,
                    algo == Algorithm::Ls,
                    cfg.preference_range,
                    cfg.lr_preference,
                )),
                PreferenceEncoding {
                    objectives: vec![],
                    centre: vec![],
                    half_range: vec![],
                },
            ),
        };
        let p = encoding.objectives.len();
        let a = spec.action_dim;
        // Modules start without gradient tracking in burn 0.22: `train()` turns it on.
        let policy = PolicyNet::new(spec.obs_dim + p, &cfg.policy_hidden, a, cfg.init_scale, &device).train();
        let critic = CriticNet::new(spec.obs_dim + a + p, &cfg.critic_hidden, k, cfg.atoms, &device).train();
        drop(backend_rng);
        let kt = if cfg.algo == Algorithm::Ls { 1 } else { k };
        let j = match &preference {
            PreferenceModule::Distribution(_) => cfg.preference_support.len(),
            PreferenceModule::Single(_) => 1,
        };
        let duals = Duals {
            temperature: Param::from_tensor(tensor2(
                vec![cfg.init_log_temperature; kt * j],
                [kt, j],
                &device,
            )),
            alpha_mean: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![cfg.init_log_alpha_mean; a], [a]),
                &device,
            )),
            alpha_stddev: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![cfg.init_log_alpha_stddev; a], [a]),
                &device,
            )),
        }
        .train();
        let adam = |lr_eps: f32| {
            AdamConfig::new()
                .with_epsilon(lr_eps)
                .with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(
                    cfg.grad_clip,
                )))
                .init()
        };
        let supports = spec
            .reward_bounds
            .iter()
            .map(|(lo, hi)| Support::for_rewards(*lo, *hi, spec.episode_len, cfg.gamma, cfg.atoms))
            .collect();
        Learner {
            target_policy: policy.clone().no_grad(),
            target_critic: critic.clone().no_grad(),
            opt_policy: adam(cfg.adam_epsilon),
            opt_critic: adam(cfg.adam_epsilon),
            opt_duals: adam(cfg.adam_epsilon),
            policy,
            critic,
            duals,
            supports,
            preference,
            encoding,
            rng,
            steps: 0,
            cfg,
            spec,
            problem,
            device,
        }
    }

    /// The ε of every objective that has no learned value: the task objective and unconstrained
    /// ones get `epsilon_task` (MO-MPO) or weight 1 (LS).
    fn base_eps(&self) -> Vec<f32> {
        let fixed = if self.cfg.algo == Algorithm::Ls {
            1.0
        } else {
            self.cfg.epsilon_task
        };
        let mut eps = vec![fixed; self.spec.objectives.len()];
        if let PreferenceModule::Single(p) = &self.preference {
            for (k, v) in p.objectives.iter().zip(p.values()) {
                eps[*k] = v;
            }
        }
        eps
    }

    /// The preference in force: the single learned one, or every distribution at its median.
    pub fn current_preference(&self) -> DrawnPreference {
        let mut eps = self.base_eps();
        let mut index = Vec::new();
        if let PreferenceModule::Distribution(ds) = &self.preference {
            for d in ds {
                let j = d.median_index();
                eps[d.objective] = d.support[j];
                index.push(j);
            }
        }
        DrawnPreference { eps, index }
    }

    /// A preference drawn from p_old(ε) (hindsight relabelling, exploration).
    pub fn draw_preference(&mut self) -> DrawnPreference {
        let mut eps = self.base_eps();
        let mut index = Vec::new();
        if let PreferenceModule::Distribution(ds) = &self.preference {
            for d in ds {
                let j = d.sample(&mut self.rng);
                eps[d.objective] = d.support[j];
                index.push(j);
            }
        }
        DrawnPreference { eps, index }
    }

    fn normal(&mut self, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect()
    }

    /// Policy input rows `[obs, enc(ε)]` for `B` states.
    fn policy_input(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Tensor<2> {
        let d = self.spec.obs_dim + self.encoding.objectives.len();
        let mut v = Vec::with_capacity(obs.len() * d);
        for (o, p) in obs.iter().zip(prefs) {
            v.extend_from_slice(o);
            v.extend(self.encoding.encode(&p.eps));
        }
        tensor2(v, [obs.len(), d], &self.device)
    }

    /// The target critic's logits `[N·B, K, Z]` for `N` actions `[N, B, A]` per state of the
    /// policy input `s_in` `[B, O + P]`: with `e_step_shared_state`, the state part of the first
    /// layer is computed once per state; otherwise the states are repeated N times.
    fn e_step_logits(&self, s_in: Tensor<2>, actions: Tensor<3>) -> Tensor<3> {
        let [n, b, a] = actions.dims();
        if self.cfg.e_step_shared_state {
            return self
                .target_critic
                .forward_samples(s_in, actions, self.spec.obs_dim);
        }
        let width = s_in.dims()[1];
        let s_rep = s_in
            .unsqueeze_dim::<3>(0)
            .repeat_dim(0, n)
            .reshape([n * b, width]);
        self.target_critic
            .forward(self.critic_input(s_rep, actions.reshape([n * b, a])))
    }

    /// Critic input `[obs, action, enc(ε)]` from a policy input `[B, O + P]` and actions `[B, A]`.
    fn critic_input(&self, policy_in: Tensor<2>, actions: Tensor<2>) -> Tensor<2> {
        let [b, d] = policy_in.dims();
        let o = self.spec.obs_dim;
        let obs = policy_in.clone().slice([0..b, 0..o]);
        if d > o {
            let enc = policy_in.slice([0..b, o..d]);
            Tensor::cat(vec![obs, actions, enc], 1)
        } else {
            Tensor::cat(vec![obs, actions], 1)
        }
    }

    /// Expected Q per objective `[B, K]` from critic logits `[B, K, Z]`.
    fn expected_q(&self, logits: Tensor<3>) -> Tensor<2> {
        let [b, k, z] = logits.dims();
        let atoms: Vec<f32> = self.supports.iter().flat_map(|s| s.atoms.clone()).collect();
        let atoms = tensor3(atoms, [1, k, z], &self.device);
        softmax(logits, 2).mul(atoms).sum_dim(2).reshape([b, k])
    }

    fn clip_actions<const D: usize>(&self, a: Tensor<D>) -> Tensor<D> {
        a.clamp(self.spec.action_low[0], self.spec.action_high[0])
    }

    /// Mean actions of the online policy for `B` states, on the host.
    pub fn act_mean(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let (mean, _) = self.policy.forward(self.policy_input(obs, prefs));
        host(self.clip_actions(mean.detach()))
    }

    /// Actions sampled from the online policy (clipped to the bounds), on the host.
    pub fn act_sample(&mut self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let (mean, std) = self.policy.forward(self.policy_input(obs, prefs));
        let [b, a] = mean.dims();
        let noise = tensor2(self.normal(b * a), [b, a], &self.device);
        host(self.clip_actions(mean.detach() + std.detach() * noise))
    }

    /// The E-step's critic forward alone: Q of `action_samples` actions per state of `batch`,
    /// `[N·B, K]` values on the host (for the learner benchmark).
    pub fn e_step_q(&mut self, batch: &[&Transition]) -> Vec<f32> {
        let b = batch.len();
        let (a, n) = (self.spec.action_dim, self.cfg.action_samples);
        let prefs: Vec<DrawnPreference> = (0..b).map(|_| self.draw_preference()).collect();
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        let s_in = self.policy_input(&obs, &prefs);
        let (mu, sd) = self.target_policy.forward(s_in.clone());
        let xi = tensor3(self.normal(n * b * a), [n, b, a], &self.device);
        let sampled =
            mu.unsqueeze_dim::<3>(0).repeat_dim(0, n) + sd.unsqueeze_dim::<3>(0).repeat_dim(0, n) * xi;
        host(
            self.expected_q(self.e_step_logits(s_in, self.clip_actions(sampled)))
                .detach(),
        )
    }

    /// One learning step of each module on a batch; Module 2 scores the preference on the
    /// batch's states.
    pub fn step(&mut self, batch: &[&Transition]) -> StepStats {
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        self.step_with_fitness_states(batch, &obs)
    }

    /// One learning step of each module: Module 1 on `batch`, Module 2 scoring the preference
    /// (Q̄ = mean over `fitness_states` of Q at the policy's mean action) on `fitness_states`.
    pub fn step_with_fitness_states(
        &mut self,
        batch: &[&Transition],
        fitness_states: &[&[f32]],
    ) -> StepStats {
        let t_start = std::time::Instant::now();
        let b = batch.len();
        let k = self.spec.objectives.len();
        let a = self.spec.action_dim;
        let z = self.cfg.atoms;
        let n = self.cfg.action_samples;
        // Hindsight relabelling: every transition gets a preference from p_old(ε).
        let prefs: Vec<DrawnPreference> = (0..b).map(|_| self.draw_preference()).collect();
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        let next: Vec<&[f32]> = batch.iter().map(|t| t.next_obs.as_slice()).collect();
        let s_in = self.policy_input(&obs, &prefs);
        let next_in = self.policy_input(&next, &prefs);
        let actions = tensor2(
            batch.iter().flat_map(|t| t.action.clone()).collect(),
            [b, a],
            &self.device,
        );

        // ---- Policy evaluation: distributional n-step TD through the target networks ----
        let (mu_n, sd_n) = self.target_policy.forward(next_in);
        let noise = tensor2(self.normal(b * a), [b, a], &self.device);
        let next_a = self.clip_actions(mu_n + sd_n * noise);
        let target_logits = self
            .target_critic
            .forward(self.critic_input(self.policy_input(&next, &prefs), next_a));
        let target_probs = host(softmax(target_logits, 2));
        let mut projected = vec![0.0f32; b * k * z];
        for (i, t) in batch.iter().enumerate() {
            for obj in 0..k {
                let at = (i * k + obj) * z;
                project(
                    &self.supports[obj],
                    &target_probs[at..at + z],
                    t.rewards[obj],
                    t.discount,
                    &mut projected[at..at + z],
                );
            }
        }
        let projected = tensor3(projected, [b, k, z], &self.device);
        let logits = self.critic.forward(self.critic_input(s_in.clone(), actions));
        let log_probs = burn::tensor::activation::log_softmax(logits, 2);
        let critic_loss = (projected * log_probs).sum_dim(2).mean().neg();
        let critic_loss_value = host(critic_loss.clone())[0];
        let grads = critic_loss.backward();
        let grads = GradientsParams::from_grads(grads, &self.critic);
        self.critic = self
            .opt_critic
            .step(self.cfg.lr_critic, self.critic.clone(), grads);

        let t_critic = std::time::Instant::now();
        // ---- Policy improvement: E-step on the target policy and critic ----
        let (mu_t, sd_t) = self.target_policy.forward(s_in.clone());
        let xi = tensor3(self.normal(n * b * a), [n, b, a], &self.device);
        let mu_t3 = mu_t.clone().unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let sd_t3 = sd_t.clone().unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let sampled = mu_t3.clone() + sd_t3.clone() * xi; // [N, B, A]
        let q = self.expected_q(self.e_step_logits(s_in.clone(), self.clip_actions(sampled.clone())));
        let q = q.reshape([n, b, k]);
        // E-step objectives: every objective (MO-MPO) or the scalarized Q (LS).
        let (q, bounds, kt) = match self.cfg.algo {
            Algorithm::Ls => {
                let w: Vec<f32> = prefs.iter().flat_map(|p| p.eps.clone()).collect();
                let w = tensor3(w, [1, b, k], &self.device);
                let qs = (q * w).sum_dim(2); // [N, B, 1]
                (qs, vec![self.cfg.epsilon_task; b], 1)
            }
            _ => {
                let bounds: Vec<f32> = prefs.iter().flat_map(|p| p.eps.clone()).collect();
                (q, bounds, k)
            }
        };
        let bounds = tensor3(bounds, [1, b, kt], &self.device);
        // Temperatures: η[k, j] with j the support index of objective k's distribution (the task
        // and unconstrained objectives use column 0 of their row).
        let j = self.duals.temperature.dims()[1];
        let mut select = vec![0.0f32; b * kt * j];
        for (i, p) in prefs.iter().enumerate() {
            for obj in 0..kt {
                let col = self
                    .encoding
                    .objectives
                    .iter()
                    .position(|o| *o == obj)
                    .map(|d| p.index[d])
                    .unwrap_or(0);
                select[(i * kt + obj) * j + col] = 1.0;
            }
        }
        let select = tensor3(select, [b, kt, j], &self.device);
        let eta_table = softplus(self.duals.temperature.val(), 1.0).add_scalar(1e-8);
        let eta = (eta_table.clone().unsqueeze_dim::<3>(0) * select)
            .sum_dim(2)
            .reshape([1, b, kt]);
        let (weights, temperature_loss) = crate::mompo::e_step(q, eta, bounds);
        let total_weight = weights.sum_dim(2).reshape([n, b]).detach(); // Σ_k w_ik

        let t_e_step = std::time::Instant::now();
        // ---- M-step with decoupled trust regions ----
        let (mu_o, sd_o) = self.policy.forward(s_in.clone());
        let mu_o3 = mu_o.clone().unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let sd_o3 = sd_o.clone().unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let sampled = sampled.detach();
        let (mu_t3, sd_t3) = (mu_t3.detach(), sd_t3.detach());
        // Decoupled trust regions: π_μ = N(μ_online, σ_target), π_σ = N(μ_target, σ_online).
        let log_lik = (crate::mompo::gaussian_log_prob(sampled.clone(), mu_o3, sd_t3.clone())
            + crate::mompo::gaussian_log_prob(sampled, mu_t3, sd_o3))
        .reshape([n, b]);
        let policy_loss = (total_weight * log_lik).sum_dim(0).mean().neg();
        let (mu_t, sd_t) = (mu_t.detach(), sd_t.detach());
        let kl_mean = crate::mompo::gaussian_kl(mu_t.clone(), sd_t.clone(), mu_o, sd_t.clone()).mean_dim(0); // [1, A]
        let kl_std = crate::mompo::gaussian_kl(mu_t.clone(), sd_t, mu_t, sd_o).mean_dim(0);
        let alpha_mean = softplus(self.duals.alpha_mean.val(), 1.0)
            .add_scalar(1e-8)
            .unsqueeze_dim::<2>(0);
        let alpha_std = softplus(self.duals.alpha_stddev.val(), 1.0)
            .add_scalar(1e-8)
            .unsqueeze_dim::<2>(0);
        let kl_mean_value = host(kl_mean.clone().detach().mean())[0];
        let trust = (alpha_mean.clone().detach() * kl_mean.clone()).sum()
            + (alpha_std.clone().detach() * kl_std.clone()).sum()
            + (alpha_mean
                * kl_mean
                    .detach()
                    .neg()
                    .add_scalar(self.cfg.epsilon_mean / self.spec.action_dim as f32))
            .sum()
            + (alpha_std * kl_std.detach().neg().add_scalar(self.cfg.epsilon_stddev)).sum();
        let policy_loss_value = host(policy_loss.clone().detach())[0];
        let temperature_loss_value = host(temperature_loss.clone().detach())[0];
        let total = policy_loss + trust + temperature_loss;
        let mut grads = total.backward();
        let policy_grads = GradientsParams::from_module(&mut grads, &self.policy);
        let dual_grads = GradientsParams::from_module(&mut grads, &self.duals);
        self.policy = self
            .opt_policy
            .step(self.cfg.lr_policy, self.policy.clone(), policy_grads);
        self.duals = self
            .opt_duals
            .step(self.cfg.lr_dual, self.duals.clone(), dual_grads);

        let t_m_step = std::time::Instant::now();
        // ---- Module 2: the preference ----
        let q_bar = self.update_preference(fitness_states);
        let t_preference = std::time::Instant::now();

        self.steps += 1;
        if self.steps % self.cfg.target_update_period == 0 {
            self.target_policy = self.policy.clone().no_grad();
            self.target_critic = self.critic.clone().no_grad();
        }
        let eta = host(eta_table.detach());
        let temperatures = (0..kt)
            .map(|r| eta[r * j..(r + 1) * j].iter().sum::<f32>() / j as f32)
            .collect();
        StepStats {
            critic_loss: critic_loss_value,
            policy_loss: policy_loss_value,
            temperature_loss: temperature_loss_value,
            temperatures,
            kl_mean: kl_mean_value,
            q_bar,
            phase_seconds: [
                (t_critic - t_start).as_secs_f64(),
                (t_e_step - t_critic).as_secs_f64(),
                (t_m_step - t_e_step).as_secs_f64(),
                (t_preference - t_m_step).as_secs_f64(),
            ],
        }
    }

    /// Q̄_k(ε) = mean over `obs` of Q_k(s, mean π(s, ε), ε) for each preference in `prefs`
    /// (each row of the result is one preference, `[P, K]`).
    pub fn q_bar(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<Vec<f32>> {
        let b = obs.len();
        let rows: Vec<&[f32]> = prefs.iter().flat_map(|_| obs.iter().copied()).collect();
        let row_prefs: Vec<DrawnPreference> = prefs
            .iter()
            .flat_map(|p| std::iter::repeat_n(p.clone(), b))
            .collect();
        let input = self.policy_input(&rows, &row_prefs);
        let (mean, _) = self.policy.forward(input.clone());
        let q = self.expected_q(
            self.critic
                .forward(self.critic_input(input, self.clip_actions(mean))),
        );
        let k = self.spec.objectives.len();
        let q = host(q.detach());
        (0..prefs.len())
            .map(|p| {
                (0..k)
                    .map(|obj| (0..b).map(|i| q[(p * b + i) * k + obj]).sum::<f32>() / b as f32)
                    .collect()
            })
            .collect()
    }

    /// Module 2's step; returns Q̄ at the current preference.
    fn update_preference(&mut self, obs: &[&[f32]]) -> Vec<f32> {
        let current = self.current_preference();
        match &self.preference {
            PreferenceModule::Single(p) => {
                let q_bar = self.q_bar(obs, std::slice::from_ref(&current)).remove(0);
                let gaps: Vec<f32> = p
                    .objectives
                    .iter()
                    .map(|o| {
                        let c = self.problem.objectives[*o]
                            .constraint_q
                            .as_ref()
                            .expect("constrained");
                        c.signed_gap(q_bar[*o])
                    })
                    .collect();
                if let PreferenceModule::Single(p) = &mut self.preference {
                    p.update(&gaps);
                }
                q_bar
            }
            PreferenceModule::Distribution(ds) => {
                // Score every support point of each distribution exactly, the others at their
                // medians.
                let mut all_fitness = Vec::new();
                for (d_index, d) in ds.iter().enumerate() {
                    let prefs: Vec<DrawnPreference> = (0..d.support.len())
                        .map(|j| {
                            let mut p = current.clone();
                            p.eps[d.objective] = d.support[j];
                            p.index[d_index] = j;
                            p
                        })
                        .collect();
                    let q = self.q_bar(obs, &prefs);
                    let c = self.problem.objectives[d.objective]
                        .constraint_q
                        .as_ref()
                        .expect("constrained");
                    all_fitness.push(
                        q.iter()
                            .map(|row| c.fitness(row[d.objective]))
                            .collect::<Vec<f32>>(),
                    );
                }
                if let PreferenceModule::Distribution(ds) = &mut self.preference {
                    for (d, f) in ds.iter_mut().zip(&all_fitness) {
                        d.update(f);
                    }
                }
                self.q_bar(obs, std::slice::from_ref(&current)).remove(0)
            }
        }
    }
}
