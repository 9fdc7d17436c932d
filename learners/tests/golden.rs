//! Golden tests against PyTorch: `scripts/export_golden.py` wrote the
//! outputs and gradients of the same networks (torch.nn.Linear, GRUCell,
//! activations) and an Adam trajectory; Rust loads the weights and must
//! reproduce them. Tolerances: 1e-10 in f64, 2e-5 (relative to the value's
//! scale) in f32, where our activations use a fast exp.

use learners::nn::{
    Activation, Adam, Init, Mlp, MlpCache, Params, Real, RecurrentCache, RecurrentNet,
};
use ndarray::Array2;
use serde_json::Value;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/golden/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close<T: Real>(got: &[T], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let g = g.to_f64().unwrap();
        assert!(
            (g - w).abs() <= tol * scale,
            "{what}[{k}]: rust {g} vs torch {w}"
        );
    }
}

fn check_recurrent<T: Real>(case: &Value, tol: f64) {
    let d: Vec<usize> = case["dims"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let (b, i, h, o, seq) = (d[0], d[1], d[2], d[3], d[4]);
    let act = match case["activation"].as_str().unwrap() {
        "identity" => Activation::Identity,
        "sigmoid" => Activation::Sigmoid,
        _ => Activation::Tanh,
    };
    let mut net = RecurrentNet::<T>::new(i, h, o, act, &mut Init::new(0));
    for k in 0..net.tensor_count() {
        let name = net.tensor_name(k);
        let values = nums(&case["weights"][name]);
        net.tensor_mut(k)
            .iter_mut()
            .zip(&values)
            .for_each(|(p, &v)| *p = T::of(v));
    }
    let mut cache = RecurrentCache::new(&net, b, seq);
    for (t, x) in case["inputs"].as_array().unwrap().iter().enumerate() {
        let v: Vec<T> = nums(x).into_iter().map(T::of).collect();
        cache.x[t].assign(&Array2::from_shape_vec((b, i), v).unwrap());
    }
    let h0 =
        Array2::from_shape_vec((b, h), nums(&case["h0"]).into_iter().map(T::of).collect()).unwrap();
    net.forward(&mut cache, h0.view());
    let what = format!("{} {}", case["dtype"], case["activation"]);
    close(
        cache.y.as_slice().unwrap(),
        &nums(&case["output"]),
        tol,
        &format!("{what} output"),
    );
    let w =
        Array2::from_shape_vec((b, o), nums(&case["w"]).into_iter().map(T::of).collect()).unwrap();
    cache.dy.assign(&w);
    let mut grad = net.zeros_like();
    net.backward(&mut cache, &mut grad, true);
    for k in 0..net.tensor_count() {
        let name = net.tensor_name(k);
        close(
            grad.tensor(k),
            &nums(&case["grads"][name]),
            tol,
            &format!("{what} grad {name}"),
        );
    }
    close(
        cache.dx.as_slice().unwrap(),
        &nums(&case["dx_last"]),
        tol,
        &format!("{what} dx"),
    );
}

#[test]
fn recurrent_net_matches_pytorch() {
    for case in load("recurrent.json").as_array().unwrap() {
        if case["dtype"] == "float64" {
            check_recurrent::<f64>(case, 1e-10);
        } else {
            check_recurrent::<f32>(case, 2e-5);
        }
    }
}

#[test]
fn mlp_matches_pytorch() {
    let case = load("mlp.json");
    let widths: Vec<usize> = case["widths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let mut net = Mlp::<f64>::new(&widths, Activation::Identity, &mut Init::new(0));
    for k in 0..net.tensor_count() {
        let values = nums(&case["weights"][net.tensor_name(k)]);
        net.tensor_mut(k).copy_from_slice(&values);
    }
    let mut cache = MlpCache::new(&net, 4);
    cache
        .x
        .assign(&Array2::from_shape_vec((4, widths[0]), nums(&case["x"])).unwrap());
    net.forward(&mut cache);
    close(
        cache.y().as_slice().unwrap(),
        &nums(&case["output"]),
        1e-10,
        "mlp output",
    );
    cache
        .dy
        .assign(&Array2::from_shape_vec((4, 3), nums(&case["w"])).unwrap());
    let mut grad = net.zeros_like();
    net.backward(&mut cache, &mut grad);
    for k in 0..net.tensor_count() {
        close(
            grad.tensor(k),
            &nums(&case["grads"][net.tensor_name(k)]),
            1e-10,
            net.tensor_name(k),
        );
    }
}

/// One tensor, for driving Adam directly.
struct Vector(Vec<f64>);

impl Params<f64> for Vector {
    fn tensor_count(&self) -> usize {
        1
    }
    fn tensor_name(&self, _: usize) -> &'static str {
        "p"
    }
    fn tensor(&self, _: usize) -> &[f64] {
        &self.0
    }
    fn tensor_mut(&mut self, _: usize) -> &mut [f64] {
        &mut self.0
    }
}

#[test]
fn adam_matches_pytorch() {
    let case = load("adam.json");
    let mut p = Vector(nums(&case["start"]));
    let mut adam = Adam::new(&p, case["lr"].as_f64().unwrap());
    for g in case["grads"].as_array().unwrap() {
        adam.update(&mut p, &Vector(nums(g)));
    }
    close(&p.0, &nums(&case["after"]), 1e-12, "adam");
}
