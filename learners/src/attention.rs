//! How an update re-computes a receiver's attention aggregate when its own
//! message changes, and the gradient back to that message: the learner's
//! side of `world.comm.aggregation = "attention"` (the world computes the
//! aggregate itself, [`env_core::Aggregation::Attention`]).
//!
//! A message m = (q, s, v) holds a query q and a signature s of d values
//! each and a value v; receiver i hears g_i = sum_j a_ij v_j with weights
//! a_ij = softmax_j(q_i . s_j / sqrt(d)) over the messages it heard. The
//! update re-computes vehicle i's own message m'_i (eq. 10) and needs g_i
//! as a function of it. Around the stored messages, to first order,
//!
//! ```text
//! g'_i = g_i + a_ii (v'_i - v_i)                                 (its value)
//!            + a_ii (v_i - g_i) (q_i . (s'_i - s_i)) / sqrt(d)   (its signature)
//!            + sum_j a_ij (v_j - g_i) (s_j . (q'_i - q_i)) / sqrt(d)   (its query)
//! ```
//!
//! The last sum runs over every sender i heard, which the replay does not
//! keep; the world draws one sender j with probability a_ij
//! (`sampled_sender`), so `(v_j - g_i) (s_j . (q'_i - q_i)) / sqrt(d)` is an
//! unbiased one-sample estimate of it. The first two terms are exact
//! derivatives; with the mean the same construction is exact
//! (`agent::block_weights`), here it is exact at the stored message and
//! off by second-order terms as the message moves.

/// The stored quantities of one replayed receiver that both passes read.
#[derive(Clone, Copy)]
pub struct Stored<'a> {
    /// Length d of the query and of the signature.
    pub attention_dim: usize,
    /// The receiver's own message m_i as it was sent, (q, s, v).
    pub own: &'a [f32],
    /// The message of the sender drawn with probability a_ij (possibly the
    /// receiver's own).
    pub sampled: &'a [f32],
    /// The aggregate g_i the receiver heard.
    pub heard: &'a [f32],
    /// The receiver's weight a_ii on its own message.
    pub self_weight: f32,
}

impl Stored<'_> {
    fn split<'m>(&self, m: &'m [f32]) -> (&'m [f32], &'m [f32], &'m [f32]) {
        let d = self.attention_dim;
        (&m[..d], &m[d..2 * d], &m[2 * d..])
    }

    fn inv_sqrt_d(&self) -> f32 {
        1.0 / (self.attention_dim as f32).sqrt()
    }

    /// g'_i for the re-computed message `new` (module doc) into `out`
    /// (`heard.len()` values).
    pub fn forward(&self, new: &[f32], out: &mut [f32]) {
        let (q, s, v) = self.split(self.own);
        let (q_new, s_new, v_new) = self.split(new);
        let (_, s_j, v_j) = self.split(self.sampled);
        let c = self.inv_sqrt_d();
        let signature_shift = c * dot_of_difference(q, s_new, s);
        let query_shift = c * dot_of_difference(s_j, q_new, q);
        for (r, o) in out.iter_mut().enumerate() {
            let g = self.heard[r];
            *o = g
                + self.self_weight * (v_new[r] - v[r])
                + self.self_weight * (v[r] - g) * signature_shift
                + (v_j[r] - g) * query_shift;
        }
    }

    /// The gradient of a loss with gradient `d_out` at g'_i back to the
    /// re-computed message: `d_new` = (dq, ds, dv), the transpose of
    /// [`Stored::forward`]'s Jacobian.
    pub fn backward(&self, d_out: &[f32], d_new: &mut [f32]) {
        let d = self.attention_dim;
        let (q, _, v) = self.split(self.own);
        let (_, s_j, v_j) = self.split(self.sampled);
        let c = self.inv_sqrt_d();
        let (mut along_own, mut along_sampled) = (0.0, 0.0);
        for (r, &g_out) in d_out.iter().enumerate() {
            along_own += g_out * (v[r] - self.heard[r]);
            along_sampled += g_out * (v_j[r] - self.heard[r]);
        }
        let (dq, rest) = d_new.split_at_mut(d);
        let (ds, dv) = rest.split_at_mut(d);
        for t in 0..d {
            dq[t] = c * along_sampled * s_j[t];
            ds[t] = c * self.self_weight * along_own * q[t];
        }
        for (dv, &g_out) in dv.iter_mut().zip(d_out) {
            *dv = self.self_weight * g_out;
        }
    }
}

/// a . (b - c).
fn dot_of_difference(a: &[f32], b: &[f32], c: &[f32]) -> f32 {
    a.iter().zip(b).zip(c).map(|((a, b), c)| a * (b - c)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use env_core::comm::LearnerView;
    use env_core::{Aggregation, World, WorldConfig};

    const D: usize = 2;
    const K: usize = 2 * D + 3;

    /// A world of `n` vehicles with the attention aggregate and some dropout
    /// (so receivers hear different sets), and messages that are no special
    /// case.
    fn setting(n: usize) -> (World, Vec<f32>) {
        let mut cfg = WorldConfig {
            num_vehicles: n,
            ..WorldConfig::paper()
        };
        cfg.comm.aggregation = Aggregation::Attention;
        cfg.comm.attention_dim = D;
        cfg.comm.dropout = 0.3;
        let mut w = World::new(cfg).unwrap();
        w.reset(5);
        let msgs = (0..n * K)
            .map(|x| ((x * 37 % 23) as f32 / 11.0 - 1.0) * 0.8)
            .collect();
        (w, msgs)
    }

    /// The world's aggregate for `msgs`, and the learner view.
    fn aggregate(w: &World, msgs: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<u32>) {
        let n = w.num_vehicles();
        let r = K - 2 * D;
        let (mut weight, mut sender, mut direction) = (vec![0.0; n], vec![0; n], vec![0.0; 2 * n]);
        let mut out = vec![0.0; n * r];
        let view = LearnerView {
            self_weight: &mut weight,
            sampled_sender: &mut sender,
            sampled_direction: &mut direction,
        };
        w.aggregate_messages_weighted(msgs, K, &mut out, view)
            .unwrap();
        (out, weight, sender)
    }

    /// The derivative of receiver i's true aggregate (the world's) along
    /// component `t` of its own message, by central differences in f64 of
    /// the f32 world (step 1e-2: the aggregate is smooth, and rounding
    /// stays far below the tolerance).
    fn numeric(w: &World, msgs: &[f32], i: usize, t: usize) -> Vec<f32> {
        let r = K - 2 * D;
        let h = 1e-2f32;
        let mut plus = msgs.to_vec();
        plus[i * K + t] += h;
        let mut minus = msgs.to_vec();
        minus[i * K + t] -= h;
        let (gp, _, _) = aggregate(w, &plus);
        let (gm, _, _) = aggregate(w, &minus);
        (0..r)
            .map(|c| ((gp[i * r + c] as f64 - gm[i * r + c] as f64) / (2.0 * h as f64)) as f32)
            .collect()
    }

    /// What the update stores for receiver i with sender j drawn, from the
    /// world's aggregate `heard` and self weights `weight` of `msgs`.
    fn stored<'a>(
        msgs: &'a [f32],
        heard: &'a [f32],
        weight: &[f32],
        i: usize,
        j: usize,
    ) -> Stored<'a> {
        let r = K - 2 * D;
        Stored {
            attention_dim: D,
            own: &msgs[i * K..(i + 1) * K],
            sampled: &msgs[j * K..(j + 1) * K],
            heard: &heard[i * r..(i + 1) * r],
            self_weight: weight[i],
        }
    }

    /// The Jacobian column along component `t` that [`Stored::forward`]
    /// gives with sender `j` drawn (it is linear in the new message).
    fn linear(w: &World, msgs: &[f32], i: usize, j: usize, t: usize) -> Vec<f32> {
        let r = K - 2 * D;
        let (heard, weight, _) = aggregate(w, msgs);
        let stored = stored(msgs, &heard, &weight, i, j);
        let mut new = stored.own.to_vec();
        new[t] += 1.0;
        let (mut base, mut moved) = (vec![0.0; r], vec![0.0; r]);
        stored.forward(stored.own, &mut base);
        stored.forward(&new, &mut moved);
        moved.iter().zip(&base).map(|(a, b)| a - b).collect()
    }

    /// Receiver i's weights on every vehicle (0 for those it did not hear),
    /// read back from the world with one-hot values.
    fn weights(w: &World, msgs: &[f32], i: usize) -> Vec<f32> {
        let n = w.num_vehicles();
        let r = K - 2 * D;
        (0..n)
            .map(|j| {
                let mut probe = msgs.to_vec();
                for v in 0..n {
                    probe[v * K + 2 * D] = if v == j { 1.0 } else { 0.0 };
                }
                aggregate(w, &probe).0[i * r]
            })
            .collect()
    }

    #[test]
    fn value_and_signature_gradients_match_finite_differences_of_the_world() {
        let (w, msgs) = setting(6);
        let (_, _, sender) = aggregate(&w, &msgs);
        for (i, &j) in sender.iter().enumerate() {
            // The query's own term is estimated; the value and signature
            // terms are exact whichever sender was drawn.
            for t in D..K {
                let want = numeric(&w, &msgs, i, t);
                let got = linear(&w, &msgs, i, j as usize, t);
                for (g, n) in got.iter().zip(&want) {
                    assert!(
                        (g - n).abs() < 2e-3,
                        "vehicle {i}, component {t}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_query_gradient_is_right_on_average_over_the_drawn_sender() {
        let (w, msgs) = setting(6);
        for i in 0..6 {
            let a = weights(&w, &msgs, i);
            for t in 0..D {
                let want = numeric(&w, &msgs, i, t);
                // E_j~a[estimate] = sum_j a_ij estimate_j.
                let mut mean = vec![0.0f32; want.len()];
                for (j, &aj) in a.iter().enumerate().filter(|(_, &aj)| aj > 0.0) {
                    for (m, g) in mean.iter_mut().zip(linear(&w, &msgs, i, j, t)) {
                        *m += aj * g;
                    }
                }
                for (g, n) in mean.iter().zip(&want) {
                    assert!(
                        (g - n).abs() < 2e-3,
                        "vehicle {i}, query {t}: {mean:?} vs {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn backward_is_the_transpose_of_forward() {
        let (w, msgs) = setting(5);
        let r = K - 2 * D;
        let (heard, weight, sender) = aggregate(&w, &msgs);
        for (i, &j) in sender.iter().enumerate() {
            let j = j as usize;
            let d_out: Vec<f32> = (0..r).map(|c| 0.3 * c as f32 - 0.4).collect();
            let mut d_new = vec![0.0; K];
            stored(&msgs, &heard, &weight, i, j).backward(&d_out, &mut d_new);
            for (t, &dt) in d_new.iter().enumerate() {
                let column = linear(&w, &msgs, i, j, t);
                let want: f32 = column.iter().zip(&d_out).map(|(c, g)| c * g).sum();
                assert!(
                    (dt - want).abs() < 1e-4,
                    "vehicle {i}, component {t}: {dt} vs {want}"
                );
            }
        }
    }

    #[test]
    fn the_stored_message_gives_back_the_heard_aggregate() {
        let (w, msgs) = setting(4);
        let r = K - 2 * D;
        let (heard, weight, sender) = aggregate(&w, &msgs);
        let stored = stored(&msgs, &heard, &weight, 0, sender[0] as usize);
        let mut out = vec![0.0; r];
        stored.forward(stored.own, &mut out);
        assert_eq!(out, heard[..r]);
    }
}
