//! The numerical kernels, each in the one operation order the format specification fixes.
//!
//! Every loop runs over iterators (no indexing), so the code has no panic path. The order of
//! additions per output value is the contract; the loops may be unrolled or vectorized *across*
//! output values only, which never changes a result bit.

use lp3_model_format::array::{read_f32, Rows};
use lp3_model_format::half::widen_finite;
use lp3_model_format::{F16s, F32s};

#[cfg(all(
    target_arch = "arm",
    target_abi = "eabihf",
    target_os = "none",
    not(feature = "portable-kernels")
))]
#[allow(unsafe_code)]
mod m4f;

/// `out_j = b_j + Σ_i x_i W[i][j]`, with the sum taken for `i` ascending, starting from the bias.
///
/// `weights` is input-major (`W[i][j]` at `i * out.len() + j`). Several inputs are folded per
/// pass over `out` to cut the loads and stores of the accumulators; each output still sees `((acc + x0 w0) + x1 w1) + …`, the same sequence as one
/// input per pass.
/// Weights 4-byte aligned in memory are read as `f32` (one load each on every target);
/// others byte-wise. Both paths give the same bits.
#[inline]
pub fn linear(x: &[f32], weights: F32s<'_>, bias: F32s<'_>, out: &mut [f32]) {
    for (o, b) in out.iter_mut().zip(bias.iter()) {
        *o = b;
    }
    match weights.as_aligned() {
        Some(w) => linear_aligned(x, w, out),
        None => linear_bytes(x, weights.as_bytes(), out),
    }
}

/// [`linear`] with binary16 weights, each widened exactly to `f32` before its multiply: the
/// same additions in the same order as [`linear`] on the widened weights.
#[inline]
pub fn linear_f16(x: &[f32], weights: F16s<'_>, bias: F32s<'_>, out: &mut [f32]) {
    for (o, b) in out.iter_mut().zip(bias.iter()) {
        *o = b;
    }
    match weights.as_aligned() {
        Some(w) => {
            #[cfg(all(
                target_arch = "arm",
                target_abi = "eabihf",
                target_os = "none",
                not(feature = "portable-kernels")
            ))]
            if m4f::linear_f16(x, w, out) {
                return;
            }
            linear_portable(x, w, out)
        }
        None => {
            for (xi, row) in x.iter().zip(Rows::new(weights.as_bytes(), 2 * out.len())) {
                for (o, h) in out.iter_mut().zip(row.chunks_exact(2)) {
                    if let [a, b] = *h {
                        *o += xi * widen_finite(u16::from_le_bytes([a, b]));
                    }
                }
            }
        }
    }
}

/// A stored weight: `f32`, or binary16 bits widened exactly.
trait Weight: Copy {
    fn widen(&self) -> f32;
}

impl Weight for f32 {
    #[inline(always)]
    fn widen(&self) -> f32 {
        *self
    }
}

impl Weight for u16 {
    #[inline(always)]
    fn widen(&self) -> f32 {
        #[cfg(all(
            target_arch = "arm",
            target_abi = "eabihf",
            target_os = "none",
            not(feature = "portable-kernels")
        ))]
        return m4f::widen(*self);
        #[cfg(not(all(
            target_arch = "arm",
            target_abi = "eabihf",
            target_os = "none",
            not(feature = "portable-kernels")
        )))]
        widen_finite(*self)
    }
}

#[inline]
fn linear_aligned(x: &[f32], weights: &[f32], out: &mut [f32]) {
    #[cfg(all(
        target_arch = "arm",
        target_abi = "eabihf",
        target_os = "none",
        not(feature = "portable-kernels")
    ))]
    if m4f::linear(x, weights, out) {
        return;
    }
    linear_portable(x, weights, out);
}

#[inline]
fn linear_portable<W: Weight>(x: &[f32], weights: &[W], out: &mut [f32]) {
    // Eight inputs per pass: on a Cortex-M4F each accumulator is loaded and stored once per
    // eight `vldr` + `vmla` pairs.
    let n = out.len();
    for (xs, block) in x.chunks_exact(8).zip(Rows::new(weights, 8 * n)) {
        let &[x0, x1, x2, x3, x4, x5, x6, x7] = xs else {
            continue;
        };
        let mut rows = Rows::new(block, n);
        let (Some(r0), Some(r1), Some(r2), Some(r3)) = (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            continue;
        };
        let (Some(r4), Some(r5), Some(r6), Some(r7)) = (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            continue;
        };
        let lanes = out
            .iter_mut()
            .zip(r0.iter().zip(r1).zip(r2.iter().zip(r3)))
            .zip(r4.iter().zip(r5).zip(r6.iter().zip(r7)));
        for ((o, ((w0, w1), (w2, w3))), ((w4, w5), (w6, w7))) in lanes {
            let mut acc = *o;
            acc += x0 * w0.widen();
            acc += x1 * w1.widen();
            acc += x2 * w2.widen();
            acc += x3 * w3.widen();
            acc += x4 * w4.widen();
            acc += x5 * w5.widen();
            acc += x6 * w6.widen();
            acc += x7 * w7.widen();
            *o = acc;
        }
    }
    let consumed = (x.len() / 8) * 8;
    let tail_x = x.get(consumed..).unwrap_or(&[]);
    let tail_w = weights.get(consumed * n..).unwrap_or(&[]);
    for (&xi, r) in tail_x.iter().zip(Rows::new(tail_w, n)) {
        for (o, w) in out.iter_mut().zip(r) {
            *o += xi * w.widen();
        }
    }
}

#[inline]
fn linear_bytes(x: &[f32], weights: &[u8], out: &mut [f32]) {
    let row = out.len() * 4;
    for (xs, block) in x.chunks_exact(4).zip(Rows::new(weights, 4 * row)) {
        let &[x0, x1, x2, x3] = xs else { continue };
        let mut rows = Rows::new(block, row);
        let (Some(r0), Some(r1), Some(r2), Some(r3)) = (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            continue;
        };
        let lanes = out
            .iter_mut()
            .zip(r0.chunks_exact(4))
            .zip(r1.chunks_exact(4))
            .zip(r2.chunks_exact(4))
            .zip(r3.chunks_exact(4));
        for ((((o, w0), w1), w2), w3) in lanes {
            let mut acc = *o;
            acc += x0 * read_f32(w0);
            acc += x1 * read_f32(w1);
            acc += x2 * read_f32(w2);
            acc += x3 * read_f32(w3);
            *o = acc;
        }
    }
    let consumed = (x.len() / 4) * 4;
    let tail_x = x.get(consumed..).unwrap_or(&[]);
    let tail_w = weights.get(consumed * row..).unwrap_or(&[]);
    for (&xi, r) in tail_x.iter().zip(Rows::new(tail_w, row)) {
        for (o, w) in out.iter_mut().zip(r.chunks_exact(4)) {
            *o += xi * read_f32(w);
        }
    }
}

/// Layer normalization in place: mean and biased variance summed in index order, then
/// `y_i = ((x_i - mean) * (1 / sqrtf(var + epsilon))) * scale_i + offset_i`.
#[inline]
pub fn layer_norm(x: &mut [f32], epsilon: f32, scale: F32s<'_>, offset: F32s<'_>) {
    let n = x.len() as f32;
    let mut sum = 0.0f32;
    for &v in x.iter() {
        sum += v;
    }
    let mean = sum / n;
    let mut squares = 0.0f32;
    for &v in x.iter() {
        let d = v - mean;
        squares += d * d;
    }
    let inv = 1.0 / libm::sqrtf(squares / n + epsilon);
    for ((v, s), b) in x.iter_mut().zip(scale.iter()).zip(offset.iter()) {
        *v = ((*v - mean) * inv) * s + b;
    }
}

/// `libm::tanhf` in place.
#[inline]
pub fn tanh(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = libm::tanhf(*v);
    }
}

/// ELU with α = 1 in place: `x > 0 ? x : expm1f(x)`.
#[inline]
pub fn elu(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = if *v > 0.0 { *v } else { libm::expm1f(*v) };
    }
}

/// ReLU in place: `x > 0 ? x : 0` (so `-0.0` becomes `+0.0`).
#[inline]
pub fn relu(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = if *v > 0.0 { *v } else { 0.0 };
    }
}

/// `softplus(x) = ln(1 + e^x)`, exact to f32 for large `x` where `e^x` overflows.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        libm::log1pf(libm::expf(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lp3_model_format::f32_bytes;

    #[test]
    fn linear_matches_the_naive_ordered_sum() {
        // 19 inputs exercise the 8-wide and 4-wide blocks and the tails.
        let (inp, out) = (19usize, 5usize);
        let w: Vec<f32> = (0..inp * out)
            .map(|k| ((k * 37 % 11) as f32 - 5.0) * 0.173)
            .collect();
        let b: Vec<f32> = (0..out).map(|j| j as f32 * 0.01 - 0.02).collect();
        let x: Vec<f32> = (0..inp).map(|i| 1.0 / (i as f32 + 1.3)).collect();
        let bb = f32_bytes(&b);
        // One byte of offset makes the weights unaligned, forcing the byte-wise path.
        let mut wb = vec![0u8; 4];
        wb.extend(f32_bytes(&w));
        let aligned = F32s::from_le_bytes(&wb[4..]);
        let unaligned_buf: Vec<u8> = std::iter::once(0).chain(f32_bytes(&w)).collect();
        let unaligned = F32s::from_le_bytes(&unaligned_buf[1..]);
        assert!(aligned.as_aligned().is_some() || unaligned.as_aligned().is_some());
        for weights in [aligned, unaligned] {
            let mut got = vec![0.0; out];
            linear(&x, weights, F32s::from_le_bytes(&bb), &mut got);
            for j in 0..out {
                let mut acc = b[j];
                for i in 0..inp {
                    acc += x[i] * w[i * out + j];
                }
                assert_eq!(got[j].to_bits(), acc.to_bits(), "output {j}");
            }
        }
    }

    #[test]
    fn layer_norm_gives_zero_mean_unit_variance() {
        let mut x = [1.0f32, 2.0, 3.0, 4.0];
        let ones = f32_bytes(&[1.0; 4]);
        let zeros = f32_bytes(&[0.0; 4]);
        layer_norm(
            &mut x,
            1e-5,
            F32s::from_le_bytes(&ones),
            F32s::from_le_bytes(&zeros),
        );
        // var = 1.25, so x - mean = ±0.5, ±1.5 divided by sqrt(1.25 + 1e-5).
        let expected = 1.5 / (1.25f32 + 1e-5).sqrt();
        assert!((x[3] - expected).abs() < 1e-6);
        assert!((x[0] + expected).abs() < 1e-6);
        assert!(x.iter().sum::<f32>().abs() < 1e-6);
    }

    #[test]
    fn activations_have_the_documented_edges() {
        let mut r = [-0.0f32, -1.0, 2.0];
        relu(&mut r);
        assert_eq!(
            r.map(f32::to_bits),
            [0.0f32.to_bits(), 0.0f32.to_bits(), 2.0f32.to_bits()]
        );
        let mut e = [-1.0f32, 0.5];
        elu(&mut e);
        assert!((e[0] - (-0.632_120_56)).abs() < 1e-7);
        assert_eq!(e[1], 0.5);
        assert_eq!(softplus(100.0), 100.0);
        assert!((softplus(0.0) - core::f32::consts::LN_2).abs() < 1e-7);
    }
}
