//! The MO-MPO (and MPO) losses as tensor functions (ALGORITHMS.md §2), kept apart from the
//! learner's plumbing so each can be checked against known answers.

use burn::tensor::activation::softmax;
use burn::tensor::Tensor;

/// The E-step for fixed Q-values `q` `[N, B, K]` (N sampled actions per state, detached),
/// temperatures `eta` `[1, B, K]` (tracked) and KL bounds `bounds` `[1, B, K]`:
/// * weights `w_ik = softmax_i(Q_ik / η_k)` `[N, B, K]`, gradients stopped;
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
    use crate::learner::host;
    use burn::module::{Module, Param};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::activation::softplus;
    use burn::tensor::{Device, TensorData};

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn t3(v: Vec<f32>, s: [usize; 3]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, s), &device())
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
            let eta = softplus(temp.raw.val(), 1.0).add_scalar(1e-8);
            let (_, loss) = e_step(t3(q.clone(), [n, 1, 1]), eta, t3(vec![bound], [1, 1, 1]));
            let grads = GradientsParams::from_grads(loss.backward(), &temp);
            temp = opt.step(0.05, temp.clone(), grads);
        }
        let eta = softplus(temp.raw.val(), 1.0).add_scalar(1e-8);
        let (w, _) = e_step(t3(q, [n, 1, 1]), eta, t3(vec![bound], [1, 1, 1]));
        // KL(weights ‖ uniform) = Σ w ln(N w).
        let kl: f32 = host(w).iter().map(|w| w * (n as f32 * w).ln()).sum();
        assert!((kl - bound).abs() < 0.01, "KL {kl} vs bound {bound}");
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
