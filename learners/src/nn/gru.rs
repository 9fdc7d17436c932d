//! Gated recurrent unit with PyTorch's equations and weight layout, so that
//! weights can be exchanged (gate order r, z, n in the 3H rows):
//!
//! r = sigma(W_ir x + b_ir + W_hr h + b_hr)
//! z = sigma(W_iz x + b_iz + W_hz h + b_hz)
//! n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
//! h' = (1 - z) * n + z * h

use ndarray::{Array1, Array2, ArrayView2, ArrayViewMut2, Zip};

use super::activation::{sigmoid, tanh};
use super::gemm::{matmul, Output};
use super::real::Real;
use super::simd::vectorised;
use super::{bias, flat, flat_mut, Init};

/// A GRU cell.
#[derive(Clone, Debug, PartialEq)]
pub struct GruCell<T> {
    /// `[3H, in]`, rows r, z, n.
    pub weight_ih: Array2<T>,
    /// `[3H, H]`.
    pub weight_hh: Array2<T>,
    /// `[3H]`.
    pub bias_ih: Array1<T>,
    /// `[3H]`.
    pub bias_hh: Array1<T>,
}

/// What one forward step keeps for its backward step (batch B).
#[derive(Clone, Debug)]
pub struct GruCache<T> {
    /// Hidden state before the step, `[B, H]`.
    pub h_prev: Array2<T>,
    /// W_ih x + b_ih, `[B, 3H]`.
    pub gi: Array2<T>,
    /// W_hh h + b_hh, `[B, 3H]`.
    pub gh: Array2<T>,
    /// Reset gate `[B, H]`.
    pub r: Array2<T>,
    /// Update gate `[B, H]`.
    pub z: Array2<T>,
    /// Candidate `[B, H]`.
    pub n: Array2<T>,
    /// Hidden state after the step, `[B, H]`.
    pub h: Array2<T>,
}

impl<T: Real> GruCache<T> {
    /// Buffers for batch `b` and hidden size `h`.
    pub fn new(b: usize, h: usize) -> Self {
        let z = || Array2::zeros((b, h));
        Self {
            h_prev: z(),
            gi: Array2::zeros((b, 3 * h)),
            gh: Array2::zeros((b, 3 * h)),
            r: z(),
            z: z(),
            n: z(),
            h: z(),
        }
    }
}

/// Scratch of the backward step.
#[derive(Clone, Debug)]
pub struct GruScratch<T> {
    dgi: Array2<T>,
    dgh: Array2<T>,
}

impl<T: Real> GruScratch<T> {
    /// Buffers for batch `b` and hidden size `h`.
    pub fn new(b: usize, h: usize) -> Self {
        Self {
            dgi: Array2::zeros((b, 3 * h)),
            dgh: Array2::zeros((b, 3 * h)),
        }
    }
}

impl<T: Real> GruCell<T> {
    /// PyTorch initialisation: every parameter U(-1/sqrt(H), 1/sqrt(H)).
    pub fn new(inputs: usize, hidden: usize, init: &mut Init) -> Self {
        let bound = 1.0 / (hidden as f64).sqrt();
        let mut u =
            |shape: (usize, usize)| Array2::from_shape_fn(shape, |_| T::of(init.uniform(bound)));
        let weight_ih = u((3 * hidden, inputs));
        let weight_hh = u((3 * hidden, hidden));
        let bias_ih = Array1::from_shape_fn(3 * hidden, |_| T::of(init.uniform(bound)));
        let bias_hh = Array1::from_shape_fn(3 * hidden, |_| T::of(init.uniform(bound)));
        Self {
            weight_ih,
            weight_hh,
            bias_ih,
            bias_hh,
        }
    }

    /// All-zero cell of the same shape (a gradient accumulator).
    pub fn zeros_like(&self) -> Self {
        Self {
            weight_ih: Array2::zeros(self.weight_ih.raw_dim()),
            weight_hh: Array2::zeros(self.weight_hh.raw_dim()),
            bias_ih: Array1::zeros(self.bias_ih.raw_dim()),
            bias_hh: Array1::zeros(self.bias_hh.raw_dim()),
        }
    }

    /// Hidden size H.
    pub fn hidden(&self) -> usize {
        self.weight_hh.ncols()
    }

    /// One step for a batch: reads `x: [B, in]` and `h_prev`, fills `cache`
    /// (its `h` is the new hidden state).
    pub fn forward(&self, x: ArrayView2<T>, h_prev: ArrayView2<T>, cache: &mut GruCache<T>) {
        cache.h_prev.assign(&h_prev);
        matmul(
            x,
            self.weight_ih.t(),
            cache.gi.view_mut(),
            Output::Overwrite,
        );
        matmul(
            h_prev,
            self.weight_hh.t(),
            cache.gh.view_mut(),
            Output::Overwrite,
        );
        bias::forward(flat_mut(&mut cache.gi), flat(&self.bias_ih));
        bias::forward(flat_mut(&mut cache.gh), flat(&self.bias_hh));
        gates_forward(
            self.hidden(),
            [flat(&cache.gi), flat(&cache.gh), flat(&cache.h_prev)],
            flat_mut(&mut cache.r),
            flat_mut(&mut cache.z),
            flat_mut(&mut cache.n),
            flat_mut(&mut cache.h),
        );
    }

    /// Backward of one step: given dL/dh' in `dh`, accumulates parameter
    /// gradients into `grad` (if given), writes dL/dx into `dx` (if given)
    /// and, when `want_dh_prev`, replaces `dh` with dL/dh_prev. Without it
    /// `dh` is left as it was: the first step of a sequence starts from a
    /// stored hidden state that takes no gradient, so its dL/dh_prev (a
    /// [B, 3H] x [3H, H] product) would be thrown away.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        x: ArrayView2<T>,
        cache: &GruCache<T>,
        dh: &mut Array2<T>,
        grad: Option<&mut Self>,
        dx: Option<ArrayViewMut2<T>>,
        scratch: &mut GruScratch<T>,
        want_dh_prev: bool,
    ) {
        gates_backward(
            self.hidden(),
            flat(dh),
            [flat(&cache.r), flat(&cache.z), flat(&cache.n)],
            flat(&cache.h_prev),
            flat(&cache.gh),
            flat_mut(&mut scratch.dgi),
            flat_mut(&mut scratch.dgh),
        );
        if let Some(grad) = grad {
            let (dgi, dgh) = (scratch.dgi.t(), scratch.dgh.t());
            matmul(dgi, x, grad.weight_ih.view_mut(), Output::Accumulate);
            matmul(
                dgh,
                cache.h_prev.view(),
                grad.weight_hh.view_mut(),
                Output::Accumulate,
            );
            bias::backward(flat(&scratch.dgi), flat_mut(&mut grad.bias_ih));
            bias::backward(flat(&scratch.dgh), flat_mut(&mut grad.bias_hh));
        }
        if let Some(mut dx) = dx {
            matmul(
                scratch.dgi.view(),
                self.weight_ih.view(),
                dx.view_mut(),
                Output::Overwrite,
            );
        }
        if !want_dh_prev {
            return;
        }
        // dh_prev = dh * z + dgh W_hh.
        Zip::from(&mut *dh)
            .and(&cache.z)
            .for_each(|d, &z| *d = *d * z);
        matmul(
            scratch.dgh.view(),
            self.weight_hh.view(),
            dh.view_mut(),
            Output::Accumulate,
        );
    }

    /// Naive per-element forward, the reference the fast path is tested against.
    pub fn forward_reference(&self, x: ArrayView2<T>, h_prev: ArrayView2<T>) -> Array2<T> {
        let hs = self.hidden();
        let mut out = Array2::zeros((x.nrows(), hs));
        for b in 0..x.nrows() {
            let gate = |row: usize| {
                let mut gi = self.bias_ih[row];
                for i in 0..x.ncols() {
                    gi += self.weight_ih[[row, i]] * x[[b, i]];
                }
                let mut gh = self.bias_hh[row];
                for k in 0..hs {
                    gh += self.weight_hh[[row, k]] * h_prev[[b, k]];
                }
                (gi, gh)
            };
            for j in 0..hs {
                let (ir, hr) = gate(j);
                let (iz, hz) = gate(hs + j);
                let (inn, hn) = gate(2 * hs + j);
                let r = T::one() / (T::one() + (-(ir + hr)).exp());
                let z = T::one() / (T::one() + (-(iz + hz)).exp());
                let n = (inn + r * hn).tanh();
                out[[b, j]] = (T::one() - z) * n + z * h_prev[[b, j]];
            }
        }
        out
    }
}

vectorised! {
    /// The backward step's elementwise part, over the batch's rows of `hs`
    /// hidden units: from dL/dh' (`dh`), the forward's gates (`gates`: r,
    /// z, n), h_prev and `gh`, writes the gradients of the gates'
    /// pre-activations: `dgi` (input side, rows r, z, n) and `dgh` (hidden
    /// side, whose n part is scaled by r).
    fn gates_backward<T: Real>(
        hs: usize,
        dh: &[T],
        gates: [&[T]; 3],
        h_prev: &[T],
        gh: &[T],
        dgi: &mut [T],
        dgh: &mut [T],
    ) {
        let [r, z, n] = gates;
        let one = T::one();
        let rows = dgi
            .chunks_exact_mut(3 * hs)
            .zip(dgh.chunks_exact_mut(3 * hs))
            .zip(gh.chunks_exact(3 * hs))
            .zip(dh.chunks_exact(hs))
            .zip(r.chunks_exact(hs))
            .zip(z.chunks_exact(hs))
            .zip(n.chunks_exact(hs))
            .zip(h_prev.chunks_exact(hs));
        for (((((((dgi, dgh), gh), dh), r), z), n), hp) in rows {
            let (dgi_r, rest) = dgi.split_at_mut(hs);
            let (dgi_z, dgi_n) = rest.split_at_mut(hs);
            let (dgh_r, rest) = dgh.split_at_mut(hs);
            let (dgh_z, dgh_n) = rest.split_at_mut(hs);
            let gh_n = &gh[2 * hs..];
            // Candidate: d(pre-tanh), then its hidden-side part.
            for (((dan, &dh), &z), &n) in dgi_n.iter_mut().zip(dh).zip(z).zip(n) {
                *dan = dh * (one - z) * (one - n * n);
            }
            for ((dghn, &dan), &r) in dgh_n.iter_mut().zip(&*dgi_n).zip(r) {
                *dghn = dan * r;
            }
            // Reset gate (pre-sigmoid).
            for (((dar, &dan), &r), &ghn) in dgi_r.iter_mut().zip(&*dgi_n).zip(r).zip(gh_n) {
                *dar = dan * ghn * r * (one - r);
            }
            // Update gate (pre-sigmoid).
            for ((((daz, &dh), &z), &n), &hp) in dgi_z.iter_mut().zip(dh).zip(z).zip(n).zip(hp) {
                *daz = dh * (hp - n) * z * (one - z);
            }
            dgh_r.copy_from_slice(dgi_r);
            dgh_z.copy_from_slice(dgi_z);
        }
    }
}

vectorised! {
    /// The forward step after its two products and biases, over the
    /// batch's rows of `hs` hidden units: the gates r, z, n and the new
    /// hidden state h from `inputs` (`gi`, `gh`, `h_prev`). The outputs are
    /// separate slice arguments, so that the compiler knows they do not
    /// overlap and vectorises each loop; the arithmetic per element is the
    /// equations'.
    fn gates_forward<T: Real>(
        hs: usize,
        inputs: [&[T]; 3],
        r: &mut [T],
        z: &mut [T],
        n: &mut [T],
        h: &mut [T],
    ) {
        let [gi, gh, h_prev] = inputs;
        let rows = gi
            .chunks_exact(3 * hs)
            .zip(gh.chunks_exact(3 * hs))
            .zip(h_prev.chunks_exact(hs))
            .zip(r.chunks_exact_mut(hs))
            .zip(z.chunks_exact_mut(hs))
            .zip(n.chunks_exact_mut(hs))
            .zip(h.chunks_exact_mut(hs));
        for ((((((gi, gh), hp), r), z), n), h) in rows {
            let (gi_r, gi_z, gi_n) = (&gi[..hs], &gi[hs..2 * hs], &gi[2 * hs..]);
            let (gh_r, gh_z, gh_n) = (&gh[..hs], &gh[hs..2 * hs], &gh[2 * hs..]);
            for ((r, &i), &h) in r.iter_mut().zip(gi_r).zip(gh_r) {
                *r = sigmoid(i + h);
            }
            for ((z, &i), &h) in z.iter_mut().zip(gi_z).zip(gh_z) {
                *z = sigmoid(i + h);
            }
            for (((n, &i), &h), &r) in n.iter_mut().zip(gi_n).zip(gh_n).zip(&*r) {
                *n = tanh(i + r * h);
            }
            for (((h, &z), &n), &hp) in h.iter_mut().zip(&*z).zip(&*n).zip(hp) {
                *h = (T::one() - z) * n + z * hp;
            }
        }
    }
}
