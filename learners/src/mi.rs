//! The mutual-information reward of ConComm (eq. 12 to 14).
//!
//! I(mu_i; m_g) >= H(m_g) + E[log q(m_g | traj_i)] (eq. 14). We make both
//! terms concrete with Gaussians, per sample and per message dimension d:
//!
//! - q(m_g | traj_i) = N(m_g; f(traj_i), s_q^2): f is the variation network
//!   (trained by MSE, the paper's loss), s_q^2 a running estimate of its
//!   residual variance, so that -log q is its cross entropy in nats;
//! - p(m_g) = N(m_g; mu_p, s_p^2): running mean and variance of m_g.
//!
//! Then I_i = sum_d [ log N(m_gd; f_d, s_qd^2) - log N(m_gd; mu_pd, s_pd^2) ]
//!          = sum_d [ (m_gd - mu_pd)^2 / (2 s_pd^2) - (m_gd - f_d)^2 / (2 s_qd^2)
//!                    + ln(s_pd / s_qd) ],
//! in nats, positive when the vehicle's own trajectory predicts the message
//! it receives better than the marginal does. Running estimates are
//! exponential moving averages over minibatches (rate `RATE`), started from
//! the first batch, with variances floored at `VAR_FLOOR`.

/// EMA rate of the running moments.
pub const RATE: f64 = 0.01;
/// Lower bound of the running variances.
pub const VAR_FLOOR: f64 = 1e-6;

/// Running moments of the Gaussian MI estimate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MiEstimator {
    /// Residual variance of q per dimension.
    pub var_q: Vec<f64>,
    /// Marginal mean of m_g per dimension.
    pub mean_p: Vec<f64>,
    /// Marginal variance of m_g per dimension.
    pub var_p: Vec<f64>,
    /// Whether the moments hold data yet.
    pub started: bool,
}

/// Per-batch results of [`MiEstimator::evaluate`].
#[derive(Clone, Copy, Debug, Default)]
pub struct MiBatch {
    /// Mean MI estimate over the batch (nats).
    pub mean_mi: f64,
    /// Mean cross entropy E[-log q(m_g | traj_i)] (nats; the paper's Fig. 8).
    pub cross_entropy: f64,
}

impl MiEstimator {
    /// Moments for `k`-dimensional messages.
    pub fn new(k: usize) -> Self {
        Self {
            var_q: vec![1.0; k],
            mean_p: vec![0.5; k],
            var_p: vec![1.0; k],
            started: false,
        }
    }

    /// For a batch of received messages `mg` and predictions `pred` (both
    /// `[B, k]` row-major), writes the per-sample MI into `mi_out` (`[B]`)
    /// using the moments before this batch, then updates the moments.
    pub fn evaluate(&mut self, mg: &[f32], pred: &[f32], k: usize, mi_out: &mut [f32]) -> MiBatch {
        let b = mi_out.len();
        if !self.started {
            self.update_moments(mg, pred, k, 1.0);
            self.started = true;
        }
        let ln2pi = (2.0 * std::f64::consts::PI).ln();
        let (mut sum_mi, mut sum_ce) = (0.0, 0.0);
        for s in 0..b {
            let mut mi = 0.0;
            for d in 0..k {
                let m = mg[s * k + d] as f64;
                let e = m - pred[s * k + d] as f64;
                let (vq, vp) = (self.var_q[d], self.var_p[d]);
                let dp = m - self.mean_p[d];
                mi += dp * dp / (2.0 * vp) - e * e / (2.0 * vq) + 0.5 * (vp / vq).ln();
                sum_ce += e * e / (2.0 * vq) + 0.5 * (ln2pi + vq.ln());
            }
            mi_out[s] = mi as f32;
            sum_mi += mi;
        }
        self.update_moments(mg, pred, k, RATE);
        MiBatch {
            mean_mi: sum_mi / b as f64,
            cross_entropy: sum_ce / b as f64,
        }
    }

    fn update_moments(&mut self, mg: &[f32], pred: &[f32], k: usize, rate: f64) {
        let b = mg.len() / k;
        for d in 0..k {
            let (mut se, mut sm) = (0.0, 0.0);
            for s in 0..b {
                let e = mg[s * k + d] as f64 - pred[s * k + d] as f64;
                se += e * e;
                sm += mg[s * k + d] as f64;
            }
            let mean = sm / b as f64;
            let mut sv = 0.0;
            for s in 0..b {
                let dm = mg[s * k + d] as f64 - mean;
                sv += dm * dm;
            }
            self.var_q[d] = ((1.0 - rate) * self.var_q[d] + rate * se / b as f64).max(VAR_FLOOR);
            self.mean_p[d] = (1.0 - rate) * self.mean_p[d] + rate * mean;
            self.var_p[d] = ((1.0 - rate) * self.var_p[d] + rate * sv / b as f64).max(VAR_FLOOR);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mi_is_positive_when_predictions_explain_the_messages_and_negative_when_not() {
        let k = 2;
        let mg: Vec<f32> = (0..200).map(|i| ((i * 37) % 100) as f32 / 100.0).collect();
        let good = mg.clone();
        let mut est = MiEstimator::new(k);
        let mut mi = vec![0.0; 100];
        let mut r = est.evaluate(&mg, &good, k, &mut mi);
        for _ in 0..50 {
            r = est.evaluate(&mg, &good, k, &mut mi);
        }
        assert!(r.mean_mi > 1.0, "{r:?}");
        // Predicting the constant mean carries no information: about 0 or less.
        let mean = vec![mg.iter().sum::<f32>() / 200.0; 200];
        let mut est = MiEstimator::new(k);
        for _ in 0..50 {
            r = est.evaluate(&mg, &mean, k, &mut mi);
        }
        assert!(r.mean_mi.abs() < 0.2, "{r:?}");
    }

    #[test]
    fn cross_entropy_falls_as_predictions_improve() {
        let k = 1;
        let mg: Vec<f32> = (0..100).map(|i| (i % 10) as f32 / 10.0).collect();
        let noisy: Vec<f32> = mg
            .iter()
            .enumerate()
            .map(|(i, &m)| m + if i % 2 == 0 { 0.3 } else { -0.3 })
            .collect();
        let mut mi = vec![0.0; 100];
        let bad = MiEstimator::new(k)
            .evaluate(&mg, &noisy, k, &mut mi)
            .cross_entropy;
        let good = MiEstimator::new(k)
            .evaluate(&mg, &mg, k, &mut mi)
            .cross_entropy;
        assert!(good < bad, "{good} vs {bad}");
    }
}
