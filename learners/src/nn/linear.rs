//! Fully connected layer y = x W^T + b, with PyTorch's layout (W is
//! `[out, in]`) and initialisation U(-1/sqrt(in), 1/sqrt(in)).

use ndarray::linalg::general_mat_mul;
use ndarray::{Array1, Array2, ArrayView2, ArrayViewMut2};

use super::real::Real;
use super::Init;

/// A fully connected layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear<T> {
    /// `[out, in]`.
    pub weight: Array2<T>,
    /// `[out]`.
    pub bias: Array1<T>,
}

impl<T: Real> Linear<T> {
    /// PyTorch-like initialisation from `init`.
    pub fn new(inputs: usize, outputs: usize, init: &mut Init) -> Self {
        let bound = 1.0 / (inputs as f64).sqrt();
        Self {
            weight: Array2::from_shape_fn((outputs, inputs), |_| T::of(init.uniform(bound))),
            bias: Array1::from_shape_fn(outputs, |_| T::of(init.uniform(bound))),
        }
    }

    /// All-zero layer of the same shape (a gradient accumulator).
    pub fn zeros_like(&self) -> Self {
        Self {
            weight: Array2::zeros(self.weight.raw_dim()),
            bias: Array1::zeros(self.bias.raw_dim()),
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.weight.ncols()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.weight.nrows()
    }

    /// y = x W^T + b for a batch `x: [B, in]` into `y: [B, out]`.
    pub fn forward(&self, x: ArrayView2<T>, mut y: ArrayViewMut2<T>) {
        general_mat_mul(T::one(), &x, &self.weight.t(), T::zero(), &mut y);
        y += &self.bias;
    }

    /// Accumulates dW += dy^T x and db += sum(dy) into `grad` when it is
    /// given, and writes dx = dy W when `dx` is given. Without `grad` only
    /// the input gradient is computed (the critic's backward for the
    /// actor's gradient needs dx, not the critic's own weight gradients).
    pub fn backward(
        &self,
        x: ArrayView2<T>,
        dy: ArrayView2<T>,
        grad: Option<&mut Self>,
        dx: Option<ArrayViewMut2<T>>,
    ) {
        if let Some(grad) = grad {
            general_mat_mul(T::one(), &dy.t(), &x, T::one(), &mut grad.weight);
            for row in dy.rows() {
                grad.bias += &row;
            }
        }
        if let Some(mut dx) = dx {
            general_mat_mul(T::one(), &dy, &self.weight, T::zero(), &mut dx);
        }
    }

    /// The naive triple loop the fast path is tested against.
    pub fn forward_reference(&self, x: ArrayView2<T>) -> Array2<T> {
        let mut y = Array2::zeros((x.nrows(), self.outputs()));
        for b in 0..x.nrows() {
            for o in 0..self.outputs() {
                let mut s = self.bias[o];
                for i in 0..self.inputs() {
                    s += x[[b, i]] * self.weight[[o, i]];
                }
                y[[b, o]] = s;
            }
        }
        y
    }
}
