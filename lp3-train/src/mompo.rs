//! Module 1's policy improvement as one loss that owns its dual variables
//! (`docs/algorithms.md` §3): the E-step with per-objective temperatures (MO-MPO) or on the
//! scalarized Q (LS), and the M-step's weighted likelihood with decoupled trust regions. It takes
//! Q values and the two policies' parameters and returns the loss and its statistics; it knows
//! nothing of networks, replay or threads, so each part is checked on fixed inputs below.
//!
//! Shapes: B states, N sampled actions per state, K objectives, Kt objectives the E-step sees
//! (K for MO-MPO, 1 for LS), A action dimensions, J preference support points.

use burn::module::{Module, Param};
use burn::tensor::activation::{softmax, softplus};
use burn::tensor::{Device, Tensor, TensorData};

/// The dual variables: temperatures η (one per E-step objective and preference support point)
/// and the trust-region multipliers α (one per action dimension, for the mean and the stddev).
/// Each is stored raw; the value is `softplus(raw) + 1e-8`.
#[derive(Module, Debug)]
pub struct Duals {
    /// Raw temperatures `[Kt, J]`.
    pub temperature: Param<Tensor<2>>,
    /// Raw α of the mean's KL `[A]`.
    pub alpha_mean: Param<Tensor<1>>,
    /// Raw α of the stddev's KL `[A]`.
    pub alpha_stddev: Param<Tensor<1>>,
}

/// Initial raw values of the duals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualInit {
    /// Raw temperature.
    pub temperature: f32,
    /// Raw α of the mean.
    pub alpha_mean: f32,
    /// Raw α of the stddev.
    pub alpha_stddev: f32,
}

fn positive<const D: usize>(raw: Tensor<D>) -> Tensor<D> {
    softplus(raw, 1.0).add_scalar(1e-8)
}

impl Duals {
    /// Duals for `kt` E-step objectives, `j` support points and `a` action dimensions, with
    /// gradient tracking on.
    pub fn new(kt: usize, j: usize, a: usize, init: DualInit, device: &Device) -> Self {
        let vector = |v: f32| Param::from_tensor(Tensor::from_data(TensorData::new(vec![v; a], [a]), device));
        Duals {
            temperature: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![init.temperature; kt * j], [kt, j]),
                device,
            )),
            alpha_mean: vector(init.alpha_mean),
            alpha_stddev: vector(init.alpha_stddev),
        }
        .train()
    }

    /// The temperatures η `[Kt, J]`.
    pub fn temperatures(&self) -> Tensor<2> {
        positive(self.temperature.val())
    }
}

/// A diagonal Gaussian's parameters, each `[B, A]`.
#[derive(Debug, Clone)]
pub struct Gaussian {
    /// Means `[B, A]`.
    pub mean: Tensor<2>,
    /// Standard deviations.
    pub stddev: Tensor<2>,
}

/// What the E-step sees for a batch.
#[derive(Debug, Clone)]
pub struct EStepInput {
    /// Expected Q of every sampled action per objective `[N, B, K]` (target critic).
    pub q: Tensor<3>,
    /// The preference of each state, `B × K` values row-major: KL bounds ε_k (MO-MPO) or
    /// scalarization weights (LS).
    pub preference: Vec<f32>,
    /// The temperature column of each state and E-step objective, `B × Kt` values: the support
    /// index of the objective's preference distribution, 0 for fixed preferences.
    pub temperature_column: Vec<usize>,
}

/// The E-step's result.
#[derive(Debug, Clone)]
pub struct EStep {
    /// Total weight of each sample, `W_i = Σ_k w_ik` `[N, B]`, gradients stopped.
    pub weights: Tensor<2>,
    /// The temperature dual `L_η` (tracked into the temperatures).
    pub temperature_loss: Tensor<1>,
    /// The temperatures used `[Kt, J]`.
    temperatures: Tensor<2>,
}

/// The loss and what `metrics.csv` records of it.
#[derive(Debug, Clone)]
pub struct ImprovementLoss {
    /// `L_π + L_trust + L_η`, to be minimized over the policy and the duals.
    pub total: Tensor<1>,
    /// Its statistics.
    pub stats: ImprovementStats,
}

/// Named statistics of one policy-improvement loss.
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
    /// The action penalty's temperature, when `action_penalty` is on.
    pub penalty_temperature: Option<f32>,
}

/// MO-MPO's (or, scalarized, MPO's) policy improvement with its duals.
#[derive(Debug)]
pub struct PolicyImprovement {
    /// The dual variables (optimized with the policy).
    pub duals: Duals,
    /// `Some(ε)`: LS — the E-step sees the one scalarized Q with KL bound ε.
    scalarized_bound: Option<f32>,
    /// Bound on the mean's KL summed over action dimensions.
    epsilon_mean: f32,
    /// Bound on the stddev's KL per action dimension.
    epsilon_stddev: f32,
}

impl PolicyImprovement {
    /// The loss for MO-MPO (`scalarized_bound` None) or LS (`Some(epsilon_task)`), with trust
    /// regions `epsilon_mean` (summed over dimensions) and `epsilon_stddev` (per dimension).
    pub fn new(duals: Duals, scalarized_bound: Option<f32>, epsilon_mean: f32, epsilon_stddev: f32) -> Self {
        PolicyImprovement {
            duals,
            scalarized_bound,
            epsilon_mean,
            epsilon_stddev,
        }
    }

    /// The E-step (`docs/algorithms.md` §3.1) on fixed Q values.
    pub fn e_step(&self, input: EStepInput) -> EStep {
        let [n, b, k] = input.q.dims();
        let device = input.q.device();
        let (q, bounds, kt) = match self.scalarized_bound {
            Some(bound) => {
                let w = Tensor::<3>::from_data(TensorData::new(input.preference, [1, b, k]), &device);
                ((input.q * w).sum_dim(2), vec![bound; b], 1)
            }
            None => (input.q, input.preference, k),
        };
        let bounds = Tensor::<3>::from_data(TensorData::new(bounds, [1, b, kt]), &device);
        let temperatures = self.duals.temperatures();
        let eta = select_temperatures(temperatures.clone(), &input.temperature_column, b, kt);
        let (weights, temperature_loss) = e_step(q, eta, bounds);
        EStep {
            weights: weights.sum_dim(2).reshape([n, b]).detach(),
            temperature_loss,
            temperatures,
        }
    }

    /// The M-step (`docs/algorithms.md` §3.2): the online policy fits the E-step's weights on the
    /// `samples` `[N, B, A]` drawn from `target`, inside the decoupled trust regions. `online` is
    /// tracked; `target` and `samples` are constants.
    pub fn m_step(
        &self,
        e: EStep,
        samples: Tensor<3>,
        target: Gaussian,
        online: Gaussian,
    ) -> ImprovementLoss {
        let [n, b, a] = samples.dims();
        let repeat = |t: Tensor<2>| t.unsqueeze_dim::<3>(0).repeat_dim(0, n);
        let (mu_t, sd_t) = (target.mean.detach(), target.stddev.detach());
        let samples = samples.detach();
        // π_μ = N(μ_online, σ_target), π_σ = N(μ_target, σ_online).
        let log_lik = (gaussian_log_prob(samples.clone(), repeat(online.mean.clone()), repeat(sd_t.clone()))
            + gaussian_log_prob(samples, repeat(mu_t.clone()), repeat(online.stddev.clone())))
        .reshape([n, b]);
        let policy_loss = (e.weights * log_lik).sum_dim(0).mean().neg();
        let kl_mean = gaussian_kl(mu_t.clone(), sd_t.clone(), online.mean, sd_t.clone()).mean_dim(0); // [1, A]
        let kl_std = gaussian_kl(mu_t.clone(), sd_t, mu_t, online.stddev).mean_dim(0);
        let alpha_mean = positive(self.duals.alpha_mean.val()).unsqueeze_dim::<2>(0);
        let alpha_std = positive(self.duals.alpha_stddev.val()).unsqueeze_dim::<2>(0);
        let kl_mean_value = scalar(kl_mean.clone().detach().mean());
        // Σ_d sg(α_d) KL_d pulls the policy inside each region; Σ_d α_d (ε − sg(KL_d)) moves α.
        let trust = (alpha_mean.clone().detach() * kl_mean.clone()).sum()
            + (alpha_std.clone().detach() * kl_std.clone()).sum()
            + (alpha_mean * kl_mean.detach().neg().add_scalar(self.epsilon_mean / a as f32)).sum()
            + (alpha_std * kl_std.detach().neg().add_scalar(self.epsilon_stddev)).sum();
        let stats = ImprovementStats {
            policy_loss: scalar(policy_loss.clone().detach()),
            temperature_loss: scalar(e.temperature_loss.clone().detach()),
            temperatures: row_means(e.temperatures.detach()),
            kl_mean: kl_mean_value,
            penalty_temperature: None,
        };
        ImprovementLoss {
            total: policy_loss + trust + e.temperature_loss,
            stats,
        }
    }

    /// The E-step and the M-step together.
    pub fn loss(
        &self,
        input: EStepInput,
        samples: Tensor<3>,
        target: Gaussian,
        online: Gaussian,
    ) -> ImprovementLoss {
        let e = self.e_step(input);
        self.m_step(e, samples, target, online)
    }
}

/// η of each state and E-step objective `[1, B, Kt]` from the table `[Kt, J]` and the column of
/// each state's preference (`B × Kt` indices).
fn select_temperatures(table: Tensor<2>, column: &[usize], b: usize, kt: usize) -> Tensor<3> {
    let j = table.dims()[1];
    let mut one_hot = vec![0.0f32; b * kt * j];
    for (row, col) in column.iter().enumerate() {
        one_hot[row * j + col] = 1.0;
    }
    let one_hot = Tensor::<3>::from_data(TensorData::new(one_hot, [b, kt, j]), &table.device());
    (table.unsqueeze_dim::<3>(0) * one_hot)
        .sum_dim(2)
        .reshape([1, b, kt])
}

fn scalar(t: Tensor<1>) -> f32 {
    t.into_data().as_slice::<f32>().expect("f32 tensors")[0]
}

fn row_means(t: Tensor<2>) -> Vec<f32> {
    let [rows, cols] = t.dims();
    let v = t.into_data().as_slice::<f32>().expect("f32 tensors").to_vec();
    (0..rows)
        .map(|r| v[r * cols..(r + 1) * cols].iter().sum::<f32>() / cols as f32)
        .collect()
}

/// The E-step for fixed Q-values `q` `[N, B, Kt]` (detached), temperatures `eta` `[1, B, Kt]`
/// (tracked) and KL bounds `bounds` `[1, B, Kt]`:
/// * weights `w_ik = softmax_i(Q_ik / η_k)` `[N, B, Kt]`, gradients stopped;
/// * the dual `L_η = mean_b Σ_k η_k (ε_k + logsumexp_i(Q_ik / η_k) − ln N)`, minimized over η
///   so that the KL between the weights and the uniform sample distribution reaches ε_k.
pub fn e_step(q: Tensor<3>, eta: Tensor<3>, bounds: Tensor<3>) -> (Tensor<3>, Tensor<1>) {
    let [n, _, _] = q.dims();
    let q = q.detach();
    let weights = softmax(q.clone() / eta.clone().detach(), 0).detach();
    let scaled = q / eta.clone();
    let peak = scaled.clone().max_dim(0).detach();
    let lse = (scaled - peak.clone()).exp().sum_dim(0).log() + peak;
    let loss = (eta * (bounds + lse).sub_scalar((n as f32).ln()))
        .sum_dim(2)
        .mean();
    (weights, loss)
}

/// `KL(N(μ₁, σ₁) ‖ N(μ₂, σ₂))` elementwise: `ln(σ₂/σ₁) + (σ₁² + (μ₁ − μ₂)²) / (2σ₂²) − ½`.
pub fn gaussian_kl<const D: usize>(
    mu1: Tensor<D>,
    sd1: Tensor<D>,
    mu2: Tensor<D>,
    sd2: Tensor<D>,
) -> Tensor<D> {
    let var2 = sd2.clone().powi_scalar(2);
    sd2.log() - sd1.clone().log() + (sd1.powi_scalar(2) + (mu1 - mu2).powi_scalar(2)) / var2.mul_scalar(2.0)
        - 0.5
}

/// Log-density of `x` under `N(μ, σ)` summed over the last dimension, without the `ln 2π`
/// constant (it cancels in every use).
pub fn gaussian_log_prob(x: Tensor<3>, mu: Tensor<3>, sd: Tensor<3>) -> Tensor<3> {
    (((x - mu) / sd.clone()).powi_scalar(2).mul_scalar(-0.5) - sd.log()).sum_dim(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamConfig, GradientsParams};

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn t2(v: Vec<f32>, s: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, s), &device())
    }

    fn t3(v: Vec<f32>, s: [usize; 3]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, s), &device())
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().as_slice::<f32>().unwrap().to_vec()
    }

    /// The raw value whose softplus is `v`.
    fn raw(v: f32) -> f32 {
        v.exp_m1().ln()
    }

    fn duals(kt: usize, j: usize, a: usize, eta: f32, alpha: f32) -> Duals {
        let init = DualInit {
            temperature: raw(eta),
            alpha_mean: raw(alpha),
            alpha_stddev: raw(alpha),
        };
        Duals::new(kt, j, a, init, &device())
    }

    #[test]
    fn e_step_weights_are_the_softmax_over_samples() {
        // Two samples with Q = 0 and ln 2 at η = 1: weights 1/3 and 2/3.
        let q = t3(vec![0.0, 2f32.ln()], [2, 1, 1]);
        let (w, _) = e_step(q, t3(vec![1.0], [1, 1, 1]), t3(vec![0.1], [1, 1, 1]));
        let w = host(w);
        assert!(
            (w[0] - 1.0 / 3.0).abs() < 1e-6 && (w[1] - 2.0 / 3.0).abs() < 1e-6,
            "{w:?}"
        );
    }

    #[test]
    fn each_state_uses_the_temperature_of_its_support_point() {
        // Table η[k, j] for Kt = 2, J = 3; state 0 uses columns (2, 0), state 1 (1, 1).
        let table = t2(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [2, 3]);
        let eta = host(select_temperatures(table, &[2, 0, 1, 1], 2, 2));
        assert_eq!(eta, vec![3.0, 4.0, 2.0, 5.0]);
    }

    #[test]
    fn ls_runs_the_e_step_on_the_scalarized_q() {
        // Q_0 = [0, ln 2], Q_1 = [ln 4, 0] with weights (1, 0.5): Σ = [ln 2, ln 2], equal weights;
        // MO-MPO on the same Q weighs each objective separately: W = [1/3 + 2/3, 2/3 + 1/3].
        let q = || t3(vec![0.0, 4f32.ln(), 2f32.ln(), 0.0], [2, 1, 2]);
        let ls = PolicyImprovement::new(duals(1, 1, 1, 1.0, 1.0), Some(0.1), 1e-2, 1e-4);
        let e = ls.e_step(EStepInput {
            q: q(),
            preference: vec![1.0, 0.5],
            temperature_column: vec![0],
        });
        let w = host(e.weights);
        assert!((w[0] - 0.5).abs() < 1e-6 && (w[1] - 0.5).abs() < 1e-6, "{w:?}");
        let mo = PolicyImprovement::new(duals(2, 1, 1, 1.0, 1.0), None, 1e-2, 1e-4);
        let e = mo.e_step(EStepInput {
            q: q(),
            preference: vec![0.1, 0.1],
            temperature_column: vec![0, 0],
        });
        // Objective 0: softmax(0, ln 2) = (1/3, 2/3); objective 1: softmax(ln 4, 0) = (4/5, 1/5).
        let w = host(e.weights);
        let expected = [1.0 / 3.0 + 0.8, 2.0 / 3.0 + 0.2];
        assert!(w.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-6), "{w:?}");
    }

    #[derive(Module, Debug)]
    struct Temperature {
        raw: Param<Tensor<3>>,
    }

    #[test]
    fn the_temperature_dual_reaches_the_kl_bound_on_a_fixed_q() {
        let n = 20;
        let q: Vec<f32> = (0..n).map(|i| -((i as f32 - 7.0) / 4.0).powi(2)).collect();
        let bound = 0.1f32;
        let mut temp = Temperature {
            raw: Param::from_tensor(t3(vec![1.0], [1, 1, 1])),
        }
        .train();
        let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
        for _ in 0..1500 {
            let eta = positive(temp.raw.val());
            let (_, loss) = e_step(t3(q.clone(), [n, 1, 1]), eta, t3(vec![bound], [1, 1, 1]));
            let grads = GradientsParams::from_grads(loss.backward(), &temp);
            temp = opt.step(0.05, temp.clone(), grads);
        }
        let eta = positive(temp.raw.val());
        let (w, _) = e_step(t3(q, [n, 1, 1]), eta, t3(vec![bound], [1, 1, 1]));
        // KL(weights ‖ uniform) = Σ w ln(N w).
        let kl: f32 = host(w).iter().map(|w| w * (n as f32 * w).ln()).sum();
        assert!((kl - bound).abs() < 0.01, "KL {kl} vs bound {bound}");
    }

    /// A free Gaussian over one action dimension, trained by the loss with its duals.
    #[derive(Module, Debug)]
    struct Fit {
        mean: Param<Tensor<2>>,
        log_std: Param<Tensor<2>>,
        duals: Duals,
    }

    /// Trains a free Gaussian from N(0, 1) toward samples whose Q rises steeply with the action,
    /// and returns its final mean and the KL of its mean from the target.
    fn fit_with_trust_region(epsilon_mean: f32) -> (f32, f32) {
        let n = 8;
        let samples: Vec<f32> = (0..n).map(|i| -2.0 + 4.0 * i as f32 / (n - 1) as f32).collect();
        let q: Vec<f32> = samples.iter().map(|a| 5.0 * a).collect();
        let mut fit = Fit {
            mean: Param::from_tensor(t2(vec![0.0], [1, 1])),
            log_std: Param::from_tensor(t2(vec![0.0], [1, 1])),
            duals: duals(1, 1, 1, 1.0, 0.01),
        }
        .train();
        let target = Gaussian {
            mean: t2(vec![0.0], [1, 1]),
            stddev: t2(vec![1.0], [1, 1]),
        };
        let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
        let mut kl_mean = 0.0;
        for _ in 0..3000 {
            let loss = PolicyImprovement::new(fit.duals.clone(), None, epsilon_mean, 1e-4).loss(
                EStepInput {
                    q: t3(q.clone(), [n, 1, 1]),
                    preference: vec![0.5],
                    temperature_column: vec![0],
                },
                t3(samples.clone(), [n, 1, 1]),
                target.clone(),
                Gaussian {
                    mean: fit.mean.val(),
                    stddev: fit.log_std.val().exp(),
                },
            );
            kl_mean = loss.stats.kl_mean;
            let grads = GradientsParams::from_grads(loss.total.backward(), &fit);
            fit = opt.step(0.01, fit.clone(), grads);
        }
        (host(fit.mean.val())[0], kl_mean)
    }

    #[test]
    fn the_m_step_stays_inside_the_mean_trust_region() {
        let (mean, kl) = fit_with_trust_region(0.01);
        // KL of a mean shift μ at σ = 1 is μ²/2: the bound allows μ ≈ 0.14.
        assert!(mean > 0.0, "the mean moves toward higher Q: {mean}");
        assert!(kl < 0.015, "KL {kl} beyond the bound 0.01");
        assert!(kl > 0.005, "the bound is active, KL {kl} well inside it");
        let (loose_mean, _) = fit_with_trust_region(10.0);
        assert!(
            loose_mean > 2.0 * mean,
            "a loose bound moves further: {loose_mean} vs {mean}"
        );
    }

    #[test]
    fn gaussian_kl_has_the_closed_form_values() {
        let d = device();
        let t = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [2]), &d);
        let kl = host(gaussian_kl(
            t(vec![0.0, 0.0]),
            t(vec![1.0, 1.0]),
            t(vec![1.0, 0.0]),
            t(vec![1.0, 2.0]),
        ));
        assert!((kl[0] - 0.5).abs() < 1e-6, "mean shift of one σ: {}", kl[0]);
        let expected = 2f32.ln() + 1.0 / 8.0 - 0.5;
        assert!(
            (kl[1] - expected).abs() < 1e-6,
            "σ doubled: {} vs {expected}",
            kl[1]
        );
        let zero = host(gaussian_kl(
            t(vec![0.3, -1.0]),
            t(vec![0.5, 2.0]),
            t(vec![0.3, -1.0]),
            t(vec![0.5, 2.0]),
        ));
        assert!(zero.iter().all(|v| v.abs() < 1e-6));
    }

    #[test]
    fn log_prob_is_the_gaussian_density() {
        let lp = host(gaussian_log_prob(
            t3(vec![1.0, 0.0], [1, 1, 2]),
            t3(vec![0.0, 0.0], [1, 1, 2]),
            t3(vec![1.0, 2.0], [1, 1, 2]),
        ));
        // -0.5 (1)^2 - ln 1 + (-0 - ln 2)
        assert!((lp[0] - (-0.5 - 2f32.ln())).abs() < 1e-6);
    }
}
