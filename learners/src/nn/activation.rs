//! Element-wise activations, each an explicit forward/backward pair.
//! Backward functions take the forward *output* where that is enough.

use ndarray::{ArrayView2, ArrayViewMut2, Zip};

use super::real::Real;

/// y = max(x, 0).
pub fn relu_forward<T: Real>(x: ArrayView2<T>, mut y: ArrayViewMut2<T>) {
    Zip::from(&mut y)
        .and(&x)
        .for_each(|y, &x| *y = if x > T::zero() { x } else { T::zero() });
}

/// dx = dy where y > 0 (using the forward output y).
pub fn relu_backward<T: Real>(y: ArrayView2<T>, dy: ArrayView2<T>, mut dx: ArrayViewMut2<T>) {
    Zip::from(&mut dx)
        .and(&y)
        .and(&dy)
        .for_each(|dx, &y, &dy| *dx = if y > T::zero() { dy } else { T::zero() });
}

/// sigma(x) = 1 / (1 + e^-x).
#[inline(always)]
pub fn sigmoid<T: Real>(x: T) -> T {
    T::one() / (T::one() + (-x).fast_exp())
}

/// tanh(x) = 2 sigma(2x) - 1.
#[inline(always)]
pub fn tanh<T: Real>(x: T) -> T {
    let two = T::one() + T::one();
    two * sigmoid(two * x) - T::one()
}

/// y = sigma(x), element-wise.
pub fn sigmoid_forward<T: Real>(x: ArrayView2<T>, mut y: ArrayViewMut2<T>) {
    Zip::from(&mut y).and(&x).for_each(|y, &x| *y = sigmoid(x));
}

/// dx = dy * y (1 - y).
pub fn sigmoid_backward<T: Real>(y: ArrayView2<T>, dy: ArrayView2<T>, mut dx: ArrayViewMut2<T>) {
    Zip::from(&mut dx)
        .and(&y)
        .and(&dy)
        .for_each(|dx, &y, &dy| *dx = dy * y * (T::one() - y));
}

/// y = tanh(x), element-wise.
pub fn tanh_forward<T: Real>(x: ArrayView2<T>, mut y: ArrayViewMut2<T>) {
    Zip::from(&mut y).and(&x).for_each(|y, &x| *y = tanh(x));
}

/// dx = dy * (1 - y^2).
pub fn tanh_backward<T: Real>(y: ArrayView2<T>, dy: ArrayView2<T>, mut dx: ArrayViewMut2<T>) {
    Zip::from(&mut dx)
        .and(&y)
        .and(&dy)
        .for_each(|dx, &y, &dy| *dx = dy * (T::one() - y * y));
}

/// The output activation of a network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// y = x.
    Identity,
    /// y = sigma(x), for outputs in (0, 1).
    Sigmoid,
    /// y = tanh(x), for outputs in (-1, 1).
    Tanh,
}

impl Activation {
    /// Applies the activation in place.
    pub fn forward_inplace<T: Real>(self, mut y: ArrayViewMut2<T>) {
        match self {
            Activation::Identity => {}
            Activation::Sigmoid => y.mapv_inplace(sigmoid),
            Activation::Tanh => y.mapv_inplace(tanh),
        }
    }

    /// Turns dL/dy into dL/dx in place, given the output y.
    pub fn backward_inplace<T: Real>(self, y: ArrayView2<T>, mut d: ArrayViewMut2<T>) {
        match self {
            Activation::Identity => {}
            Activation::Sigmoid => Zip::from(&mut d)
                .and(&y)
                .for_each(|d, &y| *d = *d * y * (T::one() - y)),
            Activation::Tanh => Zip::from(&mut d)
                .and(&y)
                .for_each(|d, &y| *d = *d * (T::one() - y * y)),
        }
    }
}
