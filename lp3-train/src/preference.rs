//! Module 2: learning the preference (ALGORITHMS.md §3), as small host-side state.
//!
//! * A single learned preference: λ_k = softplus(θ_k) (LS) or ε_k = exp(θ_k) clipped to a range
//!   (MO-MPO), moved by Adam on `L(ε) = Σ ε_k f_k` with the signed gap `f_k = Q̄_k − β_k`.
//! * A distribution p(ε_k) per constrained objective: a categorical over a fixed support, its
//!   logits moved by Adam ascent on `E_p[f_k]`, scored exactly on every support point with
//!   fitness (8)/(9): every satisfying point scores 0, so mass stays on the whole satisfying set.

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

/// A learned categorical distribution over one objective's preference values.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnedDistribution {
    /// The objective.
    pub objective: usize,
    /// Support points (KL bounds), increasing.
    pub support: Vec<f32>,
    /// Logits, one per support point.
    pub logits: Vec<f32>,
    lr: f32,
}

impl LearnedDistribution {
    /// Uniform over `support`.
    pub fn uniform(objective: usize, support: Vec<f32>, lr: f64) -> Self {
        let n = support.len();
        LearnedDistribution {
            objective,
            support,
            logits: vec![0.0; n],
            lr: lr as f32,
        }
    }

    /// The probabilities (softmax of the logits).
    pub fn probabilities(&self) -> Vec<f32> {
        let max = self.logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = self.logits.iter().map(|l| (l - max).exp()).collect();
        let total: f32 = e.iter().sum();
        e.iter().map(|x| x / total).collect()
    }

    /// A support index drawn from the distribution.
    pub fn sample(&self, rng: &mut impl Rng) -> usize {
        let u: f32 = rng.random();
        let mut cdf = 0.0;
        let probs = self.probabilities();
        for (i, p) in probs.iter().enumerate() {
            cdf += p;
            if u < cdf {
                return i;
            }
        }
        probs.len() - 1
    }

    /// The index of the median (first point where the CDF reaches 0.5, as lp3-runtime's rule).
    pub fn median_index(&self) -> usize {
        let mut cdf = 0.0;
        for (i, p) in self.probabilities().iter().enumerate() {
            if *p > 0.0 {
                cdf += p;
                if cdf >= 0.5 {
                    return i;
                }
            }
        }
        self.support.len() - 1
    }

    /// One ascent step on `E_p[f]` given the fitness of every support point, in the natural
    /// geometry of the softmax: `logit_i += lr (f_i − E_p[f]) / max_j |f_j − E_p[f]|`.
    ///
    /// The plain gradient `p_i (f_i − E_p[f])` (or Adam on it) favours points that already have
    /// mass, so p(ε) collapses onto one satisfying point; this step gives every satisfying point
    /// (f = 0) the same increment, so the mass stays spread over the whole satisfying set — the
    /// *set* of policies the paper is after. Dividing by the largest gap makes the step size
    /// independent of the task's reward scale.
    pub fn update(&mut self, fitness: &[f32]) {
        let p = self.probabilities();
        let mean: f32 = p.iter().zip(fitness).map(|(p, f)| p * f).sum();
        let scale = fitness.iter().map(|f| (f - mean).abs()).fold(0.0f32, f32::max);
        if scale <= 1e-12 {
            return;
        }
        for (l, f) in self.logits.iter_mut().zip(fitness) {
            *l += self.lr * (f - mean) / scale;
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
}

fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

fn inverse_softplus(y: f32) -> f32 {
    if y > 20.0 {
        y
    } else {
        y.exp_m1().ln()
    }
}

impl LearnedPreference {
    /// Starts every covered objective at `init`.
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
        }
    }

    /// The current values (λ or ε), one per covered objective.
    pub fn values(&self) -> Vec<f32> {
        self.theta
            .iter()
            .map(|t| {
                if self.scalarization {
                    softplus(*t)
                } else {
                    t.exp().clamp(self.range.0, self.range.1)
                }
            })
            .collect()
    }

    /// One descent step on `L = Σ ε_k f_k` given the signed gaps `f_k`.
    pub fn update(&mut self, gaps: &[f32]) {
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
        if !self.scalarization {
            let (lo, hi) = (self.range.0.ln(), self.range.1.ln());
            for t in &mut self.theta {
                *t = t.clamp(lo, hi);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distribution_moves_mass_toward_satisfying_points() {
        let mut d = LearnedDistribution::uniform(1, vec![0.01, 0.1, 1.0, 2.0], 0.05);
        // The two largest KL bounds satisfy the constraint.
        for _ in 0..200 {
            d.update(&[-1.0, -0.5, 0.0, 0.0]);
        }
        let p = d.probabilities();
        assert!(p[2] + p[3] > 0.9, "{p:?}");
        assert!(
            (p[2] - p[3]).abs() < 1e-6,
            "satisfying points share the mass equally: {p:?}"
        );
        assert!(p[0] < p[1], "the worse point loses more: {p:?}");
        // All satisfying: the gradient is zero and a fresh distribution stays uniform.
        let mut fresh = LearnedDistribution::uniform(1, vec![0.01, 0.1, 1.0], 0.05);
        fresh.update(&[0.0, 0.0, 0.0]);
        assert_eq!(fresh.probabilities(), vec![1.0 / 3.0; 3]);
        assert_eq!(fresh.logits, vec![0.0; 3]);
    }

    #[test]
    fn a_violated_constraint_raises_its_preference_and_slack_lowers_it() {
        let mut lagrange = LearnedPreference::new(vec![1], 1.0, true, (1e-3, 1.0), 0.1);
        for _ in 0..10 {
            lagrange.update(&[-0.5]); // Q̄ below β
        }
        assert!(lagrange.values()[0] > 1.5, "{:?}", lagrange.values());
        let mut kl = LearnedPreference::new(vec![1], 0.1, false, (1e-3, 1.0), 0.1);
        for _ in 0..10 {
            kl.update(&[0.3]); // Q̄ above β: less weight needed
        }
        assert!(kl.values()[0] < 0.1);
        for _ in 0..1000 {
            kl.update(&[1.0]);
        }
        assert_eq!(kl.values()[0], 1e-3, "clipped to the range");
    }

    #[test]
    fn median_and_sampling_follow_the_probabilities() {
        let mut d = LearnedDistribution::uniform(1, vec![1.0, 2.0, 3.0, 4.0], 0.1);
        d.logits = vec![0.0, 0.0, 0.0, 10.0];
        assert_eq!(d.median_index(), 3);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let draws: Vec<usize> = (0..100).map(|_| d.sample(&mut rng)).collect();
        assert!(draws.iter().filter(|i| **i == 3).count() > 95);
    }

    use rand::SeedableRng;
}
