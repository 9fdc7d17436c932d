//! Gated recurrent unit with PyTorch's equations and weight layout, so that
//! weights can be exchanged (gate order r, z, n in the 3H rows):
//!
//! r = sigma(W_ir x + b_ir + W_hr h + b_hr)
//! z = sigma(W_iz x + b_iz + W_hz h + b_hz)
//! n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
//! h' = (1 - z) * n + z * h

use ndarray::linalg::general_mat_mul;
use ndarray::{s, Array1, Array2, ArrayView2, ArrayViewMut2, Zip};

use super::activation::{sigmoid, tanh};
use super::real::Real;
use super::Init;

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
        let hs = self.hidden();
        cache.h_prev.assign(&h_prev);
        general_mat_mul(T::one(), &x, &self.weight_ih.t(), T::zero(), &mut cache.gi);
        cache.gi += &self.bias_ih;
        general_mat_mul(
            T::one(),
            &h_prev,
            &self.weight_hh.t(),
            T::zero(),
            &mut cache.gh,
        );
        cache.gh += &self.bias_hh;
        // Row by row over contiguous slices, so the gates vectorise (the
        // same arithmetic per element as a Zip over column slices).
        let rows = cache
            .gi
            .rows()
            .into_iter()
            .zip(cache.gh.rows())
            .zip(cache.h_prev.rows())
            .zip(cache.r.rows_mut())
            .zip(cache.z.rows_mut())
            .zip(cache.n.rows_mut())
            .zip(cache.h.rows_mut());
        for ((((((gi, gh), hp), mut r), mut z), mut n), mut h) in rows {
            let (gi, gh, hp) = (contiguous(&gi), contiguous(&gh), contiguous(&hp));
            let (r, z) = (contiguous_mut(&mut r), contiguous_mut(&mut z));
            let (n, h) = (contiguous_mut(&mut n), contiguous_mut(&mut h));
            let (gi_r, gi_z, gi_n) = (&gi[..hs], &gi[hs..2 * hs], &gi[2 * hs..]);
            let (gh_r, gh_z, gh_n) = (&gh[..hs], &gh[hs..2 * hs], &gh[2 * hs..]);
            for j in 0..hs {
                r[j] = sigmoid(gi_r[j] + gh_r[j]);
            }
            for j in 0..hs {
                z[j] = sigmoid(gi_z[j] + gh_z[j]);
            }
            for j in 0..hs {
                n[j] = tanh(gi_n[j] + r[j] * gh_n[j]);
            }
            for j in 0..hs {
                h[j] = (T::one() - z[j]) * n[j] + z[j] * hp[j];
            }
        }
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
        let hs = self.hidden();
        let one = T::one();
        {
            let (mut dgi_r, mut rest) = scratch.dgi.view_mut().split_at(ndarray::Axis(1), hs);
            let (mut dgi_z, mut dgi_n) = rest.view_mut().split_at(ndarray::Axis(1), hs);
            let (mut dgh_r, mut rest_h) = scratch.dgh.view_mut().split_at(ndarray::Axis(1), hs);
            let (mut dgh_z, mut dgh_n) = rest_h.view_mut().split_at(ndarray::Axis(1), hs);
            let gh_n = cache.gh.slice(s![.., 2 * hs..]);
            // Candidate: d(pre-tanh) into dgi_n, then its parts.
            Zip::from(&mut dgi_n)
                .and(&*dh)
                .and(&cache.z)
                .and(&cache.n)
                .for_each(|dan, &dh, &z, &n| *dan = dh * (one - z) * (one - n * n));
            Zip::from(&mut dgh_n)
                .and(&dgi_n)
                .and(&cache.r)
                .for_each(|dghn, &dan, &r| *dghn = dan * r);
            // Reset gate (pre-sigmoid).
            Zip::from(&mut dgi_r)
                .and(&dgi_n)
                .and(&cache.r)
                .and(gh_n)
                .for_each(|dar, &dan, &r, &ghn| *dar = dan * ghn * r * (one - r));
            // Update gate (pre-sigmoid).
            Zip::from(&mut dgi_z)
                .and(&*dh)
                .and(&cache.z)
                .and(&cache.n)
                .and(&cache.h_prev)
                .for_each(|daz, &dh, &z, &n, &hp| *daz = dh * (hp - n) * z * (one - z));
            dgh_r.assign(&dgi_r);
            dgh_z.assign(&dgi_z);
        }
        if let Some(grad) = grad {
            general_mat_mul(one, &scratch.dgi.t(), &x, one, &mut grad.weight_ih);
            general_mat_mul(
                one,
                &scratch.dgh.t(),
                &cache.h_prev,
                one,
                &mut grad.weight_hh,
            );
            for row in scratch.dgi.rows() {
                grad.bias_ih += &row;
            }
            for row in scratch.dgh.rows() {
                grad.bias_hh += &row;
            }
        }
        if let Some(mut dx) = dx {
            general_mat_mul(one, &scratch.dgi, &self.weight_ih, T::zero(), &mut dx);
        }
        if !want_dh_prev {
            return;
        }
        // dh_prev = dh * z + dgh W_hh.
        Zip::from(&mut *dh)
            .and(&cache.z)
            .for_each(|d, &z| *d = *d * z);
        general_mat_mul(one, &scratch.dgh, &self.weight_hh, one, dh);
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

/// A row of a standard-layout array as a slice.
fn contiguous<'a, T>(row: &'a ndarray::ArrayView1<'_, T>) -> &'a [T] {
    row.as_slice()
        .expect("rows of the GRU's buffers are contiguous")
}

/// A mutable row of a standard-layout array as a slice.
fn contiguous_mut<'a, T>(row: &'a mut ndarray::ArrayViewMut1<'_, T>) -> &'a mut [T] {
    row.as_slice_mut()
        .expect("rows of the GRU's buffers are contiguous")
}
