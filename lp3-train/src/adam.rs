//! Adam on host parameter lists, with the gradients clipped to a maximum L2 norm first (each
//! parameter's own norm, or the list's global norm): the optimizer the host learner
//! (`host_learner`) steps its networks and duals with. With per-parameter clipping it is the
//! same update as burn's `Adam` with `GradientClippingConfig::Norm` (β₁ 0.9, β₂ 0.999; the step
//! `lr · m̂ / (√v̂ + ε)` written as burn writes it), so the two learners train alike.

use serde::{Deserialize, Serialize};

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;

/// Which norm a step's gradients are clipped by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clip {
    /// Each parameter tensor's gradient scaled to at most the maximum norm on its own (burn's
    /// `GradientClippingConfig::Norm`).
    EachParameter,
    /// All gradients of the list scaled by one factor, so that their joint L2 norm is at most
    /// the maximum (Acme's `clip_by_global_norm`).
    Global,
    /// Not clipped.
    Off,
}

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
    /// clipped in place by the `clip` rule).
    pub fn step(&mut self, lr: f64, clip: Clip, params: Vec<&mut [f32]>, grads: &mut [Vec<f32>]) {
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
        match clip {
            Clip::EachParameter => grads.iter_mut().for_each(|g| {
                let own = squares(g).sqrt();
                scale_to(g, own, self.max_norm)
            }),
            Clip::Global => {
                // The list's norm: each parameter's sum of squares, added in list order.
                let total = grads.iter().map(|g| squares(g)).sum::<f32>().sqrt();
                grads.iter_mut().for_each(|g| scale_to(g, total, self.max_norm));
            }
            Clip::Off => {}
        }
        for (((p, g), m), v) in params
            .into_iter()
            .zip(grads.iter_mut())
            .zip(&mut self.first)
            .zip(&mut self.second)
        {
            for (((p, g), m), v) in p.iter_mut().zip(g.iter()).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = *m * BETA_1 + g * (1.0 - BETA_1);
                *v = *v * BETA_2 + g * g * (1.0 - BETA_2);
                *p -= lr * (*m * factor / (v.sqrt() + eps));
            }
        }
    }
}

/// The sum of squares of `g` (its squared L2 norm).
fn squares(g: &[f32]) -> f32 {
    g.iter().map(|v| v * v).sum::<f32>()
}

/// Scales `g` by `max_norm / (norm + tiny)`, capped at 1: a gradient whose norm (its own, or
/// its list's) is `norm` ends with a norm of at most `max_norm`.
fn scale_to(g: &mut [f32], norm: f32, max_norm: f32) {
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
            adam.step(0.1, Clip::EachParameter, vec![&mut a, &mut b], &mut g);
        }
        for (h, burn) in [(a, host(module.a.val())), (b, host(module.b.val()))] {
            for (x, y) in h.iter().zip(&burn) {
                assert!((x - y).abs() < 1e-6, "{h:?} against burn's {burn:?}");
            }
        }
    }

    /// Global clipping scales every gradient by the list's norm; each-parameter clipping only
    /// the one over the limit; off leaves both.
    #[test]
    fn global_clipping_scales_the_list_by_one_factor() {
        let first_step = |clip| {
            let (mut a, mut b) = (vec![0.0f32; 2], vec![0.0f32; 1]);
            // Norms 5 and 1, joint norm √26; limit 2.
            let mut g = vec![vec![3.0, 4.0], vec![1.0]];
            let mut adam = Adam::new(&[2, 1], 1e-8, 2.0);
            adam.step(0.1, clip, vec![&mut a, &mut b], &mut g);
            g
        };
        let global = first_step(Clip::Global);
        let k = 2.0 / 26f32.sqrt();
        for (x, y) in global.concat().iter().zip([3.0 * k, 4.0 * k, k]) {
            assert!((x - y).abs() < 1e-6, "{global:?}");
        }
        let each = first_step(Clip::EachParameter);
        assert!((each[0][0] - 1.2).abs() < 1e-6 && (each[0][1] - 1.6).abs() < 1e-6);
        assert_eq!(each[1], vec![1.0]);
        assert_eq!(first_step(Clip::Off), vec![vec![3.0, 4.0], vec![1.0]]);
    }
}
