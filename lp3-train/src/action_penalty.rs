//! Action penalization (`action_penalty`): the E-step objective that MO-MPO's authors added to
//! keep a Gaussian policy's samples inside the action box (Acme's MPO calls it action
//! penalization). The environment clips every action, so without it nothing stops a policy's
//! mean from drifting past the bounds, where the critic sees no difference between actions.
//!
//! Each sampled action `a` scores `c(a) = −‖a − clip(a)‖₂`: 0 inside the box, falling with the
//! distance outside it. This is computed directly, not learned by a critic. The score gets its
//! own E-step, with its own temperature η_p and KL bound `epsilon_penalty`, exactly as an
//! objective's Q values do (`docs/algorithms.md` §3.1). Its weights are added to the objectives'
//! weights before the M-step; its dual is added to the temperature loss.

use crate::adam::{Adam, Clip};
use crate::mompo_host::{positive, sigmoid, tempered};
use serde::{Deserialize, Serialize};

/// `c(a) = −‖a − clip(a, low, high)‖₂` of each sample of `samples` (`[N, B, A]` row-major):
/// `[N, B]`.
pub fn out_of_bounds_cost(samples: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    samples
        .chunks_exact(low.len())
        .map(|a| {
            let squares: f32 = a
                .iter()
                .zip(low.iter().zip(high))
                .map(|(v, (lo, hi))| {
                    let d = v - v.clamp(*lo, *hi);
                    d * d
                })
                .sum();
            -squares.sqrt()
        })
        .collect()
}

/// The penalty's E-step over a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct PenaltyEStep {
    /// Each state's weights over its samples, `[N, B]`, to add to the objectives' weights.
    pub weights: Vec<f32>,
    /// `L_ηp = mean_b ηp (ε_p + logsumexp_i(c_i / ηp) − ln N)`.
    pub loss: f32,
    /// `d L_ηp / d raw ηp`.
    pub grad_raw: f32,
}

/// The E-step on the scores `cost` (`[N, B]`) at KL bound `epsilon` and the raw temperature
/// `raw` (`ηp = softplus(raw) + 1e-8`).
pub fn e_step(cost: &[f32], n: usize, b: usize, epsilon: f32, raw: f32) -> PenaltyEStep {
    let mut weights = vec![0.0f32; n * b];
    let mut loss = 0.0f32;
    let mut d_eta = 0.0f32;
    let mut c = vec![0.0f32; n];
    let mut w = vec![0.0f32; n];
    for s in 0..b {
        for (i, c) in c.iter_mut().enumerate() {
            *c = cost[i * b + s];
        }
        let t = tempered(&c, epsilon, raw, &mut w);
        for (i, w) in w.iter().enumerate() {
            weights[i * b + s] = *w;
        }
        loss += t.loss;
        d_eta += t.d_eta;
    }
    PenaltyEStep {
        weights,
        loss: loss / b as f32,
        grad_raw: d_eta / b as f32 * sigmoid(raw),
    }
}

/// The penalty's temperature (raw, one value) and its Adam state: part of the learner's state,
/// saved in checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionPenalty {
    /// The raw temperature, one value.
    pub raw_temperature: Vec<f32>,
    /// The KL bound ε_p.
    pub epsilon: f32,
    adam: Adam,
}

impl ActionPenalty {
    /// A fresh penalty at the raw temperature `init` (the objectives' initial raw temperature)
    /// with bound `epsilon`; `adam_epsilon` and `max_norm` as the other duals' optimizer.
    pub fn new(init: f32, epsilon: f32, adam_epsilon: f32, max_norm: f32) -> Self {
        ActionPenalty {
            raw_temperature: vec![init],
            epsilon,
            adam: Adam::new(&[1], adam_epsilon, max_norm),
        }
    }

    /// `ηp`.
    pub fn temperature(&self) -> f32 {
        positive(self.raw_temperature[0])
    }

    /// The E-step on `samples` (`[N, B, A]`, unclipped) at the current temperature.
    pub fn e_step(&self, samples: &[f32], n: usize, low: &[f32], high: &[f32]) -> PenaltyEStep {
        let cost = out_of_bounds_cost(samples, low, high);
        e_step(&cost, n, cost.len() / n, self.epsilon, self.raw_temperature[0])
    }

    /// One Adam step of the temperature on the E-step's gradient.
    pub fn step(&mut self, e: &PenaltyEStep, lr: f64, clip: Clip) {
        let mut grads = [vec![e.grad_raw]];
        self.adam
            .step(lr, clip, vec![self.raw_temperature.as_mut_slice()], &mut grads);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_the_box_costs_nothing_and_outside_the_distance() {
        // N = 1, B = 3, A = 2; box [-1, 1] x [0, 2].
        let samples = [0.5, 1.0, 1.0, 3.0, -4.0, -4.0];
        let cost = out_of_bounds_cost(&samples, &[-1.0, 0.0], &[1.0, 2.0]);
        assert_eq!(cost, vec![0.0, -1.0, -5.0]);
    }

    /// Written out for one state of three samples: weights softmax(c/η), loss and gradient
    /// from the closed forms, and the gradient against a central difference of the loss.
    #[test]
    fn the_e_step_matches_its_closed_form_and_its_finite_difference() {
        let cost = [0.0, -0.5, -2.0];
        let (eps, raw) = (1e-3f32, 0.3f32);
        let e = e_step(&cost, 3, 1, eps, raw);
        let eta = (1.0 + raw.exp()).ln() + 1e-8;
        let z: f32 = cost.iter().map(|c| (c / eta).exp()).sum();
        for (w, c) in e.weights.iter().zip(cost) {
            assert!((w - (c / eta).exp() / z).abs() < 1e-6);
        }
        let loss = |raw: f32| {
            let eta = (1.0f64 + (raw as f64).exp()).ln();
            let lse = cost.iter().map(|c| (*c as f64 / eta).exp()).sum::<f64>().ln();
            eta * (eps as f64 + lse - 3f64.ln())
        };
        assert!((e.loss as f64 - loss(raw)).abs() < 1e-5);
        let h = 1e-3f32;
        let numeric = (loss(raw + h) - loss(raw - h)) / (2.0 * h as f64);
        assert!(
            (e.grad_raw as f64 - numeric).abs() < 1e-3,
            "{} vs {numeric}",
            e.grad_raw
        );
    }

    /// Two states are independent: each column of weights sums to one, and a state whose
    /// samples all lie inside the box weighs them evenly.
    #[test]
    fn each_state_is_normalized_on_its_own() {
        // N = 2, B = 2, A = 1: state 0 inside (0.2, -0.3), state 1 one sample outside.
        let samples = [0.2, 1.0, -0.3, 3.0];
        let p = ActionPenalty::new(1.0, 1e-3, 1e-8, 40.0);
        let e = p.e_step(&samples, 2, &[-1.0], &[1.0]);
        assert_eq!((e.weights[0], e.weights[2]), (0.5, 0.5));
        assert!((e.weights[1] + e.weights[3] - 1.0).abs() < 1e-6);
        assert!(e.weights[1] > e.weights[3], "the sample inside weighs more");
    }

    /// A temperature step moves η against its gradient's sign.
    #[test]
    fn a_step_descends_the_dual() {
        let mut p = ActionPenalty::new(1.0, 1e-3, 1e-8, 40.0);
        let e = p.e_step(&[0.0, 3.0, 0.5, -2.5], 2, &[-1.0], &[1.0]);
        let before = p.raw_temperature[0];
        p.step(&e, 0.01, Clip::EachParameter);
        assert_eq!((p.raw_temperature[0] - before).signum(), -e.grad_raw.signum());
    }
}
