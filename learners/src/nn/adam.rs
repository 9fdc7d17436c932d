//! Adam (Kingma and Ba 2015) with PyTorch's defaults and update order.

use super::simd::vectorised;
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
        let rates = [self.beta1, self.beta2, step_size, bc2_sqrt, self.eps];
        for k in 0..params.tensor_count() {
            let (m, v) = (&mut self.m[k], &mut self.v[k]);
            adam_step(params.tensor_mut(k), grads.tensor(k), m, v, rates);
        }
    }
}

vectorised! {
    /// One tensor's step; `rates` are beta1, beta2, lr / (1 - b1^t),
    /// sqrt(1 - b2^t) and eps.
    fn adam_step<T: Real>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], rates: [T; 5]) {
        let [beta1, beta2, step_size, bc2_sqrt, eps] = rates;
        let one = T::one();
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = beta1 * *m + (one - beta1) * g;
            *v = beta2 * *v + (one - beta2) * g * g;
            *p = *p - step_size * *m / (v.sqrt() / bc2_sqrt + eps);
        }
    }
}
