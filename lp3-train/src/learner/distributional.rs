//! The categorical (C51-style) support and the L2 projection of a shifted distribution onto it.

use crate::learner::simd::avx2_dispatch;

/// Evenly spaced atoms on `[vmin, vmax]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Support {
    /// Smallest atom.
    pub vmin: f32,
    /// Largest atom.
    pub vmax: f32,
    /// The atoms.
    pub atoms: Vec<f32>,
}

impl Support {
    /// `n` atoms on `[vmin, vmax]` (n ≥ 2, vmin < vmax).
    pub fn new(vmin: f32, vmax: f32, n: usize) -> Self {
        let step = (vmax - vmin) / (n - 1) as f32;
        Support {
            vmin,
            vmax,
            atoms: (0..n).map(|i| vmin + step * i as f32).collect(),
        }
    }

    /// The atoms for an objective with per-step rewards in `[lo, hi]` over `len`-step episodes
    /// with discount γ: the discounted-return range, widened by 10 % so targets rarely clip.
    pub fn for_rewards(lo: f32, hi: f32, len: usize, gamma: f32, n: usize) -> Self {
        let horizon = crate::objective::episode_to_q(len as f32, len, gamma);
        let (qlo, qhi) = (lo * horizon, hi * horizon);
        let pad = 0.1 * (qhi - qlo).max(1e-3);
        Support::new(qlo - pad, qhi + pad, n)
    }

    /// The mean of a distribution over these atoms.
    pub fn mean(&self, probs: &[f32]) -> f32 {
        probs.iter().zip(&self.atoms).map(|(p, z)| p * z).sum()
    }
}

avx2_dispatch! {
    /// Projects the distribution of `reward + discount · Z` (Z with `probs` on `support`) back
    /// onto `support`: each shifted atom's mass is split between its two neighbours in
    /// proportion to closeness; values outside the support land on the nearest end.
    ///
    /// The shifted positions and the two shares are computed for a block of atoms at a time
    /// in a loop without branches (it vectorizes); only the scatter onto the neighbours, whose
    /// indices depend on the values, is scalar.
    pub fn project(support: &Support, probs: &[f32], reward: f32, discount: f32, out: &mut [f32]) {
        const BLOCK: usize = 64;
        out.iter_mut().for_each(|m| *m = 0.0);
        let n = support.atoms.len();
        let (vmin, vmax) = (support.vmin, support.vmax);
        let dz = (vmax - vmin) / (n - 1) as f32;
        let last = (n - 1) as f32;
        for (p, z) in probs.chunks(BLOCK).zip(support.atoms.chunks(BLOCK)) {
            let (mut lower, mut upper) = ([0.0f32; BLOCK], [0.0f32; BLOCK]);
            let (mut to_lower, mut to_upper) = ([0.0f32; BLOCK], [0.0f32; BLOCK]);
            for i in 0..p.len().min(z.len()) {
                let tz = (reward + discount * z[i]).clamp(vmin, vmax);
                let b = ((tz - vmin) / dz).clamp(0.0, last);
                (lower[i], upper[i]) = (b.floor(), b.ceil());
                to_lower[i] = p[i] * (upper[i] - b);
                to_upper[i] = p[i] * (b - lower[i]);
            }
            for i in 0..p.len().min(z.len()) {
                let (l, u) = (lower[i] as usize, upper[i] as usize);
                if l == u {
                    out[l] += p[i];
                } else {
                    out[l] += to_lower[i];
                    out[u] += to_upper[i];
                }
            }
        }
    }
}

avx2_dispatch! {
    /// The critic's loss, `−mean over distributions of Σ_z target_z · log softmax(logits)_z`,
    /// and its gradient in the logits, `(softmax · Σ_z target_z − target) / distributions`.
    /// `logits` and `targets` hold `len / atoms` distributions of `atoms` values each.
    pub fn cross_entropy(logits: &[f32], targets: &[f32], atoms: usize) -> (f32, Vec<f32>) {
        let count = (logits.len() / atoms) as f32;
        let mut grad = Vec::with_capacity(logits.len());
        let mut loss = 0.0f32;
        for (l, t) in logits.chunks_exact(atoms).zip(targets.chunks_exact(atoms)) {
            let peak = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let exps: Vec<f32> = l.iter().map(|v| crate::learner::networks::exp(v - peak)).collect();
            let total: f32 = exps.iter().sum();
            let lse = total.ln() + peak;
            let mass: f32 = t.iter().sum();
            loss -= l.iter().zip(t).map(|(l, t)| t * (l - lse)).sum::<f32>();
            grad.extend(exps.iter().zip(t).map(|(e, t)| (e / total * mass - t) / count));
        }
        (loss / count, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_terminal_reward_lands_on_its_two_neighbours() {
        let s = Support::new(-1.0, 1.0, 5); // atoms -1, -0.5, 0, 0.5, 1
        let mut m = [0.0; 5];
        project(&s, &[0.2, 0.2, 0.2, 0.2, 0.2], 0.25, 0.0, &mut m);
        assert_eq!(m, [0.0, 0.0, 0.5, 0.5, 0.0]);
        assert!((s.mean(&m) - 0.25).abs() < 1e-6, "the projection keeps the mean");
    }

    #[test]
    fn the_projection_keeps_mass_and_the_mean_inside_the_support() {
        let s = Support::new(-10.0, 10.0, 51);
        let probs: Vec<f32> = (0..51).map(|i| (i * 7 % 13) as f32 + 1.0).collect();
        let total: f32 = probs.iter().sum();
        let probs: Vec<f32> = probs.iter().map(|p| p / total).collect();
        let mut m = vec![0.0; 51];
        project(&s, &probs, 0.3, 0.9, &mut m);
        assert!((m.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let expected = 0.3 + 0.9 * s.mean(&probs);
        assert!((s.mean(&m) - expected).abs() < 1e-4);
        // Far outside: all mass on the end atom.
        project(&s, &probs, 100.0, 0.0, &mut m);
        assert_eq!(m[50], 1.0);
    }
}

#[cfg(test)]
mod cross_entropy_tests {
    use super::*;

    /// Equal logits against a one-hot target: the loss is ln Z and the gradient
    /// `(softmax − target) / rows`, `(1/Z − 1) / rows` at the target and `1/(Z·rows)` elsewhere
    /// (the numpy oracle checks general values, `tests/numpy_oracle.rs`).
    #[test]
    fn equal_logits_against_a_one_hot_target() {
        let (rows, z) = (2, 11);
        let logits = vec![0.5f32; rows * z];
        let mut targets = vec![0.0f32; rows * z];
        targets[3] = 1.0;
        targets[z + 7] = 1.0;
        let (loss, grad) = cross_entropy(&logits, &targets, z);
        assert!((loss - (z as f32).ln()).abs() < 1e-6, "{loss}");
        for (i, g) in grad.iter().enumerate() {
            let expected = (1.0 / z as f32 - targets[i]) / rows as f32;
            assert!((g - expected).abs() < 1e-7, "{i}: {g} against {expected}");
        }
    }
}
