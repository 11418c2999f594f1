//! Adam on parameter lists, each parameter's gradient clipped to a maximum L2 norm first: the
//! optimizer of the networks and the duals (β₁ 0.9, β₂ 0.999; the step `lr · m̂ / (√v̂ + ε)`
//! with the bias corrections folded into one factor and into ε).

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

    /// One step of size `lr` on `params` with `grads` (same order and sizes; each gradient is
    /// first scaled in place to at most the maximum norm).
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
        for g in grads.iter_mut() {
            let own = squares(g).sqrt();
            scale_to(g, own, self.max_norm);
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

/// Scales `g` by `max_norm / (norm + tiny)`, capped at 1: a gradient whose norm is `norm` ends
/// with a norm of at most `max_norm`.
fn scale_to(g: &mut [f32], norm: f32, max_norm: f32) {
    let coef = (max_norm / (norm + f32::MIN_POSITIVE)).min(1.0);
    g.iter_mut().for_each(|v| *v *= coef);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam's first step moves each value by `lr · g / (|g| + ε)` whatever the gradient's
    /// scale; a gradient above the norm is scaled down to it first, which the second step
    /// shows (checked with numpy over several steps in `tests/numpy_oracle.rs`).
    #[test]
    fn the_first_step_is_lr_times_the_sign_and_large_gradients_are_clipped() {
        let (lr, eps, max_norm) = (0.01, 1e-8, 1.0);
        let mut p = vec![vec![1.0f32, -2.0, 0.5]];
        let mut adam = Adam::new(&[3], eps, max_norm);
        let g = vec![0.3f32, -4.0, 0.0];
        adam.step(lr, vec![&mut p[0]], &mut [g.clone()]);
        for (after, (before, g)) in p[0].iter().zip([1.0f32, -2.0, 0.5].iter().zip(&g)) {
            let expected = before - lr as f32 * g / (g.abs() + eps);
            assert!((after - expected).abs() < 1e-6, "{after} vs {expected}");
        }
        // Clipping: the second step of the same gradient at 10× and at 1× agree once both
        // are clipped to norm 1 (4.01 and 40.1 exceed it).
        let mut big = Adam::new(&[3], eps, max_norm);
        let mut q = vec![vec![1.0f32, -2.0, 0.5]];
        let g10: Vec<f32> = g.iter().map(|v| v * 10.0).collect();
        big.step(lr, vec![&mut q[0]], &mut [g10.clone()]);
        big.step(lr, vec![&mut q[0]], &mut [g10]);
        adam.step(lr, vec![&mut p[0]], &mut [g]);
        assert_eq!(p, q);
    }
}
