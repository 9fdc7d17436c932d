//! A layer's bias: added to every row of a batch (forward), and its
//! gradient, the sum of the output gradient's rows (backward).

use super::real::Real;
use super::simd::vectorised;

vectorised! {
    /// y[b, :] += bias for every row b of the row-major `y`.
    pub fn forward<T: Real>(y: &mut [T], bias: &[T]) {
        for row in y.chunks_exact_mut(bias.len()) {
            for (y, &b) in row.iter_mut().zip(bias) {
                *y += b;
            }
        }
    }
}

vectorised! {
    /// grad += dy[b, :] for every row b of the row-major `dy`, row after
    /// row (the order of a sequential sum, so the bits do not depend on
    /// the vector width).
    pub fn backward<T: Real>(dy: &[T], grad: &mut [T]) {
        for row in dy.chunks_exact(grad.len()) {
            for (g, &d) in grad.iter_mut().zip(row) {
                *g += d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_adds_the_bias_to_every_row_and_backward_sums_the_rows() {
        let mut y = vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        forward(&mut y, &[0.5, -1.0]);
        assert_eq!(y, [1.5, 1.0, 3.5, 3.0, 5.5, 5.0]);
        let mut g = vec![1.0f32, 0.0];
        backward(&y, &mut g);
        assert_eq!(g, [11.5, 9.0]);
    }
}
