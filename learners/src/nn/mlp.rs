//! A plain multilayer perceptron (Linear, ReLU, ..., Linear, activation):
//! the paper's variation network q(m_g | traj_i) is FC 64, ReLU, two FC 64
//! layers and an output layer.

use ndarray::{Array2, ArrayView2};

use super::activation::{relu_forward, Activation};
use super::linear::Linear;
use super::{flat, flat_mut, Init, Params, Real};

/// Linear layers with ReLU between them.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<T> {
    /// The layers, input first.
    pub layers: Vec<Linear<T>>,
    /// Output activation.
    pub out_act: Activation,
}

/// Forward activations and backward scratch for batch B.
#[derive(Clone, Debug)]
pub struct MlpCache<T> {
    /// Input `[B, in]`; the caller fills it.
    pub x: Array2<T>,
    /// Output of each layer after its activation; the last is the output.
    acts: Vec<Array2<T>>,
    /// dL/d output; the caller fills it before `backward`.
    pub dy: Array2<T>,
    d: Vec<Array2<T>>,
}

impl<T: Real> MlpCache<T> {
    /// Buffers for `net` and batch `batch`.
    pub fn new(net: &Mlp<T>, batch: usize) -> Self {
        let acts: Vec<Array2<T>> = net
            .layers
            .iter()
            .map(|l| Array2::zeros((batch, l.outputs())))
            .collect();
        Self {
            x: Array2::zeros((batch, net.layers[0].inputs())),
            d: acts.clone(),
            dy: Array2::zeros((batch, net.layers[net.layers.len() - 1].outputs())),
            acts,
        }
    }

    /// The output `[B, out]`.
    pub fn y(&self) -> &Array2<T> {
        &self.acts[self.acts.len() - 1]
    }

    /// The output and dL/d output together, to turn one into the other.
    pub fn y_and_dy(&mut self) -> (&Array2<T>, &mut Array2<T>) {
        let last = self.acts.len() - 1;
        (&self.acts[last], &mut self.dy)
    }
}

const NAMES: [&str; 8] = [
    "layers.0.weight",
    "layers.0.bias",
    "layers.1.weight",
    "layers.1.bias",
    "layers.2.weight",
    "layers.2.bias",
    "layers.3.weight",
    "layers.3.bias",
];

impl<T: Real> Mlp<T> {
    /// Widths `[in, h1, ..., out]` (at most four layers).
    pub fn new(widths: &[usize], out_act: Activation, init: &mut Init) -> Self {
        assert!((2..=5).contains(&widths.len()), "an Mlp has 1 to 4 layers");
        let layers = widths
            .windows(2)
            .map(|w| Linear::new(w[0], w[1], init))
            .collect();
        Self { layers, out_act }
    }

    /// All-zero network of the same shape (a gradient accumulator).
    pub fn zeros_like(&self) -> Self {
        Self {
            layers: self.layers.iter().map(Linear::zeros_like).collect(),
            out_act: self.out_act,
        }
    }

    /// Forward pass of `cache.x`.
    pub fn forward(&self, cache: &mut MlpCache<T>) {
        let last = self.layers.len() - 1;
        for (k, layer) in self.layers.iter().enumerate() {
            let (before, rest) = cache.acts.split_at_mut(k);
            let input = if k == 0 {
                cache.x.view()
            } else {
                before[k - 1].view()
            };
            layer.forward(input, rest[0].view_mut());
            if k < last {
                let y = rest[0].view();
                let copy = &mut cache.d[k];
                copy.assign(&y);
                relu_forward(copy.view(), rest[0].view_mut());
            }
        }
        self.out_act.forward_inplace(cache.acts[last].view_mut());
    }

    /// Backward pass of `cache.dy`, accumulating into `grad`.
    pub fn backward(&self, cache: &mut MlpCache<T>, grad: &mut Self) {
        let last = self.layers.len() - 1;
        self.out_act
            .backward_inplace(cache.acts[last].view(), cache.dy.view_mut());
        cache.d[last].assign(&cache.dy);
        for k in (0..=last).rev() {
            let input: ArrayView2<T> = if k == 0 {
                cache.x.view()
            } else {
                cache.acts[k - 1].view()
            };
            let (below, here) = cache.d.split_at_mut(k);
            let dx = if k == 0 {
                None
            } else {
                Some(below[k - 1].view_mut())
            };
            self.layers[k].backward(input, here[0].view(), Some(&mut grad.layers[k]), dx);
            if k > 0 {
                // Through the ReLU of layer k - 1, in place.
                ndarray::Zip::from(&mut below[k - 1])
                    .and(&cache.acts[k - 1])
                    .for_each(|d, &y| {
                        if y <= T::zero() {
                            *d = T::zero()
                        }
                    });
            }
        }
    }
}

impl<T: Real> Params<T> for Mlp<T> {
    fn tensor_count(&self) -> usize {
        2 * self.layers.len()
    }
    fn tensor_name(&self, k: usize) -> &'static str {
        NAMES[k]
    }
    fn tensor(&self, k: usize) -> &[T] {
        let l = &self.layers[k / 2];
        if k.is_multiple_of(2) {
            flat(&l.weight)
        } else {
            flat(&l.bias)
        }
    }
    fn tensor_mut(&mut self, k: usize) -> &mut [T] {
        let l = &mut self.layers[k / 2];
        if k.is_multiple_of(2) {
            flat_mut(&mut l.weight)
        } else {
            flat_mut(&mut l.bias)
        }
    }
}
