//! Gradients of the networks ([`super`]): a forward pass that keeps what the backward pass
//! needs (a tape), and the backward pass itself, layer by layer, on the same matrix products
//! and vectorized activations; no autodiff graph is built per update. Checked against numpy's
//! finite differences in `tests/numpy_oracle.rs`.
//!
//! Parameters are listed in one fixed order, [`parameters`](Policy::parameters): the
//! first linear layer's weights and biases, the layer norm's γ and β, each further layer's
//! weights and biases, then the head's. Gradients come back in the same order.

use crate::learner::gemm::{gemm, View};
use crate::learner::networks::{
    dot, elu_in_place, row_statistics, split_rows, sum, tanh, Critic, Linear, Policy, Torso,
};
use crate::learner::simd::avx2_dispatch;

/// Gradients in the order of the network's parameter list.
pub type Grads = Vec<Vec<f32>>;

/// What a torso's forward pass keeps: its input, the normalized first layer and each row's
/// inverse standard deviation, and every activation output (tanh, then each ELU).
#[derive(Debug)]
pub struct TorsoTape {
    rows: usize,
    input: Vec<f32>,
    normed: Vec<f32>,
    inv: Vec<f32>,
    outputs: Vec<Vec<f32>>,
}

impl TorsoTape {
    /// The torso's output `[rows, width]`.
    pub fn output(&self) -> &[f32] {
        self.outputs.last().expect("a torso has a layer")
    }
}

impl Linear {
    fn parameters(&mut self) -> [&mut [f32]; 2] {
        [&mut self.weights, &mut self.bias]
    }

    fn sizes(&self) -> [usize; 2] {
        [self.weights.len(), self.bias.len()]
    }

    /// Adds `xᵀ dz` and the column sums of `dz` to `dw` and `db`; returns `dz Wᵀ` if asked.
    /// The two products split over `threads`: `xᵀ dz` by rows of the result (input units),
    /// `dz Wᵀ` by batch rows, so each element is computed as without the split.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        x: &[f32],
        dz: &[f32],
        rows: usize,
        dw: &mut [f32],
        db: &mut [f32],
        dx: bool,
        threads: usize,
    ) -> Option<Vec<f32>> {
        let (i, o) = (self.input, self.output);
        let threads = Linear::threads_for(rows * i * o, threads);
        split_rows(dw, o, threads, |start, block| {
            let units = block.len() / o;
            let xt = View {
                values: &x[start..],
                row_stride: 1,
                col_stride: i,
            };
            gemm(xt, View::rows(dz, o), block, [units, rows, o]);
        });
        for row in dz.chunks_exact(o) {
            db.iter_mut().zip(row).for_each(|(b, g)| *b += g);
        }
        dx.then(|| {
            let mut out = vec![0.0; rows * i];
            split_rows(&mut out, i, threads, |start, block| {
                let len = block.len() / i;
                let dz = View::rows(&dz[start * o..], o);
                gemm(dz, View::transposed(&self.weights, o), block, [len, o, i]);
            });
            out
        })
    }
}

impl Torso {
    fn parameters(&mut self) -> Vec<&mut [f32]> {
        let [w, b] = self.first.parameters();
        let mut list: Vec<&mut [f32]> = vec![w, b, &mut self.gamma, &mut self.beta];
        for l in &mut self.rest {
            list.extend(l.parameters());
        }
        list
    }

    fn sizes(&self) -> Vec<usize> {
        let mut list = self.first.sizes().to_vec();
        list.extend([self.gamma.len(), self.beta.len()]);
        for l in &self.rest {
            list.extend(l.sizes());
        }
        list
    }

    /// The forward pass on `x` `[rows, input]`, keeping its tape.
    fn forward_taped(&self, x: &[f32], rows: usize, threads: usize) -> TorsoTape {
        let width = self.first.output;
        let z = self.first.forward_split(x, rows, threads);
        let mut normed = vec![0.0; z.len()];
        let mut inv = vec![0.0; rows];
        let mut h = vec![0.0; z.len()];
        layer_norm_tanh_taped(
            &z,
            width,
            [&self.gamma, &self.beta],
            [&mut normed, &mut inv, &mut h],
        );
        let mut outputs = vec![h];
        for l in &self.rest {
            let mut y = l.forward_split(outputs.last().expect("one output per layer"), rows, threads);
            elu_in_place(&mut y);
            outputs.push(y);
        }
        TorsoTape {
            rows,
            input: x.to_vec(),
            normed,
            inv,
            outputs,
        }
    }

    /// The gradients of the torso's parameters for the output gradient `dh` `[rows, width]`,
    /// written into `grads` (the torso's part of the parameter list, in its order).
    fn backward(&self, tape: &TorsoTape, mut dh: Vec<f32>, grads: &mut [Vec<f32>], threads: usize) {
        let rows = tape.rows;
        for (i, l) in self.rest.iter().enumerate().rev() {
            // ELU's derivative from its output: 1 above zero, e^z = y + 1 below.
            elu_backward(&mut dh, &tape.outputs[i + 1]);
            let (dw, db) = pair(&mut grads[4 + 2 * i..6 + 2 * i]);
            dh = l
                .backward(&tape.outputs[i], &dh, rows, dw, db, true, threads)
                .expect("asked for dx");
        }
        let mut dn = vec![0.0; dh.len()];
        let (dgamma, dbeta) = pair(&mut grads[2..4]);
        let tape_rows = [&tape.normed[..], &tape.inv, &tape.outputs[0]];
        layer_norm_tanh_backward(&mut dh, &mut dn, tape_rows, &self.gamma, [dgamma, dbeta]);
        let (dw, db) = pair(&mut grads[0..2]);
        self.first
            .backward(&tape.input, &dn, rows, dw, db, false, threads);
    }
}

avx2_dispatch! {
    /// The first layer's layer norm and tanh, keeping the tape: for pre-activations `z`
    /// (rows of `width`), writes the normalized values, each row's inverse standard deviation
    /// and `tanh(n·γ + β)`, as [`Torso::forward_taped`] needs them.
    fn layer_norm_tanh_taped(z: &[f32], width: usize, affine: [&[f32]; 2], tape: [&mut [f32]; 3]) {
        let ([gamma, beta], [normed, inv, h]) = (affine, tape);
        for (((row, n_row), r), h_row) in z
            .chunks_exact(width)
            .zip(normed.chunks_exact_mut(width))
            .zip(inv.iter_mut())
            .zip(h.chunks_exact_mut(width))
        {
            let (mean, inv) = row_statistics(row);
            *r = inv;
            for c in 0..width {
                let n = (row[c] - mean) * *r;
                n_row[c] = n;
                h_row[c] = tanh(n * gamma[c] + beta[c]);
            }
        }
    }
}

avx2_dispatch! {
    /// `dh ·= ELU'(z)`, the derivative from ELU's output `y`: 1 above zero, `e^z = y + 1`
    /// below.
    fn elu_backward(dh: &mut [f32], y: &[f32]) {
        dh.iter_mut()
            .zip(y)
            .for_each(|(d, y)| *d *= if *y > 0.0 { 1.0 } else { y + 1.0 });
    }
}

avx2_dispatch! {
    /// Back through tanh, the affine map and the layer norm of the first layer: from the
    /// gradient `dh` at tanh's output and the tape (normalized values, inverse standard
    /// deviations, tanh outputs), adds to `dγ`, `dβ` and writes the pre-activation gradient
    /// into `dn` (`dh` is overwritten with the gradient before tanh).
    fn layer_norm_tanh_backward(
        dh: &mut [f32],
        dn: &mut [f32],
        tape: [&[f32]; 3],
        gamma: &[f32],
        d_affine: [&mut [f32]; 2],
    ) {
        let ([normed, inv, h0], [dgamma, dbeta]) = (tape, d_affine);
        let width = gamma.len();
        // tanh, then the affine map: du = dh (1 − h²); dγ = Σ du·n, dβ = Σ du, dn = du γ.
        for ((du_row, n_row), (h_row, dn_row)) in dh
            .chunks_exact_mut(width)
            .zip(normed.chunks_exact(width))
            .zip(h0.chunks_exact(width).zip(dn.chunks_exact_mut(width)))
        {
            for c in 0..width {
                let du = du_row[c] * (1.0 - h_row[c] * h_row[c]);
                du_row[c] = du;
                dgamma[c] += du * n_row[c];
                dbeta[c] += du;
                dn_row[c] = du * gamma[c];
            }
        }
        // Layer norm: dz = inv · (dn − mean(dn) − n · mean(dn · n)) per row.
        for ((dn_row, n_row), r) in dn.chunks_exact_mut(width).zip(normed.chunks_exact(width)).zip(inv) {
            let mean_dn = sum(dn_row) / width as f32;
            let mean_dnn = dot(dn_row, n_row) / width as f32;
            for (d, n) in dn_row.iter_mut().zip(n_row) {
                *d = r * (*d - mean_dn - n * mean_dnn);
            }
        }
    }
}

/// The two gradients of a linear layer from a slice of two.
fn pair(grads: &mut [Vec<f32>]) -> (&mut [f32], &mut [f32]) {
    let (w, b) = grads.split_at_mut(1);
    (&mut w[0], &mut b[0])
}

/// Zeroed gradients of the given sizes.
fn zeros(sizes: &[usize]) -> Grads {
    sizes.iter().map(|n| vec![0.0; *n]).collect()
}

/// The parameter list of a network of `torso` and `head`, in the documented order.
fn network_parameters<'a>(torso: &'a mut Torso, head: &'a mut Linear) -> Vec<&'a mut [f32]> {
    let mut list = torso.parameters();
    list.extend(head.parameters());
    list
}

/// The parameter sizes of a network of `torso` and `head`, in the same order.
fn network_sizes(torso: &Torso, head: &Linear) -> Vec<usize> {
    let mut list = torso.sizes();
    list.extend(head.sizes());
    list
}

/// The gradients of a network of `torso` and `head` for the head's output gradient `d_out`.
fn network_backward(torso: &Torso, head: &Linear, tape: &TorsoTape, d_out: &[f32], threads: usize) -> Grads {
    let mut grads = zeros(&network_sizes(torso, head));
    let n = grads.len();
    let (torso_grads, head_grads) = grads.split_at_mut(n - 2);
    let (dw, db) = pair(head_grads);
    let dh = head
        .backward(tape.output(), d_out, tape.rows, dw, db, true, threads)
        .expect("asked for dx");
    torso.backward(tape, dh, torso_grads, threads);
    grads
}

/// What the policy's forward pass keeps: the torso's tape and the head's outputs.
#[derive(Debug)]
pub struct PolicyTape {
    torso: TorsoTape,
    head_out: Vec<f32>,
}

impl Policy {
    /// The parameters, in the documented order.
    pub fn parameters(&mut self) -> Vec<&mut [f32]> {
        network_parameters(&mut self.torso, &mut self.head)
    }

    /// The length of each parameter, in the same order.
    pub fn sizes(&self) -> Vec<usize> {
        network_sizes(&self.torso, &self.head)
    }

    /// (means, standard deviations) `[rows, A]` as [`Policy::forward`], with the tape.
    pub fn forward_taped(&self, x: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>, PolicyTape) {
        let torso = self.torso.forward_taped(x, rows, 1);
        let head_out = self.head.forward(torso.output(), rows);
        let (mean, std) = self.gaussian(&head_out);
        (mean, std, PolicyTape { torso, head_out })
    }

    /// The parameters' gradients for the gradients of the means and standard deviations.
    pub fn backward(&self, tape: &PolicyTape, d_mean: &[f32], d_std: &[f32]) -> Grads {
        let a = self.action_dim;
        let mut d_out = Vec::with_capacity(tape.head_out.len());
        for ((out, dm), ds) in tape
            .head_out
            .chunks_exact(2 * a)
            .zip(d_mean.chunks_exact(a))
            .zip(d_std.chunks_exact(a))
        {
            d_out.extend_from_slice(dm);
            // d softplus(s) / ds = sigmoid(s).
            d_out.extend(
                ds.iter()
                    .zip(&out[a..])
                    .map(|(d, s)| d * self.unit / (1.0 + (-s).exp())),
            );
        }
        network_backward(&self.torso, &self.head, &tape.torso, &d_out, 1)
    }
}

impl Critic {
    /// The parameters, in the documented order.
    pub fn parameters(&mut self) -> Vec<&mut [f32]> {
        network_parameters(&mut self.torso, &mut self.head)
    }

    /// The length of each parameter, in the same order.
    pub fn sizes(&self) -> Vec<usize> {
        network_sizes(&self.torso, &self.head)
    }

    /// Logits `[rows, K·Z]` for critic input rows `x` `[rows, O + A + P]`, with the tape.
    /// The products split over `threads`; the results do not depend on it.
    pub fn logits_taped(&self, x: &[f32], rows: usize, threads: usize) -> (Vec<f32>, TorsoTape) {
        let torso = self.torso.forward_taped(x, rows, threads);
        (self.head.forward_split(torso.output(), rows, threads), torso)
    }

    /// The parameters' gradients for the logits' gradient `d_logits` `[rows, K·Z]`.
    /// The products split over `threads`; the results do not depend on it.
    pub fn backward(&self, tape: &TorsoTape, d_logits: &[f32], threads: usize) -> Grads {
        network_backward(&self.torso, &self.head, tape, d_logits, threads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn values(len: usize, seed: f32) -> Vec<f32> {
        (0..len).map(|i| (i as f32 * seed).sin() * 1.5).collect()
    }

    /// The critic's taped forward and its backward give the same bits on any thread count
    /// (their values are checked against numpy's finite differences in
    /// `tests/numpy_oracle.rs`).
    #[test]
    fn the_critic_gradients_do_not_depend_on_the_thread_count() {
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(3);
        // 256 rows of a 128-wide layer: large enough for the products to split over threads.
        let (d, k, z, b) = (7, 2, 11, 256);
        let hc = Critic::init(d, &[128, 128], [4, 2], vec![vec![0.0; z]; k], &mut rng);
        assert!(b * 128 * 128 >= crate::learner::networks::SPLIT_MACS);
        let x = values(b * d, 0.29);
        let w = values(b * k * z, 0.07);
        let (logits, tape) = hc.logits_taped(&x, b, 1);
        let grads = hc.backward(&tape, &w, 1);
        for threads in [2, 3, 7] {
            let (split_logits, split_tape) = hc.logits_taped(&x, b, threads);
            assert!(split_logits == logits, "{threads} threads: other logits");
            assert!(
                hc.backward(&split_tape, &w, threads) == grads,
                "{threads} threads: other gradients"
            );
        }
    }
}
