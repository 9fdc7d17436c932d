//! M worlds stepped in parallel into contiguous `[M, N, ...]` buffers, with
//! auto-reset. Each world is independent, so results are bit-identical
//! whatever the thread count.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::WorldConfig;
use crate::error::{EnvError, Result};
use crate::map::EventMap;
use crate::rng::{mix64, stream_key};
use crate::world::{StepInfo, World, WorldSnapshot};

/// Output buffers of one [`VecWorld::step_into`], all borrowed from the
/// caller (e.g. numpy arrays), shapes in the field docs.
pub struct VecStepOut<'a> {
    /// `[M, N, obs_dim]`: observations after the step; for a world that just
    /// ended an episode, the first observation of its next episode.
    pub observations: &'a mut [f32],
    /// `[M, N, obs_dim]`: the observation at the end of the step before any
    /// auto-reset (equal to `observations` for worlds that did not reset);
    /// learners bootstrap truncated episodes from it.
    pub final_observations: &'a mut [f32],
    /// `[M, N]`: rewards r_i of the step.
    pub rewards: &'a mut [f32],
    /// `[M]`: the episode ended by termination (hard mode, all stopped).
    pub terminated: &'a mut [bool],
    /// `[M]`: the episode reached `episode_steps`.
    pub truncated: &'a mut [bool],
    /// `[M]`: each world's step info (before any auto-reset).
    pub infos: &'a mut [StepInfo],
}

/// Owned output buffers sized for one [`VecWorld`], for Rust callers that
/// do not bring their own arrays.
pub struct VecStepBuffers {
    /// `[M, N, obs_dim]`.
    pub observations: Vec<f32>,
    /// `[M, N, obs_dim]`.
    pub final_observations: Vec<f32>,
    /// `[M, N]`.
    pub rewards: Vec<f32>,
    /// `[M]`.
    pub terminated: Vec<bool>,
    /// `[M]`.
    pub truncated: Vec<bool>,
    /// `[M]`.
    pub infos: Vec<StepInfo>,
}

impl VecStepBuffers {
    /// Buffers for `vw`.
    pub fn new(vw: &VecWorld) -> Self {
        let m = vw.num_envs();
        let n = vw.worlds[0].num_vehicles();
        let obs = m * vw.per_world_obs();
        Self {
            observations: vec![0.0; obs],
            final_observations: vec![0.0; obs],
            rewards: vec![0.0; m * n],
            terminated: vec![false; m],
            truncated: vec![false; m],
            infos: vec![StepInfo::default(); m],
        }
    }

    /// The buffers as a [`VecStepOut`].
    pub fn out(&mut self) -> VecStepOut<'_> {
        VecStepOut {
            observations: &mut self.observations,
            final_observations: &mut self.final_observations,
            rewards: &mut self.rewards,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            infos: &mut self.infos,
        }
    }
}

/// One vehicle at the end of the last [`VecWorld::step_into`], read before
/// an auto-reset replaces its world, so that a finished episode's last step
/// is reported like every other.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleStep {
    /// Sensing share of the step.
    pub sensing: f32,
    /// Battery penalty of the step.
    pub penalty: f32,
    /// Cost of the step: 1 on a depletion event, else 0 (`World::last_cost`).
    pub cost: f32,
    /// Battery after the step.
    pub battery: f32,
    /// Whether the vehicle still runs after the step.
    pub alive: bool,
}

/// A batch of worlds on one shared map.
pub struct VecWorld {
    /// Per vehicle (`[M * N]`), the last step before any auto-reset.
    last_step: Vec<VehicleStep>,
    worlds: Vec<World>,
    episodes: Vec<u64>,
    base_seed: u64,
    auto_reset: bool,
    /// Threads a step runs on, the caller's included (`Some(k)`: k).
    threads: Option<usize>,
    /// The helpers of a private pool: k - 1 threads for `threads = Some(k)`,
    /// since the calling thread steps its own share of the worlds.
    pool: Option<rayon::ThreadPool>,
    /// How long the calling thread spins for the helpers at the end of a
    /// step: [`JOIN_SPIN`] when the step's threads fit the cores this
    /// process may use, else zero (a spinning caller would keep a helper
    /// from a core).
    join_spin: Duration,
}

/// The dynamic state of a [`VecWorld`], for pickling and checkpoints.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VecWorldSnapshot {
    /// Seed given to the last reset.
    pub base_seed: u64,
    /// Episodes finished per world.
    pub episodes: Vec<u64>,
    /// Each world's state.
    pub worlds: Vec<WorldSnapshot>,
}

impl VecWorld {
    /// `num_envs` worlds of `config` on one map. `threads`: how many threads
    /// a step runs on, the calling thread included, which steps its own
    /// share of the worlds; `None`: as many as rayon's global pool has,
    /// with the global pool's threads as helpers; `Some(k)`: k, with a
    /// private pool of k - 1 helpers (none for k = 1).
    pub fn new(config: WorldConfig, num_envs: usize, threads: Option<usize>) -> Result<Self> {
        let config = config.validated()?;
        let map = Arc::new(EventMap::build(&config)?);
        Self::from_valid(config, map, num_envs, threads)
    }

    /// Like [`VecWorld::new`] on an existing map.
    pub fn with_map(
        config: WorldConfig,
        map: Arc<EventMap>,
        num_envs: usize,
        threads: Option<usize>,
    ) -> Result<Self> {
        Self::from_valid(config.validated()?, map, num_envs, threads)
    }

    /// Like [`VecWorld::with_map`] for a config validated before.
    pub fn from_valid(
        config: crate::config::ValidConfig,
        map: Arc<EventMap>,
        num_envs: usize,
        threads: Option<usize>,
    ) -> Result<Self> {
        if !(1..=65_536).contains(&num_envs) {
            return Err(EnvError::config(
                "num_envs",
                format!("expected an integer in [1, 65536], got {num_envs}"),
            ));
        }
        let pool = match threads {
            None | Some(1) => None,
            Some(k) if (2..=1024).contains(&k) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(k - 1)
                    .build()
                    .map_err(|e| EnvError::config("threads", e.to_string()))?,
            ),
            Some(k) => {
                return Err(EnvError::config(
                    "threads",
                    format!("expected an integer in [1, 1024], got {k}"),
                ))
            }
        };
        let first = World::from_valid(config, map)?;
        let first_n = first.num_vehicles();
        // Each world, its last-step record and the step buffers kept per
        // world (observations and final observations, here and again in the
        // Python bindings), checked before anything is allocated.
        let per_world = first.heap_bytes()
            + first_n * std::mem::size_of::<VehicleStep>()
            + 4 * 4 * first_n * first.obs_dim();
        crate::memory::check_allocation(
            "num_envs",
            &format!("{num_envs} worlds of {first_n} vehicles"),
            num_envs as u128 * per_world as u128,
        )?;
        let mut worlds = vec![first; num_envs];
        worlds.shrink_to_fit();
        let mut vw = Self {
            last_step: vec![VehicleStep::default(); num_envs * first_n],
            worlds,
            episodes: vec![0; num_envs],
            base_seed: 0,
            auto_reset: true,
            threads,
            pool,
            join_spin: Duration::ZERO,
        };
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        if vw.step_threads() <= cores {
            vw.join_spin = JOIN_SPIN;
        }
        vw.reset_worlds(0);
        Ok(vw)
    }

    /// Turns auto-reset on (the default) or off. Off, a finished world keeps
    /// its final state until [`VecWorld::reset`], for episodic wrappers.
    pub fn set_auto_reset(&mut self, on: bool) {
        self.auto_reset = on;
    }

    /// Whether finished worlds reset themselves.
    pub fn auto_reset(&self) -> bool {
        self.auto_reset
    }

    /// The dynamic state of every world.
    pub fn snapshot(&self) -> VecWorldSnapshot {
        VecWorldSnapshot {
            base_seed: self.base_seed,
            episodes: self.episodes.clone(),
            worlds: self.worlds.iter().map(World::snapshot).collect(),
        }
    }

    /// Continues from a [`VecWorldSnapshot`] of a batch with the same config
    /// and size.
    pub fn restore(&mut self, s: &VecWorldSnapshot) -> Result<()> {
        let m = self.worlds.len();
        if s.worlds.len() != m || s.episodes.len() != m {
            return Err(EnvError::Shape {
                what: "snapshot worlds",
                expected: m,
                got: s.worlds.len(),
            });
        }
        for (w, ws) in self.worlds.iter_mut().zip(&s.worlds) {
            w.restore(ws)?;
        }
        self.episodes.copy_from_slice(&s.episodes);
        self.base_seed = s.base_seed;
        Ok(())
    }

    /// Number of worlds M.
    pub fn num_envs(&self) -> usize {
        self.worlds.len()
    }

    /// The worlds, e.g. to read positions or batteries.
    pub fn worlds(&self) -> &[World] {
        &self.worlds
    }

    /// Seed of world `m`'s episode `e`: distinct for every (seed, m, e).
    pub fn episode_seed(base_seed: u64, m: usize, episode: u64) -> u64 {
        mix64(stream_key(base_seed, m as u64).wrapping_add(episode))
    }

    fn reset_worlds(&mut self, seed: u64) {
        self.base_seed = seed;
        for (m, w) in self.worlds.iter_mut().enumerate() {
            self.episodes[m] = 0;
            w.reset(Self::episode_seed(seed, m, 0));
        }
    }

    /// Resets every world (world m gets [`VecWorld::episode_seed`]`(seed, m, 0)`)
    /// and writes the `[M, N, obs_dim]` observations into `observations`.
    pub fn reset(&mut self, seed: u64, observations: &mut [f32]) -> Result<()> {
        let per = self.per_world_obs();
        if observations.len() != per * self.worlds.len() {
            return Err(EnvError::Shape {
                what: "observations",
                expected: per * self.worlds.len(),
                got: observations.len(),
            });
        }
        self.reset_worlds(seed);
        for (w, o) in self.worlds.iter().zip(observations.chunks_exact_mut(per)) {
            w.observe(o)?;
        }
        Ok(())
    }

    /// Resets world m with exactly `seeds[m]`, as [`World::reset`] does (the
    /// native learners' evaluation protocol seeds worlds this way), and
    /// writes the observations. Later auto-resets continue from `seeds[0]`.
    pub fn reset_with_seeds(&mut self, seeds: &[u64], observations: &mut [f32]) -> Result<()> {
        let per = self.per_world_obs();
        let m = self.worlds.len();
        if seeds.len() != m {
            return Err(EnvError::Shape {
                what: "seeds",
                expected: m,
                got: seeds.len(),
            });
        }
        if observations.len() != per * m {
            return Err(EnvError::Shape {
                what: "observations",
                expected: per * m,
                got: observations.len(),
            });
        }
        self.base_seed = seeds[0];
        for ((w, &s), o) in self
            .worlds
            .iter_mut()
            .zip(seeds)
            .zip(observations.chunks_exact_mut(per))
        {
            w.reset(s);
            w.observe(o)?;
        }
        self.episodes.fill(0);
        Ok(())
    }

    fn per_world_obs(&self) -> usize {
        self.worlds[0].num_vehicles() * self.worlds[0].obs_dim()
    }

    /// Steps every world with its slice of `actions` (`[M, N, 2]`, as in
    /// [`World::step`]) and auto-resets worlds whose episode ended. All
    /// actions are checked before any world moves, so an error changes
    /// nothing.
    pub fn step_into(&mut self, actions: &[f32], out: VecStepOut<'_>) -> Result<()> {
        self.step_all(actions, Actions::Physical, out)
    }

    /// [`VecWorld::step_into`] with unit-box actions (`[M, N, stride]`, as
    /// in [`World::step_unit`]: the first two values of each vehicle are its
    /// action in [-1, 1]^2, the rest is not read). Each world maps its own
    /// vehicles' actions on the thread that steps it, so the mapping splits
    /// across threads too.
    pub fn step_unit_into(
        &mut self,
        actions: &[f32],
        stride: usize,
        out: VecStepOut<'_>,
    ) -> Result<()> {
        if stride < 2 {
            return Err(EnvError::Shape {
                what: "unit action values per vehicle (the stride; at least the 2 of the action)",
                expected: 2,
                got: stride,
            });
        }
        self.step_all(actions, Actions::Unit { stride }, out)
    }

    fn step_all(&mut self, actions: &[f32], kind: Actions, out: VecStepOut<'_>) -> Result<()> {
        let m = self.worlds.len();
        let n = self.worlds[0].num_vehicles();
        let per = self.per_world_obs();
        let per_vehicle = match kind {
            Actions::Physical => 2,
            Actions::Unit { stride } => stride,
        };
        let checks: [(&'static str, usize, usize); 6] = [
            ("actions", m * n * per_vehicle, actions.len()),
            ("observations", m * per, out.observations.len()),
            ("final observations", m * per, out.final_observations.len()),
            ("rewards", m * n, out.rewards.len()),
            ("terminated", m, out.terminated.len()),
            ("truncated", m, out.truncated.len()),
        ];
        for (what, expected, got) in checks {
            if expected != got {
                return Err(EnvError::Shape {
                    what,
                    expected,
                    got,
                });
            }
        }
        if out.infos.len() != m {
            return Err(EnvError::Shape {
                what: "infos",
                expected: m,
                got: out.infos.len(),
            });
        }
        // A unit action's values after its first two (a message, say) are
        // not read here, so they are not checked here either.
        let read = |k: usize| matches!(kind, Actions::Physical) || k % per_vehicle < 2;
        if let Some(k) = (0..actions.len()).find(|&k| read(k) && !actions[k].is_finite()) {
            let what = match (kind, k % per_vehicle) {
                (Actions::Physical, 0) => "speed".to_string(),
                (Actions::Physical, _) => "angle".to_string(),
                (Actions::Unit { .. }, c) => format!("unit action component {c}"),
            };
            return Err(EnvError::InvalidAction {
                vehicle: (k / per_vehicle) % n,
                message: format!(
                    "in world {}: {what} is {}; expected a finite number",
                    k / (per_vehicle * n),
                    actions[k]
                ),
            });
        }
        let base = self.base_seed;
        let auto_reset = self.auto_reset;
        let runs = self.step_threads().min(m);
        let slots = Slots {
            first: 0,
            worlds: &mut self.worlds,
            episodes: &mut self.episodes,
            actions,
            observations: out.observations,
            final_observations: out.final_observations,
            rewards: out.rewards,
            terminated: out.terminated,
            truncated: out.truncated,
            infos: out.infos,
            last_step: &mut self.last_step,
        };
        let step = move |run: Slots<'_>| run.step(n, per_vehicle, per, base, auto_reset, kind);
        if runs <= 1 {
            return step(slots);
        }
        // One contiguous run of worlds per thread. The calling thread steps
        // the last run itself instead of handing everything to the pool
        // and sleeping: from Python, a caller that waits while every pool
        // thread spins on two cores slowed the step it waited for.
        let mut rest = Vec::with_capacity(runs - 1);
        let mut own = slots;
        for r in 0..runs - 1 {
            let size = (m - own.first) / (runs - r);
            let (run, after) = own.split_at(size);
            rest.push(run);
            own = after;
        }
        let mut results: Vec<Result<()>> = (0..rest.len()).map(|_| Ok(())).collect();
        let pending = AtomicUsize::new(rest.len());
        let join = Join {
            pending: &pending,
            spin: self.join_spin,
        };
        let first = match &self.pool {
            Some(pool) => {
                pool.in_place_scope(|s| spawn_runs(s, rest, &mut results, join, own, step))
            }
            None => rayon::in_place_scope(|s| spawn_runs(s, rest, &mut results, join, own, step)),
        };
        results.into_iter().fold(first, Result::and)
    }

    /// Every vehicle at the end of the last step (`[M * N]`, world-major),
    /// read before auto-resets: a finished world's vehicles report their
    /// final step here, not the fresh episode.
    pub fn last_step(&self) -> &[VehicleStep] {
        &self.last_step
    }

    /// Aggregates messages for every world: `messages` is `[M, N, dim]` and
    /// `out` `[M, N, received_dim(dim)]` (see [`World::aggregate_messages`]).
    pub fn aggregate_messages(&self, messages: &[f32], dim: usize, out: &mut [f32]) -> Result<()> {
        let n = self.worlds[0].num_vehicles();
        let (per, per_out) = (n * dim, n * self.worlds[0].received_dim(dim));
        let m = self.worlds.len();
        if messages.len() != m * per {
            return Err(EnvError::Shape {
                what: "messages",
                expected: m * per,
                got: messages.len(),
            });
        }
        if out.len() != m * per_out {
            return Err(EnvError::Shape {
                what: "aggregated messages",
                expected: m * per_out,
                got: out.len(),
            });
        }
        if per == 0 {
            return Ok(());
        }
        // On the calling thread: 64 worlds' aggregation is a few
        // microseconds, less than handing it to a pool and waiting for it
        // (which also made `threads = 1` use rayon's global pool here).
        self.worlds
            .iter()
            .zip(messages.chunks(per))
            .zip(out.chunks_mut(per_out))
            .try_for_each(|((w, msg), o)| w.aggregate_messages(msg, dim, o))
    }
}

/// Hands each of `rest` to the pool behind `scope`, with its result slot,
/// and steps `own` on the calling thread.
fn spawn_runs<'a>(
    scope: &rayon::Scope<'a>,
    rest: Vec<Slots<'a>>,
    results: &'a mut [Result<()>],
    join: Join<'a>,
    own: Slots<'a>,
    step: impl Fn(Slots<'a>) -> Result<()> + Copy + Send + 'a,
) -> Result<()> {
    for (run, result) in rest.into_iter().zip(results.iter_mut()) {
        scope.spawn(move |_| {
            *result = step(run);
            join.pending.fetch_sub(1, Ordering::Release);
        });
    }
    let own = step(own);
    // Wait for the helpers here, spinning for a while, rather than in the
    // scope's end: a thread outside the pool waits there on a condition
    // variable, and being woken from it cost about 6 us of each two-thread
    // step, a tenth of it.
    let start = Instant::now();
    while join.pending.load(Ordering::Acquire) > 0 && start.elapsed() < join.spin {
        for _ in 0..32 {
            std::hint::spin_loop();
        }
    }
    own
}

/// The helpers of a step still at work, and how long the calling thread
/// spins for them before it sleeps until they are done.
#[derive(Clone, Copy)]
struct Join<'a> {
    pending: &'a AtomicUsize,
    spin: Duration,
}

/// The calling thread's spin for its helpers, when the threads fit the
/// cores: longer than the usual difference between the threads' shares of
/// a step, and bounded, so that it never keeps the caller busy for long.
const JOIN_SPIN: Duration = Duration::from_micros(50);

/// A contiguous run of a batch's worlds (from world `first` on) with their
/// parts of the step's inputs and outputs.
struct Slots<'a> {
    first: usize,
    worlds: &'a mut [World],
    episodes: &'a mut [u64],
    actions: &'a [f32],
    observations: &'a mut [f32],
    final_observations: &'a mut [f32],
    rewards: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    infos: &'a mut [StepInfo],
    last_step: &'a mut [VehicleStep],
}

impl<'a> Slots<'a> {
    /// The first `worlds` worlds, and the rest.
    fn split_at(self, worlds: usize) -> (Self, Self) {
        let n = self.rewards.len() / self.worlds.len();
        let (per_obs, per_act) = (
            self.observations.len() / self.worlds.len(),
            self.actions.len() / self.worlds.len(),
        );
        let (w0, w1) = self.worlds.split_at_mut(worlds);
        let (e0, e1) = self.episodes.split_at_mut(worlds);
        let (a0, a1) = self.actions.split_at(worlds * per_act);
        let (o0, o1) = self.observations.split_at_mut(worlds * per_obs);
        let (f0, f1) = self.final_observations.split_at_mut(worlds * per_obs);
        let (r0, r1) = self.rewards.split_at_mut(worlds * n);
        let (te0, te1) = self.terminated.split_at_mut(worlds);
        let (tr0, tr1) = self.truncated.split_at_mut(worlds);
        let (i0, i1) = self.infos.split_at_mut(worlds);
        let (l0, l1) = self.last_step.split_at_mut(worlds * n);
        let head = Slots {
            first: self.first,
            worlds: w0,
            episodes: e0,
            actions: a0,
            observations: o0,
            final_observations: f0,
            rewards: r0,
            terminated: te0,
            truncated: tr0,
            infos: i0,
            last_step: l0,
        };
        let tail = Slots {
            first: self.first + worlds,
            worlds: w1,
            episodes: e1,
            actions: a1,
            observations: o1,
            final_observations: f1,
            rewards: r1,
            terminated: te1,
            truncated: tr1,
            infos: i1,
            last_step: l1,
        };
        (head, tail)
    }

    /// Steps the run's worlds one after the other on this thread.
    fn step(
        self,
        n: usize,
        per_vehicle: usize,
        per: usize,
        base: u64,
        auto_reset: bool,
        kind: Actions,
    ) -> Result<()> {
        let first = self.first;
        self.worlds
            .iter_mut()
            .zip(self.episodes.iter_mut())
            .enumerate()
            .map(|(k, we)| (first + k, we))
            .zip(self.actions.chunks(per_vehicle * n))
            .zip(self.observations.chunks_mut(per))
            .zip(self.final_observations.chunks_mut(per))
            .zip(self.rewards.chunks_mut(n))
            .zip(self.infos.iter_mut())
            .zip(self.last_step.chunks_mut(n))
            .try_for_each(|slot| step_slot(slot, base, auto_reset, kind))?;
        // The flags after all of the run's worlds, not one per world: two
        // threads' runs share the flags' cache line (64 worlds' flags are
        // 64 bytes), and writing it world by world from both threads
        // bounced the line between the cores at every world.
        let flags = self.terminated.iter_mut().zip(self.truncated.iter_mut());
        for ((term, trunc), info) in flags.zip(self.infos.iter()) {
            (*term, *trunc) = (info.terminated, info.truncated);
        }
        Ok(())
    }
}

/// One world's part of a batched step, as the zipped iterators yield it:
/// index, world, episode counter, actions, observations, final
/// observations, rewards, info, last-step records.
type WorldSlot<'a> = (
    (
        (
            (
                (
                    ((usize, (&'a mut World, &'a mut u64)), &'a [f32]),
                    &'a mut [f32],
                ),
                &'a mut [f32],
            ),
            &'a mut [f32],
        ),
        &'a mut StepInfo,
    ),
    &'a mut [VehicleStep],
);

/// What a step's actions are: physical (speed, angle) pairs, or unit-box
/// actions of `stride` values per vehicle that each world maps itself.
#[derive(Clone, Copy, Debug)]
enum Actions {
    Physical,
    Unit { stride: usize },
}

/// Steps one world of a batch and auto-resets it when its episode ended.
fn step_slot(slot: WorldSlot<'_>, base: u64, auto_reset: bool, kind: Actions) -> Result<()> {
    let (((((((k, (world, episode)), act), obs), fin), rew), info), last) = slot;
    let i = match kind {
        Actions::Physical => world.step(act, rew)?,
        Actions::Unit { stride } => world.step_unit(act, stride, rew)?,
    };
    world.observe(fin)?;
    for (v, l) in last.iter_mut().enumerate() {
        *l = VehicleStep {
            sensing: world.last_sensing()[v],
            penalty: world.last_penalty()[v],
            cost: world.last_cost()[v],
            battery: world.batteries()[v],
            alive: world.alive()[v],
        };
    }
    *info = i;
    if auto_reset && (i.terminated || i.truncated) {
        *episode += 1;
        world.reset(VecWorld::episode_seed(base, k, *episode));
        world.observe(obs)
    } else {
        obs.copy_from_slice(fin);
        Ok(())
    }
}

impl VecWorld {
    /// Threads a step runs on, the caller's included.
    fn step_threads(&self) -> usize {
        self.threads.unwrap_or_else(rayon::current_num_threads)
    }
}
