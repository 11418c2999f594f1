//! The policy and the critic (Acme's shapes: a first layer with LayerNorm and tanh, then ELU
//! layers, then a linear head), their initializer and their forward passes; the gradients are
//! in [`backward`]. Matrix products run on [`crate::learner::gemm`]; the activations (tanh, ELU,
//! the atoms' softmax) on branch-free polynomial approximations that the compiler vectorizes
//! ([`crate::learner::simd`]).
//!
//! The approximations are for training only: an exported policy is evaluated by lp3-runtime
//! with libm's exact semantics. Their accuracy is checked below (exp within 3 ulp; tanh and ELU
//! within 3e-7 absolute).

pub mod backward;

use crate::learner::gemm::{count_multiply_adds, gemm, multiply_adds, View};
use crate::learner::simd::avx2_dispatch;
use rand::Rng;

/// Smallest standard deviation of the policy.
pub const MIN_SCALE: f32 = 1e-6;

/// Products smaller than this many multiply-adds run on one thread (measured: splitting the
/// control defaults' critic step, 128 rows of 128-wide layers, took its phase from 1.48 ms to
/// 2.20 ms on two threads).
pub(crate) const SPLIT_MACS: usize = 1 << 22;

/// Rows per block of the E-step's and Q̄'s critic forwards ([`split_cached_rows`]): 256 rows of
/// a 512-wide layer are 512 KiB of activations, which stay in a core's L2 cache from one layer
/// to the next.
const CACHE_ROWS: usize = 256;

/// `y = x W + b` for row-major `x` `[R, input]`, `W` `[input, output]`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct Linear {
    pub input: usize,
    pub output: usize,
    pub weights: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Linear {
    /// A layer drawn as PyTorch's default linear layer is: weights and biases
    /// uniform in `±1/√input`.
    pub(crate) fn init(input: usize, output: usize, rng: &mut impl Rng) -> Self {
        let bound = 1.0 / (input as f32).sqrt();
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
        let weights = draw(input * output);
        let bias = draw(output);
        Linear {
            input,
            output,
            weights,
            bias,
        }
    }

    /// The rows `rows` of the weights (in that order) as a layer of their own, without bias.
    fn select_rows(&self, rows: impl Iterator<Item = usize>) -> Linear {
        let mut weights = Vec::new();
        let mut input = 0;
        for r in rows {
            weights.extend_from_slice(&self.weights[r * self.output..(r + 1) * self.output]);
            input += 1;
        }
        Linear {
            input,
            output: self.output,
            weights,
            bias: vec![0.0; self.output],
        }
    }

    /// The threads worth using for a product of `macs` multiply-adds: one below
    /// [`SPLIT_MACS`], where starting a thread (about 40 µs here) costs more than it saves.
    pub(crate) fn threads_for(macs: usize, threads: usize) -> usize {
        if macs < SPLIT_MACS {
            1
        } else {
            threads
        }
    }

    /// [`Linear::forward`] with the rows split over `threads` (same bits).
    pub(crate) fn forward_split(&self, x: &[f32], rows: usize, threads: usize) -> Vec<f32> {
        let threads = Linear::threads_for(rows * self.input * self.output, threads);
        let mut out = Vec::with_capacity(rows * self.output);
        for _ in 0..rows {
            out.extend_from_slice(&self.bias);
        }
        let (i, o) = (self.input, self.output);
        split_rows(&mut out, o, threads, |start, block| {
            let len = block.len() / o;
            gemm(
                View::rows(&x[start * i..], i),
                View::rows(&self.weights, o),
                block,
                [len, i, o],
            );
        });
        out
    }

    /// `x W + b` for `rows` rows of `x`.
    pub(crate) fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(rows * self.output);
        for _ in 0..rows {
            out.extend_from_slice(&self.bias);
        }
        sgemm_accumulate(x, &self.weights, &mut out, rows, self.input, self.output);
        out
    }
}

/// `c += a b` for row-major `a` `[m, k]`, `b` `[k, n]`, `c` `[m, n]`.
fn sgemm_accumulate(a: &[f32], b: &[f32], c: &mut [f32], m: usize, k: usize, n: usize) {
    gemm(View::rows(a, k), View::rows(b, n), c, [m, k, n]);
}

/// Lanes of the fixed-order reductions below.
const LANES: usize = 8;

/// `Σ f(i)` for `i < len` in a fixed order that vectorizes: lane `l` adds the terms
/// `l, l + 8, …` in sequence, then the lanes are added pairwise (0+4, 1+5, …), and the tail
/// last. A plain left-to-right float sum cannot be vectorized (each addition waits for the one
/// before); this one is as deterministic, whatever the thread or the run.
#[inline(always)]
pub(crate) fn lane_sum(len: usize, f: impl Fn(usize) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let body = len - len % LANES;
    for start in (0..body).step_by(LANES) {
        for (l, a) in acc.iter_mut().enumerate() {
            *a += f(start + l);
        }
    }
    let mut width = LANES / 2;
    while width > 0 {
        for l in 0..width {
            acc[l] += acc[l + width];
        }
        width /= 2;
    }
    (body..len).fold(acc[0], |total, i| total + f(i))
}

/// `Σ v` in [`lane_sum`]'s order.
#[inline(always)]
pub(crate) fn sum(v: &[f32]) -> f32 {
    lane_sum(v.len(), |i| v[i])
}

/// `Σ a·b` in [`lane_sum`]'s order.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let len = a.len().min(b.len());
    lane_sum(len, |i| a[i] * b[i])
}

/// The largest value (`-inf` for none), in lanes like [`lane_sum`].
#[inline(always)]
pub(crate) fn max(v: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let mut chunks = v.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a = if *x > *a { *x } else { *a };
        }
    }
    let larger = |a: f32, x: f32| if x > a { x } else { a };
    let lanes = acc.iter().copied().fold(f32::NEG_INFINITY, larger);
    chunks.remainder().iter().copied().fold(lanes, larger)
}

/// `e^x`, branch-free (vectorizable): `x = n ln 2 + r`, `e^r` by a degree-6 polynomial on
/// |r| ≤ ln 2 / 2, `2^n` through the exponent bits. Inputs are clamped to [−87.3, 88.3].
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Rounding to nearest by the 1.5·2^23 trick (no `round` call, so SSE2 vectorizes it).
    const SHIFT: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.3);
    let shifted = x * LOG2E + SHIFT;
    let n = shifted - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    // 2^n from the integer n held in the low bits of `shifted` (its exponent is SHIFT's):
    // integer arithmetic only, as `n as i32` would be a saturating, per-lane conversion.
    let biased = shifted.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(127);
    let scale = f32::from_bits(biased << 23);
    p * scale
}

/// `tanh x = 1 − 2 / (e^{2x} + 1)`, with [`exp`].
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// `x > 0 ? x : e^x − 1`, with [`exp`].
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    let negative = exp(x.min(0.0)) - 1.0;
    if x > 0.0 {
        x
    } else {
        negative
    }
}

/// A layer-norm row's mean and inverse standard deviation (biased variance, `eps` 1e-5, as
/// the runtime), in [`lane_sum`]'s order.
#[inline(always)]
pub(crate) fn row_statistics(row: &[f32]) -> (f32, f32) {
    let width = row.len();
    let mean = sum(row) / width as f32;
    let var = lane_sum(width, |i| (row[i] - mean) * (row[i] - mean)) / width as f32;
    (mean, 1.0 / (var + 1e-5).sqrt())
}

avx2_dispatch! {
    /// Layer norm over each row of `x` (`width` values; biased variance, `eps` 1e-5),
    /// the affine map, then tanh.
    fn layer_norm_tanh(x: &mut [f32], width: usize, gamma: &[f32], beta: &[f32]) {
        for row in x.chunks_exact_mut(width) {
            let (mean, inv) = row_statistics(row);
            for ((v, g), b) in row.iter_mut().zip(gamma).zip(beta) {
                *v = tanh((*v - mean) * inv * g + b);
            }
        }
    }
}

avx2_dispatch! {
    /// ELU of every value of `v`.
    pub(crate) fn elu_in_place(v: &mut [f32]) {
        v.iter_mut().for_each(|x| *x = elu(*x));
    }
}

avx2_dispatch! {
    /// The softmax of each `z` consecutive values of `v`, in place.
    fn softmax_rows(v: &mut [f32], z: usize) {
        v.chunks_exact_mut(z).for_each(softmax_in_place);
    }
}

avx2_dispatch! {
    /// Expected Q of each head of `logits` `[rows, K·Z]` into `out` `[rows, K]`, head `k`
    /// on `atoms[k]` (overwrites `logits` with exponentials).
    fn softmax_means(logits: &mut [f32], atoms: &[Vec<f32>], out: &mut [f32]) {
        // Σ softmax(logits)_z · atoms_z without normalizing each probability: each head
        // shifted by its largest logit, one exponential pass over the whole block (no
        // per-head remainder loop), then each head's dot with its atoms over its sum.
        let z = atoms[0].len();
        logits.chunks_exact_mut(z).for_each(|head| {
            let peak = max(head);
            head.iter_mut().for_each(|x| *x -= peak);
        });
        logits.iter_mut().for_each(|x| *x = exp(*x));
        for ((i, head), q) in logits.chunks_exact(z).enumerate().zip(out.iter_mut()) {
            *q = dot(head, &atoms[i % atoms.len()]) / sum(head);
        }
    }
}

/// [`Torso`] on the host.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct Torso {
    pub first: Linear,
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub rest: Vec<Linear>,
}

impl Torso {
    /// A torso from `input` through the `hidden` widths (LayerNorm's scale 1, shift 0).
    pub(crate) fn init(input: usize, hidden: &[usize], rng: &mut impl Rng) -> Self {
        let first = Linear::init(input, hidden[0], rng);
        let rest = hidden.windows(2).map(|w| Linear::init(w[0], w[1], rng)).collect();
        Torso {
            first,
            gamma: vec![1.0; hidden[0]],
            beta: vec![0.0; hidden[0]],
            rest,
        }
    }

    /// The layers after the first linear one, on its output `h` `[rows, width]`.
    fn after_first(&self, mut h: Vec<f32>, rows: usize) -> Vec<f32> {
        layer_norm_tanh(&mut h, self.first.output, &self.gamma, &self.beta);
        for l in &self.rest {
            h = l.forward(&h, rows);
            elu_in_place(&mut h);
        }
        h
    }
}

/// The policy on the host.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Policy {
    pub(crate) torso: Torso,
    pub(crate) head: Linear,
    pub(crate) action_dim: usize,
    /// `init_scale / softplus(0)`: the standard deviation's scale.
    pub(crate) unit: f32,
}

impl Policy {
    /// π(a|s,ε) for `input` features through the `hidden` widths, `action_dim` actions, with
    /// Acme's scale head: `std = softplus(raw) · init_scale / softplus(0) + MIN_SCALE`.
    pub fn init(
        input: usize,
        hidden: &[usize],
        action_dim: usize,
        init_scale: f32,
        rng: &mut impl Rng,
    ) -> Self {
        let torso = Torso::init(input, hidden, rng);
        let head = Linear::init(*hidden.last().expect("validated non-empty"), 2 * action_dim, rng);
        Policy {
            torso,
            head,
            action_dim,
            unit: init_scale / std::f32::consts::LN_2,
        }
    }

    /// [`Policy::forward`] with the rows split over `threads` (same bits).
    pub fn forward_split(&self, x: &[f32], rows: usize, threads: usize) -> (Vec<f32>, Vec<f32>) {
        let (width, d) = (2 * self.action_dim, self.torso.first.input);
        let mut out = vec![0.0; rows * width];
        split_rows(&mut out, width, threads, |start, block| {
            let len = block.len() / width;
            block.copy_from_slice(&self.head_outputs(&x[start * d..(start + len) * d], len));
        });
        self.gaussian(&out)
    }

    /// (means, standard deviations), each `[rows, A]`, for input rows `x` `[rows, O + P]`.
    pub fn forward(&self, x: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>) {
        self.gaussian(&self.head_outputs(x, rows))
    }

    /// The head's outputs `[rows, 2A]` (means, then raw scales) for input rows `x`.
    fn head_outputs(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let h = self.torso.after_first(self.torso.first.forward(x, rows), rows);
        self.head.forward(&h, rows)
    }

    /// (means, standard deviations) from the head's outputs `[rows, 2A]`:
    /// `std = softplus(raw) · unit + MIN_SCALE`.
    pub(crate) fn gaussian(&self, out: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let a = self.action_dim;
        let rows = out.len() / (2 * a);
        let mut mean = Vec::with_capacity(rows * a);
        let mut std = Vec::with_capacity(rows * a);
        for row in out.chunks_exact(2 * a) {
            mean.extend_from_slice(&row[..a]);
            std.extend(row[a..].iter().map(|s| softplus(*s) * self.unit + MIN_SCALE));
        }
        (mean, std)
    }
}

pub(crate) fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// The critic on the host, returning expected Q per objective.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Critic {
    pub(crate) torso: Torso,
    pub(crate) head: Linear,
    /// The first layer's rows for the state part (`[obs, features]`) and the action part.
    state_part: Linear,
    action_part: Linear,
    pub(crate) objectives: usize,
    pub(crate) atoms: Vec<Vec<f32>>,
    obs_dim: usize,
}

impl Critic {
    /// Q_k(s,a,ε) for inputs `[obs (obs_dim), action (action_dim), features]` (`input` in all)
    /// through the `hidden` widths: one categorical distribution over each objective's `atoms`.
    pub fn init(
        input: usize,
        hidden: &[usize],
        [obs_dim, action_dim]: [usize; 2],
        atoms: Vec<Vec<f32>>,
        rng: &mut impl Rng,
    ) -> Self {
        let torso = Torso::init(input, hidden, rng);
        let z = atoms[0].len();
        let head = Linear::init(*hidden.last().expect("validated non-empty"), atoms.len() * z, rng);
        Critic::new(torso, head, [obs_dim, action_dim], atoms.len(), atoms)
    }

    /// A critic of `torso` and `head` for inputs `[obs (obs_dim), action (action_dim),
    /// features]`, with `objectives` heads of `atoms` each.
    pub(crate) fn new(
        torso: Torso,
        head: Linear,
        [obs_dim, action_dim]: [usize; 2],
        objectives: usize,
        atoms: Vec<Vec<f32>>,
    ) -> Self {
        let input = torso.first.input;
        let state_rows = (0..obs_dim).chain(obs_dim + action_dim..input);
        let state_part = torso.first.select_rows(state_rows);
        let action_part = torso.first.select_rows(obs_dim..obs_dim + action_dim);
        Critic {
            head,
            state_part,
            action_part,
            objectives,
            atoms,
            torso,
            obs_dim,
        }
    }

    /// A copy whose split first layer (the E-step's state and action parts) is rebuilt from
    /// the current weights: the copy a target network takes of the online one.
    pub(crate) fn snapshot(&self) -> Self {
        let action_dim = self.action_part.input;
        Critic::new(
            self.torso.clone(),
            self.head.clone(),
            [self.obs_dim, action_dim],
            self.objectives,
            self.atoms.clone(),
        )
    }

    /// Softmax probabilities `[rows, K, Z]` for critic input rows `x` `[rows, O + A + P]`.
    pub fn probabilities(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut logits = self.logits(x, rows);
        let z = self.atoms[0].len();
        softmax_rows(&mut logits, z);
        logits
    }

    /// Expected Q `[rows, K]` for critic input rows `x` `[rows, O + A + P]`, the rows split
    /// over `threads` as in [`Critic::expected_q_samples`] (same bits for any count).
    pub fn expected_q(&self, x: &[f32], rows: usize, threads: usize) -> Vec<f32> {
        let (k, d) = (self.objectives, self.torso.first.input);
        let mut q = vec![0.0; rows * k];
        split_cached_rows(&mut q, k, threads, |first, block| {
            let len = block.len() / k;
            let mut logits = self.logits(&x[first * d..(first + len) * d], len);
            self.means(&mut logits, block);
        });
        q
    }

    /// [`Critic::probabilities`] with the rows split over `threads` (same bits).
    pub fn probabilities_split(&self, x: &[f32], rows: usize, threads: usize) -> Vec<f32> {
        let (kz, d) = (self.head.output, self.torso.first.input);
        let mut probs = vec![0.0; rows * kz];
        split_rows(&mut probs, kz, threads, |start, out| {
            let len = out.len() / kz;
            out.copy_from_slice(&self.probabilities(&x[start * d..(start + len) * d], len));
        });
        probs
    }

    /// Logits `[rows, K·Z]` for critic input rows `x`.
    fn logits(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let h = self.torso.after_first(self.torso.first.forward(x, rows), rows);
        self.head.forward(&h, rows)
    }

    /// Expected Q `[N·B, K]` of `n` actions per state: `state` `[B, O + P]` (the policy input),
    /// `actions` `[N, B, A]`. The state part of the first layer is computed once per state; the
    /// rows are split into `threads` contiguous blocks evaluated in parallel. Each row's value
    /// does not depend on the split (unit-tested), so the thread count does not change results.
    pub fn expected_q_samples(
        &self,
        state: &[f32],
        actions: &[f32],
        n: usize,
        b: usize,
        threads: usize,
    ) -> Vec<f32> {
        let per_state = self.state_part.forward(state, b);
        let (rows, k, a) = (n * b, self.objectives, self.action_part.input);
        let mut q = vec![0.0; rows * k];
        split_cached_rows(&mut q, k, threads, |first, block| {
            let len = block.len() / k;
            let actions = &actions[first * a..(first + len) * a];
            self.q_rows(&per_state, actions, first, b, block);
        });
        q
    }

    /// Expected Q of the sample rows `start..start + actions.len() / A` into `out` `[rows, K]`.
    fn q_rows(&self, per_state: &[f32], actions: &[f32], start: usize, b: usize, out: &mut [f32]) {
        let rows = out.len() / self.objectives;
        let mut first = self.action_part.forward(actions, rows);
        let width = self.torso.first.output;
        for (i, row) in first.chunks_exact_mut(width).enumerate() {
            let j = (start + i) % b;
            let s = &per_state[j * width..(j + 1) * width];
            for ((v, s), bias) in row.iter_mut().zip(s).zip(&self.torso.first.bias) {
                *v += s + bias;
            }
        }
        let h = self.torso.after_first(first, rows);
        let mut logits = self.head.forward(&h, rows);
        self.means(&mut logits, out);
    }

    /// Expected Q of each head of `logits` `[rows, K·Z]` into `out` `[rows, K]`.
    fn means(&self, logits: &mut [f32], out: &mut [f32]) {
        debug_assert_eq!(self.atoms.len(), self.objectives);
        softmax_means(logits, &self.atoms, out);
    }
}

/// Runs `work(first_row, block)` on `threads` contiguous blocks of the rows of `out` (`width`
/// values per row) in parallel, the last block on the calling thread.
pub(crate) fn split_rows(
    out: &mut [f32],
    width: usize,
    threads: usize,
    work: impl Fn(usize, &mut [f32]) + Sync,
) {
    let rows = out.len() / width;
    let block = rows.div_ceil(threads.max(1)).max(1);
    let blocks = rows.div_ceil(block);
    let work = &work;
    std::thread::scope(|scope| {
        let mut helpers = Vec::new();
        for (t, chunk) in out.chunks_mut(block * width).enumerate() {
            if t + 1 == blocks {
                work(t * block, chunk);
            } else {
                // A fresh thread counts from zero: what it returns is its block's work.
                helpers.push(scope.spawn(move || {
                    work(t * block, chunk);
                    multiply_adds()
                }));
            }
        }
        for helper in helpers {
            match helper.join() {
                Ok(done) => count_multiply_adds(done),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
}

/// [`split_rows`], each thread then running `work(first_row, block)` on blocks of at most
/// [`CACHE_ROWS`] rows, small enough for a network's activations to stay in the core's cache
/// from one layer to the next (a row's value does not depend on the block it is in).
fn split_cached_rows(out: &mut [f32], width: usize, threads: usize, work: impl Fn(usize, &mut [f32]) + Sync) {
    split_rows(out, width, threads, |start, rows| {
        for (i, block) in rows.chunks_mut(CACHE_ROWS * width).enumerate() {
            work(start + i * CACHE_ROWS, block);
        }
    });
}

#[inline(always)]
pub(crate) fn softmax_in_place(v: &mut [f32]) {
    let peak = max(v);
    v.iter_mut().for_each(|x| *x = exp(*x - peak));
    let total = sum(v);
    let inv = 1.0 / total;
    v.iter_mut().for_each(|x| *x *= inv);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i32 - b.to_bits() as i32).unsigned_abs()
    }

    #[test]
    fn exp_is_within_three_ulp_of_libm() {
        let mut worst = 0;
        for i in 0..200_000 {
            let x = -80.0 + 160.0 * i as f32 / 200_000.0;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        assert!(worst <= 3, "{worst} ulp");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(-200.0) >= 0.0 && exp(-200.0) < 1e-37 && exp(200.0).is_finite());
    }

    #[test]
    fn tanh_and_elu_are_within_3e_7_of_libm() {
        let (mut t, mut e) = (0.0f32, 0.0f32);
        for i in 0..200_000 {
            let x = -20.0 + 40.0 * i as f32 / 200_000.0;
            t = t.max((tanh(x) - x.tanh()).abs());
            let exact = if x > 0.0 { x } else { x.exp_m1() };
            e = e.max((elu(x) - exact).abs());
        }
        assert!(t < 3e-7 && e < 3e-7, "tanh {t}, elu {e}");
        assert_eq!(elu(2.5), 2.5);
    }

    #[test]
    fn the_lane_reductions_are_exact_on_integers_and_match_the_plain_ones() {
        for len in [0, 1, 7, 8, 9, 23, 64, 100] {
            let v: Vec<f32> = (0..len).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
            let w: Vec<f32> = (0..len).map(|i| ((i * 13) % 7) as f32).collect();
            assert_eq!(sum(&v), v.iter().sum::<f32>(), "sum of {len}");
            assert_eq!(
                dot(&v, &w),
                v.iter().zip(&w).map(|(a, b)| a * b).sum::<f32>(),
                "dot of {len}"
            );
            assert_eq!(
                max(&v),
                v.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                "max of {len}"
            );
        }
    }

    #[test]
    fn sgemm_accumulates_the_product() {
        // [[1, 2], [3, 4]] × [[1, 0, 2], [0, 1, 3]] + 1 = [[2, 3, 9], [4, 5, 19]].
        let mut c = vec![1.0; 6];
        sgemm_accumulate(
            &[1.0, 2.0, 3.0, 4.0],
            &[1.0, 0.0, 2.0, 0.0, 1.0, 3.0],
            &mut c,
            2,
            2,
            3,
        );
        assert_eq!(c, vec![2.0, 3.0, 9.0, 4.0, 5.0, 19.0]);
    }

    #[test]
    fn the_multiply_adds_of_split_products_are_counted_on_the_calling_thread() {
        let layer = Linear {
            input: 3,
            output: 5,
            weights: vec![0.5; 15],
            bias: vec![0.0; 5],
        };
        let x = vec![1.0; 7 * 3];
        for threads in [1, 2, 3] {
            let before = multiply_adds();
            layer.forward_split(&x, 7, threads);
            let mut out = vec![0.0; 7 * 5];
            split_rows(&mut out, 5, threads, |start, block| {
                let rows = block.len() / 5;
                block.copy_from_slice(&layer.forward(&x[start * 3..(start + rows) * 3], rows));
            });
            assert_eq!(multiply_adds() - before, 2 * 7 * 3 * 5, "{threads} threads");
        }
    }
}

#[cfg(test)]
mod agreement_tests {
    use super::*;
    use rand::SeedableRng;

    fn values(len: usize, seed: f32) -> Vec<f32> {
        (0..len).map(|i| (i as f32 * seed).sin() * 1.5).collect()
    }

    fn worst(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
            .fold(0.0, f32::max)
    }

    /// Splitting rows over threads never changes a bit, and the E-step's shared-state critic
    /// (the first layer's state part once per state) equals the critic on the repeated rows to
    /// rounding. The values themselves are checked against numpy in `tests/numpy_oracle.rs`.
    #[test]
    fn split_and_shared_state_forwards_agree_with_the_plain_ones() {
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(7);
        let (o, a, p, n, b, k, z) = (5, 2, 1, 4, 16, 2, 11);
        let policy = Policy::init(o + p, &[32, 24], a, 0.7, &mut rng);
        let atoms: Vec<Vec<f32>> = (0..k)
            .map(|j| (0..z).map(|i| i as f32 - 5.0 * j as f32).collect())
            .collect();
        let critic = Critic::init(o + a + p, &[32, 24], [o, a], atoms, &mut rng);
        let state = values(b * (o + p), 0.37);
        let actions = values(n * b * a, 0.23);
        let plain = policy.forward(&state, b);
        assert!(
            policy.forward_split(&state, b, 3) == plain,
            "the policy split over 3 threads"
        );
        let shared = critic.expected_q_samples(&state, &actions, n, b, 1);
        for threads in [2, 3, 64] {
            let split = critic.expected_q_samples(&state, &actions, n, b, threads);
            assert!(split == shared, "{threads} threads gave other bits than one");
        }
        // The same samples as full critic input rows `[obs, action, features]`, sample-major.
        let rows: Vec<f32> = (0..n * b)
            .flat_map(|r| {
                let s = &state[(r % b) * (o + p)..(r % b + 1) * (o + p)];
                let act = &actions[r * a..(r + 1) * a];
                s[..o]
                    .iter()
                    .chain(act)
                    .chain(&s[o..])
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect();
        let row_q = critic.expected_q(&rows, n * b, 1);
        for threads in [2, 5] {
            assert!(
                critic.expected_q(&rows, n * b, threads) == row_q,
                "{threads} threads"
            );
        }
        let probs = critic.probabilities(&rows, n * b);
        assert!(critic.probabilities_split(&rows, n * b, 3) == probs, "3 threads");
        let error = worst(&shared, &row_q);
        assert!(error < 1e-5, "shared state against repeated rows: {error}");
    }
}
