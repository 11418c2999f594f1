//! The LP3 learner: the wiring of networks, target networks, optimizers and the two modules.
//! One step runs policy evaluation, policy improvement (Module 1: LS or MO-MPO, the loss in
//! [`crate::mompo`]) and preference learning (Module 2, [`crate::preference`]) in that order
//! (`docs/algorithms.md` §7).
//!
//! Shapes: B states, N sampled actions, K objectives, A action dims, Z atoms.
//! Random numbers come from the run's seeded host RNG and are uploaded, so a run is
//! reproducible whatever the backend does with its own generator.

use crate::action_penalty::ActionPenalty;
use crate::config::{Algorithm, ConstraintTarget, PreferenceFitness, TrainConfig};
use crate::distributional::{project, Support};
use crate::env::EnvSpec;
use crate::host_forward::{multiply_adds, HostCritic, HostPolicy};
use crate::host_learner::{HostLearner, ImprovementInput};
use crate::mompo::{DualInit, Duals, EStep, EStepInput, Gaussian, ImprovementStats, PolicyImprovement};
use crate::mompo_host::{EStepValues, GaussianValues, TrustRegion};
use crate::networks::{CriticNet, PolicyNet};
use crate::objective::episode_to_q;
use crate::preference::{DrawnPreference, PreferenceFeatures, PreferenceModule};
use crate::problem::Problem;
use crate::replay::Transition;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;
use std::time::Instant;

/// Seconds in each part of one update (wall clock at the boundaries; the Flex backend executes
/// eagerly).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateTimes {
    /// Policy evaluation: critic forward, backward and Adam step.
    pub critic: f64,
    /// E-step: sampling, the target critic, the weights and the temperature dual.
    pub e_step: f64,
    /// M-step: policy and dual losses, their backward and Adam steps.
    pub m_step: f64,
    /// Module 2: scoring and moving the preference.
    pub preference: f64,
}

impl std::ops::AddAssign for UpdateTimes {
    fn add_assign(&mut self, other: UpdateTimes) {
        self.critic += other.critic;
        self.e_step += other.e_step;
        self.m_step += other.m_step;
        self.preference += other.preference;
    }
}

/// Multiply-adds of the host learner's matrix products in each part of one update
/// ([`crate::host_forward::multiply_adds`]; zero for the parts that run in burn).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateWork {
    pub critic: u64,
    pub e_step: u64,
    pub m_step: u64,
    pub preference: u64,
}

impl std::ops::AddAssign for UpdateWork {
    fn add_assign(&mut self, other: UpdateWork) {
        self.critic += other.critic;
        self.e_step += other.e_step;
        self.m_step += other.m_step;
        self.preference += other.preference;
    }
}

/// The learner's record of one step, for `metrics.csv`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepStats {
    /// Critic cross-entropy.
    pub critic_loss: f32,
    /// The policy-improvement loss's statistics.
    pub improvement: ImprovementStats,
    /// Q̄_k at the policy mean, per objective (Q units), at the current preference; empty when
    /// no objective is constrained (Module 2 then has nothing to learn).
    pub q_bar: Vec<f32>,
    /// Where the step's time went.
    pub times: UpdateTimes,
    /// The matrix products' work in each part.
    pub multiply_adds: UpdateWork,
}

/// What the host E-step draws and scores: the target policy's means and standard deviations
/// `[B, A]`, the unclipped samples `[N, B, A]` and the expected Q of their clipped values
/// `[N·B, K]`.
struct HostSamples {
    mean: Vec<f32>,
    std: Vec<f32>,
    samples: Vec<f32>,
    q: Vec<f32>,
}

/// The E-step's result for the M-step: burn tensors, or the host's samples.
enum Sampled {
    Burn(Box<BurnSamples>),
    Host(HostSamples),
}

/// The burn learner's E-step result.
struct BurnSamples {
    e_step: EStep,
    samples: Tensor<3>,
    target: Gaussian,
}

/// Networks, targets, optimizers and both modules' state.
pub struct Learner {
    /// The run's configuration.
    pub cfg: TrainConfig,
    /// Task spec.
    pub spec: EnvSpec,
    /// Objectives and constraints.
    pub problem: Problem,
    /// The autodiff device the online networks train on.
    pub device: Device,
    /// The device of the forward-only passes: `device` without autodiff (`plain_forward`), or
    /// `device` itself.
    forward_device: Device,
    /// Host copies of the target networks (`host_target_forward`).
    pub(crate) host_targets: Option<(HostPolicy, HostCritic)>,
    /// Threads of the host target forward.
    threads: usize,
    /// The online networks, duals and optimizers on the host (`host_learner`); the burn
    /// modules below then only give shapes.
    pub(crate) host_learner: Option<HostLearner>,
    /// The action penalty's dual (`action_penalty`, host learner only).
    pub(crate) action_penalty: Option<ActionPenalty>,
    /// Online policy π(a|s,ε).
    pub policy: PolicyNet,
    pub(crate) target_policy: PolicyNet,
    /// Online critic Q_k(s,a,ε).
    pub critic: CriticNet,
    pub(crate) target_critic: CriticNet,
    /// Module 1's policy-improvement loss with its duals.
    pub improvement: PolicyImprovement,
    pub(crate) opt_policy: ModuleOptimizer,
    pub(crate) opt_critic: ModuleOptimizer,
    pub(crate) opt_duals: ModuleOptimizer,
    /// Atoms per objective.
    pub supports: Vec<Support>,
    /// Module 2.
    pub preference: PreferenceModule,
    /// How ε enters the networks (no inputs for single preferences).
    pub features: PreferenceFeatures,
    pub(crate) rng: ChaCha12Rng,
    /// Learner steps taken.
    pub steps: usize,
    /// The last measured returns of the deterministic policy per objective, in Q units, at each
    /// preference Module 2 scores, keyed by the preference's support indices: none for a single
    /// learned preference, whose one measurement holds until the next however ε moves in
    /// between (`preference_fitness = "episodes"`; empty before the first measurement).
    measured_q: Vec<(Vec<usize>, Vec<f32>)>,
}

fn tensor2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn tensor3(values: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Each objective's atoms.
fn atoms(supports: &[Support]) -> Vec<Vec<f32>> {
    supports.iter().map(|s| s.atoms.clone()).collect()
}

/// Values of a tensor on the host.
pub fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().as_slice::<f32>().expect("f32 tensors").to_vec()
}

/// Adam with the run's epsilon and per-parameter gradient-norm clipping.
pub(crate) fn adam(cfg: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_epsilon(cfg.adam_epsilon)
        .with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(
            cfg.grad_clip,
        )))
        .init()
}

impl Learner {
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
        let (preference, features) = PreferenceModule::for_problem(&cfg, &problem);
        let (k, a, p) = (spec.objectives.len(), spec.action_dim, features.objectives.len());
        // Modules start without gradient tracking in burn 0.22: `train()` turns it on.
        let policy = PolicyNet::new(spec.obs_dim + p, &cfg.policy_hidden, a, cfg.init_scale, &device).train();
        let critic = CriticNet::new(spec.obs_dim + a + p, &cfg.critic_hidden, k, cfg.atoms, &device).train();
        drop(backend_rng);
        let kt = if cfg.algo == Algorithm::Ls { 1 } else { k };
        let init = DualInit {
            temperature: cfg.init_log_temperature,
            alpha_mean: cfg.init_log_alpha_mean,
            alpha_stddev: cfg.init_log_alpha_stddev,
        };
        let duals = Duals::new(kt, preference.support_len(), a, init, &device);
        let scalarized = (cfg.algo == Algorithm::Ls).then_some(cfg.epsilon_task);
        let improvement = PolicyImprovement::new(duals, scalarized, cfg.epsilon_mean, cfg.epsilon_stddev);
        let supports: Vec<Support> = spec
            .reward_bounds
            .iter()
            .map(|(lo, hi)| Support::for_rewards(*lo, *hi, spec.episode_len, cfg.gamma, cfg.atoms))
            .collect();
        let forward_device = if cfg.plain_forward {
            device.clone().inner()
        } else {
            device.clone()
        };
        let threads = cfg.learner_thread_count();
        let host_learner = cfg.host_learner.then(|| {
            let host_critic = HostCritic::from_burn(&critic, spec.obs_dim, a, atoms(&supports));
            HostLearner::from_burn(&policy, host_critic, &improvement.duals, &cfg)
        });
        let mut learner = Learner {
            target_policy: policy.clone(),
            target_critic: critic.clone(),
            opt_policy: adam(&cfg),
            opt_critic: adam(&cfg),
            opt_duals: adam(&cfg),
            policy,
            critic,
            improvement,
            supports,
            preference,
            features,
            rng,
            steps: 0,
            measured_q: Vec::new(),
            action_penalty: cfg.action_penalty.then(|| {
                ActionPenalty::new(
                    cfg.init_log_temperature,
                    cfg.epsilon_penalty,
                    cfg.adam_epsilon,
                    cfg.grad_clip,
                )
            }),
            cfg,
            spec,
            problem,
            device,
            forward_device,
            host_targets: None,
            threads,
            host_learner,
        };
        learner.update_targets();
        learner
    }

    /// Copies the online networks into the target networks (forward-only).
    fn update_targets(&mut self) {
        if let Some(h) = &self.host_learner {
            self.host_targets = Some((h.policy.clone(), h.critic.snapshot()));
            return;
        }
        self.target_policy = self.forward_only(&self.policy);
        self.target_critic = self.forward_only(&self.critic);
        self.copy_targets_to_host();
    }

    /// Rebuilds the host copies of the target networks from them (`host_target_forward`); after
    /// every change of the targets, a checkpoint's restore included.
    pub(crate) fn copy_targets_to_host(&mut self) {
        self.host_targets = self.cfg.host_target_forward.then(|| {
            let (o, a) = (self.spec.obs_dim, self.spec.action_dim);
            (
                HostPolicy::from_burn(&self.target_policy),
                HostCritic::from_burn(&self.target_critic, o, a, atoms(&self.supports)),
            )
        });
    }

    /// `module` for forward passes that no gradient flows through: on the plain backend with
    /// `plain_forward`, untracked on the autodiff device otherwise.
    fn forward_only<M: Module>(&self, module: &M) -> M {
        if self.cfg.plain_forward {
            module.valid()
        } else {
            module.clone().no_grad()
        }
    }

    /// A forward-only result as a constant on the autodiff device.
    fn to_autodiff<const D: usize>(&self, t: Tensor<D>) -> Tensor<D> {
        if self.cfg.plain_forward {
            t.autodiff()
        } else {
            t
        }
    }

    /// The online policy as a burn module (export reads it): the module itself, or the host
    /// learner's weights written into its shapes.
    pub fn policy_net(&self) -> PolicyNet {
        match &self.host_learner {
            Some(h) => h.policy_net(&self.policy),
            None => self.policy.clone(),
        }
    }

    /// The online critic as a burn module, as [`Learner::policy_net`].
    pub fn critic_net(&self) -> CriticNet {
        match &self.host_learner {
            Some(h) => h.critic_net(&self.critic),
            None => self.critic.clone(),
        }
    }

    /// The preference in force: the single learned one, or every distribution at its median.
    pub fn current_preference(&self) -> DrawnPreference {
        self.preference.current(&self.cfg, self.spec.objectives.len())
    }

    /// A preference drawn from p_old(ε) (hindsight relabelling, exploration).
    pub fn draw_preference(&mut self) -> DrawnPreference {
        self.preference
            .draw(&self.cfg, self.spec.objectives.len(), &mut self.rng)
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
        let (t_start, m_start) = (Instant::now(), multiply_adds());
        // Hindsight relabelling: every transition gets a preference from p_old(ε).
        let prefs: Vec<DrawnPreference> = (0..batch.len()).map(|_| self.draw_preference()).collect();
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        let rows = self.input_rows(&obs, &prefs);
        let critic_loss = self.evaluate_policy(batch, &prefs, &rows);
        let (t_critic, m_critic) = (Instant::now(), multiply_adds());
        let sampled = self.e_step(&prefs, &rows);
        let (t_e_step, m_e_step) = (Instant::now(), multiply_adds());
        let improvement = self.m_step(sampled, &prefs, &rows);
        let (t_m_step, m_m_step) = (Instant::now(), multiply_adds());
        let q_bar = self.update_preference(fitness_states);
        let (t_preference, m_preference) = (Instant::now(), multiply_adds());
        self.steps += 1;
        if self.steps % self.cfg.target_update_period == 0 {
            self.update_targets();
        }
        StepStats {
            critic_loss,
            improvement,
            q_bar,
            times: UpdateTimes {
                critic: (t_critic - t_start).as_secs_f64(),
                e_step: (t_e_step - t_critic).as_secs_f64(),
                m_step: (t_m_step - t_e_step).as_secs_f64(),
                preference: (t_preference - t_m_step).as_secs_f64(),
            },
            multiply_adds: UpdateWork {
                critic: m_critic - m_start,
                e_step: m_e_step - m_critic,
                m_step: m_m_step - m_e_step,
                preference: m_preference - m_m_step,
            },
        }
    }

    /// Policy evaluation (`docs/algorithms.md` §2): one Adam step of the critic on the
    /// distributional n-step TD loss through the target networks, for the policy input `rows`
    /// of the batch's states; returns the loss.
    fn evaluate_policy(&mut self, batch: &[&Transition], prefs: &[DrawnPreference], rows: &[f32]) -> f32 {
        let (b, a) = (batch.len(), self.spec.action_dim);
        let next: Vec<&[f32]> = batch.iter().map(|t| t.next_obs.as_slice()).collect();
        if self.host_learner.is_some() {
            let target_probs = self.target_distributions(&next, prefs);
            let projected = self.projected_values(batch, &target_probs);
            let actions: Vec<f32> = batch.iter().flat_map(|t| t.action.iter().copied()).collect();
            let critic_rows = self.critic_rows(rows, &actions, b);
            let learner = self.host_learner.as_mut().expect("checked above");
            return learner.critic_step(&critic_rows, &projected, b, &self.cfg, self.threads);
        }
        let s_in = self.rows_tensor(rows.to_vec(), &self.device);
        let actions = tensor2(
            batch.iter().flat_map(|t| t.action.clone()).collect(),
            [b, a],
            &self.device,
        );
        let target_probs = self.target_distributions(&next, prefs);
        let projected = self.projected_targets(batch, &target_probs);
        let log_probs = log_softmax(self.critic.forward(self.critic_input(s_in, actions)), 2);
        let loss = (projected * log_probs).sum_dim(2).mean().neg();
        let value = host(loss.clone())[0];
        let grads = GradientsParams::from_grads(loss.backward(), &self.critic);
        self.critic = self
            .opt_critic
            .step(self.cfg.lr_critic, self.critic.clone(), grads);
        value
    }

    /// The target critic's distributions `[B, K, Z]` at next actions drawn from the target
    /// policy at `next`: one draw, or the average over `target_action_samples` draws.
    fn target_distributions(&mut self, next: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let (b, a) = (next.len(), self.spec.action_dim);
        if let Some((policy, critic)) = self.host_targets.take() {
            let rows = self.input_rows(next, prefs);
            let (mean, std) = policy.forward(&rows, b);
            let m = self.cfg.target_action_samples;
            let probs = if m == 1 {
                let actions = self.sample_clipped(&mean, &std);
                critic.probabilities_split(&self.critic_rows(&rows, &actions, b), b, self.threads)
            } else {
                let (rows_m, mean_m, std_m) = (rows.repeat(m), mean.repeat(m), std.repeat(m));
                let actions = self.sample_clipped(&mean_m, &std_m);
                let all = critic.probabilities_split(
                    &self.critic_rows(&rows_m, &actions, m * b),
                    m * b,
                    self.threads,
                );
                average_over_samples(&all, m)
            };
            let probs = match self.cfg.constraint_target {
                ConstraintTarget::Sampled => probs,
                ConstraintTarget::Mean => {
                    let at_mean = self.clip_host(mean);
                    let det =
                        critic.probabilities_split(&self.critic_rows(&rows, &at_mean, b), b, self.threads);
                    self.with_constrained_from(probs, &det)
                }
            };
            self.host_targets = Some((policy, critic));
            return probs;
        }
        let fwd = self.forward_device.clone();
        let (mu_n, sd_n) = self
            .target_policy
            .forward(self.policy_input_on(next, prefs, &fwd));
        let noise = tensor2(self.normal(b * a), [b, a], &fwd);
        let next_a = self.clip_actions(mu_n + sd_n * noise);
        let target_logits = self
            .target_critic
            .forward(self.critic_input(self.policy_input_on(next, prefs, &fwd), next_a));
        host(softmax(target_logits, 2))
    }

    /// `probs` (`[B, K, Z]`) with each constrained objective's distributions taken from `det`.
    fn with_constrained_from(&self, mut probs: Vec<f32>, det: &[f32]) -> Vec<f32> {
        let (k, z) = (self.spec.objectives.len(), self.cfg.atoms);
        for obj in self.problem.constrained() {
            for (p, d) in probs.chunks_exact_mut(k * z).zip(det.chunks_exact(k * z)) {
                p[obj * z..(obj + 1) * z].copy_from_slice(&d[obj * z..(obj + 1) * z]);
            }
        }
        probs
    }

    /// The TD targets `[B, K, Z]`: each target distribution shifted by the transition's rewards
    /// and discount and projected back onto its objective's atoms.
    fn projected_targets(&self, batch: &[&Transition], target_probs: &[f32]) -> Tensor<3> {
        let (k, z) = (self.spec.objectives.len(), self.cfg.atoms);
        let projected = self.projected_values(batch, target_probs);
        tensor3(projected, [batch.len(), k, z], &self.device)
    }

    /// [`Learner::projected_targets`] on the host, `[B, K, Z]` row-major.
    fn projected_values(&self, batch: &[&Transition], target_probs: &[f32]) -> Vec<f32> {
        let (k, z) = (self.spec.objectives.len(), self.cfg.atoms);
        let mut projected = vec![0.0f32; batch.len() * k * z];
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
        projected
    }

    /// The E-step's inputs from the target networks: N actions per state from the target policy
    /// (returned unclipped, with the target policy's parameters, for the M-step's likelihood),
    /// scored by the target critic at their clipped values.
    fn e_step(&mut self, prefs: &[DrawnPreference], rows: &[f32]) -> Sampled {
        let (b, a, n) = (prefs.len(), self.spec.action_dim, self.cfg.action_samples);
        let k = self.spec.objectives.len();
        if self.host_learner.is_some() {
            return Sampled::Host(self.host_samples(rows, b));
        }
        if self.host_targets.is_some() {
            return self.e_step_on_host(prefs, rows);
        }
        let s_in = self.rows_tensor(rows.to_vec(), &self.forward_device);
        let (mean, stddev) = self.target_policy.forward(s_in.clone());
        let xi = tensor3(self.normal(n * b * a), [n, b, a], &self.forward_device.clone());
        let repeat = |t: Tensor<2>| t.unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let samples = repeat(mean.clone()) + repeat(stddev.clone()) * xi; // [N, B, A]
        let q = self
            .expected_q(self.e_step_logits(s_in, self.clip_actions(samples.clone())))
            .reshape([n, b, k]);
        let q = self.to_autodiff(q);
        let e_step = self.improvement.e_step(EStepInput {
            q,
            preference: Learner::preference_values(prefs),
            temperature_column: self.temperature_columns(prefs),
        });
        let target = Gaussian {
            mean: self.to_autodiff(mean),
            stddev: self.to_autodiff(stddev),
        };
        Sampled::Burn(Box::new(BurnSamples {
            e_step,
            samples: self.to_autodiff(samples),
            target,
        }))
    }

    /// [`Learner::e_step`] with the host copies of the target networks.
    fn e_step_on_host(&mut self, prefs: &[DrawnPreference], rows: &[f32]) -> Sampled {
        let (b, a, n) = (prefs.len(), self.spec.action_dim, self.cfg.action_samples);
        let k = self.spec.objectives.len();
        let HostSamples {
            mean,
            std,
            samples,
            q,
        } = self.host_samples(rows, b);
        let e_step = self.improvement.e_step(EStepInput {
            q: tensor3(q, [n, b, k], &self.device),
            preference: Learner::preference_values(prefs),
            temperature_column: self.temperature_columns(prefs),
        });
        let target = Gaussian {
            mean: tensor2(mean, [b, a], &self.device),
            stddev: tensor2(std, [b, a], &self.device),
        };
        Sampled::Burn(Box::new(BurnSamples {
            e_step,
            samples: tensor3(samples, [n, b, a], &self.device),
            target,
        }))
    }

    /// N actions per state of the policy input `rows` (`b` states) drawn from the host target
    /// policy, and the host target critic's expected Q of their clipped values.
    fn host_samples(&mut self, rows: &[f32], b: usize) -> HostSamples {
        let (a, n) = (self.spec.action_dim, self.cfg.action_samples);
        let (policy, critic) = self.host_targets.take().expect("host targets");
        let (mean, std) = policy.forward(rows, b);
        let xi = self.normal(n * b * a);
        let samples: Vec<f32> = xi
            .iter()
            .enumerate()
            .map(|(i, e)| mean[i % (b * a)] + std[i % (b * a)] * e)
            .collect();
        let q = critic.expected_q_samples(rows, &self.clip_host(samples.clone()), n, b, self.threads);
        self.host_targets = Some((policy, critic));
        HostSamples {
            mean,
            std,
            samples,
            q,
        }
    }

    /// The temperature column of every state and E-step objective (`B × Kt`).
    fn temperature_columns(&self, prefs: &[DrawnPreference]) -> Vec<usize> {
        let kt = self.improvement.duals.temperature.dims()[0];
        prefs
            .iter()
            .flat_map(|p| (0..kt).map(|obj| self.features.temperature_column(p, obj)))
            .collect()
    }

    /// The M-step: the online policy's loss against the E-step's weights, its gradients in
    /// the policy and the duals, and their Adam steps; at the policy input `rows`.
    fn m_step(&mut self, sampled: Sampled, prefs: &[DrawnPreference], rows: &[f32]) -> ImprovementStats {
        let (e_step, samples, target) = match sampled {
            Sampled::Host(s) => return self.improve_on_host(s, prefs, rows),
            Sampled::Burn(burn) => (burn.e_step, burn.samples, burn.target),
        };
        let s_in = self.rows_tensor(rows.to_vec(), &self.device);
        let (mean, stddev) = self.policy.forward(s_in);
        let loss = self
            .improvement
            .m_step(e_step, samples, target, Gaussian { mean, stddev });
        let mut grads = loss.total.backward();
        let policy_grads = GradientsParams::from_module(&mut grads, &self.policy);
        let dual_grads = GradientsParams::from_module(&mut grads, &self.improvement.duals);
        self.policy = self
            .opt_policy
            .step(self.cfg.lr_policy, self.policy.clone(), policy_grads);
        self.improvement.duals =
            self.opt_duals
                .step(self.cfg.lr_dual, self.improvement.duals.clone(), dual_grads);
        loss.stats
    }

    /// The E-step's weights and the M-step on the host learner from the host samples.
    fn improve_on_host(
        &mut self,
        s: HostSamples,
        prefs: &[DrawnPreference],
        rows: &[f32],
    ) -> ImprovementStats {
        let (n, b, k) = (self.cfg.action_samples, prefs.len(), self.spec.objectives.len());
        let preference = Learner::preference_values(prefs);
        let columns = self.temperature_columns(prefs);
        let weighted = self.weighted_objectives();
        let input = ImprovementInput {
            e_step: EStepValues {
                q: &s.q,
                preference: &preference,
                temperature_column: &columns,
                shape: [n, b, k],
                scalarized_bound: (self.cfg.algo == Algorithm::Ls).then_some(self.cfg.epsilon_task),
                weighted: &weighted,
            },
            rows,
            samples: &s.samples,
            action_box: (&self.spec.action_low, &self.spec.action_high),
            target: GaussianValues {
                mean: &s.mean,
                stddev: &s.std,
            },
        };
        let bounds = TrustRegion {
            epsilon_mean: self.cfg.epsilon_mean,
            epsilon_stddev: self.cfg.epsilon_stddev,
        };
        let learner = self.host_learner.as_mut().expect("host samples come from it");
        learner.improvement_step(input, bounds, self.action_penalty.as_mut(), &self.cfg)
    }

    /// Which E-step objectives' weights enter the M-step at this step: all, but the
    /// constrained ones during the first `constraint_warmup` learner steps.
    fn weighted_objectives(&self) -> Vec<bool> {
        let kt = self.improvement.duals.temperature.dims()[0];
        let warming = self.steps < self.cfg.constraint_warmup;
        let constrained = self.problem.constrained();
        (0..kt).map(|k| !(warming && constrained.contains(&k))).collect()
    }

    /// Module 2's step (`docs/algorithms.md` §4) on `states`; returns Q̄ at the current
    /// preference.
    fn update_preference(&mut self, states: &[&[f32]]) -> Vec<f32> {
        if self.problem.constrained().is_empty() {
            return Vec::new(); // no constraint: nothing to learn, and no Q̄ to report
        }
        let current = self.current_preference();
        let mut module = self.preference.clone();
        let q_bar = match self.cfg.preference_fitness {
            PreferenceFitness::Critic => {
                module.step(&self.problem, &current, |prefs| self.q_bar(states, prefs))
            }
            PreferenceFitness::Episodes => {
                let wanted = self.preference.scored_preferences(&current).concat();
                let Some(rows) = self.measured_at(&wanted) else {
                    // Not measured (yet) at these preferences: report Q̄, move nothing.
                    return self.q_bar(states, std::slice::from_ref(&current)).remove(0);
                };
                let mut rows = rows.into_iter();
                module.step(&self.problem, &current, |prefs| {
                    rows.by_ref().take(prefs.len()).collect()
                })
            }
        };
        if self.steps >= self.cfg.preference_warmup {
            self.preference = module;
        }
        q_bar
    }

    /// The preferences Module 2 scores next, where `preference_fitness = "episodes"` measures
    /// the deterministic policy.
    pub fn fitness_preferences(&self) -> Vec<DrawnPreference> {
        self.preference
            .scored_preferences(&self.current_preference())
            .concat()
    }

    /// Records the deterministic policy's measured undiscounted returns per objective (one
    /// episode's sum, averaged over episodes) at each of `prefs`, which Module 2 scores from now
    /// on when `preference_fitness = "episodes"`.
    pub fn set_measured_returns(&mut self, prefs: &[DrawnPreference], returns: &[Vec<f32>]) {
        let (len, gamma) = (self.spec.episode_len, self.cfg.gamma);
        self.measured_q = prefs
            .iter()
            .zip(returns)
            .map(|(p, r)| {
                (
                    p.index.clone(),
                    r.iter().map(|v| episode_to_q(*v, len, gamma)).collect(),
                )
            })
            .collect();
    }

    /// The measured Q-unit returns at each of `prefs`, or `None` if one was not measured.
    fn measured_at(&self, prefs: &[DrawnPreference]) -> Option<Vec<Vec<f32>>> {
        prefs
            .iter()
            .map(|p| {
                self.measured_q
                    .iter()
                    .find(|(index, _)| *index == p.index)
                    .map(|(_, q)| q.clone())
            })
            .collect()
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
        let k = self.spec.objectives.len();
        let q = match &self.host_learner {
            Some(h) => {
                let input = self.input_rows(&rows, &row_prefs);
                let (mean, _) = h.policy.forward_split(&input, rows.len(), self.threads);
                let actions = self.clip_host(mean);
                h.critic.expected_q(
                    &self.critic_rows(&input, &actions, rows.len()),
                    rows.len(),
                    self.threads,
                )
            }
            None => {
                let input = self.policy_input_on(&rows, &row_prefs, &self.forward_device);
                let (policy, critic) = (self.forward_only(&self.policy), self.forward_only(&self.critic));
                let (mean, _) = policy.forward(input.clone());
                let q = self.expected_q(critic.forward(self.critic_input(input, self.clip_actions(mean))));
                host(q.detach())
            }
        };
        (0..prefs.len())
            .map(|p| {
                (0..k)
                    .map(|obj| (0..b).map(|i| q[(p * b + i) * k + obj]).sum::<f32>() / b as f32)
                    .collect()
            })
            .collect()
    }

    /// Mean actions of the online policy for `B` states, on the host.
    pub fn act_mean(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        if let Some(h) = &self.host_learner {
            let (mean, _) = h.policy.forward(&self.input_rows(obs, prefs), obs.len());
            return self.clip_host(mean);
        }
        let input = self.policy_input_on(obs, prefs, &self.forward_device);
        let (mean, _) = self.forward_only(&self.policy).forward(input);
        host(self.clip_actions(mean))
    }

    /// Actions sampled from the online policy (clipped to the bounds), on the host.
    pub fn act_sample(&mut self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        if let Some(h) = &self.host_learner {
            let (mean, std) = h.policy.forward(&self.input_rows(obs, prefs), obs.len());
            return self.sample_clipped(&mean, &std);
        }
        let input = self.policy_input_on(obs, prefs, &self.forward_device);
        let (mean, std) = self.forward_only(&self.policy).forward(input);
        let [b, a] = mean.dims();
        let noise = tensor2(self.normal(b * a), [b, a], &self.forward_device);
        host(self.clip_actions(mean + std * noise))
    }

    /// The E-step's critic forward alone: Q of `action_samples` actions per state of `batch`,
    /// `[N·B, K]` values on the host (for the learner benchmark).
    pub fn e_step_q(&mut self, batch: &[&Transition]) -> Vec<f32> {
        let b = batch.len();
        let (a, n) = (self.spec.action_dim, self.cfg.action_samples);
        let prefs: Vec<DrawnPreference> = (0..b).map(|_| self.draw_preference()).collect();
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        if self.host_targets.is_some() {
            let rows = self.input_rows(&obs, &prefs);
            return self.host_samples(&rows, b).q;
        }
        let fwd = self.forward_device.clone();
        let s_in = self.policy_input_on(&obs, &prefs, &fwd);
        let (mu, sd) = self.target_policy.forward(s_in.clone());
        let xi = tensor3(self.normal(n * b * a), [n, b, a], &fwd);
        let sampled =
            mu.unsqueeze_dim::<3>(0).repeat_dim(0, n) + sd.unsqueeze_dim::<3>(0).repeat_dim(0, n) * xi;
        host(
            self.expected_q(self.e_step_logits(s_in, self.clip_actions(sampled)))
                .detach(),
        )
    }

    fn normal(&mut self, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect()
    }

    /// Policy input rows `[obs, features(ε)]` for `B` states, on `device`.
    fn policy_input_on(&self, obs: &[&[f32]], prefs: &[DrawnPreference], device: &Device) -> Tensor<2> {
        self.rows_tensor(self.input_rows(obs, prefs), device)
    }

    /// Policy input rows from [`Learner::input_rows`] as a tensor `[B, O + P]` on `device`.
    fn rows_tensor(&self, rows: Vec<f32>, device: &Device) -> Tensor<2> {
        let d = self.spec.obs_dim + self.features.objectives.len();
        let b = rows.len() / d;
        tensor2(rows, [b, d], device)
    }

    /// Policy input rows `[obs, features(ε)]` for `B` states, row-major on the host.
    fn input_rows(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let d = self.spec.obs_dim + self.features.objectives.len();
        let mut v = Vec::with_capacity(obs.len() * d);
        for (o, p) in obs.iter().zip(prefs) {
            v.extend_from_slice(o);
            v.extend(self.features.encode(&p.eps));
        }
        v
    }

    /// Critic input rows `[obs, action, features(ε)]` from policy input rows and actions
    /// `[B, A]`, on the host.
    fn critic_rows(&self, policy_rows: &[f32], actions: &[f32], b: usize) -> Vec<f32> {
        let (o, a) = (self.spec.obs_dim, self.spec.action_dim);
        let d = policy_rows.len() / b.max(1);
        let mut v = Vec::with_capacity(b * (d + a));
        for i in 0..b {
            let row = &policy_rows[i * d..(i + 1) * d];
            v.extend_from_slice(&row[..o]);
            v.extend_from_slice(&actions[i * a..(i + 1) * a]);
            v.extend_from_slice(&row[o..]);
        }
        v
    }

    /// One draw `mean + std · ξ` per value (ξ standard normal from the run's generator),
    /// clamped to the action bounds.
    fn sample_clipped(&mut self, mean: &[f32], std: &[f32]) -> Vec<f32> {
        let noise = self.normal(mean.len());
        let actions = mean
            .iter()
            .zip(std)
            .zip(&noise)
            .map(|((m, s), e)| m + s * e)
            .collect();
        self.clip_host(actions)
    }

    /// Each state's preference values, `B × K` row-major.
    fn preference_values(prefs: &[DrawnPreference]) -> Vec<f32> {
        prefs.iter().flat_map(|p| p.eps.iter().copied()).collect()
    }

    /// Actions (any number of rows of `A` values) clamped to the task's per-dimension bounds.
    fn clip_host(&self, mut actions: Vec<f32>) -> Vec<f32> {
        let (low, high) = (&self.spec.action_low, &self.spec.action_high);
        for row in actions.chunks_exact_mut(self.spec.action_dim) {
            for ((v, lo), hi) in row.iter_mut().zip(low).zip(high) {
                *v = v.clamp(*lo, *hi);
            }
        }
        actions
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

    /// Critic input `[obs, action, features(ε)]` from a policy input `[B, O + P]` and actions
    /// `[B, A]`.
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
        let atoms = tensor3(atoms, [1, k, z], &logits.device());
        softmax(logits, 2).mul(atoms).sum_dim(2).reshape([b, k])
    }

    /// Clamps actions `[…, A]` into the task's per-dimension bounds.
    fn clip_actions<const D: usize>(&self, a: Tensor<D>) -> Tensor<D> {
        let (low, high) = (&self.spec.action_low, &self.spec.action_high);
        if low.iter().all(|l| *l == low[0]) && high.iter().all(|h| *h == high[0]) {
            return a.clamp(low[0], high[0]);
        }
        let dims = a.dims();
        let mut shape = [1; D];
        shape[D - 1] = low.len();
        let device = a.device();
        let bound =
            |v: &[f32]| Tensor::<D>::from_data(TensorData::new(v.to_vec(), shape), &device).expand(dims);
        a.max_pair(bound(low)).min_pair(bound(high))
    }
}

/// The mean of `m` equal-sized blocks of `all` (block j: the j-th draw for every row), in
/// draw order for each element.
fn average_over_samples(all: &[f32], m: usize) -> Vec<f32> {
    let len = all.len() / m;
    let mut out = all[..len].to_vec();
    for block in all.chunks_exact(len).skip(1) {
        for (o, v) in out.iter_mut().zip(block) {
            *o += v;
        }
    }
    let scale = 1.0 / m as f32;
    out.iter_mut().for_each(|o| *o *= scale);
    out
}

#[cfg(test)]
mod tests {

    #[test]
    fn target_draws_average_block_by_block() {
        let all = [0.2, 0.8, 0.6, 0.4, 0.1, 0.9];
        let avg = super::average_over_samples(&all, 3);
        assert!(
            (avg[0] - 0.3).abs() < 1e-6 && (avg[1] - 0.7).abs() < 1e-6,
            "{avg:?}"
        );
    }
    use super::*;

    #[test]
    fn every_action_dimension_is_clipped_to_its_own_bounds() {
        let cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpo);
        let mut spec = crate::env::make("toy-schaffer").unwrap().spec().clone();
        spec.action_dim = 2;
        spec.action_low = vec![-4.0, -0.5];
        spec.action_high = vec![4.0, 0.25];
        let problem = Problem::new(&spec, &[], cfg.gamma).unwrap();
        let device = Device::flex().autodiff();
        let learner = Learner::new(cfg, spec, problem, device.clone());
        let a = tensor2(vec![-5.0, -5.0, 1.0, 1.0, 3.0, 0.1], [3, 2], &device);
        assert_eq!(
            host(learner.clip_actions(a)),
            vec![-4.0, -0.5, 1.0, 0.25, 3.0, 0.1]
        );
        let samples = tensor3(vec![9.0, 9.0, -9.0, -9.0], [2, 1, 2], &device);
        assert_eq!(host(learner.clip_actions(samples)), vec![4.0, 0.25, -4.0, -0.5]);
    }

    /// A constrained MO-MPO learner on the toy task with `preference_fitness = "episodes"`.
    fn measured_learner() -> Learner {
        let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpo);
        cfg.preference_fitness = PreferenceFitness::Episodes;
        cfg.preference_step = crate::config::PreferenceStep::Proportional;
        cfg.lr_preference = 0.1;
        let spec = crate::env::make("toy-fonseca-fleming").unwrap().spec().clone();
        let constraint = "r2>=-0.5".parse().unwrap();
        let problem = Problem::new(&spec, &[constraint], cfg.gamma).unwrap();
        Learner::new(cfg, spec, problem, Device::flex().autodiff())
    }

    /// With `constraint_warmup`, the constraint's weights join the M-step at that step.
    #[test]
    fn the_constraint_joins_the_m_step_after_its_warmup() {
        let mut learner = measured_learner();
        assert_eq!(learner.weighted_objectives(), vec![true, true]);
        learner.cfg.constraint_warmup = 3;
        assert_eq!(learner.weighted_objectives(), vec![true, false]);
        learner.steps = 3;
        assert_eq!(learner.weighted_objectives(), vec![true, true]);
    }

    #[test]
    fn measured_fitness_moves_the_preference_by_the_measured_gap() {
        let mut learner = measured_learner();
        let states = [[0.1f32, -0.2].as_slice()];
        let eps = |l: &Learner| l.current_preference().eps[1];
        let start = eps(&learner);
        // Nothing measured yet: Module 2 reports Q̄ and does not move.
        learner.update_preference(&states);
        assert_eq!(eps(&learner), start);
        // A violating measurement (−0.9 against −0.5) raises the constraint's KL bound,
        // proportionally to the gap; a satisfying one lowers it.
        let at = learner.fitness_preferences();
        assert_eq!(at.len(), 1);
        learner.set_measured_returns(&at, &[vec![0.0, -0.9]]);
        learner.update_preference(&states);
        let raised = eps(&learner);
        let expected = start * (0.1f32 * 0.4 / 0.5).exp();
        assert!(
            (raised - expected).abs() < 1e-5 * expected,
            "{raised} vs {expected}"
        );
        let at = learner.fitness_preferences();
        learner.set_measured_returns(&at, &[vec![0.0, -0.1]]);
        learner.update_preference(&states);
        assert!(eps(&learner) < raised);
        // The measurement holds until the next one while ε moves: every step uses it.
        let before = eps(&learner);
        learner.update_preference(&states);
        learner.update_preference(&states);
        assert!(eps(&learner) < before);
    }

    #[test]
    fn measured_returns_are_converted_to_q_units_like_the_threshold() {
        let mut learner = measured_learner();
        let at = learner.fitness_preferences();
        learner.set_measured_returns(&at, &[vec![1.0, -0.5]]);
        let (len, gamma) = (learner.spec.episode_len, learner.cfg.gamma);
        let expected = vec![episode_to_q(1.0, len, gamma), episode_to_q(-0.5, len, gamma)];
        assert_eq!(learner.measured_q, vec![(Vec::new(), expected)]);
    }

    #[test]
    fn the_mean_target_replaces_only_the_constrained_objectives_distributions() {
        let learner = measured_learner();
        let z = learner.cfg.atoms;
        let (b, k) = (3, 2);
        let sampled: Vec<f32> = (0..b * k * z).map(|i| i as f32).collect();
        let at_mean: Vec<f32> = (0..b * k * z).map(|i| -(i as f32)).collect();
        let mixed = learner.with_constrained_from(sampled.clone(), &at_mean);
        for row in 0..b {
            let at = |obj: usize| (row * k + obj) * z..(row * k + obj + 1) * z;
            assert_eq!(mixed[at(0)], sampled[at(0)], "the task keeps its sampled target");
            assert_eq!(mixed[at(1)], at_mean[at(1)], "r2 (constrained) takes the mean's");
        }
    }

    #[test]
    fn measured_fitness_scores_every_support_point_of_p_eps() {
        let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
        cfg.preference_fitness = PreferenceFitness::Episodes;
        let spec = crate::env::make("toy-fonseca-fleming").unwrap().spec().clone();
        let problem = Problem::new(&spec, &["r2>=-0.5".parse().unwrap()], cfg.gamma).unwrap();
        let mut learner = Learner::new(cfg, spec, problem, Device::flex().autodiff());
        let prefs = learner.fitness_preferences();
        assert_eq!(prefs.len(), learner.cfg.preference_support.len());
        let probabilities = |l: &Learner| match &l.preference {
            PreferenceModule::Distribution(ds) => ds[0].probabilities(),
            PreferenceModule::Single(_) => unreachable!("MO-MPO-D learns a distribution"),
        };
        let before = probabilities(&learner);
        // The smallest KL bound violates (−0.9 against −0.5), every other point meets it.
        let returns: Vec<Vec<f32>> = (0..prefs.len())
            .map(|j| vec![0.0, if j == 0 { -0.9 } else { -0.2 }])
            .collect();
        learner.set_measured_returns(&prefs, &returns);
        learner.update_preference(&[[0.1f32, -0.2].as_slice()]);
        let after = probabilities(&learner);
        assert!(after[0] < before[0], "{before:?} -> {after:?}");
        // Support points that were not measured: p(ε) does not move.
        learner.set_measured_returns(&prefs[1..], &returns[1..]);
        learner.update_preference(&[[0.1f32, -0.2].as_slice()]);
        assert_eq!(probabilities(&learner), after);
    }
}
