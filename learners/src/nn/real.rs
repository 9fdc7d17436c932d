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
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let bits = ((n as i32 + 127) as u32) << 23;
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
}
