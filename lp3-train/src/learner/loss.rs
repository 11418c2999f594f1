//! Module 1's policy improvement (MO-MPO, or MPO on the scalarized Q for LS;
//! `docs/algorithms.md` §3) with its gradients written out: the E-step's weights and the
//! temperature dual's gradient, the M-step's gradients with respect to the online policy's
//! means and standard deviations, and the trust-region multipliers' gradients. The loss owns
//! its duals ([`Duals`]). `tests/numpy_oracle.rs` checks every value and gradient against an
//! independent float64 implementation with finite differences, on fixed inputs.
//!
//! Shapes: B states, N samples, K objectives, Kt E-step objectives (K, or 1 for LS), A action
//! dimensions, J support points; arrays are row-major.

/// Named statistics of one policy-improvement step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImprovementStats {
    /// The weighted log-likelihood part `L_π`.
    pub policy_loss: f32,
    /// The temperature dual `L_η`.
    pub temperature_loss: f32,
    /// Mean temperature of each E-step objective (over its support points).
    pub temperatures: Vec<f32>,
    /// The mean's KL from the target policy, averaged over states and action dimensions.
    pub kl_mean: f32,
}

/// Initial raw values of the duals (`softplus(raw) + 1e-8` is each dual's value).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DualInit {
    /// Raw temperature.
    pub temperature: f32,
    /// Raw α of the mean.
    pub alpha_mean: f32,
    /// Raw α of the stddev.
    pub alpha_stddev: f32,
}

/// `softplus(raw) + 1e-8`: a dual's value from its raw parameter.
pub fn positive(raw: f32) -> f32 {
    crate::learner::networks::softplus(raw) + 1e-8
}

/// `d positive(raw) / d raw`.
pub fn sigmoid(raw: f32) -> f32 {
    1.0 / (1.0 + (-raw).exp())
}

/// The raw dual parameters (`softplus(raw) + 1e-8` is each value).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Duals {
    /// Temperatures `[Kt, J]`.
    pub temperature: Vec<f32>,
    /// The mean's trust-region multipliers `[A]`.
    pub alpha_mean: Vec<f32>,
    /// The stddev's trust-region multipliers `[A]`.
    pub alpha_stddev: Vec<f32>,
    /// Support points per temperature row.
    pub support: usize,
}

impl Duals {
    /// `kt × j` temperatures and `a` multipliers of each kind at their initial values.
    pub fn new(kt: usize, j: usize, a: usize, init: DualInit) -> Self {
        Duals {
            temperature: vec![init.temperature; kt * j],
            alpha_mean: vec![init.alpha_mean; a],
            alpha_stddev: vec![init.alpha_stddev; a],
            support: j,
        }
    }

    /// E-step objectives (rows of the temperature table).
    pub fn objectives(&self) -> usize {
        self.temperature.len() / self.support
    }

    /// The parameters in one list: temperature, α of the mean, α of the stddev.
    pub fn parameters(&mut self) -> Vec<&mut [f32]> {
        vec![
            &mut self.temperature,
            &mut self.alpha_mean,
            &mut self.alpha_stddev,
        ]
    }

    /// Their sizes, in the same order.
    pub fn sizes(&self) -> Vec<usize> {
        vec![
            self.temperature.len(),
            self.alpha_mean.len(),
            self.alpha_stddev.len(),
        ]
    }

    /// Mean temperature of each E-step objective (over its support points).
    pub fn mean_temperatures(&self) -> Vec<f32> {
        self.temperature
            .chunks_exact(self.support)
            .map(|row| row.iter().map(|r| positive(*r)).sum::<f32>() / self.support as f32)
            .collect()
    }
}

/// What the E-step sees, on the host.
#[derive(Debug, Clone, Copy)]
pub struct EStepValues<'a> {
    /// Expected Q of every sample per objective `[N, B, K]`.
    pub q: &'a [f32],
    /// Each state's preference `[B, K]`: KL bounds (MO-MPO) or scalarization weights (LS).
    pub preference: &'a [f32],
    /// Each state's temperature column per E-step objective `[B, Kt]`.
    pub temperature_column: &'a [usize],
    /// `[N, B, K]`.
    pub shape: [usize; 3],
    /// `Some(ε)`: LS, one scalarized Q with KL bound ε.
    pub scalarized_bound: Option<f32>,
}

/// The E-step's result on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct EStep {
    /// `W_i = Σ_k w_ik` `[N, B]`.
    pub weights: Vec<f32>,
    /// `L_η`.
    pub temperature_loss: f32,
    /// `d L_η / d raw temperature` `[Kt, J]`.
    pub temperature_grad: Vec<f32>,
}

/// The E-step: per state and E-step objective the weights `softmax_i(Q_i / η)` and the dual
/// `L_η = mean_b Σ_k η (ε + logsumexp_i(Q_i / η) − ln N)`, whose gradient in η is
/// `(ε + logsumexp − ln N − Σ_i w_i Q_i / η) / B` (`docs/algorithms.md` §3.1).
pub fn e_step(input: EStepValues, duals: &Duals) -> EStep {
    let [n, b, k] = input.shape;
    let (kt, j) = (duals.temperature.len() / duals.support, duals.support);
    let mut weights = vec![0.0f32; n * b];
    let mut loss = 0.0f32;
    let mut grad = vec![0.0f32; kt * j];
    let mut q = vec![0.0f32; n];
    let mut w = vec![0.0f32; n];
    for s in 0..b {
        let pref = &input.preference[s * k..(s + 1) * k];
        let mut state_loss = 0.0f32;
        for obj in 0..kt {
            let bound = match input.scalarized_bound {
                Some(bound) => {
                    for (i, q) in q.iter_mut().enumerate() {
                        let row = &input.q[(i * b + s) * k..(i * b + s + 1) * k];
                        *q = row.iter().zip(pref).map(|(q, p)| q * p).sum();
                    }
                    bound
                }
                None => {
                    for (i, q) in q.iter_mut().enumerate() {
                        *q = input.q[(i * b + s) * k + obj];
                    }
                    pref[obj]
                }
            };
            let col = obj * j + input.temperature_column[s * kt + obj];
            let t = tempered(&q, bound, duals.temperature[col], &mut w);
            for (i, w) in w.iter().enumerate() {
                weights[i * b + s] += *w;
            }
            state_loss += t.loss;
            grad[col] += t.d_eta / b as f32 * sigmoid(duals.temperature[col]);
        }
        loss += state_loss;
    }
    EStep {
        weights,
        temperature_loss: loss / b as f32,
        temperature_grad: grad,
    }
}

/// One state's E-step for one objective: [`tempered`]'s result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tempered {
    /// `η (ε + logsumexp_i(Q_i / η) − ln N)`, this state's term of `L_η`.
    pub loss: f32,
    /// Its derivative in `η`.
    pub d_eta: f32,
}

/// The weights `w_i = softmax_i(Q_i / η)` of one state's N samples for one objective, written
/// to `w`, at the temperature `η = positive(raw)` and KL bound `bound`, with this state's term
/// of the temperature dual and that term's derivative in `η`.
pub fn tempered(q: &[f32], bound: f32, raw: f32, w: &mut [f32]) -> Tempered {
    let eta = positive(raw);
    let peak = q.iter().map(|q| q / eta).fold(f32::NEG_INFINITY, f32::max);
    let total: f32 = q
        .iter()
        .zip(w.iter_mut())
        .map(|(q, w)| {
            *w = (q / eta - peak).exp();
            *w
        })
        .sum();
    let lse = total.ln() + peak;
    let mut weighted_q = 0.0f32;
    for (w, q) in w.iter_mut().zip(q) {
        *w /= total;
        weighted_q += *w * q;
    }
    let log_n = (q.len() as f32).ln();
    Tempered {
        loss: eta * (bound + lse - log_n),
        d_eta: bound + lse - log_n - weighted_q / eta,
    }
}

/// A diagonal Gaussian on the host, `[B, A]` each.
#[derive(Debug, Clone, Copy)]
pub struct GaussianValues<'a> {
    /// Means.
    pub mean: &'a [f32],
    /// Standard deviations.
    pub stddev: &'a [f32],
}

/// The M-step's gradients and statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct MStepGrads {
    /// `dL / d mean` of the online policy `[B, A]`.
    pub d_mean: Vec<f32>,
    /// `dL / d stddev` of the online policy `[B, A]`.
    pub d_stddev: Vec<f32>,
    /// `dL / d raw α` of the mean's and the stddev's multipliers `[A]` each.
    pub d_alpha_mean: Vec<f32>,
    /// See `d_alpha_mean`.
    pub d_alpha_stddev: Vec<f32>,
    /// `L_π`.
    pub policy_loss: f32,
    /// The mean's KL from the target, averaged over states and dimensions.
    pub kl_mean: f32,
}

/// The M-step's bounds.
#[derive(Debug, Clone, Copy)]
pub struct TrustRegion {
    /// On the mean's KL, summed over dimensions.
    pub epsilon_mean: f32,
    /// On the stddev's KL, per dimension.
    pub epsilon_stddev: f32,
}

/// The M-step (`docs/algorithms.md` §3.2): the gradients of
/// `L_π = −mean_b Σ_i W_ib [log N(x; μ, σ_t) + log N(x; μ_t, σ)]` and of the trust-region
/// terms `Σ_d sg(α_d) KL_d + α_d (ε − sg(KL_d))` with respect to the online policy's `(μ, σ)`
/// and the raw α. `weights` `[N, B]`, `samples` `[N, B, A]`.
pub fn m_step(
    weights: &[f32],
    samples: &[f32],
    target: GaussianValues,
    online: GaussianValues,
    duals: &Duals,
    bounds: TrustRegion,
) -> MStepGrads {
    let a = duals.alpha_mean.len();
    let b = target.mean.len() / a;
    let n = weights.len() / b;
    let inv_b = 1.0 / b as f32;
    let mut d_mean = vec![0.0f32; b * a];
    let mut d_stddev = vec![0.0f32; b * a];
    let mut log_lik = 0.0f32;
    for i in 0..n {
        for s in 0..b {
            let w = weights[i * b + s];
            let mut ll = 0.0f32;
            for d in 0..a {
                let at = s * a + d;
                let x = samples[(i * b + s) * a + d];
                let (mu_t, sd_t) = (target.mean[at], target.stddev[at]);
                let (mu, sd) = (online.mean[at], online.stddev[at]);
                let zm = (x - mu) / sd_t;
                let zs = (x - mu_t) / sd;
                ll += -0.5 * zm * zm - sd_t.ln() + (-0.5 * zs * zs - sd.ln());
                d_mean[at] -= inv_b * w * (x - mu) / (sd_t * sd_t);
                d_stddev[at] -= inv_b * w * ((x - mu_t) * (x - mu_t) / (sd * sd * sd) - 1.0 / sd);
            }
            log_lik += w * ll;
        }
    }
    let (mut kl_mean, mut kl_std) = (vec![0.0f32; a], vec![0.0f32; a]);
    for s in 0..b {
        for d in 0..a {
            let at = s * a + d;
            let (mu_t, sd_t) = (target.mean[at], target.stddev[at]);
            let (mu, sd) = (online.mean[at], online.stddev[at]);
            kl_mean[d] += (mu_t - mu) * (mu_t - mu) / (2.0 * sd_t * sd_t) * inv_b;
            kl_std[d] += (sd.ln() - sd_t.ln() + sd_t * sd_t / (2.0 * sd * sd) - 0.5) * inv_b;
            let (am, as_) = (positive(duals.alpha_mean[d]), positive(duals.alpha_stddev[d]));
            d_mean[at] += am * inv_b * (mu - mu_t) / (sd_t * sd_t);
            d_stddev[at] += as_ * inv_b * (1.0 / sd - sd_t * sd_t / (sd * sd * sd));
        }
    }
    let d_alpha = |raw: &[f32], kl: &[f32], bound: f32| -> Vec<f32> {
        raw.iter()
            .zip(kl)
            .map(|(r, kl)| sigmoid(*r) * (bound - kl))
            .collect()
    };
    MStepGrads {
        d_alpha_mean: d_alpha(&duals.alpha_mean, &kl_mean, bounds.epsilon_mean / a as f32),
        d_alpha_stddev: d_alpha(&duals.alpha_stddev, &kl_std, bounds.epsilon_stddev),
        d_mean,
        d_stddev,
        policy_loss: -log_lik * inv_b,
        kl_mean: kl_mean.iter().sum::<f32>() / a as f32,
    }
}

/// The statistics `metrics.csv` records of one host policy-improvement step.
pub fn stats(e: &EStep, m: &MStepGrads, duals: &Duals) -> ImprovementStats {
    ImprovementStats {
        policy_loss: m.policy_loss,
        temperature_loss: e.temperature_loss,
        temperatures: duals.mean_temperatures(),
        kl_mean: m.kl_mean,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal Q values give every sample the same weight, 1/N, for each E-step objective
    /// (summed over the K objectives: K/N); the online policy equal to the target has no KL.
    #[test]
    fn equal_values_weigh_samples_alike_and_the_target_has_no_kl() {
        let (n, b, k, a) = (4, 2, 2, 3);
        let duals = Duals::new(k, 1, a, DualInit::default());
        let q = vec![1.5; n * b * k];
        let preference = vec![0.1; b * k];
        let e = e_step(
            EStepValues {
                q: &q,
                preference: &preference,
                temperature_column: &vec![0; b * k],
                shape: [n, b, k],
                scalarized_bound: None,
            },
            &duals,
        );
        assert!(
            e.weights.iter().all(|w| (w - 2.0 / n as f32).abs() < 1e-6),
            "{:?}",
            e.weights
        );
        let (mean, std) = (vec![0.2; b * a], vec![0.5; b * a]);
        let samples = vec![0.1; n * b * a];
        let g = GaussianValues {
            mean: &mean,
            stddev: &std,
        };
        let bounds = TrustRegion {
            epsilon_mean: 0.01,
            epsilon_stddev: 1e-4,
        };
        let m = m_step(&e.weights, &samples, g, g, &duals, bounds);
        assert_eq!(m.kl_mean, 0.0);
    }
}
