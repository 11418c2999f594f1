//! dm_control's `rewards.tolerance`: 1 inside `[lower, upper]`, falling off with a sigmoid
//! outside, reaching `value_at_margin` at distance `margin` from the nearest bound.

/// The fall-off shapes the ported tasks use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sigmoid {
    /// `exp(−½ (x·scale)²)`, `scale = sqrt(−2 ln v)`.
    Gaussian,
    /// `1 − x·scale` for `|x·scale| < 1`, else 0; `scale = 1 − v`.
    Linear,
    /// `1 − (x·scale)²` for `|x·scale| < 1`, else 0; `scale = sqrt(1 − v)`.
    Quadratic,
}

/// dm_control's default `value_at_margin`.
pub const DEFAULT_VALUE_AT_MARGIN: f64 = 0.1;

/// `tolerance(x, bounds, margin, sigmoid, value_at_margin)`, evaluated as dm_control does.
pub fn tolerance(x: f64, bounds: (f64, f64), margin: f64, sigmoid: Sigmoid, value_at_margin: f64) -> f64 {
    let (lower, upper) = bounds;
    debug_assert!(lower <= upper && margin >= 0.0);
    let in_bounds = lower <= x && x <= upper;
    if in_bounds {
        return 1.0;
    }
    if margin == 0.0 {
        return 0.0;
    }
    let d = if x < lower { lower - x } else { x - upper } / margin;
    match sigmoid {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * value_at_margin.ln()).sqrt();
            (-0.5 * (d * scale).powi(2)).exp()
        }
        Sigmoid::Linear => {
            let scaled = d * (1.0 - value_at_margin);
            if scaled.abs() < 1.0 {
                1.0 - scaled
            } else {
                0.0
            }
        }
        Sigmoid::Quadratic => {
            let scaled = d * (1.0 - value_at_margin).sqrt();
            if scaled.abs() < 1.0 {
                1.0 - scaled * scaled
            } else {
                0.0
            }
        }
    }
}

/// `tolerance(x, margin=m)` with the defaults: bounds (0, 0), Gaussian, value 0.1 at the margin.
pub fn gaussian_around_zero(x: f64, margin: f64) -> f64 {
    tolerance(x, (0.0, 0.0), margin, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN)
}

/// The suite's small-control term: `tolerance(u, margin=1, value_at_margin=0, 'quadratic')`.
pub fn small_control(u: f64) -> f64 {
    tolerance(u, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_dm_control_at_its_defining_points() {
        // Inside the bounds: 1; at the margin: value_at_margin.
        assert_eq!(tolerance(0.5, (0.0, 1.0), 1.0, Sigmoid::Gaussian, 0.1), 1.0);
        assert!((gaussian_around_zero(2.0, 2.0) - 0.1).abs() < 1e-15);
        assert!((tolerance(-3.0, (-1.0, 1.0), 2.0, Sigmoid::Linear, 0.5) - 0.5).abs() < 1e-15);
        assert_eq!(small_control(1.0), 0.0);
        assert!((small_control(0.5) - 0.75).abs() < 1e-15);
        // Past the zero of a linear sigmoid: 0; margin 0: a step.
        assert_eq!(tolerance(10.0, (0.0, 1.0), 1.0, Sigmoid::Linear, 0.0), 0.0);
        assert_eq!(tolerance(1.5, (0.0, 1.0), 0.0, Sigmoid::Gaussian, 0.1), 0.0);
    }
}
