//! The LP3 learner. One step runs policy evaluation, policy improvement (Module 1: LS or
//! MO-MPO, the loss in [`loss`]) and preference learning (Module 2, [`crate::learner::preference`]) in
//! that order (`docs/algorithms.md` §7), on hand-written networks ([`networks`], forward and
//! backward), [`adam`] and the matrix products of [`gemm`].
//!
//! Shapes: B states, N sampled actions, K objectives, A action dims, Z atoms.
//! Every random number comes from the run's seeded generator, so a run is reproducible.

pub mod adam;
pub mod distributional;
pub mod gemm;
pub mod loss;
pub mod networks;
pub mod online;
pub mod preference;
pub mod simd;

use crate::config::{Algorithm, PreferenceFitness, TrainConfig};
use crate::env::EnvSpec;
use crate::learner::preference::{DrawnPreference, PreferenceConfig, PreferenceFeatures, PreferenceModule};
use crate::objective::episode_to_q;
use crate::problem::Problem;
use crate::replay::Transition;
use distributional::{project, Support};
use gemm::multiply_adds;
use loss::{DualInit, Duals, EStepValues, GaussianValues, ImprovementStats, TrustRegion};
use networks::{Critic, Policy};
use online::{ImprovementInput, Online, OptimizerConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Seconds in each part of one update.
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

/// Multiply-adds of the matrix products in each part of one update ([`gemm::multiply_adds`]).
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

/// What the E-step draws and scores: the target policy's means and standard deviations
/// `[B, A]`, the unclipped samples `[N, B, A]` and the expected Q of their clipped values
/// `[N·B, K]`.
struct Samples {
    mean: Vec<f32>,
    std: Vec<f32>,
    samples: Vec<f32>,
    q: Vec<f32>,
}

/// Everything a learner needs to continue exactly where it is: what a checkpoint stores.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NetworkState {
    /// The online networks, duals and Adam states.
    pub online: Online,
    /// The target networks.
    pub targets: (Policy, Critic),
}

/// The learner's state besides its networks (Module 2, the generator, the step count).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModuleState {
    /// Module 2.
    pub preference: PreferenceModule,
    /// The learner's generator.
    pub rng: ChaCha12Rng,
    /// Learner steps taken.
    pub steps: usize,
}

/// Why a learner refused a state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RestoreError {
    /// The state's networks or duals have other sizes than this learner's configuration.
    #[error("the checkpoint's network or dual sizes differ from the configuration's")]
    Sizes,
}

/// What a learner takes of a run's config: its steps' part, the networks' shapes and the
/// duals' initial values (read once, by [`Learner::new`]), Module 2's and the optimizer's parts,
/// and the threads of the batched forwards.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerConfig {
    pub step: StepConfig,
    pub networks: NetworkConfig,
    /// The duals' initial raw values (`init_log_temperature`, `init_log_alpha_mean`,
    /// `init_log_alpha_stddev`).
    pub dual_init: DualInit,
    pub preference: PreferenceConfig,
    pub optimizer: OptimizerConfig,
    /// Threads of the batched forwards ([`TrainConfig::learner_thread_count`]).
    pub threads: usize,
}

impl LearnerConfig {
    /// The learner's part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        LearnerConfig {
            step: StepConfig::of(cfg),
            networks: NetworkConfig::of(cfg),
            dual_init: DualInit {
                temperature: cfg.init_log_temperature,
                alpha_mean: cfg.init_log_alpha_mean,
                alpha_stddev: cfg.init_log_alpha_stddev,
            },
            preference: PreferenceConfig::of(cfg),
            optimizer: OptimizerConfig::of(cfg),
            threads: cfg.learner_thread_count(),
        }
    }
}

/// The networks' hidden layers (each drawn by [`Learner::new`] from the run's generator).
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkConfig {
    /// The policy's hidden widths (`policy_hidden`).
    pub policy_hidden: Vec<usize>,
    /// The critic's hidden widths (`critic_hidden`).
    pub critic_hidden: Vec<usize>,
}

impl NetworkConfig {
    /// The networks' part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        NetworkConfig {
            policy_hidden: cfg.policy_hidden.clone(),
            critic_hidden: cfg.critic_hidden.clone(),
        }
    }
}

/// What the learner's steps take of a run's config.
#[derive(Debug, Clone, PartialEq)]
pub struct StepConfig {
    /// LS, MO-MPO or MO-MPO-D (`algo`).
    pub algo: Algorithm,
    /// The run's seed (`seed`): the exported file's golden cases derive from it.
    pub seed: u64,
    /// The discount (`gamma`).
    pub gamma: f32,
    /// Atoms per objective of the distributional critic (`atoms`).
    pub atoms: usize,
    /// Learner steps between hard target-network copies (`target_update_period`).
    pub target_update_period: usize,
    /// Actions sampled per state in the E-step (`action_samples`).
    pub action_samples: usize,
    /// The KL bound of each objective's E-step weights, or LS's scalarized one (`epsilon_task`).
    pub epsilon_task: f32,
    /// The M-step's trust region on the mean (`epsilon_mean`).
    pub epsilon_mean: f32,
    /// The M-step's trust region on the standard deviation (`epsilon_stddev`).
    pub epsilon_stddev: f32,
    /// What Module 2 scores (`preference_fitness`).
    pub preference_fitness: PreferenceFitness,
    /// Learner steps before Module 2 moves the preference (`preference_warmup`).
    pub preference_warmup: usize,
    /// The policy head's standard-deviation scale (`init_scale`), which the exported file
    /// records.
    pub init_scale: f32,
}

impl StepConfig {
    /// The learner steps' part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        StepConfig {
            algo: cfg.algo,
            seed: cfg.seed,
            gamma: cfg.gamma,
            atoms: cfg.atoms,
            target_update_period: cfg.target_update_period,
            action_samples: cfg.action_samples,
            epsilon_task: cfg.epsilon_task,
            epsilon_mean: cfg.epsilon_mean,
            epsilon_stddev: cfg.epsilon_stddev,
            preference_fitness: cfg.preference_fitness,
            preference_warmup: cfg.preference_warmup,
            init_scale: cfg.init_scale,
        }
    }
}

/// Networks, targets, optimizers and both modules' state.
pub struct Learner {
    /// What the steps take of the run's config.
    cfg: StepConfig,
    spec: EnvSpec,
    problem: Problem,
    /// The online networks, duals and optimizers.
    online: Online,
    /// The target networks (hard copies every `target_update_period` steps).
    targets: (Policy, Critic),
    /// Threads of the batched forwards.
    threads: usize,
    /// Atoms per objective.
    supports: Vec<Support>,
    preference: PreferenceModule,
    /// What Module 2 takes of `cfg`.
    preference_cfg: PreferenceConfig,
    /// What the optimizer takes of `cfg`.
    optimizer_cfg: OptimizerConfig,
    features: PreferenceFeatures,
    rng: ChaCha12Rng,
    steps: usize,
    /// The last measured returns of the deterministic policy per objective, in Q units, at each
    /// preference Module 2 scores, keyed by the preference's support indices: none for a single
    /// learned preference, whose one measurement holds until the next however ε moves in
    /// between (`preference_fitness = "episodes"`; empty before the first measurement).
    measured_q: Vec<(Vec<usize>, Vec<f32>)>,
}

impl Learner {
    /// A learner for `problem` on `spec` with `cfg`; the networks are drawn from a generator
    /// seeded by the run's.
    pub fn new(cfg: &LearnerConfig, spec: EnvSpec, problem: Problem) -> Self {
        let step = cfg.step.clone();
        let mut rng = ChaCha12Rng::seed_from_u64(step.seed);
        let init_seed: u64 = rng.random();
        let (preference, features) = PreferenceModule::for_problem(&cfg.preference, &problem);
        let (k, a, p) = (spec.objectives.len(), spec.action_dim, features.objectives.len());
        let supports: Vec<Support> = spec
            .reward_bounds
            .iter()
            .map(|(lo, hi)| Support::for_rewards(*lo, *hi, spec.episode_len, step.gamma, step.atoms))
            .collect();
        let atoms = supports.iter().map(|s| s.atoms.clone()).collect();
        let mut init = ChaCha12Rng::seed_from_u64(init_seed);
        let nets = &cfg.networks;
        let policy = Policy::init(
            spec.obs_dim + p,
            &nets.policy_hidden,
            a,
            step.init_scale,
            &mut init,
        );
        let critic = Critic::init(
            spec.obs_dim + a + p,
            &nets.critic_hidden,
            [spec.obs_dim, a],
            atoms,
            &mut init,
        );
        let kt = if step.algo == Algorithm::Ls { 1 } else { k };
        let duals = Duals::new(kt, preference.support_len(), a, cfg.dual_init);
        let online = Online::new(policy, critic, duals, &cfg.optimizer);
        Learner {
            targets: (online.policy.clone(), online.critic.snapshot()),
            online,
            threads: cfg.threads,
            supports,
            preference,
            preference_cfg: cfg.preference.clone(),
            optimizer_cfg: cfg.optimizer,
            features,
            rng,
            steps: 0,
            measured_q: Vec::new(),
            cfg: step,
            spec,
            problem,
        }
    }

    /// What the learner's steps take of the run's config.
    pub fn cfg(&self) -> &StepConfig {
        &self.cfg
    }

    /// The task's spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Objectives and constraints.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// Module 2.
    pub fn preference(&self) -> &PreferenceModule {
        &self.preference
    }

    /// How ε enters the networks (no inputs for single preferences).
    pub fn features(&self) -> &PreferenceFeatures {
        &self.features
    }

    /// Learner steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The online policy (what export writes).
    pub fn policy(&self) -> &Policy {
        &self.online.policy
    }

    /// The networks' state, for a checkpoint.
    pub fn network_state(&self) -> NetworkState {
        NetworkState {
            online: self.online.clone(),
            targets: self.targets.clone(),
        }
    }

    /// Module 2, the generator and the step count, for a checkpoint.
    pub fn module_state(&self) -> ModuleState {
        ModuleState {
            preference: self.preference.clone(),
            rng: self.rng.clone(),
            steps: self.steps,
        }
    }

    /// Continues from a checkpoint's states (written by a learner of the same configuration).
    pub fn restore(&mut self, networks: NetworkState, modules: ModuleState) -> Result<(), RestoreError> {
        if !self.online.fits(&networks.online) {
            return Err(RestoreError::Sizes);
        }
        self.online = networks.online;
        self.targets = networks.targets;
        self.preference = modules.preference;
        self.rng = modules.rng;
        self.steps = modules.steps;
        Ok(())
    }

    /// The preference in force: the single learned one, or every distribution at its median.
    pub fn current_preference(&self) -> DrawnPreference {
        self.preference
            .current(&self.preference_cfg, self.spec.objectives.len())
    }

    /// A preference drawn from p_old(ε) (hindsight relabelling, exploration).
    pub fn draw_preference(&mut self) -> DrawnPreference {
        self.preference
            .draw(&self.preference_cfg, self.spec.objectives.len(), &mut self.rng)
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
        let sampled = self.samples(&rows, batch.len());
        let (t_e_step, m_e_step) = (Instant::now(), multiply_adds());
        let improvement = self.improve_policy(sampled, &prefs, &rows);
        let (t_m_step, m_m_step) = (Instant::now(), multiply_adds());
        let q_bar = self.update_preference(fitness_states);
        let (t_preference, m_preference) = (Instant::now(), multiply_adds());
        self.steps += 1;
        if self.steps.is_multiple_of(self.cfg.target_update_period) {
            self.targets = (self.online.policy.clone(), self.online.critic.snapshot());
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
        let b = batch.len();
        let next: Vec<&[f32]> = batch.iter().map(|t| t.next_obs.as_slice()).collect();
        let target_probs = self.target_distributions(&next, prefs);
        let projected = self.projected_values(batch, &target_probs);
        let actions: Vec<f32> = batch.iter().flat_map(|t| t.action.iter().copied()).collect();
        let critic_rows = self.critic_rows(rows, &actions, b);
        self.online
            .critic_step(&critic_rows, &projected, b, &self.optimizer_cfg, self.threads)
    }

    /// The target critic's distributions `[B, K, Z]` at next actions drawn from the target
    /// policy at `next`.
    fn target_distributions(&mut self, next: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let b = next.len();
        let rows = self.input_rows(next, prefs);
        let (mean, std) = self.targets.0.forward(&rows, b);
        let actions = self.sample_clipped(&mean, &std);
        let critic_rows = self.critic_rows(&rows, &actions, b);
        self.targets.1.probabilities_split(&critic_rows, b, self.threads)
    }

    /// The TD targets `[B, K, Z]` row-major: each target distribution shifted by the
    /// transition's rewards and discount and projected back onto its objective's atoms.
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

    /// The E-step's inputs from the target networks: N actions per state of the policy input
    /// `rows` (`b` states) from the target policy (kept unclipped, with the target policy's
    /// parameters, for the M-step's likelihood), scored by the target critic at their clipped
    /// values.
    fn samples(&mut self, rows: &[f32], b: usize) -> Samples {
        let (a, n) = (self.spec.action_dim, self.cfg.action_samples);
        let (mean, std) = self.targets.0.forward(rows, b);
        let xi = self.normal(n * b * a);
        let samples: Vec<f32> = xi
            .iter()
            .enumerate()
            .map(|(i, e)| mean[i % (b * a)] + std[i % (b * a)] * e)
            .collect();
        let clipped = self.clip(samples.clone());
        let q = self
            .targets
            .1
            .expected_q_samples(rows, &clipped, n, b, self.threads);
        Samples {
            mean,
            std,
            samples,
            q,
        }
    }

    /// The E-step's weights and the M-step (Module 1) from the samples, at the policy input
    /// `rows`.
    fn improve_policy(&mut self, s: Samples, prefs: &[DrawnPreference], rows: &[f32]) -> ImprovementStats {
        let (n, b, k) = (self.cfg.action_samples, prefs.len(), self.spec.objectives.len());
        let preference = Learner::preference_values(prefs);
        let columns = self.temperature_columns(prefs);
        let input = ImprovementInput {
            e_step: EStepValues {
                q: &s.q,
                preference: &preference,
                temperature_column: &columns,
                shape: [n, b, k],
                scalarized_bound: (self.cfg.algo == Algorithm::Ls).then_some(self.cfg.epsilon_task),
            },
            rows,
            samples: &s.samples,
            target: GaussianValues {
                mean: &s.mean,
                stddev: &s.std,
            },
        };
        let bounds = TrustRegion {
            epsilon_mean: self.cfg.epsilon_mean,
            epsilon_stddev: self.cfg.epsilon_stddev,
        };
        self.online.improvement_step(input, bounds, &self.optimizer_cfg)
    }

    /// The temperature column of every state and E-step objective (`B × Kt`).
    fn temperature_columns(&self, prefs: &[DrawnPreference]) -> Vec<usize> {
        let kt = self.online.duals.objectives();
        prefs
            .iter()
            .flat_map(|p| (0..kt).map(|obj| self.features.temperature_column(p, obj)))
            .collect()
    }

    /// Module 2's step (`docs/algorithms.md` §4) on `states`; returns Q̄ at the current
    /// preference.
    pub fn update_preference(&mut self, states: &[&[f32]]) -> Vec<f32> {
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
        let input = self.input_rows(&rows, &row_prefs);
        let (mean, _) = self.online.policy.forward_split(&input, rows.len(), self.threads);
        let actions = self.clip(mean);
        let critic_rows = self.critic_rows(&input, &actions, rows.len());
        let q = self
            .online
            .critic
            .expected_q(&critic_rows, rows.len(), self.threads);
        (0..prefs.len())
            .map(|p| {
                (0..k)
                    .map(|obj| (0..b).map(|i| q[(p * b + i) * k + obj]).sum::<f32>() / b as f32)
                    .collect()
            })
            .collect()
    }

    /// Mean actions of the online policy for `B` states, clipped to the bounds.
    pub fn act_mean(&self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let (mean, _) = self
            .online
            .policy
            .forward(&self.input_rows(obs, prefs), obs.len());
        self.clip(mean)
    }

    /// Actions sampled from the online policy, clipped to the bounds.
    pub fn act_sample(&mut self, obs: &[&[f32]], prefs: &[DrawnPreference]) -> Vec<f32> {
        let (mean, std) = self
            .online
            .policy
            .forward(&self.input_rows(obs, prefs), obs.len());
        self.sample_clipped(&mean, &std)
    }

    /// The E-step's critic forward alone: Q of `action_samples` actions per state of `batch`,
    /// `[N·B, K]` (for the learner benchmark).
    pub fn e_step_q(&mut self, batch: &[&Transition]) -> Vec<f32> {
        let b = batch.len();
        let prefs: Vec<DrawnPreference> = (0..b).map(|_| self.draw_preference()).collect();
        let obs: Vec<&[f32]> = batch.iter().map(|t| t.obs.as_slice()).collect();
        let rows = self.input_rows(&obs, &prefs);
        self.samples(&rows, b).q
    }

    fn normal(&mut self, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect()
    }

    /// Policy input rows `[obs, features(ε)]` for `B` states, row-major.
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
    /// `[B, A]`.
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
        self.clip(actions)
    }

    /// Each state's preference values, `B × K` row-major.
    fn preference_values(prefs: &[DrawnPreference]) -> Vec<f32> {
        prefs.iter().flat_map(|p| p.eps.iter().copied()).collect()
    }

    /// Actions (any number of rows of `A` values) clamped to the task's per-dimension bounds.
    fn clip(&self, mut actions: Vec<f32>) -> Vec<f32> {
        let (low, high) = (&self.spec.action_low, &self.spec.action_high);
        for row in actions.chunks_exact_mut(self.spec.action_dim) {
            for ((v, lo), hi) in row.iter_mut().zip(low).zip(high) {
                *v = v.clamp(*lo, *hi);
            }
        }
        actions
    }
}

#[cfg(test)]
mod tests {

    use super::*;

    #[test]
    fn every_action_dimension_is_clipped_to_its_own_bounds() {
        let cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpo);
        let mut spec = crate::env::make("toy-schaffer").unwrap().spec().clone();
        spec.action_dim = 2;
        spec.action_low = vec![-4.0, -0.5];
        spec.action_high = vec![4.0, 0.25];
        let problem = Problem::new(&spec, &[], cfg.gamma).unwrap();
        let learner = Learner::new(&LearnerConfig::of(&cfg), spec, problem);
        assert_eq!(
            learner.clip(vec![-5.0, -5.0, 1.0, 1.0, 3.0, 0.1]),
            vec![-4.0, -0.5, 1.0, 0.25, 3.0, 0.1]
        );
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
        Learner::new(&LearnerConfig::of(&cfg), spec, problem)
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
    fn measured_fitness_scores_every_support_point_of_p_eps() {
        let mut cfg = TrainConfig::for_task("toy-fonseca-fleming", Algorithm::MoMpoD);
        cfg.preference_fitness = PreferenceFitness::Episodes;
        let spec = crate::env::make("toy-fonseca-fleming").unwrap().spec().clone();
        let problem = Problem::new(&spec, &["r2>=-0.5".parse().unwrap()], cfg.gamma).unwrap();
        let mut learner = Learner::new(&LearnerConfig::of(&cfg), spec, problem);
        let prefs = learner.fitness_preferences();
        assert_eq!(prefs.len(), learner.preference_cfg.support.len());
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
