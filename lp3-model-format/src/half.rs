//! IEEE 754 binary16 ("f16") weights: the exact widening to `f32` that every target evaluates
//! with, and the rounding that writes them.

/// Widens binary16 bits to the `f32` of the same value (exact: every binary16 value, subnormals
/// included, is an `f32`). Infinities and NaNs keep their sign and payload bits; model
/// validation refuses them in a file.
#[inline]
pub const fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h & 0x8000) as u32) << 16;
    let exponent = ((h >> 10) & 0x1f) as u32;
    let mantissa = (h & 0x03ff) as u32;
    let magnitude = match exponent {
        0 if mantissa == 0 => 0,
        // Subnormal: mantissa · 2^-24. Normalize: shift the leading one into the implicit bit.
        0 => {
            let shift = mantissa.leading_zeros() - 21; // 1..=10 places up to bit 10
            let exponent = 113 - shift; // 2^-14 is exponent 113 in f32's bias
            (exponent << 23) | ((mantissa << shift) & 0x03ff) << 13
        }
        31 => 0x7f80_0000 | (mantissa << 13),
        _ => ((exponent + 112) << 23) | (mantissa << 13),
    };
    f32::from_bits(sign | magnitude)
}

/// [`f16_to_f32`] for finite values, without a branch (so kernels vectorize it): the half's
/// exponent and mantissa bits placed in an `f32`'s, then scaled by 2^112, which is exact for
/// normals and subnormals alike. Infinities and NaNs give wrong finite values; a validated
/// model has none.
#[inline(always)]
pub fn widen_finite(h: u16) -> f32 {
    let sign = ((h & 0x8000) as u32) << 16;
    let scaled = f32::from_bits(((h & 0x7fff) as u32) << 13) * f32::from_bits(0x7780_0000);
    f32::from_bits(scaled.to_bits() | sign)
}

/// Rounds an `f32` to the nearest binary16, ties to even, as IEEE 754 `convertFormat` does.
/// Magnitudes from 65520 up round to infinity; NaN stays NaN.
pub const fn f32_to_f16(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let magnitude = bits & 0x7fff_ffff;
    if magnitude > 0x7f80_0000 {
        return sign | 0x7e00; // NaN
    }
    if magnitude >= 0x477f_f000 {
        return sign | 0x7c00; // 65520 and above (and infinity)
    }
    if magnitude < 0x3880_0000 {
        // Below 2^-14: a subnormal multiple of 2^-24 (or 0), ties to even. The f32's own
        // mantissa with its implicit bit, shifted right by 126 - exponent, is the multiple.
        let exponent = magnitude >> 23;
        if exponent < 102 {
            return sign; // below 2^-25: rounds to zero
        }
        let full = (magnitude & 0x007f_ffff) | 0x0080_0000;
        let shift = 126 - exponent; // 14..=24
        let kept = full >> shift;
        let rest = full & ((1 << shift) - 1);
        let half = 1 << (shift - 1);
        let round_up = rest > half || (rest == half && kept & 1 == 1);
        return sign | (kept + round_up as u32) as u16;
    }
    let exponent = (magnitude >> 23) - 112;
    let mantissa = magnitude & 0x007f_ffff;
    let kept = (exponent << 10) | (mantissa >> 13);
    let rest = mantissa & 0x1fff;
    let round_up = rest > 0x1000 || (rest == 0x1000 && kept & 1 == 1);
    sign | (kept + round_up as u32) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0400), 2f32.powi(-14));
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x03ff), 1023.0 * 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x8000).to_bits(), (-0.0f32).to_bits());
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f32_to_f16(1.0 / 3.0), 0x3555);
        assert_eq!(f32_to_f16(65504.0), 0x7bff);
        assert_eq!(f32_to_f16(65519.99), 0x7bff);
        assert_eq!(f32_to_f16(65520.0), 0x7c00);
        assert_eq!(f32_to_f16(2f32.powi(-25)), 0x0000); // a tie with 0: even
        assert_eq!(f32_to_f16(1.5 * 2f32.powi(-24)), 0x0002); // a tie between 1 and 2: even
        assert_eq!(f32_to_f16(2f32.powi(-26)), 0x0000);
        assert_eq!(f32_to_f16(-0.0), 0x8000);
    }

    /// Every finite binary16 value survives the round trip, and its widening is the value the
    /// bits mean (`m · 2^(e-25)` computed in f64).
    #[test]
    fn every_finite_half_widens_exactly_and_rounds_back() {
        for h in 0..=u16::MAX {
            let exponent = (h >> 10) & 0x1f;
            if exponent == 31 {
                continue;
            }
            let mantissa = (h & 0x3ff) as f64;
            let value = if exponent == 0 {
                mantissa * 2f64.powi(-24)
            } else {
                (1024.0 + mantissa) * 2f64.powi(exponent as i32 - 25)
            };
            let value = if h & 0x8000 != 0 { -value } else { value };
            let wide = f16_to_f32(h);
            assert_eq!(wide as f64, value, "{h:#06x}");
            assert_eq!(wide.is_sign_negative(), h & 0x8000 != 0, "{h:#06x}");
            assert_eq!(f32_to_f16(wide), h, "{h:#06x}");
            assert_eq!(widen_finite(h).to_bits(), wide.to_bits(), "{h:#06x}");
        }
    }

    /// Rounding gives the nearest binary16 (ties to even) for f32 values between every pair of
    /// neighbouring halves: the two neighbours, their midpoint and the f32s next to it.
    #[test]
    fn rounding_picks_the_nearest_half_ties_to_even() {
        for h in 0..0x7bffu16 {
            let (lo, hi) = (f16_to_f32(h), f16_to_f32(h + 1));
            let mid = ((lo as f64 + hi as f64) / 2.0) as f32; // exact: halves have 11 bits
            let even = if h % 2 == 0 { h } else { h + 1 };
            assert_eq!(f32_to_f16(mid), even, "tie above {h:#06x}");
            assert_eq!(
                f32_to_f16(f32::from_bits(mid.to_bits() - 1)),
                h,
                "below the tie of {h:#06x}"
            );
            assert_eq!(
                f32_to_f16(f32::from_bits(mid.to_bits() + 1)),
                h + 1,
                "above the tie of {h:#06x}"
            );
            assert_eq!(f32_to_f16(-mid), even | 0x8000);
        }
    }
}
