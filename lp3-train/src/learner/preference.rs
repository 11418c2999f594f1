//! Module 2: learning the preference (`docs/algorithms.md` §4), as small host-side state.
//!
//! * A single learned preference: λ_k = softplus(θ_k) (LS) or ε_k = exp(θ_k) clipped to a range
//!   (MO-MPO), moved by Adam on `L(ε) = Σ ε_k f_k` with the signed gap `f_k = Q̄_k − β_k`.
//! * A distribution p(ε_k) per constrained objective: a categorical over a fixed support, its
//!   logits moved by natural-gradient ascent on `E_p[f_k]` plus an entropy term, scored exactly
//!   on every support point with fitness (8)/(9): every satisfying point scores 0, so the mass
//!   settles on the whole satisfying set, and follows it as the policy changes.

use crate::config::{Algorithm, PreferenceStep, TrainConfig};
use crate::problem::Problem;
use rand::Rng;

/// Adam for a handful of host-side parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HostAdam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
    lr: f64,
}

impl HostAdam {
    /// Adam over `n` parameters with learning rate `lr` (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(n: usize, lr: f64) -> Self {
        HostAdam {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
            lr,
        }
    }

    /// One descent step of `params` along `grads`.
    pub fn descend(&mut self, params: &mut [f32], grads: &[f32]) {
        self.t += 1;
        let (b1, b2) = (0.9f64, 0.999f64);
        for (i, (p, g)) in params.iter_mut().zip(grads).enumerate() {
            let g = *g as f64;
            self.m[i] = b1 * self.m[i] + (1.0 - b1) * g;
            self.v[i] = b2 * self.v[i] + (1.0 - b2) * g * g;
            let mh = self.m[i] / (1.0 - b1.powi(self.t));
            let vh = self.v[i] / (1.0 - b2.powi(self.t));
            *p -= (self.lr * mh / (vh.sqrt() + 1e-8)) as f32;
        }
    }
}

/// One index drawn from `probabilities`, or, with probability `explore`, uniformly. The learner
/// and the actor threads (which read the probabilities from a policy snapshot) draw alike.
pub fn draw_index(probabilities: &[f32], explore: f32, rng: &mut impl Rng) -> usize {
    let n = probabilities.len();
    if explore > 0.0 && rng.random::<f32>() < explore {
        return rng.random_range(0..n);
    }
    let u: f32 = rng.random();
    let mut cdf = 0.0;
    for (i, p) in probabilities.iter().enumerate() {
        cdf += p;
        if u < cdf {
            return i;
        }
    }
    n - 1
}

/// A learned categorical distribution over one objective's preference values.
///
/// The logits follow the natural gradient of the entropy-regularized fitness
/// `J(p) = E_p[f] / s + τ H(p)`, whose maximizer is the Boltzmann distribution
/// `p_i ∝ exp(f_i / (s τ))`: every satisfying point (f = 0) gets the same, largest mass, a point
/// violating by `s τ` gets e⁻¹ of it, and a point whose policy improves regains mass as soon as its
/// fitness does. `s` is the constraint's scale ([`crate::objective::ConstraintKind::scale`]), so
/// the temperature is relative to the threshold and the step does not depend on the task's reward
/// units.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnedDistribution {
    /// The objective.
    pub objective: usize,
    /// Support points (KL bounds), increasing.
    pub support: Vec<f32>,
    /// Logits, one per support point.
    pub logits: Vec<f32>,
    lr: f32,
    temperature: f32,
    scale: f32,
    explore: f32,
}

impl LearnedDistribution {
    /// Uniform over `support`. `lr` is the step of the logits, `temperature` τ, `scale` s (a
    /// positive number in fitness units), `explore` the probability that [`Self::sample`] draws
    /// uniformly instead.
    pub fn uniform(
        objective: usize,
        support: Vec<f32>,
        lr: f64,
        temperature: f32,
        scale: f32,
        explore: f32,
    ) -> Self {
        let n = support.len();
        LearnedDistribution {
            objective,
            support,
            logits: vec![0.0; n],
            lr: lr as f32,
            temperature,
            scale,
            explore,
        }
    }

    /// The probabilities (softmax of the logits).
    pub fn probabilities(&self) -> Vec<f32> {
        let max = self.logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = self.logits.iter().map(|l| (l - max).exp()).collect();
        let total: f32 = e.iter().sum();
        e.iter().map(|x| x / total).collect()
    }

    /// A support index drawn for relabelling and acting: from the distribution, or, with
    /// probability `explore`, uniformly, so that the conditioned critic keeps being trained (and
    /// the fitness kept measured) at every support point, including those p(ε) has left.
    pub fn sample(&self, rng: &mut impl Rng) -> usize {
        draw_index(&self.probabilities(), self.explore, rng)
    }

    /// The index of the median, by lp3-runtime's percentile rule (`docs/algorithms.md` §6).
    pub fn median_index(&self) -> usize {
        lp3_runtime::percentile_index(self.probabilities(), 0.5)
    }

    /// One natural-gradient ascent step on `J` given the fitness of every support point:
    /// `logit_i += lr (f_i / s − τ logit_i)`.
    ///
    /// In the softmax's natural geometry the gradient of `E_p[f]` is `f − E_p[f]` and that of
    /// `H(p)` is `−(log p − E_p[log p])`; constants do not change p, so the step above is that
    /// ascent, and its fixed point is `logit = f / (s τ)`. The plain gradient `p_i (f_i − E_p[f])`
    /// instead favours points that already have mass, and without the entropy term the first
    /// points to satisfy keep a lead that later-satisfying ones can never close: p(ε) collapses
    /// onto whatever satisfied first (measured: on cartpole-swingup and walker-walk, ε = 0.5 with
    /// p ≥ 0.99 within about 500 steps in every run).
    pub fn update(&mut self, fitness: &[f32]) {
        for (l, f) in self.logits.iter_mut().zip(fitness) {
            *l += self.lr * (f / self.scale - self.temperature * *l);
        }
    }
}

/// A single learned preference for the constrained objectives.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnedPreference {
    /// Objectives it covers.
    pub objectives: Vec<usize>,
    /// Unconstrained parameters θ, one per covered objective.
    pub theta: Vec<f32>,
    /// Linear scalarization (λ = softplus θ) or MO-MPO (ε = exp θ, clipped).
    pub scalarization: bool,
    /// Range of ε (MO-MPO).
    pub range: (f32, f32),
    adam: HostAdam,
    /// The step rule (runs saved before it existed took Adam steps).
    #[serde(default)]
    step: PreferenceStep,
}

fn inverse_softplus(y: f32) -> f32 {
    if y > 20.0 {
        y
    } else {
        y.exp_m1().ln()
    }
}

impl LearnedPreference {
    /// Starts every covered objective at `init`, stepping with Adam.
    pub fn new(objectives: Vec<usize>, init: f32, scalarization: bool, range: (f32, f32), lr: f64) -> Self {
        let theta = if scalarization {
            inverse_softplus(init)
        } else {
            init.clamp(range.0, range.1).ln()
        };
        let n = objectives.len();
        LearnedPreference {
            objectives,
            theta: vec![theta; n],
            scalarization,
            range,
            adam: HostAdam::new(n, lr),
            step: PreferenceStep::Adam,
        }
    }

    /// The same with the step rule `step`.
    pub fn with_step(mut self, step: PreferenceStep) -> Self {
        self.step = step;
        self
    }

    /// The current values (λ or ε), one per covered objective.
    pub fn values(&self) -> Vec<f32> {
        self.theta
            .iter()
            .map(|t| {
                if self.scalarization {
                    lp3_runtime::kernels::softplus(*t)
                } else {
                    t.exp().clamp(self.range.0, self.range.1)
                }
            })
            .collect()
    }

    /// One step given the signed gaps `f_k` and the thresholds' magnitudes `s_k` (both in Q
    /// units): Adam descent on `L = Σ ε_k f_k`, or the proportional step `θ_k −= lr f_k / s_k`.
    pub fn update(&mut self, gaps: &[f32], scales: &[f32]) {
        match self.step {
            PreferenceStep::Adam => self.adam_step(gaps),
            PreferenceStep::Proportional => {
                let lr = self.adam.lr;
                for ((t, f), s) in self.theta.iter_mut().zip(gaps).zip(scales) {
                    *t -= (lr * (*f as f64 / *s as f64)) as f32;
                }
            }
        }
        if !self.scalarization {
            let (lo, hi) = (self.range.0.ln(), self.range.1.ln());
            for t in &mut self.theta {
                *t = t.clamp(lo, hi);
            }
        }
    }

    fn adam_step(&mut self, gaps: &[f32]) {
        let grads: Vec<f32> = self
            .theta
            .iter()
            .zip(gaps)
            .map(|(t, f)| {
                let dvalue = if self.scalarization {
                    1.0 / (1.0 + (-t).exp())
                } else {
                    t.exp()
                };
                f * dvalue
            })
            .collect();
        self.adam.descend(&mut self.theta, &grads);
    }
}

/// One preference drawn for a transition or an episode: ε per objective and the support index of
/// each distribution (none for single preferences).
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnPreference {
    /// ε (KL bounds, or LS weights) per objective.
    pub eps: Vec<f32>,
    /// Support index per distribution.
    pub index: Vec<usize>,
}

/// How a preference enters the networks: `(ln ε − centre) / half_range` for each distribution's
/// objective (`docs/algorithms.md` §5); no features for single preferences.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceFeatures {
    /// Objective of each feature.
    pub objectives: Vec<usize>,
    /// Centre of ln ε per feature.
    pub centre: Vec<f32>,
    /// Half range of ln ε per feature.
    pub half_range: Vec<f32>,
}

impl PreferenceFeatures {
    /// The network features of a full ε vector.
    pub fn encode(&self, eps: &[f32]) -> Vec<f32> {
        self.objectives
            .iter()
            .zip(self.centre.iter().zip(&self.half_range))
            .map(|(k, (c, h))| (eps[*k].ln() - c) * (1.0 / h))
            .collect()
    }

    /// The temperature column of objective `objective` for `pref` (`docs/algorithms.md` §3.1):
    /// the support index of its distribution, 0 when its ε is fixed.
    pub fn temperature_column(&self, pref: &DrawnPreference, objective: usize) -> usize {
        self.objectives
            .iter()
            .position(|o| *o == objective)
            .map(|d| pref.index[d])
            .unwrap_or(0)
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

/// For each distribution, `current` with that distribution at each of its support points.
fn support_preferences(ds: &[LearnedDistribution], current: &DrawnPreference) -> Vec<Vec<DrawnPreference>> {
    ds.iter()
        .enumerate()
        .map(|(d_index, d)| {
            (0..d.support.len())
                .map(|j| {
                    let mut p = current.clone();
                    p.eps[d.objective] = d.support[j];
                    p.index[d_index] = j;
                    p
                })
                .collect()
        })
        .collect()
}

/// What Module 2 takes from a run's configuration ([`PreferenceConfig::of`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceConfig {
    /// LS learns λ, MO-MPO one ε, MO-MPO-D a distribution p(ε).
    pub algo: Algorithm,
    /// The single learned preference's first value (`preference_init`).
    pub init: f32,
    /// The range a single learned ε is kept in (`preference_range`).
    pub range: (f32, f32),
    /// Module 2's step size (`lr_preference`).
    pub lr: f64,
    /// The single preference's step rule (`preference_step`).
    pub step: PreferenceStep,
    /// p(ε)'s support (`preference_support`).
    pub support: Vec<f32>,
    /// p(ε)'s temperature (`preference_temperature`).
    pub temperature: f32,
    /// The chance of a uniform draw over the support (`preference_explore`).
    pub explore: f32,
    /// The KL bound of the objectives Module 2 does not learn (MO-MPO; `epsilon_task`).
    pub epsilon_task: f32,
}

impl PreferenceConfig {
    /// Module 2's part of `cfg`.
    pub fn of(cfg: &TrainConfig) -> Self {
        PreferenceConfig {
            algo: cfg.algo,
            init: cfg.preference_init,
            range: cfg.preference_range,
            lr: cfg.lr_preference,
            step: cfg.preference_step,
            support: cfg.preference_support.clone(),
            temperature: cfg.preference_temperature,
            explore: cfg.preference_explore,
            epsilon_task: cfg.epsilon_task,
        }
    }
}

impl PreferenceModule {
    /// Module 2 for `cfg.algo` on `problem`'s constrained objectives, and the network features
    /// it needs.
    pub fn for_problem(cfg: &PreferenceConfig, problem: &Problem) -> (Self, PreferenceFeatures) {
        let constrained = problem.constrained();
        if cfg.algo != Algorithm::MoMpoD {
            let single = LearnedPreference::new(
                constrained,
                cfg.init,
                cfg.algo == Algorithm::Ls,
                cfg.range,
                cfg.lr,
            )
            .with_step(cfg.step);
            let features = PreferenceFeatures {
                objectives: vec![],
                centre: vec![],
                half_range: vec![],
            };
            return (PreferenceModule::Single(single), features);
        }
        let dists = constrained
            .iter()
            .map(|&o| {
                let scale = problem.objectives[o]
                    .constraint_q
                    .as_ref()
                    .map_or(1.0, |c| c.scale());
                LearnedDistribution::uniform(
                    o,
                    cfg.support.clone(),
                    cfg.lr,
                    cfg.temperature,
                    scale,
                    cfg.explore,
                )
            })
            .collect();
        let support = &cfg.support;
        let (lo, hi) = (support[0].ln(), support[support.len() - 1].ln());
        let features = PreferenceFeatures {
            objectives: constrained.clone(),
            centre: vec![0.5 * (lo + hi); constrained.len()],
            half_range: vec![(0.5 * (hi - lo)).max(0.5); constrained.len()],
        };
        (PreferenceModule::Distribution(dists), features)
    }

    /// Points in each distribution's support (1 for a single preference): the temperature
    /// table's width.
    pub fn support_len(&self) -> usize {
        match self {
            PreferenceModule::Single(_) => 1,
            PreferenceModule::Distribution(ds) => ds.first().map_or(1, |d| d.support.len()),
        }
    }

    /// ε of every objective before the distributions are applied: the single learned values,
    /// and for the rest `epsilon_task` (MO-MPO) or weight 1 (LS).
    fn base(&self, cfg: &PreferenceConfig, objectives: usize) -> Vec<f32> {
        let fixed = if cfg.algo == Algorithm::Ls {
            1.0
        } else {
            cfg.epsilon_task
        };
        let mut eps = vec![fixed; objectives];
        if let PreferenceModule::Single(p) = self {
            for (k, v) in p.objectives.iter().zip(p.values()) {
                eps[*k] = v;
            }
        }
        eps
    }

    /// The preference in force: the single learned one, or every distribution at its median.
    pub fn current(&self, cfg: &PreferenceConfig, objectives: usize) -> DrawnPreference {
        self.with_indices(cfg, objectives, |d| d.median_index())
    }

    /// A preference drawn from p_old(ε) (hindsight relabelling, acting).
    pub fn draw(&self, cfg: &PreferenceConfig, objectives: usize, rng: &mut impl Rng) -> DrawnPreference {
        self.with_indices(cfg, objectives, |d| d.sample(rng))
    }

    fn with_indices(
        &self,
        cfg: &PreferenceConfig,
        objectives: usize,
        mut pick: impl FnMut(&LearnedDistribution) -> usize,
    ) -> DrawnPreference {
        let mut eps = self.base(cfg, objectives);
        let mut index = Vec::new();
        if let PreferenceModule::Distribution(ds) = self {
            for d in ds {
                let j = pick(d);
                eps[d.objective] = d.support[j];
                index.push(j);
            }
        }
        DrawnPreference { eps, index }
    }

    /// The preferences one step of Module 2 scores, given `current` (every distribution at
    /// its median): `current` itself for a single preference; for each distribution, every
    /// support point of it with the others at their medians.
    pub fn scored_preferences(&self, current: &DrawnPreference) -> Vec<Vec<DrawnPreference>> {
        match self {
            PreferenceModule::Single(_) => vec![vec![current.clone()]],
            PreferenceModule::Distribution(ds) => support_preferences(ds, current),
        }
    }

    /// One step of Module 2 (`docs/algorithms.md` §4): scores preferences with `q_bar` (Q̄ per
    /// objective, one row per preference asked for) against `problem`'s constraints in Q units
    /// and moves the preference. Returns Q̄ at `current`, the preference in force before the step.
    pub fn step(
        &mut self,
        problem: &Problem,
        current: &DrawnPreference,
        mut q_bar: impl FnMut(&[DrawnPreference]) -> Vec<Vec<f32>>,
    ) -> Vec<f32> {
        let constraint = |o: usize| {
            problem.objectives[o]
                .constraint_q
                .as_ref()
                .expect("Module 2 covers constrained objectives only")
        };
        match self {
            PreferenceModule::Single(p) => {
                let q = q_bar(std::slice::from_ref(current)).remove(0);
                let gaps: Vec<f32> = p
                    .objectives
                    .iter()
                    .map(|o| constraint(*o).signed_gap(q[*o]))
                    .collect();
                let scales: Vec<f32> = p.objectives.iter().map(|o| constraint(*o).scale()).collect();
                p.update(&gaps, &scales);
                q
            }
            PreferenceModule::Distribution(ds) => {
                // Every support point of each distribution scored exactly, the others at their
                // medians; all scored before any distribution moves. `current` has every
                // distribution at its median, so it is the first distribution's row at its
                // current index: Q̄ there needs no second evaluation (each row's value does not
                // depend on the rows evaluated beside it).
                let mut at_current = None;
                let scored = support_preferences(ds, current);
                let fitness: Vec<Vec<f32>> = ds
                    .iter()
                    .zip(&scored)
                    .enumerate()
                    .map(|(d_index, (d, prefs))| {
                        let c = constraint(d.objective);
                        let rows = q_bar(prefs);
                        if at_current.is_none() {
                            at_current = Some(rows[current.index[d_index]].clone());
                        }
                        rows.iter().map(|row| c.fitness(row[d.objective])).collect()
                    })
                    .collect();
                for (d, f) in ds.iter_mut().zip(&fitness) {
                    d.update(f);
                }
                at_current.unwrap_or_else(|| q_bar(std::slice::from_ref(current)).remove(0))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distribution_moves_mass_toward_satisfying_points() {
        let mut d = LearnedDistribution::uniform(1, vec![0.01, 0.1, 1.0, 2.0], 0.05, 0.1, 1.0, 0.0);
        // The two largest KL bounds satisfy the constraint.
        for _ in 0..2000 {
            d.update(&[-1.0, -0.5, 0.0, 0.0]);
        }
        let p = d.probabilities();
        assert!(p[2] + p[3] > 0.99, "{p:?}");
        assert!(
            (p[2] - p[3]).abs() < 1e-6,
            "satisfying points share the mass equally: {p:?}"
        );
        assert!(p[0] < p[1], "the worse point loses more: {p:?}");
        // The fixed point is the Boltzmann distribution of f / (s τ).
        let target = [(-10.0f32).exp(), (-5.0f32).exp(), 1.0, 1.0];
        let z: f32 = target.iter().sum();
        for (got, want) in p.iter().zip(target) {
            assert!((got - want / z).abs() < 1e-4, "{p:?}");
        }
        // All satisfying: a fresh distribution stays uniform.
        let mut fresh = LearnedDistribution::uniform(1, vec![0.01, 0.1, 1.0], 0.05, 0.1, 1.0, 0.0);
        fresh.update(&[0.0, 0.0, 0.0]);
        assert_eq!(fresh.probabilities(), vec![1.0 / 3.0; 3]);
        assert_eq!(fresh.logits, vec![0.0; 3]);
    }

    #[test]
    fn a_point_that_starts_satisfying_later_regains_its_share() {
        let mut d = LearnedDistribution::uniform(1, vec![0.01, 0.1, 0.5], 0.05, 0.1, 100.0, 0.0);
        // Early on only the most conservative point satisfies...
        for _ in 0..1000 {
            d.update(&[-300.0, -100.0, 0.0]);
        }
        assert!(d.probabilities()[2] > 0.99, "{:?}", d.probabilities());
        // ...then the policy improves and the middle one satisfies too.
        for _ in 0..4000 {
            d.update(&[-300.0, 0.0, 0.0]);
        }
        let p = d.probabilities();
        assert!((p[1] - p[2]).abs() < 1e-3, "the mass is shared again: {p:?}");
        assert!(p[0] < 1e-6, "{p:?}");
    }

    #[test]
    fn exploration_draws_every_support_point() {
        let mut d = LearnedDistribution::uniform(1, vec![1.0, 2.0, 3.0, 4.0], 0.1, 0.1, 1.0, 0.2);
        d.logits = vec![-50.0, -50.0, -50.0, 0.0];
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut counts = [0usize; 4];
        for _ in 0..4000 {
            counts[d.sample(&mut rng)] += 1;
        }
        // 0.2 / 4 = 5 % each for the three points p(ε) has left.
        for c in &counts[..3] {
            assert!((150..=250).contains(c), "{counts:?}");
        }
    }

    #[test]
    fn a_violated_constraint_raises_its_preference_and_slack_lowers_it() {
        let mut lagrange = LearnedPreference::new(vec![1], 1.0, true, (1e-3, 1.0), 0.1);
        for _ in 0..10 {
            lagrange.update(&[-0.5], &[1.0]); // Q̄ below β
        }
        assert!(lagrange.values()[0] > 1.5, "{:?}", lagrange.values());
        let mut kl = LearnedPreference::new(vec![1], 0.1, false, (1e-3, 1.0), 0.1);
        for _ in 0..10 {
            kl.update(&[0.3], &[1.0]); // Q̄ above β: less weight needed
        }
        assert!(kl.values()[0] < 0.1);
        for _ in 0..1000 {
            kl.update(&[1.0], &[1.0]);
        }
        assert_eq!(kl.values()[0], 1e-3, "clipped to the range");
    }

    #[test]
    fn the_proportional_step_is_the_relative_gap_times_the_rate() {
        let mut kl = LearnedPreference::new(vec![1], 0.1, false, (1e-3, 1.0), 0.01)
            .with_step(PreferenceStep::Proportional);
        // Q̄ 5 below a threshold of magnitude 10: θ = ln ε rises by 0.01 · 0.5.
        kl.update(&[-5.0], &[10.0]);
        let expected = (0.1f32.ln() + 0.005).exp();
        assert!((kl.values()[0] - expected).abs() < 1e-6, "{:?}", kl.values());
        // A gap ten times smaller moves it ten times less; none, not at all.
        let before = kl.theta[0];
        kl.update(&[-0.5], &[10.0]);
        assert!((kl.theta[0] - before - 0.0005).abs() < 1e-7);
        let before = kl.theta[0];
        kl.update(&[0.0], &[10.0]);
        assert_eq!(kl.theta[0], before);
        // Slack lowers it; the range still clips.
        for _ in 0..10_000 {
            kl.update(&[10.0], &[10.0]);
        }
        assert_eq!(kl.values()[0], 1e-3);
    }

    #[test]
    fn median_and_sampling_follow_the_probabilities() {
        let mut d = LearnedDistribution::uniform(1, vec![1.0, 2.0, 3.0, 4.0], 0.1, 0.1, 1.0, 0.0);
        d.logits = vec![0.0, 0.0, 0.0, 10.0];
        assert_eq!(d.median_index(), 3);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let draws: Vec<usize> = (0..100).map(|_| d.sample(&mut rng)).collect();
        assert!(draws.iter().filter(|i| **i == 3).count() > 95);
    }

    use crate::objective::ConstraintKind;
    use rand::SeedableRng;

    fn problem(constraint_q: ConstraintKind) -> Problem {
        let objective = |name: &str, c: Option<ConstraintKind>| crate::problem::ObjectiveDef {
            name: name.to_owned(),
            constraint: c.clone(),
            constraint_q: c,
        };
        Problem {
            objectives: vec![objective("task", None), objective("cost", Some(constraint_q))],
        }
    }

    #[test]
    fn module_2_scores_every_support_point_and_moves_p_toward_the_satisfying_ones() {
        let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
        cfg.preference_support = vec![0.01, 0.1, 1.0];
        cfg.lr_preference = 0.1;
        let problem = problem(ConstraintKind::AtLeast(-0.5));
        let (mut module, features) = PreferenceModule::for_problem(&PreferenceConfig::of(&cfg), &problem);
        assert_eq!(features.objectives, vec![1]);
        let current = module.current(&PreferenceConfig::of(&cfg), 2);
        assert_eq!(
            current.index,
            vec![1],
            "uniform over three points: the median is the middle"
        );
        // Q̄_cost = −1 + ε: only ε = 1 meets J ≥ −0.5; ε = 0.01 misses by 0.49, ε = 0.1 by 0.4.
        let mut asked = Vec::new();
        let q_bar = module.step(&problem, &current, |prefs| {
            asked.push(prefs.iter().map(|p| p.eps[1]).collect::<Vec<_>>());
            prefs.iter().map(|p| vec![0.0, -1.0 + p.eps[1]]).collect()
        });
        // One evaluation: Q̄ at the current preference is the median support point's row.
        assert_eq!(asked, vec![vec![0.01, 0.1, 1.0]]);
        assert_eq!(
            q_bar,
            vec![0.0, -0.9],
            "Q̄ at the preference in force before the step"
        );
        let PreferenceModule::Distribution(ds) = &module else {
            panic!("MO-MPO-D learns distributions")
        };
        // logit += lr (f / s − τ · 0) with s = 0.5 (the threshold's magnitude).
        let expected = [0.1 * (-0.49 / 0.5), 0.1 * (-0.4 / 0.5), 0.0];
        for (got, want) in ds[0].logits.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{:?}", ds[0].logits);
        }
    }

    #[test]
    fn the_epsilon_feature_spans_minus_1_to_1_over_the_support() {
        let mut cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpoD);
        cfg.preference_support = vec![0.0005, 0.005, 0.05];
        let problem = problem(ConstraintKind::AtLeast(-0.5));
        let (_, features) = PreferenceModule::for_problem(&PreferenceConfig::of(&cfg), &problem);
        let feature = |eps: f32| features.encode(&[0.3, eps])[0];
        assert!((feature(0.0005) + 1.0).abs() < 1e-5, "{}", feature(0.0005));
        assert!(feature(0.005).abs() < 1e-5, "the middle point in log space is 0");
        assert!((feature(0.05) - 1.0).abs() < 1e-5, "{}", feature(0.05));
    }

    #[test]
    fn module_2_raises_a_single_preference_while_its_constraint_is_violated() {
        let cfg = TrainConfig::for_task("toy-schaffer", Algorithm::MoMpo);
        let problem = problem(ConstraintKind::AtLeast(-0.5));
        let (mut module, features) = PreferenceModule::for_problem(&PreferenceConfig::of(&cfg), &problem);
        assert!(
            features.objectives.is_empty(),
            "a single preference is not a network input"
        );
        let before = module.current(&PreferenceConfig::of(&cfg), 2);
        assert_eq!(before.eps[0], cfg.epsilon_task);
        assert!(
            (before.eps[1] - cfg.preference_init).abs() < 1e-6,
            "{:?}",
            before.eps
        );
        let q = module.step(&problem, &before, |prefs| {
            prefs.iter().map(|_| vec![0.0, -0.8]).collect()
        });
        assert_eq!(q, vec![0.0, -0.8]);
        let after = module.current(&PreferenceConfig::of(&cfg), 2);
        assert!(
            after.eps[1] > before.eps[1],
            "{:?} -> {:?}",
            before.eps,
            after.eps
        );
        assert_eq!(after.eps[0], cfg.epsilon_task, "the task's ε stays fixed");
    }
}
