//! Module 1's policy improvement (the loss of [`crate::mompo`]) on host values, with its
//! gradients written out: the E-step's weights and the temperature dual's gradient, the
//! M-step's gradients with respect to the online policy's means and standard deviations, and
//! the trust-region multipliers' gradients. The host learner (`host_learner`) trains with
//! these; the tests below check values and gradients against [`crate::mompo`] under burn's
//! autodiff on fixed inputs.
//!
//! Shapes as in [`crate::mompo`]: B states, N samples, K objectives, Kt E-step objectives,
//! A action dimensions, J support points; arrays are row-major.

use crate::mompo::ImprovementStats;

/// `softplus(raw) + 1e-8`: a dual's value from its raw parameter.
pub fn positive(raw: f32) -> f32 {
    crate::host_forward::softplus(raw) + 1e-8
}

/// `d positive(raw) / d raw`.
pub fn sigmoid(raw: f32) -> f32 {
    1.0 / (1.0 + (-raw).exp())
}

/// The raw dual parameters (`softplus(raw) + 1e-8` is each value).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RawDuals {
    /// Temperatures `[Kt, J]`.
    pub temperature: Vec<f32>,
    /// The mean's trust-region multipliers `[A]`.
    pub alpha_mean: Vec<f32>,
    /// The stddev's trust-region multipliers `[A]`.
    pub alpha_stddev: Vec<f32>,
    /// Support points per temperature row.
    pub support: usize,
}

impl RawDuals {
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
    /// Per E-step objective `[Kt]`: whether its weights enter `W` (its temperature dual trains
    /// either way).
    pub weighted: &'a [bool],
}

/// The E-step's result on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct HostEStep {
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
pub fn e_step(input: EStepValues, duals: &RawDuals) -> HostEStep {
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
            if input.weighted[obj] {
                for (i, w) in w.iter().enumerate() {
                    weights[i * b + s] += *w;
                }
            }
            state_loss += t.loss;
            grad[col] += t.d_eta / b as f32 * sigmoid(duals.temperature[col]);
        }
        loss += state_loss;
    }
    HostEStep {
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
    duals: &RawDuals,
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
pub fn stats(e: &HostEStep, m: &MStepGrads, duals: &RawDuals) -> ImprovementStats {
    ImprovementStats {
        policy_loss: m.policy_loss,
        temperature_loss: e.temperature_loss,
        temperatures: duals.mean_temperatures(),
        kl_mean: m.kl_mean,
        penalty_temperature: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mompo::{DualInit, Duals, EStepInput, Gaussian, ImprovementStats, PolicyImprovement};
    use burn::module::Module;
    use burn::tensor::{Device, Tensor, TensorData};

    fn values(len: usize, seed: f32, scale: f32, offset: f32) -> Vec<f32> {
        (0..len)
            .map(|i| (i as f32 * seed).sin() * scale + offset)
            .collect()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().as_slice::<f32>().unwrap().to_vec()
    }

    fn close(what: &str, a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len(), "{what}: sizes");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-4);
        let worst = a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(worst / scale < 2e-4, "{what}: {a:?} against burn's {b:?}");
    }

    /// Fixed inputs of one loss: shapes, Q values, preferences, samples and both policies.
    struct Fixture {
        shape: [usize; 5],
        scalarized: Option<f32>,
        raw: RawDuals,
        bounds: TrustRegion,
        q: Vec<f32>,
        preference: Vec<f32>,
        columns: Vec<usize>,
        samples: Vec<f32>,
        target: [Vec<f32>; 2],
        online: [Vec<f32>; 2],
    }

    fn fixture(scalarized: Option<f32>) -> Fixture {
        let (n, b, k, a, j) = (5, 4, 2, 3, 3);
        let kt = if scalarized.is_some() { 1 } else { k };
        Fixture {
            shape: [n, b, k, a, j],
            scalarized,
            // Distinct temperatures per column, so the column selection matters.
            raw: RawDuals {
                temperature: values(kt * j, 0.9, 0.5, 0.2),
                alpha_mean: vec![-0.5; a],
                alpha_stddev: vec![1.2; a],
                support: j,
            },
            bounds: TrustRegion {
                epsilon_mean: 0.01,
                epsilon_stddev: 1e-4,
            },
            q: values(n * b * k, 0.7, 3.0, 0.0),
            preference: values(b * k, 1.3, 0.04, 0.06),
            columns: (0..b * kt).map(|i| (i * 7) % j).collect(),
            samples: values(n * b * a, 0.31, 1.0, 0.1),
            target: [values(b * a, 0.43, 0.5, 0.0), values(b * a, 0.17, 0.2, 0.6)],
            online: [values(b * a, 0.47, 0.5, 0.05), values(b * a, 0.19, 0.2, 0.55)],
        }
    }

    /// [`crate::mompo`]'s loss statistics under burn, and its gradients in the online mean and
    /// stddev, the temperatures and both multipliers, in that order.
    fn burn_loss(f: &Fixture) -> (ImprovementStats, [Vec<f32>; 5]) {
        let device = Device::flex().autodiff();
        let [n, b, k, a, j] = f.shape;
        let kt = f.raw.temperature.len() / j;
        let init = DualInit {
            temperature: 0.0,
            alpha_mean: f.raw.alpha_mean[0],
            alpha_stddev: f.raw.alpha_stddev[0],
        };
        let mut duals = Duals::new(kt, j, a, init, &device);
        duals.temperature = burn::module::Param::from_tensor(Tensor::from_data(
            TensorData::new(f.raw.temperature.clone(), [kt, j]),
            &device,
        ));
        let duals = duals.train();
        let improvement = PolicyImprovement::new(
            duals,
            f.scalarized,
            f.bounds.epsilon_mean,
            f.bounds.epsilon_stddev,
        );
        let t2 = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [b, a]), &device);
        let (mu_o, sd_o) = (t2(&f.online[0]).require_grad(), t2(&f.online[1]).require_grad());
        let loss = improvement.loss(
            EStepInput {
                q: Tensor::from_data(TensorData::new(f.q.clone(), [n, b, k]), &device),
                preference: f.preference.clone(),
                temperature_column: f.columns.clone(),
            },
            Tensor::from_data(TensorData::new(f.samples.clone(), [n, b, a]), &device),
            Gaussian {
                mean: t2(&f.target[0]),
                stddev: t2(&f.target[1]),
            },
            Gaussian {
                mean: mu_o.clone(),
                stddev: sd_o.clone(),
            },
        );
        let grads = loss.total.backward();
        let d = &improvement.duals;
        let grad = |t: Tensor<2>| host(t.grad(&grads).unwrap());
        let grad1 = |t: Tensor<1>| host(t.grad(&grads).unwrap());
        let all = [
            grad(mu_o),
            grad(sd_o),
            grad(d.temperature.val()),
            grad1(d.alpha_mean.val()),
            grad1(d.alpha_stddev.val()),
        ];
        (loss.stats, all)
    }

    /// This module's statistics and gradients on the same inputs, in the same order.
    fn host_loss(f: &Fixture) -> (ImprovementStats, [Vec<f32>; 5]) {
        let [n, b, k, _, _] = f.shape;
        let e = e_step(
            EStepValues {
                q: &f.q,
                preference: &f.preference,
                temperature_column: &f.columns,
                shape: [n, b, k],
                scalarized_bound: f.scalarized,
                weighted: &vec![true; f.raw.temperature.len() / f.raw.support],
            },
            &f.raw,
        );
        let target = GaussianValues {
            mean: &f.target[0],
            stddev: &f.target[1],
        };
        let online = GaussianValues {
            mean: &f.online[0],
            stddev: &f.online[1],
        };
        let m = m_step(&e.weights, &f.samples, target, online, &f.raw, f.bounds);
        let s = stats(&e, &m, &f.raw);
        let all = [
            m.d_mean,
            m.d_stddev,
            e.temperature_grad,
            m.d_alpha_mean,
            m.d_alpha_stddev,
        ];
        (s, all)
    }

    /// One loss on fixed inputs, host against burn: values and every gradient.
    fn compare(scalarized: Option<f32>) {
        let f = fixture(scalarized);
        let (burn_stats, burn_grads) = burn_loss(&f);
        let (s, grads) = host_loss(&f);
        close("policy loss", &[s.policy_loss], &[burn_stats.policy_loss]);
        close(
            "temperature loss",
            &[s.temperature_loss],
            &[burn_stats.temperature_loss],
        );
        close("temperatures", &s.temperatures, &burn_stats.temperatures);
        close("kl mean", &[s.kl_mean], &[burn_stats.kl_mean]);
        let names = [
            "d mean",
            "d stddev",
            "d temperature",
            "d alpha mean",
            "d alpha stddev",
        ];
        for ((name, ours), theirs) in names.iter().zip(&grads).zip(&burn_grads) {
            close(name, ours, theirs);
        }
    }

    #[test]
    fn mo_mpo_values_and_gradients_agree_with_burn() {
        compare(None);
    }

    #[test]
    fn scalarized_values_and_gradients_agree_with_burn() {
        compare(Some(0.1));
    }

    /// An objective left out of the M-step adds nothing to `W`, and its temperature dual
    /// trains as before: the two objectives' weights alone sum to the full weights.
    #[test]
    fn an_unweighted_objective_adds_no_weights_and_keeps_its_dual() {
        let f = fixture(None);
        let [n, b, k, _, _] = f.shape;
        let run = |weighted: &[bool]| {
            e_step(
                EStepValues {
                    q: &f.q,
                    preference: &f.preference,
                    temperature_column: &f.columns,
                    shape: [n, b, k],
                    scalarized_bound: None,
                    weighted,
                },
                &f.raw,
            )
        };
        let (all, task, cost) = (run(&[true, true]), run(&[true, false]), run(&[false, true]));
        let sum: Vec<f32> = task
            .weights
            .iter()
            .zip(&cost.weights)
            .map(|(a, c)| a + c)
            .collect();
        assert_eq!(sum, all.weights);
        // Each objective's weights sum to 1 per state.
        for s in 0..b {
            let per_state: f32 = (0..n).map(|i| task.weights[i * b + s]).sum();
            assert!((per_state - 1.0).abs() < 1e-5, "{per_state}");
        }
        for e in [&task, &cost] {
            assert_eq!(e.temperature_loss, all.temperature_loss);
            assert_eq!(e.temperature_grad, all.temperature_grad);
        }
        assert_ne!(task.weights, all.weights);
    }
}
