//! Fully connected layer y = x W^T + b, with PyTorch's layout (W is
//! `[out, in]`) and initialisation U(-1/sqrt(in), 1/sqrt(in)).

use ndarray::{Array1, Array2, ArrayView2, ArrayViewMut2};

use super::gemm::{matmul, Output};
use super::real::Real;
use super::{bias, flat, flat_mut, Init};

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
        matmul(x, self.weight.t(), y.view_mut(), Output::Overwrite);
        match y.as_slice_mut() {
            Some(y) => bias::forward(y, flat(&self.bias)),
            None => y += &self.bias,
        }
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
            matmul(dy.t(), x, grad.weight.view_mut(), Output::Accumulate);
            match dy.as_slice() {
                Some(dy) => bias::backward(dy, flat_mut(&mut grad.bias)),
                None => dy.rows().into_iter().for_each(|row| grad.bias += &row),
            }
        }
        if let Some(mut dx) = dx {
            matmul(dy, self.weight.view(), dx.view_mut(), Output::Overwrite);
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
