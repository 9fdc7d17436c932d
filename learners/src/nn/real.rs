//! The scalar type of the networks: f32 for training, f64 for gradient
//! checks. f32 activations use a fast branch-free `exp`.

use std::fmt::Debug;

use ndarray::{LinalgScalar, ScalarOperand};
use num_traits::{Float, FromPrimitive};

/// A floating-point scalar the layers are generic over.
pub trait Real:
    LinalgScalar
    + ScalarOperand
    + Float
    + FromPrimitive
    + Debug
    + Default
    + Send
    + Sync
    + std::ops::AddAssign
    + 'static
{
    /// e^x, fast for f32 (within 2 ulp on the activations' range), exact for f64.
    fn fast_exp(self) -> Self;
    /// Converts from f64 (constants, initialisation).
    fn of(x: f64) -> Self {
        Self::from_f64(x).unwrap_or_else(Self::zero)
    }
}

impl Real for f64 {
    #[inline(always)]
    fn fast_exp(self) -> Self {
        self.exp()
    }
}

impl Real for f32 {
    #[inline(always)]
    fn fast_exp(self) -> Self {
        fast_exp_f32(self)
    }
}

/// Branch-free e^x for f32: x = n ln 2 + r with |r| <= ln 2 / 2, then a
/// degree-6 polynomial for e^r (Taylor coefficients, error below 2e-7
/// relative) scaled by 2^n through the exponent bits. Inputs are clamped to
/// [-87, 88], where e^x stays a normal f32.
#[inline(always)]
pub fn fast_exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
                                     // Selects rather than `clamp`, and the integer n read from the bits of
                                     // the rounded sum rather than a saturating `as i32`, so that loops over
                                     // this function vectorise; the values are the same (a NaN input still
                                     // gives NaN).
    #[allow(clippy::manual_clamp)]
    let x = if x < -87.0 {
        -87.0
    } else if x > 88.0 {
        88.0
    } else {
        x
    };
    let shifted = x * LOG2E + ROUND;
    let n = shifted - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // shifted lies in [2^23, 2^24), where one unit of the mantissa is 1, so
    // its bits minus ROUND's are n exactly.
    let n_int = shifted.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    let bits = (n_int.wrapping_add(127) as u32) << 23;
    p * f32::from_bits(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_matches_std_exp() {
        let mut worst = 0.0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let rel = (fast_exp_f32(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
            x += 0.001;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        let tiny = fast_exp_f32(-1000.0);
        assert!(tiny > 0.0 && tiny < 1e-37, "{tiny}");
        assert!(fast_exp_f32(1000.0).is_finite());
    }

    /// The vectorisable form gives the values of the plain one (clamp and a
    /// saturating cast), bit for bit, so training results did not change.
    #[test]
    fn fast_exp_is_bit_identical_to_its_plain_form() {
        fn plain(x: f32) -> f32 {
            let x = x.clamp(-87.0, 88.0);
            let n = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
            let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
            let p = 1.0
                + r * (1.0
                    + r * (0.5
                        + r * (1.0 / 6.0
                            + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
            p * f32::from_bits(((n as i32 + 127) as u32) << 23)
        }
        let mut x = -200.0f32;
        while x < 200.0 {
            assert_eq!(fast_exp_f32(x).to_bits(), plain(x).to_bits(), "x = {x}");
            x += 0.000_731;
        }
        assert!(fast_exp_f32(f32::NAN).is_nan());
    }
}
