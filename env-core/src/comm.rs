//! The message channel of the paper's section 4.2: before moving, every
//! running vehicle broadcasts m_i; each receives the mean m_g of its own
//! message and those it hears (`comm.receivers`: all, or within
//! `comm.range`), each lost with probability `comm.dropout` (a counter-based
//! draw from the episode's dropout stream, the step and the pair, so the
//! same episode loses the same messages whatever the thread count).
//! With `comm.aggregation = "directional"` m_g also holds the means of the
//! messages weighted by the direction to their senders; with `"attention"`
//! m_g is the attention-weighted sum of the messages' values (see
//! [`Aggregation::Attention`]).
//! For learners it also draws, per receiver, one sender among the messages
//! it heard (its own included), from a second counter stream, so that a
//! message can be trained by what it does for a receiver: uniformly for the
//! means, with probability its attention weight for attention.

use crate::config::{Aggregation, CommConfig, Receivers};
use crate::error::check_len;
use crate::error::{EnvError, Result};
use crate::rng::{counter_uniform, mix64};

/// What a learner needs of the channel besides the aggregates, per
/// receiver (`[N]` each).
pub struct LearnerView<'a> {
    /// The receiver's weight on its own message (1 / messages it heard; its
    /// attention weight with `aggregation = "attention"`).
    pub self_weight: &'a mut [f32],
    /// One sender drawn among the messages the receiver heard, its own
    /// included: uniformly (with the mean, that sender's weight is
    /// `self_weight` too), or with probability its attention weight.
    pub sampled_sender: &'a mut [u32],
    /// The direction weights (x, y) of the sampled sender (`[N, 2]`; zero
    /// for the receiver itself and with `aggregation = "mean"`): its message
    /// enters m_g's three blocks with `self_weight` times (1, x, y).
    pub sampled_direction: &'a mut [f32],
}

/// Salt of the sender draws' stream, derived from the dropout key so the
/// world needs no extra state (any fixed odd constant works).
const SENDER_SALT: u64 = 0x5E4D_E125_A3B1_0F27;

/// What the channel reads of the world at one step.
pub struct Channel<'a> {
    /// Who hears whom, and the loss rate.
    pub config: &'a CommConfig,
    /// Vehicle positions (for `receivers = range` and the directions).
    pub positions: &'a [[f32; 2]],
    /// Running vehicles; a stopped one broadcasts nothing.
    pub alive: &'a [bool],
    /// Key of the episode's dropout stream.
    pub dropout_key: u64,
    /// The step, part of each loss draw's counter.
    pub step: u32,
}

impl Channel<'_> {
    /// The aggregate of the messages each vehicle receives (see
    /// [`crate::World::aggregate_messages`]; `out` is `[N,
    /// comm.received_dim(dim)]`); with `learner`, each receiver's weight on
    /// its own message and a sampled sender as well.
    pub fn aggregate(
        &self,
        messages: &[f32],
        dim: usize,
        out: &mut [f32],
        mut learner: Option<LearnerView>,
    ) -> Result<()> {
        let n = self.alive.len();
        let comm = self.config;
        let rd = comm.received_dim(dim);
        check_len("messages", n * dim, messages.len())?;
        check_len("aggregated messages", n * rd, out.len())?;
        if let Some(k) = messages.iter().position(|m| !m.is_finite()) {
            return Err(EnvError::InvalidMessage {
                vehicle: k / dim.max(1),
                message: format!(
                    "value {} is {}; expected a finite number",
                    k % dim.max(1),
                    messages[k]
                ),
            });
        }
        if dim == 0 {
            if let Some(view) = learner {
                view.self_weight.fill(1.0);
                view.sampled_direction.fill(0.0);
                for (i, s) in view.sampled_sender.iter_mut().enumerate() {
                    *s = i as u32;
                }
            }
            return Ok(());
        }
        let sender_key = mix64(self.dropout_key ^ SENDER_SALT);
        if comm.aggregation == Aggregation::Attention {
            comm.check_message_dim(dim)?;
            self.attend(messages, dim, out, learner, sender_key);
            return Ok(());
        }
        let all_alive = self.alive.iter().all(|&a| a);
        let directional = comm.aggregation == Aggregation::Directional;
        if comm.receivers == Receivers::All && comm.dropout == 0.0 && all_alive && !directional {
            // Everyone hears everyone: one mean serves all receivers.
            let (first, rest) = out.split_at_mut(dim);
            first.fill(0.0);
            for m in messages.chunks_exact(dim) {
                for (acc, &x) in first.iter_mut().zip(m) {
                    *acc += x;
                }
            }
            let inv = 1.0 / n as f32;
            first.iter_mut().for_each(|a| *a *= inv);
            for o in rest.chunks_exact_mut(dim) {
                o.copy_from_slice(first);
            }
            if let Some(view) = learner {
                view.self_weight.fill(inv);
                view.sampled_direction.fill(0.0);
                let base = self.step as u64 * n as u64;
                for (i, s) in view.sampled_sender.iter_mut().enumerate() {
                    let u = counter_uniform(sender_key, base + i as u64);
                    *s = ((u * n as f32) as usize).min(n - 1) as u32;
                }
            }
            return Ok(());
        }
        let base = self.step as u64 * n as u64;
        for (i, o) in out.chunks_exact_mut(rd).enumerate() {
            o.fill(0.0);
            o[..dim].copy_from_slice(&messages[i * dim..(i + 1) * dim]);
            let mut count = 1u32;
            // Reservoir sampling: the c-th heard message replaces the
            // candidate with probability 1 / c, so each is drawn with 1 / count.
            let (mut sender, mut sender_dir) = (i as u32, [0.0f32; 2]);
            for j in 0..n {
                let Some((dx, dy, d2)) = self.hears(i, j) else {
                    continue;
                };
                let m = &messages[j * dim..(j + 1) * dim];
                for (acc, &x) in o[..dim].iter_mut().zip(m) {
                    *acc += x;
                }
                let dir = if directional {
                    let scale = 1.0 / d2.sqrt().max(1.0);
                    let dir = [dx * scale, dy * scale];
                    let (xs, ys) = o[dim..].split_at_mut(dim);
                    for ((ax, ay), &x) in xs.iter_mut().zip(ys.iter_mut()).zip(m) {
                        *ax += dir[0] * x;
                        *ay += dir[1] * x;
                    }
                    dir
                } else {
                    [0.0; 2]
                };
                count += 1;
                if learner.is_some()
                    && counter_uniform(sender_key, (base + i as u64) * n as u64 + j as u64)
                        * (count as f32)
                        < 1.0
                {
                    (sender, sender_dir) = (j as u32, dir);
                }
            }
            let inv = 1.0 / count as f32;
            o.iter_mut().for_each(|a| *a *= inv);
            if let Some(view) = learner.as_mut() {
                view.self_weight[i] = inv;
                view.sampled_sender[i] = sender;
                view.sampled_direction[2 * i..2 * i + 2].copy_from_slice(&sender_dir);
            }
        }
        Ok(())
    }

    /// Whether receiver i hears another vehicle j at this step: j runs, is
    /// in range (`receivers = "range"`) and its message is not lost; then
    /// the offset (dx, dy) from i to j and its squared length.
    fn hears(&self, i: usize, j: usize) -> Option<(f32, f32, f32)> {
        let comm = self.config;
        let n = self.alive.len();
        if j == i || !self.alive[j] {
            return None;
        }
        let (dx, dy) = (
            self.positions[j][0] - self.positions[i][0],
            self.positions[j][1] - self.positions[i][1],
        );
        let d2 = dx * dx + dy * dy;
        if comm.receivers == Receivers::Range && d2 > comm.range * comm.range {
            return None;
        }
        let pair = (self.step as u64 * n as u64 + i as u64) * n as u64 + j as u64;
        if comm.dropout > 0.0 && counter_uniform(self.dropout_key, pair) < comm.dropout {
            return None;
        }
        Some((dx, dy, d2))
    }

    /// The attention aggregate ([`Aggregation::Attention`]): per receiver,
    /// the softmax over the messages it heard (its own first) of
    /// q_i . s_j / sqrt(d), and the weighted sum of their values; for
    /// learners, the receiver's own weight and one sender drawn with
    /// probability its weight (inverse CDF of one counter-based uniform).
    fn attend(
        &self,
        messages: &[f32],
        dim: usize,
        out: &mut [f32],
        mut learner: Option<LearnerView>,
        sender_key: u64,
    ) {
        let n = self.alive.len();
        let d = self.config.attention_dim;
        let rd = dim - 2 * d;
        let inv_sqrt_d = 1.0 / (d as f32).sqrt();
        let (mut heard, mut weight) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, o) in out.chunks_exact_mut(rd).enumerate() {
            heard.clear();
            heard.push(i);
            heard.extend((0..n).filter(|&j| self.hears(i, j).is_some()));
            let query = &messages[i * dim..i * dim + d];
            weight.clear();
            weight.extend(heard.iter().map(|&j| {
                let signature = &messages[j * dim + d..j * dim + 2 * d];
                inv_sqrt_d * query.iter().zip(signature).map(|(q, s)| q * s).sum::<f32>()
            }));
            // Softmax from the largest score, so no exp overflows.
            let top = weight.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            weight.iter_mut().for_each(|w| *w = (*w - top).exp());
            let inv_total = 1.0 / weight.iter().sum::<f32>();
            weight.iter_mut().for_each(|w| *w *= inv_total);
            o.fill(0.0);
            for (&j, &w) in heard.iter().zip(&weight) {
                let value = &messages[j * dim + 2 * d..(j + 1) * dim];
                for (acc, &x) in o.iter_mut().zip(value) {
                    *acc += w * x;
                }
            }
            if let Some(view) = learner.as_mut() {
                view.self_weight[i] = weight[0];
                let u = counter_uniform(sender_key, self.step as u64 * n as u64 + i as u64);
                let mut cumulative = 0.0;
                let mut sender = heard[heard.len() - 1];
                for (&j, &w) in heard.iter().zip(&weight) {
                    cumulative += w;
                    if u < cumulative {
                        sender = j;
                        break;
                    }
                }
                view.sampled_sender[i] = sender as u32;
                view.sampled_direction[2 * i..2 * i + 2].fill(0.0);
            }
        }
    }
}
