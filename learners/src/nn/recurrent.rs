//! The paper's network shape (section 6.1, "Model Parameters"): FC 64,
//! ReLU, GRU 64, FC to the output, then an output activation. Used by the
//! critic, the moving actor and the communication actor.

use ndarray::{Array2, ArrayView2};

use super::activation::{relu_backward, relu_forward, Activation};
use super::gru::{GruCache, GruCell, GruScratch};
use super::linear::Linear;
use super::{flat, flat_mut, Init, Params, Real};

/// FC -> ReLU -> GRU -> FC -> activation.
#[derive(Clone, Debug, PartialEq)]
pub struct RecurrentNet<T> {
    /// Input layer.
    pub fc: Linear<T>,
    /// Recurrent layer.
    pub gru: GruCell<T>,
    /// Output layer.
    pub head: Linear<T>,
    /// Output activation.
    pub out_act: Activation,
}

/// Activations of a forward pass over a sequence of length L for batch B,
/// and the scratch of its backward pass; allocated once and reused.
#[derive(Clone, Debug)]
pub struct RecurrentCache<T> {
    /// Inputs per step, `[L][B, in]`; the caller fills them.
    pub x: Vec<Array2<T>>,
    a1: Vec<Array2<T>>,
    gru: Vec<GruCache<T>>,
    /// Output of the last step after the activation, `[B, out]`.
    pub y: Array2<T>,
    /// Output of the last step before the activation (logits), `[B, out]`.
    pub pre: Array2<T>,
    /// Weight lambda of a penalty lambda * mean(pre^2) added to the loss by
    /// `backward` (0 = none). Keeps sigmoid outputs from saturating, as in
    /// the MADDPG reference implementation.
    pub preact_penalty: T,
    /// Logits within [-margin, margin] go unpenalised: the penalty is
    /// lambda * mean(max(0, |pre| - margin)^2), which keeps outputs off their
    /// saturated ends without pulling them to the middle (0 = the plain
    /// penalty above).
    pub preact_margin: T,
    /// dL/dy of the last step; the caller fills it before `backward`.
    pub dy: Array2<T>,
    /// dL/dx of the last step's input, written by `backward`.
    pub dx: Array2<T>,
    dh: Array2<T>,
    da1: Array2<T>,
    dz1: Array2<T>,
    scratch: GruScratch<T>,
}

impl<T: Real> RecurrentCache<T> {
    /// Buffers for `net` with batch `batch` and sequence length `seq`.
    pub fn new(net: &RecurrentNet<T>, batch: usize, seq: usize) -> Self {
        let (i, h, o) = (net.fc.inputs(), net.gru.hidden(), net.head.outputs());
        Self {
            x: (0..seq).map(|_| Array2::zeros((batch, i))).collect(),
            a1: (0..seq).map(|_| Array2::zeros((batch, h))).collect(),
            gru: (0..seq).map(|_| GruCache::new(batch, h)).collect(),
            y: Array2::zeros((batch, o)),
            pre: Array2::zeros((batch, o)),
            preact_penalty: T::zero(),
            preact_margin: T::zero(),
            dy: Array2::zeros((batch, o)),
            dx: Array2::zeros((batch, i)),
            dh: Array2::zeros((batch, h)),
            da1: Array2::zeros((batch, h)),
            dz1: Array2::zeros((batch, h)),
            scratch: GruScratch::new(batch, h),
        }
    }

    /// Sequence length L.
    pub fn seq_len(&self) -> usize {
        self.x.len()
    }

    /// Hidden state after the last step, `[B, H]`.
    pub fn hidden(&self) -> &Array2<T> {
        &self.gru[self.gru.len() - 1].h
    }
}

impl<T: Real> RecurrentNet<T> {
    /// A network `inputs -> hidden (FC, GRU) -> outputs`.
    pub fn new(
        inputs: usize,
        hidden: usize,
        outputs: usize,
        out_act: Activation,
        init: &mut Init,
    ) -> Self {
        Self {
            fc: Linear::new(inputs, hidden, init),
            gru: GruCell::new(hidden, hidden, init),
            head: Linear::new(hidden, outputs, init),
            out_act,
        }
    }

    /// All-zero network of the same shape (a gradient accumulator).
    pub fn zeros_like(&self) -> Self {
        Self {
            fc: self.fc.zeros_like(),
            gru: self.gru.zeros_like(),
            head: self.head.zeros_like(),
            out_act: self.out_act,
        }
    }

    /// Runs the sequence in `cache.x` from hidden state `h0: [B, H]`; the
    /// output of the last step lands in `cache.y`.
    pub fn forward(&self, cache: &mut RecurrentCache<T>, h0: ArrayView2<T>) {
        let steps = cache.seq_len();
        for t in 0..steps {
            self.fc.forward(cache.x[t].view(), cache.dz1.view_mut());
            relu_forward(cache.dz1.view(), cache.a1[t].view_mut());
            let (before, rest) = cache.gru.split_at_mut(t);
            let h_prev = if t == 0 { h0 } else { before[t - 1].h.view() };
            self.gru.forward(cache.a1[t].view(), h_prev, &mut rest[0]);
        }
        let last = &cache.gru[steps - 1];
        self.head.forward(last.h.view(), cache.pre.view_mut());
        cache.y.assign(&cache.pre);
        self.out_act.forward_inplace(cache.y.view_mut());
    }

    /// Backpropagates `cache.dy` (dL/d output of the last step) through
    /// time, accumulating parameter gradients into `grad` and writing the
    /// last step's input gradient into `cache.dx` when `want_dx`.
    pub fn backward(&self, cache: &mut RecurrentCache<T>, grad: &mut Self, want_dx: bool) {
        self.backward_into(cache, Some(grad), want_dx);
    }

    /// Only the last step's input gradient `cache.dx`, no parameter
    /// gradients: what the actor's update needs from the critic (dQ/da),
    /// at about three quarters of the cost of [`Self::backward`]. The input
    /// gradient is the same, bit for bit.
    pub fn backward_input(&self, cache: &mut RecurrentCache<T>) {
        self.backward_into(cache, None, true);
    }

    fn backward_into(
        &self,
        cache: &mut RecurrentCache<T>,
        mut grad: Option<&mut Self>,
        want_dx: bool,
    ) {
        let steps = cache.seq_len();
        self.out_act
            .backward_inplace(cache.y.view(), cache.dy.view_mut());
        if cache.preact_penalty > T::zero() {
            let scale = cache.preact_penalty * T::of(2.0 / cache.pre.len() as f64);
            let m = cache.preact_margin;
            if m > T::zero() {
                let excess = |z: T| z - z.max(-m).min(m);
                cache
                    .dy
                    .zip_mut_with(&cache.pre, |d, &z| *d += scale * excess(z));
            } else {
                cache.dy.zip_mut_with(&cache.pre, |d, &z| *d += scale * z);
            }
        }
        let last_h = cache.gru[steps - 1].h.view();
        self.head.backward(
            last_h,
            cache.dy.view(),
            grad.as_deref_mut().map(|g| &mut g.head),
            Some(cache.dh.view_mut()),
        );
        for t in (0..steps).rev() {
            // The first step starts from a stored hidden state, which takes
            // no gradient.
            self.gru.backward(
                cache.a1[t].view(),
                &cache.gru[t],
                &mut cache.dh,
                grad.as_deref_mut().map(|g| &mut g.gru),
                Some(cache.da1.view_mut()),
                &mut cache.scratch,
                t > 0,
            );
            relu_backward(cache.a1[t].view(), cache.da1.view(), cache.dz1.view_mut());
            let dx = if t + 1 == steps && want_dx {
                Some(cache.dx.view_mut())
            } else {
                None
            };
            self.fc.backward(
                cache.x[t].view(),
                cache.dz1.view(),
                grad.as_deref_mut().map(|g| &mut g.fc),
                dx,
            );
        }
    }
}

const NAMES: [&str; 8] = [
    "fc.weight",
    "fc.bias",
    "gru.weight_ih",
    "gru.weight_hh",
    "gru.bias_ih",
    "gru.bias_hh",
    "head.weight",
    "head.bias",
];

impl<T: Real> Params<T> for RecurrentNet<T> {
    fn tensor_count(&self) -> usize {
        8
    }
    fn tensor_name(&self, k: usize) -> &'static str {
        NAMES[k]
    }
    fn tensor(&self, k: usize) -> &[T] {
        match k {
            0 => flat(&self.fc.weight),
            1 => flat(&self.fc.bias),
            2 => flat(&self.gru.weight_ih),
            3 => flat(&self.gru.weight_hh),
            4 => flat(&self.gru.bias_ih),
            5 => flat(&self.gru.bias_hh),
            6 => flat(&self.head.weight),
            _ => flat(&self.head.bias),
        }
    }
    fn tensor_mut(&mut self, k: usize) -> &mut [T] {
        match k {
            0 => flat_mut(&mut self.fc.weight),
            1 => flat_mut(&mut self.fc.bias),
            2 => flat_mut(&mut self.gru.weight_ih),
            3 => flat_mut(&mut self.gru.weight_hh),
            4 => flat_mut(&mut self.gru.bias_ih),
            5 => flat_mut(&mut self.gru.bias_hh),
            6 => flat_mut(&mut self.head.weight),
            _ => flat_mut(&mut self.head.bias),
        }
    }
}
