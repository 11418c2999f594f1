//! The numerical kernels, each in the one operation order the format specification fixes.
//!
//! Every loop runs over iterators (no indexing), so the code has no panic path. The order of
//! additions per output value is the contract; the loops may be unrolled or vectorized *across*
//! output values only, which never changes a result bit.

use lp3_model_format::array::read_f32;
use lp3_model_format::F32s;

/// `out_j = b_j + Σ_i x_i W[i][j]`, with the sum taken for `i` ascending, starting from the bias.
///
/// `weights` is input-major (`W[i][j]` at `i * out.len() + j`). Four inputs are folded per
/// pass over `out` to cut the loads and stores of the accumulators; each output still sees
/// `((((acc + x0 w0) + x1 w1) + x2 w2) + x3 w3)`, the same sequence as one input per pass.
#[inline]
pub fn linear(x: &[f32], weights: F32s<'_>, bias: F32s<'_>, out: &mut [f32]) {
    for (o, b) in out.iter_mut().zip(bias.iter()) {
        *o = b;
    }
    let row = out.len() * 4;
    if row == 0 {
        return;
    }
    let weights = weights.as_bytes();
    let blocks = x.chunks_exact(4).zip(weights.chunks_exact(4 * row));
    let consumed = (x.len() / 4) * 4;
    for (xs, block) in blocks {
        let &[x0, x1, x2, x3] = xs else { continue };
        let mut rows = block.chunks_exact(row);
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
    let tail_x = x.get(consumed..).unwrap_or(&[]);
    let tail_w = weights.get(consumed * row..).unwrap_or(&[]);
    for (&xi, r) in tail_x.iter().zip(tail_w.chunks_exact(row)) {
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
        if !(*v > 0.0) {
            *v = libm::expm1f(*v);
        }
    }
}

/// ReLU in place: `x > 0 ? x : 0` (so `-0.0` becomes `+0.0`).
#[inline]
pub fn relu(x: &mut [f32]) {
    for v in x.iter_mut() {
        if !(*v > 0.0) {
            *v = 0.0;
        }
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
        // 7 inputs exercise both the 4-wide blocks and the tail.
        let (inp, out) = (7usize, 5usize);
        let w: Vec<f32> = (0..inp * out).map(|k| ((k * 37 % 11) as f32 - 5.0) * 0.173).collect();
        let b: Vec<f32> = (0..out).map(|j| j as f32 * 0.01 - 0.02).collect();
        let x: Vec<f32> = (0..inp).map(|i| 1.0 / (i as f32 + 1.3)).collect();
        let (wb, bb) = (f32_bytes(&w), f32_bytes(&b));
        let mut got = vec![0.0; out];
        linear(&x, F32s::from_le_bytes(&wb), F32s::from_le_bytes(&bb), &mut got);
        for j in 0..out {
            let mut acc = b[j];
            for i in 0..inp {
                acc += x[i] * w[i * out + j];
            }
            assert_eq!(got[j].to_bits(), acc.to_bits(), "output {j}");
        }
    }

    #[test]
    fn layer_norm_gives_zero_mean_unit_variance() {
        let mut x = [1.0f32, 2.0, 3.0, 4.0];
        let ones = f32_bytes(&[1.0; 4]);
        let zeros = f32_bytes(&[0.0; 4]);
        layer_norm(&mut x, 1e-5, F32s::from_le_bytes(&ones), F32s::from_le_bytes(&zeros));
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
        assert_eq!(r.map(f32::to_bits), [0.0f32.to_bits(), 0.0f32.to_bits(), 2.0f32.to_bits()]);
        let mut e = [-1.0f32, 0.5];
        elu(&mut e);
        assert!((e[0] - (-0.632_120_56)).abs() < 1e-7);
        assert_eq!(e[1], 0.5);
        assert_eq!(softplus(100.0), 100.0);
        assert!((softplus(0.0) - core::f32::consts::LN_2).abs() < 1e-7);
    }
}
