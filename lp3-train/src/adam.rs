//! Adam on host parameter lists, with each parameter's gradient clipped to a maximum L2 norm
//! first: the optimizer the host learner (`host_learner`) steps its networks and duals with.
//! The same update as burn's `Adam` with `GradientClippingConfig::Norm` (β₁ 0.9, β₂ 0.999;
//! the step `lr · m̂ / (√v̂ + ε)` written as burn writes it), so the two learners train alike.

use serde::{Deserialize, Serialize};

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;

/// Adam's moments for one parameter list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    epsilon: f32,
    max_norm: f32,
    /// Steps taken.
    time: u32,
    first: Vec<Vec<f32>>,
    second: Vec<Vec<f32>>,
}

impl Adam {
    /// Zero moments for parameters of the given sizes.
    pub fn new(sizes: &[usize], epsilon: f32, max_norm: f32) -> Self {
        let zeros = || sizes.iter().map(|n| vec![0.0; *n]).collect();
        Adam {
            epsilon,
            max_norm,
            time: 0,
            first: zeros(),
            second: zeros(),
        }
    }

    /// Whether the moments fit a parameter list of these sizes.
    pub fn fits(&self, sizes: &[usize]) -> bool {
        self.first.len() == sizes.len() && self.first.iter().zip(sizes).all(|(m, n)| m.len() == *n)
    }

    /// One step of size `lr` on `params` with `grads` (same order and sizes; the gradients are
    /// clipped in place).
    pub fn step(&mut self, lr: f64, params: Vec<&mut [f32]>, grads: &mut [Vec<f32>]) {
        assert!(
            params.len() == grads.len() && params.len() == self.first.len(),
            "one gradient and one moment per parameter"
        );
        let lr = lr as f32;
        self.time += 1;
        let t = self.time as i32;
        let bias2 = (1.0 - BETA_2.powi(t)).sqrt();
        let factor = bias2 / (1.0 - BETA_1.powi(t));
        let eps = self.epsilon * bias2;
        for (((p, g), m), v) in params
            .into_iter()
            .zip(grads.iter_mut())
            .zip(&mut self.first)
            .zip(&mut self.second)
        {
            clip(g, self.max_norm);
            for (((p, g), m), v) in p.iter_mut().zip(g.iter()).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = *m * BETA_1 + g * (1.0 - BETA_1);
                *v = *v * BETA_2 + g * g * (1.0 - BETA_2);
                *p -= lr * (*m * factor / (v.sqrt() + eps));
            }
        }
    }
}

/// Scales `g` so its L2 norm is at most `max_norm` (`max_norm / (‖g‖ + tiny)`, capped at 1).
fn clip(g: &mut [f32], max_norm: f32) {
    let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt();
    let coef = (max_norm / (norm + f32::MIN_POSITIVE)).min(1.0);
    g.iter_mut().for_each(|v| *v *= coef);
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::{Module, Param};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Device, Tensor, TensorData};

    #[derive(Module, Debug)]
    struct Two {
        a: Param<Tensor<1>>,
        b: Param<Tensor<1>>,
    }

    fn host(t: Tensor<1>) -> Vec<f32> {
        t.into_data().as_slice::<f32>().unwrap().to_vec()
    }

    /// Three steps on a quadratic give burn's parameters, with one gradient clipped.
    #[test]
    fn steps_as_burn_adam_with_norm_clipping() {
        let device = Device::flex().autodiff();
        let t = |v: Vec<f32>| {
            Param::from_tensor(Tensor::<1>::from_data(
                TensorData::new(v.clone(), [v.len()]),
                &device,
            ))
        };
        let (a0, b0) = (vec![1.0, -2.0, 0.5], vec![3.0, 0.25]);
        let mut module = Two {
            a: t(a0.clone()),
            b: t(b0.clone()),
        }
        .train();
        let mut opt = AdamConfig::new()
            .with_epsilon(1e-6)
            .with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(
                1.5,
            )))
            .init();
        let (mut a, mut b) = (a0, b0);
        let mut adam = Adam::new(&[3, 2], 1e-6, 1.5);
        // loss = Σ c_i a_i² + Σ b_i³: gradients 2 c a and 3 b².
        let c = [0.5f32, 2.0, 1.0];
        for _ in 0..3 {
            let ct = Tensor::<1>::from_data(TensorData::new(c.to_vec(), [3]), &device);
            let loss = (module.a.val().powi_scalar(2) * ct).sum() + module.b.val().powi_scalar(3).sum();
            let grads = GradientsParams::from_grads(loss.backward(), &module);
            module = opt.step(0.1, module, grads);
            let mut g = vec![
                a.iter().zip(&c).map(|(a, c)| 2.0 * c * a).collect(),
                b.iter().map(|b| 3.0 * b * b).collect::<Vec<f32>>(),
            ];
            adam.step(0.1, vec![&mut a, &mut b], &mut g);
        }
        for (h, burn) in [(a, host(module.a.val())), (b, host(module.b.val()))] {
            for (x, y) in h.iter().zip(&burn) {
                assert!((x - y).abs() < 1e-6, "{h:?} against burn's {burn:?}");
            }
        }
    }
}
