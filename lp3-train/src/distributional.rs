//! The categorical (C51-style) support and the L2 projection of a shifted distribution onto it.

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

/// Projects the distribution of `reward + discount · Z` (Z with `probs` on `support`) back onto
/// `support`: each shifted atom's mass is split between its two neighbours in proportion to
/// closeness; values outside the support land on the nearest end.
pub fn project(support: &Support, probs: &[f32], reward: f32, discount: f32, out: &mut [f32]) {
    out.iter_mut().for_each(|m| *m = 0.0);
    let n = support.atoms.len();
    let dz = (support.vmax - support.vmin) / (n - 1) as f32;
    for (p, z) in probs.iter().zip(&support.atoms) {
        let tz = (reward + discount * z).clamp(support.vmin, support.vmax);
        let b = ((tz - support.vmin) / dz).clamp(0.0, (n - 1) as f32);
        let (l, u) = (b.floor() as usize, b.ceil() as usize);
        if l == u {
            out[l] += p;
        } else {
            out[l] += p * (u as f32 - b);
            out[u] += p * (b - l as f32);
        }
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
