//! Hand-written neural networks on ndarray, llm.c style: every layer is an
//! explicit forward/backward pair, with a naive reference beside the fast
//! path for tests. Generic over f32 (training) and f64 (gradient checks).

pub mod activation;
pub mod adam;
pub mod bias;
pub mod gemm;
pub mod gru;
pub mod linear;
pub mod mlp;
pub mod real;
pub mod recurrent;
pub mod simd;

pub use activation::Activation;
pub use adam::Adam;
pub use gru::GruCell;
pub use linear::Linear;
pub use mlp::{Mlp, MlpCache};
pub use real::Real;
pub use recurrent::{RecurrentCache, RecurrentNet};

use env_core::rng::SplitMix64;

/// Source of initial weights.
pub struct Init {
    rng: SplitMix64,
}

impl Init {
    /// Weights fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: SplitMix64::new(seed),
        }
    }

    /// U(-bound, bound).
    pub fn uniform(&mut self, bound: f64) -> f64 {
        self.rng.range(-bound, bound)
    }
}

/// A set of named parameter tensors, visited by index so that optimisers,
/// target updates and checkpoints need no allocation.
pub trait Params<T> {
    /// Number of tensors.
    fn tensor_count(&self) -> usize;
    /// Name of tensor `k` (PyTorch's `state_dict` names).
    fn tensor_name(&self, k: usize) -> &'static str;
    /// Tensor `k` as a flat slice.
    fn tensor(&self, k: usize) -> &[T];
    /// Tensor `k` as a mutable flat slice.
    fn tensor_mut(&mut self, k: usize) -> &mut [T];

    /// Sets every value to zero (gradients before a backward pass).
    fn zero(&mut self)
    where
        T: Real,
    {
        for k in 0..self.tensor_count() {
            self.tensor_mut(k).fill(T::zero());
        }
    }
}

/// Scales `grads` so that their global L2 norm is at most `max_norm`
/// (no-op when `max_norm <= 0`); returns the norm before scaling.
pub fn clip_grad_norm<T: Real, P: Params<T>>(grads: &mut P, max_norm: f64) -> f64 {
    let mut sq = 0.0f64;
    for k in 0..grads.tensor_count() {
        for &g in grads.tensor(k) {
            let g = g.to_f64().unwrap_or(f64::NAN);
            sq += g * g;
        }
    }
    let norm = sq.sqrt();
    if max_norm > 0.0 && norm > max_norm {
        let scale = T::of(max_norm / norm);
        for k in 0..grads.tensor_count() {
            grads.tensor_mut(k).iter_mut().for_each(|g| *g = *g * scale);
        }
    }
    norm
}

/// Polyak averaging: target = tau * online + (1 - tau) * target.
pub fn soft_update<T: Real, P: Params<T>>(target: &mut P, online: &P, tau: T) {
    for k in 0..online.tensor_count() {
        for (t, &o) in target.tensor_mut(k).iter_mut().zip(online.tensor(k)) {
            *t = tau * o + (T::one() - tau) * *t;
        }
    }
}

/// Flat slice of a standard-layout array (always true for our own arrays).
pub(crate) fn flat<T, D: ndarray::Dimension>(a: &ndarray::Array<T, D>) -> &[T] {
    a.as_slice().expect("network arrays are contiguous")
}

/// Mutable flat slice of a standard-layout array.
pub(crate) fn flat_mut<T, D: ndarray::Dimension>(a: &mut ndarray::Array<T, D>) -> &mut [T] {
    a.as_slice_mut().expect("network arrays are contiguous")
}
