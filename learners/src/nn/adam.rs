//! Adam (Kingma and Ba 2015) with PyTorch's defaults and update order.

use super::{Params, Real};

/// Adam's state for one parameter set.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T> {
    /// Learning rate.
    pub lr: T,
    /// First-moment decay.
    pub beta1: T,
    /// Second-moment decay.
    pub beta2: T,
    /// Denominator guard.
    pub eps: T,
    /// Steps taken.
    pub step: u64,
    /// First moments, one buffer per tensor.
    pub m: Vec<Vec<T>>,
    /// Second moments, one buffer per tensor.
    pub v: Vec<Vec<T>>,
}

impl<T: Real> Adam<T> {
    /// State for `params` with learning rate `lr` (betas 0.9, 0.999; eps 1e-8).
    pub fn new<P: Params<T>>(params: &P, lr: f64) -> Self {
        let zeros: Vec<Vec<T>> = (0..params.tensor_count())
            .map(|k| vec![T::zero(); params.tensor(k).len()])
            .collect();
        Self {
            lr: T::of(lr),
            beta1: T::of(0.9),
            beta2: T::of(0.999),
            eps: T::of(1e-8),
            step: 0,
            m: zeros.clone(),
            v: zeros,
        }
    }

    /// One update of `params` from `grads`:
    /// p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
    pub fn update<P: Params<T>>(&mut self, params: &mut P, grads: &P) {
        self.step += 1;
        let one = T::one();
        let t = self.step as i32;
        let bc1 = one - self.beta1.powi(t);
        let bc2_sqrt = (one - self.beta2.powi(t)).sqrt();
        let step_size = self.lr / bc1;
        for k in 0..params.tensor_count() {
            let g = grads.tensor(k);
            let (m, v) = (&mut self.m[k], &mut self.v[k]);
            for (((p, &g), m), v) in params
                .tensor_mut(k)
                .iter_mut()
                .zip(g)
                .zip(m.iter_mut())
                .zip(v.iter_mut())
            {
                *m = self.beta1 * *m + (one - self.beta1) * g;
                *v = self.beta2 * *v + (one - self.beta2) * g * g;
                *p = *p - step_size * *m / (v.sqrt() / bc2_sqrt + self.eps);
            }
        }
    }
}
