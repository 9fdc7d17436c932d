//! The replay buffer: time-major, one slot per environment step holding the
//! transitions of all N vehicles, so that short sequences of one vehicle can
//! be replayed for the GRUs. Capacity counts vehicle transitions (the
//! paper's 10^5).

use env_core::rng::SplitMix64;

/// Sizes of one transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Vehicles per step.
    pub vehicles: usize,
    /// Observation length.
    pub obs: usize,
    /// Message length k (0 without messages).
    pub msg: usize,
    /// Length of one received aggregate m_g (k, or 3k with the directional
    /// aggregation; 0 without messages).
    pub received: usize,
    /// Hidden width of the GRUs.
    pub hidden: usize,
}

use crate::networks::{COMM, NETS};

/// The per-vehicle f32 columns of a [`StepRecord`] or a [`Replay`] (the two
/// share field names) with their file names, in one order: the one list
/// that `Replay::push`, the replay file writer and its reader all use.
/// `$m` is `mut` for mutable references. `hidden_out` of [`COMM`] is left
/// out: no update reads it.
macro_rules! replay_columns {
    ($r:expr $(, $m:tt)?) => {{
        let r = $r;
        let [hi0, hi1, hi2] = &$($m)? r.hidden_in;
        let [_, ho1, ho2] = &$($m)? r.hidden_out;
        const _: () = assert!(NETS == 3 && COMM == 0);
        [
            ("obs", &$($m)? r.obs),
            ("actions", &$($m)? r.actions),
            ("messages", &$($m)? r.messages),
            ("received", &$($m)? r.received),
            ("self_weight", &$($m)? r.self_weight),
            ("sampled_sender", &$($m)? r.sampled_sender),
            ("sampled_direction", &$($m)? r.sampled_direction),
            ("rewards", &$($m)? r.rewards),
            ("next_obs", &$($m)? r.next_obs),
            ("next_received", &$($m)? r.next_received),
            ("done", &$($m)? r.done),
            ("hidden_in.0", hi0),
            ("hidden_in.1", hi1),
            ("hidden_in.2", hi2),
            ("hidden_out.1", ho1),
            ("hidden_out.2", ho2),
        ]
    }};
}

/// One environment step of all vehicles, as slices `[N, ...]`.
pub struct StepRecord<'a> {
    /// Observations before the step.
    pub obs: &'a [f32],
    /// Moves taken, in the actor's [0, 1] units.
    pub actions: &'a [f32],
    /// Own messages m_i.
    pub messages: &'a [f32],
    /// Received aggregates m_g.
    pub received: &'a [f32],
    /// Each receiver's weight on its own message.
    pub self_weight: &'a [f32],
    /// A sender each receiver heard (vehicle indices, exact in f32).
    pub sampled_sender: &'a [f32],
    /// That sender's direction weights (x, y), `[N, 2]`.
    pub sampled_direction: &'a [f32],
    /// Rewards r_i.
    pub rewards: &'a [f32],
    /// Observations after the step (before any reset).
    pub next_obs: &'a [f32],
    /// Aggregates the vehicles receive at the next step.
    pub next_received: &'a [f32],
    /// 1 where the vehicle's episode ended by termination (no bootstrap).
    pub done: &'a [f32],
    /// Hidden states before the step, per net.
    pub hidden_in: [&'a [f32]; NETS],
    /// Hidden states after the step, per net.
    pub hidden_out: [&'a [f32]; NETS],
    /// Costs (1 on a depletion event), for a replay that keeps them
    /// ([`Replay::with_costs`]); empty otherwise.
    pub costs: &'a [f32],
    /// Episode counter, so sequences never cross a reset.
    pub episode: u64,
}

/// What [`Replay::n_step_return`] gives: the TD target is
/// `reward + bootstrap * Q'(next state of bootstrap_slot)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NStepReturn {
    /// Discounted sum of the window's rewards (raw units).
    pub reward: f32,
    /// Slot whose next observation, next aggregate and hidden state the
    /// target reads.
    pub bootstrap_slot: usize,
    /// gamma^m for an m-step window; 0 when the window ends in a termination.
    pub bootstrap: f32,
}

/// The buffer. Fields are public for checkpoints; `[slot, vehicle, ...]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Sizes.
    pub dims: Dims,
    /// Number of slots (steps).
    pub slots: usize,
    /// Next slot to write.
    pub head: usize,
    /// Slots written so far (at most `slots`).
    pub len: usize,
    /// Observations.
    pub obs: Vec<f32>,
    /// Actions in [0, 1].
    pub actions: Vec<f32>,
    /// Own messages.
    pub messages: Vec<f32>,
    /// Received aggregates.
    pub received: Vec<f32>,
    /// Self weights.
    pub self_weight: Vec<f32>,
    /// Sampled senders (vehicle indices as f32, exact below 2^24).
    pub sampled_sender: Vec<f32>,
    /// The sampled senders' direction weights (x, y).
    pub sampled_direction: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Next observations.
    pub next_obs: Vec<f32>,
    /// Next received aggregates.
    pub next_received: Vec<f32>,
    /// Termination flags.
    pub done: Vec<f32>,
    /// Hidden states before, per net.
    pub hidden_in: [Vec<f32>; NETS],
    /// Hidden states after, per net; empty for [`COMM`], whose state after
    /// the step no update reads (it saved an eighth of the buffer).
    pub hidden_out: [Vec<f32>; NETS],
    /// Episode counter per slot.
    pub episode: Vec<u64>,
    /// Costs per transition for the Lagrangian learner, whose rewards are
    /// then the sensing rewards alone (`crate::lagrangian`); empty for
    /// every other run, whose rewards carry the battery penalty.
    pub costs: Vec<f32>,
}

impl Replay {
    /// A buffer of `capacity` vehicle transitions (rounded down to whole steps).
    /// Bytes [`Replay::new`] allocates for `capacity` (checked before
    /// allocating; kept beside `new` so the two agree).
    pub fn bytes_needed(capacity: usize, dims: Dims, costs: bool) -> u128 {
        let slots = (capacity / dims.vehicles).max(2) as u128;
        let floats_per_vehicle = 2 * dims.obs
            + 2
            + dims.msg
            + 2 * dims.received
            + 6
            + (2 * NETS - 1) * dims.hidden
            + usize::from(costs);
        slots * dims.vehicles as u128 * floats_per_vehicle as u128 * 4 + slots * 8
    }

    /// A buffer without costs (every learner but the Lagrangian).
    pub fn new(capacity: usize, dims: Dims) -> Self {
        Self::with_costs(capacity, dims, false)
    }

    /// A buffer that also keeps each transition's cost when `costs`.
    pub fn with_costs(capacity: usize, dims: Dims, costs: bool) -> Self {
        let slots = (capacity / dims.vehicles).max(2);
        let per = |w: usize| vec![0.0f32; slots * dims.vehicles * w];
        Self {
            dims,
            slots,
            head: 0,
            len: 0,
            obs: per(dims.obs),
            actions: per(2),
            messages: per(dims.msg),
            received: per(dims.received),
            self_weight: per(1),
            sampled_sender: per(1),
            sampled_direction: per(2),
            rewards: per(1),
            next_obs: per(dims.obs),
            next_received: per(dims.received),
            done: per(1),
            hidden_in: [per(dims.hidden), per(dims.hidden), per(dims.hidden)],
            hidden_out: [Vec::new(), per(dims.hidden), per(dims.hidden)],
            episode: vec![0; slots],
            costs: if costs { per(1) } else { Vec::new() },
        }
    }

    /// The per-slot f32 columns with their names in replay files (all but
    /// the u64 `episode`).
    pub fn columns(&self) -> [(&'static str, &Vec<f32>); 16] {
        replay_columns!(self)
    }

    /// Mutable version of [`Replay::columns`].
    pub fn columns_mut(&mut self) -> [(&'static str, &mut Vec<f32>); 16] {
        replay_columns!(self, mut)
    }

    /// Vehicle transitions stored.
    pub fn transitions(&self) -> usize {
        self.len * self.dims.vehicles
    }

    /// Appends one step, overwriting the oldest when full.
    pub fn push(&mut self, r: &StepRecord) {
        let s = self.head;
        let n = self.dims.vehicles;
        let put = |dst: &mut Vec<f32>, src: &[f32]| {
            let w = src.len() / n;
            dst[s * n * w..(s + 1) * n * w].copy_from_slice(src);
        };
        for ((_, dst), (_, src)) in self.columns_mut().into_iter().zip(replay_columns!(r)) {
            put(dst, src);
        }
        if !self.costs.is_empty() {
            self.costs[s * n..(s + 1) * n].copy_from_slice(r.costs);
        }
        self.episode[s] = r.episode;
        self.head = (self.head + 1) % self.slots;
        self.len = (self.len + 1).min(self.slots);
    }

    /// Samples the last slot of a `seq_len`-step sequence of one vehicle
    /// that does not cross an episode boundary: returns (first slot, last
    /// slot, vehicle). Needs `len >= seq_len`. Draws up to 64 times; if every
    /// draw crossed a boundary, takes the first sequence after the last draw
    /// that does not, and crosses one only when none is stored (every stored
    /// episode shorter than `seq_len`).
    pub fn sample(&self, rng: &mut SplitMix64, seq_len: usize) -> (usize, usize, usize) {
        let n = self.dims.vehicles;
        let oldest = (self.head + self.slots - self.len) % self.slots;
        let span = self.len - (seq_len - 1);
        let at = |off: usize| {
            // Offset of the last slot from the oldest one, leaving room for the sequence.
            let last = (oldest + off + (seq_len - 1)) % self.slots;
            let first = (last + self.slots - (seq_len - 1)) % self.slots;
            (first, last)
        };
        let mut off = 0;
        for _ in 0..64 {
            off = rng.below(span as u64) as usize;
            let (first, last) = at(off);
            let v = rng.below(n as u64) as usize;
            if self.episode[first] == self.episode[last] {
                return (first, last, v);
            }
        }
        // Regression: the 64th draw was returned even when it crossed a reset.
        let v = rng.below(n as u64) as usize;
        let found = (1..=span)
            .map(|step| at((off + step) % span))
            .find(|&(first, last)| self.episode[first] == self.episode[last]);
        let (first, last) = found.unwrap_or_else(|| at(off));
        (first, last, v)
    }

    /// The n-step return of `vehicle` from slot `first_slot`: the
    /// discounted sum r_t + gamma r_t+1 + ... over up to `n` steps, the slot
    /// whose next observation the target bootstraps from, and the factor
    /// on that bootstrap (gamma^m for an m-step window, 0 after a
    /// termination). The window stops early at a termination, at an episode
    /// boundary and at the newest stored step, so it never reads a step
    /// that is not part of the same stored trajectory. With `n = 1` this is
    /// (r_t, `first_slot`, gamma (1 - done_t)), the one-step target. A
    /// replay with costs prices each step's cost at `cost_price` (the
    /// Lagrangian multiplier of this update): r_t - price * cost_t.
    pub fn n_step_return(
        &self,
        first_slot: usize,
        vehicle: usize,
        n: usize,
        gamma: f32,
        cost_price: f32,
    ) -> NStepReturn {
        let nv = self.dims.vehicles;
        let oldest = (self.head + self.slots - self.len) % self.slots;
        let offset = (first_slot + self.slots - oldest) % self.slots;
        let episode = self.episode[first_slot];
        let mut total = 0.0f32;
        let mut discount = 1.0f32;
        let mut last = first_slot;
        for j in 0..n.max(1) {
            let slot = (first_slot + j) % self.slots;
            if j > 0 && (offset + j >= self.len || self.episode[slot] != episode) {
                break;
            }
            let i = slot * nv + vehicle;
            if self.costs.is_empty() {
                total += discount * self.rewards[i];
            } else {
                total += discount * (self.rewards[i] - cost_price * self.costs[i]);
            }
            last = slot;
            if self.done[i] != 0.0 {
                return NStepReturn {
                    reward: total,
                    bootstrap_slot: last,
                    bootstrap: 0.0,
                };
            }
            discount *= gamma;
        }
        NStepReturn {
            reward: total,
            bootstrap_slot: last,
            bootstrap: discount,
        }
    }

    /// Changes one stored reward (tools and tests, e.g. injecting a NaN).
    pub fn set_reward(&mut self, slot: usize, vehicle: usize, value: f32) {
        self.rewards[slot * self.dims.vehicles + vehicle] = value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pushes one step whose every value is `v`, in episode `episode`.
    fn push_filled(r: &mut Replay, v: f32, episode: u64) {
        push_step(r, v, v, episode);
    }

    /// Pushes one step whose every value is `v` but the termination flags,
    /// which are `done`.
    fn push_step(r: &mut Replay, v: f32, done: f32, episode: u64) {
        let (d, n) = (r.dims, r.dims.vehicles);
        let w = |k: usize| vec![v; n * k];
        let (obs, act, msg, one, hid) = (w(d.obs), w(2), w(d.msg), w(1), w(d.hidden));
        let done = vec![done; n];
        r.push(&StepRecord {
            obs: &obs,
            actions: &act,
            messages: &msg,
            received: &msg,
            self_weight: &one,
            sampled_sender: &one,
            sampled_direction: &w(2),
            rewards: &one,
            next_obs: &obs,
            next_received: &msg,
            done: &done,
            hidden_in: [&hid, &hid, &hid],
            hidden_out: [&hid, &hid, &hid],
            // A replay with costs: each step's cost is its value too.
            costs: if r.costs.is_empty() { &[] } else { &one },
            episode,
        });
    }

    #[test]
    fn a_replay_with_costs_prices_them_at_the_update_and_one_without_ignores_the_price() {
        let d = ONE_VEHICLE;
        let (mut plain, mut priced) = (Replay::new(10, d), Replay::with_costs(10, d, true));
        for step in 0..3u64 {
            push_step(&mut plain, (step + 1) as f32, 0.0, 0);
            push_step(&mut priced, (step + 1) as f32, 0.0, 0);
        }
        assert!(plain.costs.is_empty() && priced.costs[..3] == [1.0, 2.0, 3.0]);
        let g = 0.5f32;
        // Rewards 1, 2, 3 with costs 1, 2, 3 priced at 2: each step r - 2c = -r.
        assert_eq!(
            priced.n_step_return(0, 0, 3, g, 2.0).reward,
            -(1.0 + g * 2.0 + g * g * 3.0)
        );
        assert_eq!(
            priced.n_step_return(0, 0, 3, g, 0.0),
            plain.n_step_return(0, 0, 3, g, 0.0)
        );
        assert_eq!(
            plain.n_step_return(0, 0, 3, g, 2.0),
            plain.n_step_return(0, 0, 3, g, 0.0)
        );
        assert_eq!(
            Replay::bytes_needed(10, d, true) - Replay::bytes_needed(10, d, false),
            10 * 4,
            "one f32 per transition"
        );
    }

    #[test]
    fn ring_overwrites_the_oldest_and_sequences_stay_in_one_episode() {
        let d = Dims {
            vehicles: 2,
            obs: 3,
            msg: 1,
            received: 1,
            hidden: 2,
        };
        let mut r = Replay::new(10, d); // 5 slots
        for step in 0..8u64 {
            push_filled(&mut r, step as f32, step / 3);
        }
        assert_eq!((r.len, r.transitions()), (5, 10));
        // Slots hold steps 5, 6, 7 (head wrapped) and 3, 4.
        let mut rng = SplitMix64::new(1);
        for _ in 0..200 {
            let (first, last, v) = r.sample(&mut rng, 2);
            assert!(v < 2);
            let (a, b) = (r.obs[first * 6], r.obs[last * 6]);
            assert_eq!(b, a + 1.0, "consecutive steps");
            assert!(a >= 3.0, "never the overwritten steps 0..3");
            assert_eq!(r.episode[first], r.episode[last]);
        }
    }

    /// One vehicle with one observation value: the trajectories the tests
    /// below build by hand.
    const ONE_VEHICLE: Dims = Dims {
        vehicles: 1,
        obs: 1,
        msg: 0,
        received: 0,
        hidden: 1,
    };

    /// Regression: after 63 crossing draws the 64th was returned even when
    /// it crossed an episode boundary.
    #[test]
    fn a_sequence_never_crosses_a_reset_while_one_fits() {
        let d = ONE_VEHICLE;
        let mut r = Replay::new(40, d);
        // Episodes of 2 steps, except one of 4 (steps 20..24): with seq_len 4
        // almost every draw crosses a reset, and only one sequence fits.
        for step in 0..40u64 {
            let episode = if (20..24).contains(&step) {
                100
            } else {
                step / 2
            };
            push_filled(&mut r, step as f32, episode);
        }
        let mut rng = SplitMix64::new(3);
        for _ in 0..50 {
            let (first, last, _) = r.sample(&mut rng, 4);
            assert_eq!(r.episode[first], r.episode[last], "{first}..{last}");
            assert_eq!((r.obs[first], r.obs[last]), (20.0, 23.0));
        }
    }

    #[test]
    fn n_step_return_sums_discounted_rewards_and_stops_where_the_trajectory_does() {
        let d = ONE_VEHICLE;
        let mut r = Replay::new(10, d);
        // Rewards 1, 2, ... 8; episode 0 is steps 0..5, step 6 terminates.
        for step in 0..8u64 {
            let done = if step == 6 { 1.0 } else { 0.0 };
            push_step(&mut r, (step + 1) as f32, done, u64::from(step >= 5));
        }
        let g = 0.5f32;
        // One step is the plain TD target.
        let one = r.n_step_return(0, 0, 1, g, 0.0);
        assert_eq!((one.reward, one.bootstrap_slot, one.bootstrap), (1.0, 0, g));
        // Three steps inside episode 0.
        let three = r.n_step_return(0, 0, 3, g, 0.0);
        assert_eq!(three.reward, 1.0 + g * 2.0 + g * g * 3.0);
        assert_eq!((three.bootstrap_slot, three.bootstrap), (2, g * g * g));
        // Stops at the episode boundary after step 4.
        let cut = r.n_step_return(3, 0, 5, g, 0.0);
        assert_eq!(cut.reward, 4.0 + g * 5.0);
        assert_eq!((cut.bootstrap_slot, cut.bootstrap), (4, g * g));
        // Stops at the termination of step 6, with no bootstrap.
        let term = r.n_step_return(5, 0, 5, g, 0.0);
        assert_eq!(term.reward, 6.0 + g * 7.0);
        assert_eq!((term.bootstrap_slot, term.bootstrap), (6, 0.0));
        // Stops at the newest stored step (7).
        let newest = r.n_step_return(7, 0, 4, g, 0.0);
        assert_eq!((newest.reward, newest.bootstrap_slot), (8.0, 7));
        assert_eq!(newest.bootstrap, g);
    }

    #[test]
    fn n_step_return_wraps_the_ring_and_never_reads_past_the_head() {
        let d = Dims {
            vehicles: 2,
            obs: 1,
            msg: 0,
            received: 0,
            hidden: 1,
        };
        let mut r = Replay::new(8, d); // 4 slots
        for step in 0..6u64 {
            push_step(&mut r, step as f32, 0.0, 0);
        }
        // Slots: 0 -> step 4, 1 -> step 5 (newest), 2 -> step 2, 3 -> step 3.
        let g = 1.0f32;
        let wrap = r.n_step_return(3, 1, 3, g, 0.0);
        assert_eq!((wrap.reward, wrap.bootstrap_slot), (3.0 + 4.0 + 5.0, 1));
        let capped = r.n_step_return(2, 0, 10, g, 0.0);
        assert_eq!(
            (capped.reward, capped.bootstrap_slot),
            (2.0 + 3.0 + 4.0 + 5.0, 1)
        );
    }
}
