//! Small numeric kernels for the hot path.

use std::f32::consts::{FRAC_2_PI, TAU};

/// pi / 2 split in two parts (Cody-Waite), so that the range reduction
/// loses no precision for angles in [0, 2 pi).
const PIO2_HI: f32 = 1.570_796_4;
const PIO2_LO: f32 = -4.371_139e-8;

/// (sin x, cos x) for angles in [0, 2 pi) (the world's wrapped angles),
/// about 5 times faster than the platform's `sinf`/`cosf` and within 2e-7
/// of them. Minimax polynomials on [-pi/4, pi/4] with the coefficients of
/// Cephes' `sinf`/`cosf` (S. Moshier), then a quadrant swap.
#[inline(always)]
pub fn sin_cos(x: f32) -> (f32, f32) {
    let q = (x * FRAC_2_PI + 0.5) as i32; // x >= 0, so this is round()
    let qf = q as f32;
    let r = (x - qf * PIO2_HI) - qf * PIO2_LO;
    let z = r * r;
    let s = r + r * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
    let c = 1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
    // The quadrant swap without a branch: a random heading's quadrant is
    // a coin toss for the branch predictor. By q mod 4 it is (s, c),
    // (c, -s), (-s, -c), (-c, s); flipping the sign bit is exact negation.
    let (a, b) = if q & 1 != 0 { (c, s) } else { (s, c) };
    let negate = |v: f32, flip: i32| f32::from_bits(v.to_bits() ^ (((flip & 2) as u32) << 30));
    (negate(a, q), negate(b, q + 1))
}

/// `a.rem_euclid(2 pi)`, bit for bit, without the `fmodf` call for the
/// angles actions usually hold: those in (-2 pi, 2 pi), where the
/// remainder is exact and `rem_euclid` is `a` or `a + 2 pi`.
#[inline(always)]
pub fn wrap_angle(a: f32) -> f32 {
    if (0.0..TAU).contains(&a) {
        a
    } else if a < 0.0 && a > -TAU {
        a + TAU
    } else {
        a.rem_euclid(TAU)
    }
}

/// `a[k] / b[k]` in four lanes at once: the same IEEE quotients, bit for
/// bit, as four scalar divisions. On x86-64 it is one SSE `divps`, which
/// costs about what one scalar `divss` does (the compiler does not make it
/// from an array expression by itself); elsewhere four divisions.
#[inline(always)]
pub fn div4(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_div_ps, _mm_loadu_ps, _mm_storeu_ps};
        let mut out = [0.0f32; 4];
        // SAFETY: SSE is part of the x86-64 baseline, and each pointer is
        // to a [f32; 4], which the unaligned load and store allow.
        unsafe {
            let quotient = _mm_div_ps(_mm_loadu_ps(a.as_ptr()), _mm_loadu_ps(b.as_ptr()));
            _mm_storeu_ps(out.as_mut_ptr(), quotient);
        }
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::array::from_fn(|k| a[k] / b[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn div4_gives_the_scalar_quotients_bit_for_bit() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let special = [
            0.0f32,
            -0.0,
            1.0,
            3.0,
            f32::MIN_POSITIVE,
            1e-40,
            f32::MAX,
            f32::INFINITY,
        ];
        let mut values: Vec<f32> = special.to_vec();
        values.extend((0..4000).map(|_| f32::from_bits(rng.next_u64() as u32)));
        for (a, b) in values.chunks_exact(4).zip(values.chunks_exact(4).rev()) {
            let (a, b) = ([a[0], a[1], a[2], a[3]], [b[0], b[1], b[2], b[3]]);
            for (k, q) in div4(a, b).into_iter().enumerate() {
                let scalar = a[k] / b[k];
                assert!(
                    q.to_bits() == scalar.to_bits() || (q.is_nan() && scalar.is_nan()),
                    "{} / {}: {q} against {scalar}",
                    a[k],
                    b[k]
                );
            }
        }
    }

    #[test]
    fn wrap_angle_is_rem_euclid_bit_for_bit() {
        let mut angles = vec![0.0f32, -0.0, TAU, -TAU, 1e-30, -1e-30, f32::MIN_POSITIVE];
        angles.extend([
            TAU.next_up(),
            TAU.next_down(),
            (-TAU).next_up(),
            (-TAU).next_down(),
        ]);
        angles.extend([1e9, -1e9, 3.0 * TAU, -7.5 * TAU, f32::MAX, f32::MIN]);
        angles.extend((0..100_000).map(|k| (k as f32 - 50_000.0) * 4e-4));
        for a in angles {
            assert_eq!(wrap_angle(a).to_bits(), a.rem_euclid(TAU).to_bits(), "{a}");
        }
    }

    #[test]
    fn sin_cos_matches_std_over_the_wrapped_range() {
        let mut worst = 0.0f32;
        for k in 0..200_000 {
            let x = std::f32::consts::TAU * k as f32 / 200_000.0;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 2e-7, "worst error {worst}");
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }

    /// `sin_cos` with the quadrant swap as a `match`, as it was written
    /// before the swap became a select: the reference for the fast path.
    fn sin_cos_by_match(x: f32) -> (f32, f32) {
        let q = (x * FRAC_2_PI + 0.5) as i32;
        let qf = q as f32;
        let r = (x - qf * PIO2_HI) - qf * PIO2_LO;
        let z = r * r;
        let s = r + r * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
        let c =
            1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
        match q & 3 {
            0 => (s, c),
            1 => (c, -s),
            2 => (-s, -c),
            _ => (-c, s),
        }
    }

    #[test]
    fn sin_cos_quadrant_select_is_the_match_bit_for_bit() {
        // A dense sweep, and the angles on either side of each quadrant
        // boundary (q changes there), up to the last float below 2 pi.
        let mut angles: Vec<f32> = (0..400_000).map(|k| TAU * k as f32 / 400_000.0).collect();
        for k in 1..=4 {
            let edge = std::f32::consts::FRAC_PI_4 * (2 * k - 1) as f32;
            angles.extend([edge.next_down(), edge, edge.next_up()]);
        }
        angles.push(TAU.next_down());
        for x in angles {
            let (s, c) = sin_cos(x);
            let (s_ref, c_ref) = sin_cos_by_match(x);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (s_ref.to_bits(), c_ref.to_bits()),
                "{x}"
            );
        }
    }
}
