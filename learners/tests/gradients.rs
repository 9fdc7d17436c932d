//! Finite-difference gradient checks in f64 (central differences, eps 1e-5)
//! for every layer and every network, including the GRU over several steps.

use learners::nn::{Activation, Init, Mlp, MlpCache, Params, RecurrentCache, RecurrentNet};
use ndarray::Array2;

const EPS: f64 = 1e-5;

fn random(shape: (usize, usize), seed: u64) -> Array2<f64> {
    let mut init = Init::new(seed);
    Array2::from_shape_fn(shape, |_| init.uniform(1.0))
}

fn assert_close(analytic: f64, numeric: f64, what: &str) {
    let tol = 1e-6 + 1e-5 * numeric.abs().max(analytic.abs());
    assert!(
        (analytic - numeric).abs() <= tol,
        "{what}: analytic {analytic} vs numeric {numeric}"
    );
}

/// Compares every parameter gradient in `grad` with central differences of `loss`.
fn check_params<P: Params<f64> + Clone>(net: &P, grad: &P, loss: impl Fn(&P) -> f64, label: &str) {
    for k in 0..net.tensor_count() {
        for j in 0..net.tensor(k).len() {
            let mut plus = net.clone();
            plus.tensor_mut(k)[j] += EPS;
            let mut minus = net.clone();
            minus.tensor_mut(k)[j] -= EPS;
            let numeric = (loss(&plus) - loss(&minus)) / (2.0 * EPS);
            assert_close(
                grad.tensor(k)[j],
                numeric,
                &format!("{label} {}[{j}]", net.tensor_name(k)),
            );
        }
    }
}

/// Checks every parameter and the last-step input of a recurrent net for
/// the loss L = sum(y * w).
fn check_recurrent(act: Activation, seq: usize) {
    let (b, i, h, o) = (3, 5, 4, 2);
    let net = RecurrentNet::<f64>::new(i, h, o, act, &mut Init::new(1));
    let h0 = random((b, h), 2);
    let xs: Vec<Array2<f64>> = (0..seq).map(|t| random((b, i), 10 + t as u64)).collect();
    let w = random((b, o), 3);
    let loss = |net: &RecurrentNet<f64>, xs: &[Array2<f64>]| {
        let mut c = RecurrentCache::new(net, b, seq);
        for (t, x) in xs.iter().enumerate() {
            c.x[t].assign(x);
        }
        net.forward(&mut c, h0.view());
        (&c.y * &w).sum()
    };
    let mut cache = RecurrentCache::new(&net, b, seq);
    for (t, x) in xs.iter().enumerate() {
        cache.x[t].assign(x);
    }
    net.forward(&mut cache, h0.view());
    cache.dy.assign(&w);
    let mut grad = net.zeros_like();
    net.backward(&mut cache, &mut grad, true);
    check_params(&net, &grad, |n| loss(n, &xs), &format!("{act:?} L={seq}"));
    for (bi, ii) in [(0, 0), (1, 3), (2, 4)] {
        let mut plus = xs.clone();
        plus[seq - 1][[bi, ii]] += EPS;
        let mut minus = xs.clone();
        minus[seq - 1][[bi, ii]] -= EPS;
        let numeric = (loss(&net, &plus) - loss(&net, &minus)) / (2.0 * EPS);
        assert_close(
            cache.dx[[bi, ii]],
            numeric,
            &format!("{act:?} L={seq} dx[{bi},{ii}]"),
        );
    }
}

#[test]
fn recurrent_net_gradients_one_step() {
    for act in [Activation::Identity, Activation::Sigmoid, Activation::Tanh] {
        check_recurrent(act, 1);
    }
}

/// The pre-activation penalty's gradient, plain and with a margin, against
/// finite differences of L = sum(y * w) + lambda mean(max(0, |pre| - m)^2).
#[test]
fn preact_penalty_gradients_with_and_without_a_margin() {
    let (b, i, h, o, seq) = (3, 5, 4, 2, 2);
    let net = RecurrentNet::<f64>::new(i, h, o, Activation::Sigmoid, &mut Init::new(5));
    let h0 = random((b, h), 2);
    let xs: Vec<Array2<f64>> = (0..seq).map(|t| random((b, i), 20 + t as u64)).collect();
    let w = random((b, o), 3);
    let lambda = 0.5;
    for margin in [0.0, 0.1] {
        let loss = |net: &RecurrentNet<f64>| {
            let mut c = RecurrentCache::new(net, b, seq);
            for (t, x) in xs.iter().enumerate() {
                c.x[t].assign(x);
            }
            net.forward(&mut c, h0.view());
            let excess = c.pre.mapv(|z: f64| (z.abs() - margin).max(0.0));
            (&c.y * &w).sum() + lambda * excess.mapv(|e| e * e).mean().unwrap()
        };
        let mut cache = RecurrentCache::new(&net, b, seq);
        for (t, x) in xs.iter().enumerate() {
            cache.x[t].assign(x);
        }
        cache.preact_penalty = lambda;
        cache.preact_margin = margin;
        net.forward(&mut cache, h0.view());
        if margin > 0.0 {
            let inside = cache.pre.iter().filter(|z| z.abs() <= margin).count();
            assert!(
                inside > 0 && inside < cache.pre.len(),
                "the margin should split the logits"
            );
        }
        cache.dy.assign(&w);
        let mut grad = net.zeros_like();
        net.backward(&mut cache, &mut grad, false);
        check_params(&net, &grad, loss, &format!("preact margin {margin}"));
    }
}

#[test]
fn gru_backpropagation_through_four_steps() {
    check_recurrent(Activation::Identity, 4);
    check_recurrent(Activation::Sigmoid, 3);
}

#[test]
fn mlp_gradients() {
    let (b, widths) = (4, [5usize, 6, 6, 6, 3]);
    for act in [Activation::Identity, Activation::Sigmoid] {
        let net = Mlp::<f64>::new(&widths, act, &mut Init::new(4));
        let x = random((b, widths[0]), 5);
        let w = random((b, 3), 6);
        let loss = |net: &Mlp<f64>| {
            let mut c = MlpCache::new(net, b);
            c.x.assign(&x);
            net.forward(&mut c);
            (c.y() * &w).sum()
        };
        let mut cache = MlpCache::new(&net, b);
        cache.x.assign(&x);
        net.forward(&mut cache);
        cache.dy.assign(&w);
        let mut grad = net.zeros_like();
        net.backward(&mut cache, &mut grad);
        check_params(&net, &grad, loss, &format!("mlp {act:?}"));
    }
}

#[test]
fn linear_and_gru_fast_paths_match_their_naive_references() {
    let mut init = Init::new(8);
    let lin = learners::nn::Linear::<f64>::new(7, 5, &mut init);
    let x = random((4, 7), 9);
    let mut y = Array2::zeros((4, 5));
    lin.forward(x.view(), y.view_mut());
    let r = lin.forward_reference(x.view());
    assert!((&y - &r).iter().all(|d| d.abs() < 1e-12));

    let gru = learners::nn::GruCell::<f64>::new(7, 6, &mut init);
    let h = random((4, 6), 10);
    let mut cache = learners::nn::gru::GruCache::new(4, 6);
    gru.forward(x.view(), h.view(), &mut cache);
    let r = gru.forward_reference(x.view(), h.view());
    assert!((&cache.h - &r).iter().all(|d| d.abs() < 1e-12));
}

/// The actor's update reads dQ/da from the critic through the cheaper
/// `backward_input`, which skips the critic's parameter gradients: its dx
/// must be the one `backward` writes, bit for bit.
#[test]
fn backward_input_gives_the_same_input_gradient_as_backward() {
    for seq in [1, 3] {
        let (b, i, h, o) = (4, 6, 5, 1);
        let net = RecurrentNet::<f32>::new(i, h, o, Activation::Identity, &mut Init::new(7));
        let h0 = Array2::from_shape_fn((b, h), |(r, c)| ((r * h + c) as f32 * 0.37).sin());
        let fill = |cache: &mut RecurrentCache<f32>| {
            for t in 0..seq {
                cache.x[t] = Array2::from_shape_fn((b, i), |(r, c)| {
                    ((t * 31 + r * i + c) as f32 * 0.71).cos()
                });
            }
            net.forward(cache, h0.view());
            cache.dy.fill(-0.25);
        };
        let mut full = RecurrentCache::new(&net, b, seq);
        fill(&mut full);
        let mut grad = net.zeros_like();
        net.backward(&mut full, &mut grad, true);
        let mut input_only = RecurrentCache::new(&net, b, seq);
        fill(&mut input_only);
        net.backward_input(&mut input_only);
        assert_eq!(input_only.dx, full.dx, "seq {seq}");
        assert!(
            full.dx.iter().any(|&v| v != 0.0),
            "seq {seq}: dx is all zero"
        );
    }
}
