//! Linear probes of what a policy's messages carry (`concomm eval --probe`).
//!
//! The execution phase is run as usual (no exploration, the normal channel),
//! and at every step each vehicle's features and a few facts about its world
//! are recorded. A ridge regression from a feature set to each fact is fitted
//! on the first half of the episodes and scored on the others (held-out R²).
//! The feature sets are the vehicle's own observation o_i (the control), the
//! message it sends m_i, the aggregate it receives m_g, and o_i with m_g
//! together: where `o_i + m_g` predicts a fact better than `o_i` alone, the
//! messages bring the vehicle something it cannot see.
//!
//! The facts: its position (x, y, as fractions of the map), its battery,
//! the event level of its own cell at this hour, the map's mean event level
//! at this hour (the fleet's world, which no vehicle sees), and the hour of
//! the day (as its sine and cosine; episodes start at a random hour and the
//! observation has no clock).

use env_core::World;

use crate::acting::ActingState;
use crate::error::{LearnError, Result};
use crate::eval::EvalSetup;
use crate::networks::Networks;

/// What each probe predicts, in the order of [`ProbeReport::r2`]'s columns.
pub const TARGETS: [&str; 7] = [
    "x",
    "y",
    "battery",
    "local_level",
    "global_level",
    "hour_sin",
    "hour_cos",
];

/// What a probe reads, in the order of [`ProbeReport::r2`]'s rows.
pub const FEATURES: [&str; 4] = ["observation", "message", "received", "observation+received"];

/// Ridge penalty per training sample, on standardised features: enough to
/// keep the normal equations well conditioned when features are constant or
/// collinear (a saturated message unit), small against their variance.
pub const RIDGE: f64 = 1e-3;

/// The samples of every vehicle-step, with the episode each came from.
#[derive(Default)]
pub struct ProbeData {
    /// Rows of o_i, `[samples, obs_dim]`.
    pub observation: Vec<Vec<f64>>,
    /// Rows of m_i, `[samples, k]`.
    pub message: Vec<Vec<f64>>,
    /// Rows of m_g, `[samples, r]`.
    pub received: Vec<Vec<f64>>,
    /// The facts of [`TARGETS`] per sample.
    pub targets: Vec<[f64; TARGETS.len()]>,
    /// Index of the sample's episode in the setup's seeds.
    pub episode: Vec<usize>,
}

impl ProbeData {
    /// The rows of feature set `f` (an index of [`FEATURES`]).
    fn features(&self, f: usize) -> Vec<Vec<f64>> {
        match f {
            0 => self.observation.clone(),
            1 => self.message.clone(),
            2 => self.received.clone(),
            _ => self
                .observation
                .iter()
                .zip(&self.received)
                .map(|(o, m)| o.iter().chain(m).copied().collect())
                .collect(),
        }
    }
}

/// Runs one episode per seed of `setup` with the policy `nets` (normal
/// channel, no exploration) and records every vehicle-step.
pub fn collect(nets: &Networks, setup: &EvalSetup) -> Result<ProbeData> {
    if nets.message_dim() == 0 {
        return Err(LearnError::Usage(
            "--probe: this policy sends no messages (DDPG); probe a ConComm checkpoint".into(),
        ));
    }
    let mut data = ProbeData::default();
    let cfg = &setup.world;
    let (k, r) = (nets.message_dim(), nets.received_dim());
    for (e, &seed) in setup.seeds.iter().enumerate() {
        let mut world = World::from_valid(cfg.clone(), setup.map.clone())?;
        world.reset(seed);
        let n = world.num_vehicles();
        let d = world.obs_dim();
        let mut acting = ActingState::new(nets, n);
        let (mut unit, mut physical, mut rewards) =
            (vec![0.0; 2 * n], vec![0.0; 2 * n], vec![0.0; n]);
        let mut obs = vec![0.0; n * d];
        for _ in 0..setup.steps {
            obs.copy_from_slice(world.observations());
            acting.listen(nets, &world)?;
            let hour = world.hour() as usize;
            let levels = world.map().hour_levels(hour);
            let global = levels.iter().map(|&l| l as f64).sum::<f64>() / levels.len() as f64;
            let angle = std::f64::consts::TAU * hour as f64 / 24.0;
            for v in 0..n {
                let p = world.positions()[v];
                let (i, j) = (
                    ((p[0] + 0.5) as usize).min(cfg.width - 1),
                    ((p[1] + 0.5) as usize).min(cfg.height - 1),
                );
                data.observation
                    .push(obs[v * d..(v + 1) * d].iter().map(|&x| x as f64).collect());
                data.message.push(
                    acting.messages[v * k..(v + 1) * k]
                        .iter()
                        .map(|&x| x as f64)
                        .collect(),
                );
                data.received.push(
                    acting.received[v * r..(v + 1) * r]
                        .iter()
                        .map(|&x| x as f64)
                        .collect(),
                );
                data.targets.push([
                    p[0] as f64 / (cfg.width - 1).max(1) as f64,
                    p[1] as f64 / (cfg.height - 1).max(1) as f64,
                    world.batteries()[v] as f64,
                    world.map().level(hour, i, j) as f64,
                    global,
                    angle.sin(),
                    angle.cos(),
                ]);
                data.episode.push(e);
            }
            acting.act(nets, &obs, &mut unit, |_| {});
            crate::action::to_physical(cfg, &unit, &mut physical);
            if world.step(&physical, &mut rewards)?.terminated {
                break;
            }
        }
    }
    Ok(data)
}

/// Held-out R² of every feature set (rows, [`FEATURES`]) for every target
/// (columns, [`TARGETS`]); NaN where the held-out target does not vary.
pub struct ProbeReport {
    pub r2: Vec<[f64; TARGETS.len()]>,
    /// Samples the probes were fitted on and scored on.
    pub train_samples: usize,
    pub test_samples: usize,
}

/// Fits every probe on the episodes before `split` and scores it on the rest.
pub fn probe(data: &ProbeData, split: usize) -> Result<ProbeReport> {
    let train: Vec<usize> = (0..data.episode.len())
        .filter(|&s| data.episode[s] < split)
        .collect();
    let test: Vec<usize> = (0..data.episode.len())
        .filter(|&s| data.episode[s] >= split)
        .collect();
    if train.is_empty() || test.is_empty() {
        return Err(LearnError::Usage(
            "--probe needs at least 2 episodes (half to fit the probes, half to score them)".into(),
        ));
    }
    let mut r2 = Vec::with_capacity(FEATURES.len());
    for f in 0..FEATURES.len() {
        let x = data.features(f);
        let (xtr, xte): (Vec<_>, Vec<_>) = (
            train.iter().map(|&s| x[s].clone()).collect(),
            test.iter().map(|&s| x[s].clone()).collect(),
        );
        let mut row = [f64::NAN; TARGETS.len()];
        for (t, cell) in row.iter_mut().enumerate() {
            let ytr: Vec<f64> = train.iter().map(|&s| data.targets[s][t]).collect();
            let yte: Vec<f64> = test.iter().map(|&s| data.targets[s][t]).collect();
            *cell = ridge_r2(&xtr, &ytr, &xte, &yte, RIDGE)?;
        }
        r2.push(row);
    }
    Ok(ProbeReport {
        r2,
        train_samples: train.len(),
        test_samples: test.len(),
    })
}

/// R² on (`xte`, `yte`) of a ridge regression fitted on (`xtr`, `ytr`):
/// features standardised with the training means and deviations (a constant
/// feature drops out), an intercept, and a penalty `lambda` per training
/// sample. NaN when the held-out target is constant.
pub fn ridge_r2(
    xtr: &[Vec<f64>],
    ytr: &[f64],
    xte: &[Vec<f64>],
    yte: &[f64],
    lambda: f64,
) -> Result<f64> {
    let d = xtr.first().map_or(0, Vec::len);
    let n = xtr.len() as f64;
    let mean: Vec<f64> = (0..d)
        .map(|j| xtr.iter().map(|x| x[j]).sum::<f64>() / n)
        .collect();
    let scale: Vec<f64> = (0..d)
        .map(|j| {
            let var = xtr.iter().map(|x| (x[j] - mean[j]).powi(2)).sum::<f64>() / n;
            if var > 1e-12 {
                1.0 / var.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let ymean = ytr.iter().sum::<f64>() / n;
    let z = |x: &[f64]| -> Vec<f64> { (0..d).map(|j| (x[j] - mean[j]) * scale[j]).collect() };
    // Normal equations (Z'Z + lambda n I) w = Z'(y - mean y).
    let mut a = vec![0.0; d * d];
    let mut b = vec![0.0; d];
    for (x, &y) in xtr.iter().zip(ytr) {
        let zx = z(x);
        for i in 0..d {
            b[i] += zx[i] * (y - ymean);
            for j in 0..=i {
                a[i * d + j] += zx[i] * zx[j];
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            a[j * d + i] = a[i * d + j];
        }
        a[i * d + i] += lambda * n;
    }
    let w = solve_spd(&mut a, &mut b, d)?;
    let ytest_mean = yte.iter().sum::<f64>() / yte.len() as f64;
    let (mut sse, mut sst) = (0.0, 0.0);
    for (x, &y) in xte.iter().zip(yte) {
        let pred = ymean + z(x).iter().zip(&w).map(|(a, b)| a * b).sum::<f64>();
        sse += (y - pred).powi(2);
        sst += (y - ytest_mean).powi(2);
    }
    Ok(if sst > 1e-12 {
        1.0 - sse / sst
    } else {
        f64::NAN
    })
}

/// Solves `a x = b` for a symmetric positive-definite `a` (`[d, d]`, row
/// major) by Cholesky; `a` and `b` are overwritten.
fn solve_spd(a: &mut [f64], b: &mut [f64], d: usize) -> Result<Vec<f64>> {
    for j in 0..d {
        let mut diag = a[j * d + j];
        for k in 0..j {
            diag -= a[j * d + k] * a[j * d + k];
        }
        if diag <= 0.0 || !diag.is_finite() {
            return Err(LearnError::Usage(format!(
                "--probe: the probe's normal equations are not positive definite (pivot {j}: {diag})"
            )));
        }
        let l = diag.sqrt();
        a[j * d + j] = l;
        for i in j + 1..d {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= a[i * d + k] * a[j * d + k];
            }
            a[i * d + j] = s / l;
        }
    }
    for i in 0..d {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * d + k] * b[k];
        }
        b[i] = s / a[i * d + i];
    }
    for i in (0..d).rev() {
        let mut s = b[i];
        for k in i + 1..d {
            s -= a[k * d + i] * b[k];
        }
        b[i] = s / a[i * d + i];
    }
    Ok(b.to_vec())
}

/// The report as JSON: `{features: {target: R²}}` and the sample counts.
pub fn report_json(r: &ProbeReport) -> serde_json::Value {
    let rows: serde_json::Map<String, serde_json::Value> = FEATURES
        .iter()
        .zip(&r.r2)
        .map(|(f, row)| {
            let cells: serde_json::Map<String, serde_json::Value> = TARGETS
                .iter()
                .zip(row)
                .map(|(t, v)| (t.to_string(), json_number(*v)))
                .collect();
            (f.to_string(), serde_json::Value::Object(cells))
        })
        .collect();
    serde_json::json!({
        "probe_r2": rows,
        "train_samples": r.train_samples,
        "test_samples": r.test_samples,
    })
}

fn json_number(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// The report as a text table, one row per feature set.
pub fn report_text(r: &ProbeReport) -> String {
    let mut out = format!(
        "held-out R² of linear probes ({} vehicle-steps fitted, {} scored):\n  {:<22}",
        r.train_samples, r.test_samples, "features \\ target"
    );
    for t in TARGETS {
        out += &format!("{t:>13}");
    }
    for (f, row) in FEATURES.iter().zip(&r.r2) {
        out += &format!("\n  {f:<22}");
        for v in row {
            out += &if v.is_nan() {
                format!("{:>13}", "-")
            } else {
                format!("{v:>13.3}")
            };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of numbers in [0, 1) (no rand dependency here).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn cholesky_solves_a_known_system() {
        // [[4, 2], [2, 3]] x = [2, 1] -> x = [0.5, 0]
        let (mut a, mut b) = (vec![4.0, 2.0, 2.0, 3.0], vec![2.0, 1.0]);
        let x = solve_spd(&mut a, &mut b, 2).unwrap();
        assert!((x[0] - 0.5).abs() < 1e-12 && x[1].abs() < 1e-12, "{x:?}");
    }

    #[test]
    fn a_message_that_encodes_the_position_exactly_has_r2_one() {
        let mut s = 1;
        let pos: Vec<f64> = (0..400).map(|_| lcg(&mut s)).collect();
        // The "message": an affine code of the position plus a useless unit.
        let x: Vec<Vec<f64>> = pos.iter().map(|&p| vec![3.0 * p - 1.0, 0.5]).collect();
        let r2 = ridge_r2(&x[..200], &pos[..200], &x[200..], &pos[200..], 1e-9).unwrap();
        assert!(r2 > 0.999_999, "{r2}");
    }

    #[test]
    fn a_message_that_encodes_nothing_has_r2_near_zero() {
        let mut s = 2;
        let pos: Vec<f64> = (0..4000).map(|_| lcg(&mut s)).collect();
        let x: Vec<Vec<f64>> = (0..4000)
            .map(|_| vec![lcg(&mut s), lcg(&mut s), lcg(&mut s)])
            .collect();
        let r2 = ridge_r2(&x[..2000], &pos[..2000], &x[2000..], &pos[2000..], RIDGE).unwrap();
        assert!(r2.abs() < 0.01, "{r2}");
    }

    #[test]
    fn a_constant_held_out_target_is_nan_not_a_number() {
        let x = vec![vec![0.0], vec![1.0], vec![2.0]];
        let r2 = ridge_r2(&x, &[0.0, 1.0, 2.0], &x, &[5.0, 5.0, 5.0], RIDGE).unwrap();
        assert!(r2.is_nan());
    }

    #[test]
    fn probes_split_by_episode_and_refuse_a_single_one() {
        let mut data = ProbeData::default();
        let mut s = 3;
        for e in 0..2 {
            for _ in 0..100 {
                let p = lcg(&mut s);
                data.observation.push(vec![p, lcg(&mut s)]);
                data.message.push(vec![lcg(&mut s)]);
                data.received.push(vec![2.0 * p]);
                data.targets.push([p, lcg(&mut s), 0.5, 1.0, 2.0, p, -p]);
                data.episode.push(e);
            }
        }
        let r = probe(&data, 1).unwrap();
        assert_eq!((r.train_samples, r.test_samples), (100, 100));
        // x is in the observation and in the received value, not in the message.
        assert!(r.r2[0][0] > 0.999 && r.r2[2][0] > 0.999 && r.r2[1][0] < 0.05);
        assert!(r.r2[0][2].is_nan(), "a constant battery has no R²");
        assert!(probe(&data, 2).is_err());
    }
}
