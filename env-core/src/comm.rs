//! The message channel of the paper's section 4.2: before moving, every
//! running vehicle broadcasts m_i; each receives the mean m_g of its own
//! message and those it hears (`comm.receivers`: all, or within
//! `comm.range`), each lost with probability `comm.dropout` (a counter-based
//! draw from the episode's dropout stream, the step and the pair, so the
//! same episode loses the same messages whatever the thread count).

use crate::config::{CommConfig, Receivers};
use crate::error::{EnvError, Result};
use crate::rng::counter_uniform;
use crate::world::check_len;

/// What the channel reads of the world at one step.
pub struct Channel<'a> {
    /// Who hears whom, and the loss rate.
    pub config: &'a CommConfig,
    /// Vehicle positions (for `receivers = range`).
    pub positions: &'a [[f32; 2]],
    /// Running vehicles; a stopped one broadcasts nothing.
    pub alive: &'a [bool],
    /// Key of the episode's dropout stream.
    pub dropout_key: u64,
    /// The step, part of each loss draw's counter.
    pub step: u32,
}

impl Channel<'_> {
    /// The mean of the messages each vehicle receives (see
    /// [`crate::World::aggregate_messages`]); with `self_weight`, each
    /// receiver's weight on its own message as well.
    pub fn aggregate(
        &self,
        messages: &[f32],
        dim: usize,
        out: &mut [f32],
        mut self_weight: Option<&mut [f32]>,
    ) -> Result<()> {
        let n = self.alive.len();
        check_len("messages", n * dim, messages.len())?;
        check_len("aggregated messages", n * dim, out.len())?;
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
            if let Some(w) = self_weight {
                w.fill(1.0);
            }
            return Ok(());
        }
        let comm = self.config;
        let all_alive = self.alive.iter().all(|&a| a);
        if comm.receivers == Receivers::All && comm.dropout == 0.0 && all_alive {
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
            if let Some(w) = self_weight {
                w.fill(inv);
            }
            return Ok(());
        }
        let range2 = comm.range * comm.range;
        let base = self.step as u64 * n as u64;
        for (i, o) in out.chunks_exact_mut(dim).enumerate() {
            o.copy_from_slice(&messages[i * dim..(i + 1) * dim]);
            let mut count = 1u32;
            for j in 0..n {
                if j == i || !self.alive[j] {
                    continue;
                }
                if comm.receivers == Receivers::Range {
                    let (dx, dy) = (
                        self.positions[j][0] - self.positions[i][0],
                        self.positions[j][1] - self.positions[i][1],
                    );
                    if dx * dx + dy * dy > range2 {
                        continue;
                    }
                }
                if comm.dropout > 0.0
                    && counter_uniform(self.dropout_key, (base + i as u64) * n as u64 + j as u64)
                        < comm.dropout
                {
                    continue;
                }
                for (acc, &x) in o.iter_mut().zip(&messages[j * dim..(j + 1) * dim]) {
                    *acc += x;
                }
                count += 1;
            }
            let inv = 1.0 / count as f32;
            o.iter_mut().for_each(|a| *a *= inv);
            if let Some(w) = self_weight.as_deref_mut() {
                w[i] = inv;
            }
        }
        Ok(())
    }
}
