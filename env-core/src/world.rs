//! The world: vehicles moving over an event map, batteries, sensing rewards
//! and the message channel. One step of the paper's system model (section 3)
//! and Markov game (section 4.1) per call to [`World::step`].
//!
//! Order of one step, for every vehicle that is still running:
//! 1. clip the action: speed to [0, S_max], angle wrapped into [0, 2 pi);
//! 2. move: x += v sin(phi), y += v cos(phi) (the paper's convention), then
//!    clamp to [0, W-1] x [0, H-1];
//! 3. battery: b -= beta v + delta_0; then, within `charge_radius` of a
//!    station, b = min(b + b_0, b_max);
//! 4. depletion: if b < 0, pay `depletion_penalty` (relaxed: every such
//!    step, the vehicle keeps running; hard: once, and the vehicle stops
//!    for good, so it does not sense at this step either); the battery is
//!    then set to 0, so it always stays in the paper's [0, b_max];
//! 5. the clock advances to t + 1 and every running vehicle senses the
//!    events within its radius at intensity tau_e(t + 1); an event covered
//!    by k vehicles gives each of them tau_e / k (the paper's eq. 7).
//!
//! An empty vehicle (relaxed mode) keeps paying the penalty on every step
//! until it reaches a station (documented in docs/choices.md).

use std::sync::Arc;

use crate::action::unit_to_physical;
use crate::comm::{Channel, LearnerView};
use crate::config::{Depletion, PatchValues, StartHour, WorldConfig};
use crate::coverage::{Coverage, PatchGrid};
use crate::error::{check_len, EnvError, Result};
use crate::map::{profile::MAX_LEVEL, EventMap};
use crate::math::{sin_cos, wrap_angle};
use crate::observation::{ObservationLayout, SelfState};
use crate::rng::{counter_uniform, stream_key, SplitMix64};

const TAG_NOISE: u64 = 1;
const TAG_START: u64 = 2;
const TAG_DROPOUT: u64 = 3;

/// Summary of one step (or of the reset, with zero rewards).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Steps taken since reset (the clock t after this step).
    pub step: u32,
    /// Hour of the day (0..=23) at which the events were sensed.
    pub hour: u32,
    /// Team sensing reward r = sum of tau_e over events covered by at least
    /// one vehicle (the paper's eq. 6), before penalties.
    pub team_sensing_reward: f32,
    /// Sum of the battery penalties paid at this step.
    pub penalty_total: f32,
    /// Number of event points covered by at least one vehicle.
    pub covered_events: u32,
    /// `covered_events / (W * H)`.
    pub coverage_fraction: f32,
    /// Vehicles still running (all of them in relaxed mode).
    pub alive_vehicles: u32,
    /// Hard mode only: every vehicle has stopped.
    pub terminated: bool,
    /// The episode reached `episode_steps`.
    pub truncated: bool,
}

impl StepInfo {
    /// The names of [`StepInfo::as_f64s`]'s values, in its order.
    pub const FIELDS: [&'static str; 9] = [
        "step",
        "hour",
        "team_sensing_reward",
        "penalty_total",
        "covered_events",
        "coverage_fraction",
        "alive_vehicles",
        "terminated",
        "truncated",
    ];

    /// Every field as an f64 (the flags as 0 or 1), in the order of
    /// [`StepInfo::FIELDS`]: the layout of a snapshot's `info` and of
    /// `VectorEnv`'s per-world info columns.
    pub fn as_f64s(&self) -> [f64; 9] {
        [
            self.step as f64,
            self.hour as f64,
            self.team_sensing_reward as f64,
            self.penalty_total as f64,
            self.covered_events as f64,
            self.coverage_fraction as f64,
            self.alive_vehicles as f64,
            self.terminated as u8 as f64,
            self.truncated as u8 as f64,
        ]
    }

    /// The inverse of [`StepInfo::as_f64s`] (a flag is set for any value
    /// but 0).
    pub fn from_f64s(v: &[f64; 9]) -> Self {
        Self {
            step: v[0] as u32,
            hour: v[1] as u32,
            team_sensing_reward: v[2] as f32,
            penalty_total: v[3] as f32,
            covered_events: v[4] as u32,
            coverage_fraction: v[5] as f32,
            alive_vehicles: v[6] as u32,
            terminated: v[7] != 0.0,
            truncated: v[8] != 0.0,
        }
    }
}

/// The dynamic state of a [`World`] (everything but its config and map),
/// for pickling and checkpoints. Restoring it continues the episode exactly.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSnapshot {
    /// Key of the episode's noise stream.
    pub noise_key: u64,
    /// Key of the episode's message-dropout stream.
    pub dropout_key: u64,
    /// Steps since reset.
    pub t: u32,
    /// Hour of the day at step 0.
    pub start_hour: u32,
    /// Vehicle positions.
    pub positions: Vec<[f32; 2]>,
    /// Vehicle batteries.
    pub batteries: Vec<f32>,
    /// Last clipped actions (speed, angle).
    pub last_actions: Vec<[f32; 2]>,
    /// Which vehicles still run.
    pub alive: Vec<bool>,
    /// Last sensing shares.
    pub sensing: Vec<f32>,
    /// Last penalties.
    pub penalty: Vec<f32>,
    /// Info of the last step.
    pub info: StepInfoSnapshot,
    /// The fleet's seen map (`seen_map`^2 values; empty when it is off, and
    /// in snapshots from before it existed; not written when empty, so
    /// that a snapshot with the map off reads as before it existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seen_map: Vec<f32>,
    /// Where each vehicle was at the last `recent_path` steps (N R
    /// positions, vehicle by vehicle, newest first; empty when it is off,
    /// and not written then, as `seen_map`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recent_path: Vec<[f32; 2]>,
}

/// [`StepInfo`] in serialisable form.
pub type StepInfoSnapshot = [f64; 9];

/// One mobile-sensing world.
#[derive(Clone, Debug)]
pub struct World {
    config: WorldConfig,
    map: Arc<EventMap>,
    layout: ObservationLayout,
    cells: usize,
    noise_key: u64,
    dropout_key: u64,
    t: u32,
    start_hour: u32,
    pos: Vec<[f32; 2]>,
    battery: Vec<f32>,
    last_action: Vec<[f32; 2]>,
    /// sin and cos of each last angle, kept for the observation.
    last_trig: Vec<[f32; 2]>,
    alive: Vec<bool>,
    /// The station nearest to each vehicle: found by the step that moves
    /// it, for its charge and its observation, and by `sense` after every
    /// other change of position (reset, restore, placing).
    nearest_station: Vec<Option<(usize, f32)>>,
    sensing: Vec<f32>,
    penalty: Vec<f32>,
    /// Each vehicle's cost at the last step: 1 on a depletion event, else 0
    /// (the constrained-RL convention of Safety-Gymnasium).
    cost: Vec<f32>,
    /// Whether the shield replaced each vehicle's move at the last step.
    shielded: Vec<bool>,
    /// Scratch for the shield: the moves as executed (`2 N`).
    safe_actions: Vec<f32>,
    /// Who senses which point at the current step, and the point cache.
    coverage: Coverage,
    /// The current observations, written by every step and reset.
    obs: Vec<f32>,
    info: StepInfo,
    /// Scratch for [`World::step_unit`]: the physical actions (`2 N`).
    physical: Vec<f32>,
    /// The fleet's seen map (`seen_map`^2 cells, empty when off): each
    /// cell's mean scaled intensity at the latest step the fleet covered it.
    seen: Vec<f32>,
    /// Scratch for `sense`: each seen-map cell's sum of intensities and
    /// count of covered points at this step.
    seen_sum: Vec<(f32, u32)>,
    /// Where each vehicle was at the last `recent_path` steps (N R
    /// positions, R per vehicle, newest first; empty when off).
    trail: Vec<[f32; 2]>,
}

impl World {
    /// Bytes this world holds on the heap beyond the shared map (vehicles,
    /// per-point caches, observations): what one more copy costs.
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        self.pos.capacity() * size_of::<[f32; 2]>()
            + self.battery.capacity() * 4
            + self.last_action.capacity() * size_of::<[f32; 2]>()
            + self.last_trig.capacity() * size_of::<[f32; 2]>()
            + self.alive.capacity()
            + self.nearest_station.capacity() * size_of::<Option<(usize, f32)>>()
            + (self.sensing.capacity() + self.penalty.capacity() + self.cost.capacity()) * 4
            + self.shielded.capacity()
            + self.safe_actions.capacity() * 4
            + self.coverage.heap_bytes()
            + self.obs.capacity() * 4
            + self.physical.capacity() * 4
            + self.seen.capacity() * 4
            + self.seen_sum.capacity() * size_of::<(f32, u32)>()
            + self.trail.capacity() * size_of::<[f32; 2]>()
            + size_of::<Self>()
    }

    /// Builds the map from `config` and resets with seed 0.
    pub fn new(config: WorldConfig) -> Result<Self> {
        Self::build(config.validated()?)
    }

    /// [`World::new`] for a config validated before.
    pub fn build(config: crate::config::ValidConfig) -> Result<Self> {
        let map = Arc::new(EventMap::build(&config)?);
        Self::from_valid(config, map)
    }

    /// A world on an existing map (shared, e.g. by a [`crate::VecWorld`]).
    pub fn with_map(config: WorldConfig, map: Arc<EventMap>) -> Result<Self> {
        Self::from_valid(config.validated()?, map)
    }

    /// A world of a config validated before ([`crate::ValidConfig`]) on an
    /// existing map: the map is checked against it, the config is not
    /// checked again.
    pub fn from_valid(config: crate::config::ValidConfig, map: Arc<EventMap>) -> Result<Self> {
        let config = config.into_inner();
        map.validate()?;
        if (map.width, map.height) != (config.width, config.height) {
            return Err(EnvError::Map(format!(
                "map is {} x {}, config asks for {} x {}",
                map.width, map.height, config.width, config.height
            )));
        }
        if config.shield == crate::config::Shield::Reserve {
            crate::shield::check_map(&map, &config)?;
        }
        let n = config.num_vehicles;
        let cells = config.width * config.height;
        let layout = ObservationLayout::for_config(&config);
        let mut world = Self {
            layout,
            config,
            map,
            cells,
            noise_key: 0,
            dropout_key: 0,
            t: 0,
            start_hour: 0,
            pos: vec![[0.0; 2]; n],
            battery: vec![0.0; n],
            last_action: vec![[0.0; 2]; n],
            last_trig: vec![[0.0, 1.0]; n],
            alive: vec![true; n],
            nearest_station: vec![None; n],
            sensing: vec![0.0; n],
            penalty: vec![0.0; n],
            cost: vec![0.0; n],
            shielded: vec![false; n],
            safe_actions: vec![0.0; 2 * n],
            coverage: Coverage::new(cells, n, layout.patch_side),
            obs: vec![0.0; n * layout.obs_dim],
            info: StepInfo::default(),
            physical: vec![0.0; 2 * n],
            seen: vec![0.0; layout.seen_map * layout.seen_map],
            seen_sum: vec![(0.0, 0); layout.seen_map * layout.seen_map],
            trail: vec![[0.0; 2]; n * layout.recent_path],
        };
        world.reset(0);
        Ok(world)
    }

    /// Starts a new episode: random start positions, full batteries, the
    /// start hour, and fresh noise and dropout streams, all from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.noise_key = stream_key(seed, TAG_NOISE);
        self.dropout_key = stream_key(seed, TAG_DROPOUT);
        let mut rng = SplitMix64::new(stream_key(seed, TAG_START));
        self.start_hour = match self.config.start_hour {
            StartHour::Fixed(h) => h as u32,
            StartHour::Random => rng.below(24) as u32,
        };
        let (w, h) = (
            (self.config.width - 1) as f64,
            (self.config.height - 1) as f64,
        );
        for p in &mut self.pos {
            *p = [rng.range(0.0, w) as f32, rng.range(0.0, h) as f32];
        }
        self.battery.fill(self.config.battery_capacity);
        self.last_action.fill([0.0; 2]);
        self.last_trig.fill([0.0, 1.0]);
        self.alive.fill(true);
        self.sensing.fill(0.0);
        self.penalty.fill(0.0);
        self.cost.fill(0.0);
        self.shielded.fill(false);
        self.seen.fill(0.0);
        let r = self.layout.recent_path;
        if r > 0 {
            for (trail, &p) in self.trail.chunks_exact_mut(r).zip(&self.pos) {
                trail.fill(p);
            }
        }
        self.t = 0;
        self.sense(false);
        self.info = StepInfo {
            hour: self.hour(),
            alive_vehicles: self.alive.len() as u32,
            ..StepInfo::default()
        };
    }

    /// Advances the world by one step. `actions` holds (speed, angle) per
    /// vehicle, `2 N` values in physical units; finite out-of-range values
    /// are clipped (speed to [0, S_max], angle wrapped), NaN or infinite
    /// values are an error and leave the world unchanged. Writes each
    /// vehicle's reward r_i (sensing share minus penalty) into `rewards`.
    pub fn step(&mut self, actions: &[f32], rewards: &mut [f32]) -> Result<StepInfo> {
        let n = self.config.num_vehicles;
        check_len("actions", 2 * n, actions.len())?;
        check_len("rewards", n, rewards.len())?;
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::InvalidAction {
                vehicle: k / 2,
                message: format!(
                    "{} is {}; expected a finite number",
                    if k % 2 == 0 { "speed" } else { "angle" },
                    actions[k]
                ),
            });
        }
        // The shield replaces unsafe moves before anything moves.
        let mut safe = std::mem::take(&mut self.safe_actions);
        let actions = if self.config.shield == crate::config::Shield::Reserve {
            for v in 0..n {
                let proposed = [actions[2 * v], actions[2 * v + 1]];
                let (a, replaced) = if self.alive[v] {
                    crate::shield::shield(
                        self.pos[v],
                        self.battery[v],
                        proposed,
                        &self.map,
                        &self.config,
                    )
                } else {
                    (proposed, false)
                };
                safe[2 * v..2 * v + 2].copy_from_slice(&a);
                self.shielded[v] = replaced;
            }
            &safe[..]
        } else {
            actions
        };
        let c = &self.config;
        let (w, h) = ((c.width - 1) as f32, (c.height - 1) as f32);
        let charge_r2 = c.charge_radius * c.charge_radius;
        let mut penalty_total = 0.0f32;
        // Three passes over the running vehicles: move, find the nearest
        // station, charge. The search is a chain of compares per vehicle;
        // in a loop of its own, the searches of several vehicles overlap.
        // (Within a step no vehicle depends on another, so the order of
        // the work is free and the results are the same.)
        self.penalty.fill(0.0);
        self.sensing.fill(0.0);
        let r = self.layout.recent_path;
        if r > 0 {
            for (trail, &p) in self.trail.chunks_exact_mut(r).zip(&self.pos) {
                trail.rotate_right(1);
                trail[0] = p;
            }
        }
        let moving = self
            .pos
            .iter_mut()
            .zip(&mut self.last_action)
            .zip(&mut self.last_trig);
        for (((p, last), trig), (a, &alive)) in moving.zip(actions.chunks_exact(2).zip(&self.alive))
        {
            if !alive {
                continue;
            }
            let speed = a[0].clamp(0.0, c.max_speed);
            let mut phi = wrap_angle(a[1]);
            if phi >= std::f32::consts::TAU {
                phi = 0.0;
            }
            let (s, co) = sin_cos(phi);
            p[0] = (p[0] + speed * s).clamp(0.0, w);
            p[1] = (p[1] + speed * co).clamp(0.0, h);
            *last = [speed, phi];
            *trig = [s, co];
        }
        self.safe_actions = safe;
        for ((nearest, &p), &alive) in self
            .nearest_station
            .iter_mut()
            .zip(&self.pos)
            .zip(&self.alive)
        {
            if alive {
                *nearest = self.map.nearest_station(p);
            }
        }
        let charging = self
            .battery
            .iter_mut()
            .zip(self.penalty.iter_mut().zip(&mut self.cost))
            .zip(&mut self.alive);
        for (((b, (penalty, cost)), alive), (last, nearest)) in
            charging.zip(self.last_action.iter().zip(&self.nearest_station))
        {
            *cost = 0.0;
            if !*alive {
                continue;
            }
            let mut battery = *b - (c.battery_per_speed * last[0] + c.battery_idle);
            // Within the charging radius of some station exactly when
            // within it of the nearest, which the observation reads too.
            let at_station = nearest.is_some_and(|(_, d2)| d2 <= charge_r2);
            if at_station {
                battery = (battery + c.charge_amount).min(c.battery_capacity);
            }
            if battery < 0.0 {
                *cost = 1.0;
                *penalty = c.depletion_penalty;
                penalty_total += c.depletion_penalty;
                if c.depletion == Depletion::Hard {
                    *alive = false;
                }
            }
            // The paper's battery lives in [0, b_max]: a step that would
            // take it below 0 pays the penalty and leaves it empty.
            *b = battery.max(0.0);
        }

        self.t += 1;
        let (team, covered) = self.sense(true);
        // Each vehicle's share of what it covers (eq. 7, summed by `sense`),
        // minus penalty (eq. 8).
        for (v, reward) in rewards.iter_mut().enumerate() {
            *reward = self.sensing[v] - self.penalty[v];
        }
        let c = &self.config;
        let hour = self.hour() as usize;
        let alive = self.alive.iter().filter(|&&a| a).count() as u32;
        self.info = StepInfo {
            step: self.t,
            hour: hour as u32,
            team_sensing_reward: team,
            penalty_total,
            covered_events: covered,
            coverage_fraction: covered as f32 / self.cells as f32,
            alive_vehicles: alive,
            terminated: c.depletion == Depletion::Hard && alive == 0,
            truncated: self.t >= c.episode_steps,
        };
        Ok(self.info)
    }

    /// [`World::step`] with unit-box actions, the action space of the
    /// Python environment: `unit` holds `stride` values per vehicle
    /// (`stride * N` in all), of which the first two are its action in
    /// [-1, 1]^2, mapped to (speed, angle) by the world's own
    /// [`crate::action::unit_to_physical`]; the rest (a message, say) is
    /// not read. Mapping here, inside the step, lets a [`crate::VecWorld`]
    /// map each world's actions on the thread that steps it.
    pub fn step_unit(
        &mut self,
        unit: &[f32],
        stride: usize,
        rewards: &mut [f32],
    ) -> Result<StepInfo> {
        let n = self.config.num_vehicles;
        if stride < 2 {
            return Err(EnvError::Shape {
                what: "unit action values per vehicle (the stride; at least the 2 of the action)",
                expected: 2,
                got: stride,
            });
        }
        check_len("unit actions", stride * n, unit.len())?;
        for (v, u) in unit.chunks_exact(stride).enumerate() {
            if let Some(k) = u[..2].iter().position(|a| !a.is_finite()) {
                return Err(EnvError::InvalidAction {
                    vehicle: v,
                    message: format!(
                        "unit action component {k} is {}; expected a finite number",
                        u[k]
                    ),
                });
            }
        }
        let mut physical = std::mem::take(&mut self.physical);
        for (p, u) in physical.chunks_exact_mut(2).zip(unit.chunks_exact(stride)) {
            p.copy_from_slice(&unit_to_physical([u[0], u[1]], &self.config));
        }
        let info = self.step(&physical, rewards);
        self.physical = physical;
        info
    }

    /// Starts a new epoch, senses at the current positions and clock, and
    /// writes every observation. Returns the team sensing reward and the
    /// number of covered points. The one place where coverage is computed.
    /// `after_step` says the call comes from [`World::step`], which has
    /// found each vehicle's nearest station; then it also writes each
    /// vehicle's sensing share into `sensing`. Otherwise (a reset, a
    /// restore, a vehicle placed) it finds the nearest stations itself.
    fn sense(&mut self, after_step: bool) -> (f32, u32) {
        let c = &self.config;
        let layout = &self.layout;
        let (w, h) = ((c.width - 1) as f32, (c.height - 1) as f32);
        let station_scale = if c.station_offset_cells > 0.0 {
            [c.station_offset_cells; 2]
        } else {
            [w, h] // v0: the offset in units of the map's side
        };
        let d = layout.obs_dim;
        let features = layout.features_offset();
        let id = layout.agent_id_offset();
        let hour_at = layout.hour_offset();
        let slack_at = layout.slack_offset();
        let (path_at, r) = (layout.recent_path_offset(), layout.recent_path);
        let hour = ObservationLayout::hour_values(self.hour());
        if !after_step {
            for (nearest, &p) in self.nearest_station.iter_mut().zip(&self.pos) {
                *nearest = self.map.nearest_station(p);
            }
        }
        // Everything but the patch values, which coverage writes.
        for (v, o) in self.obs.chunks_exact_mut(d).enumerate() {
            let [x, y] = self.pos[v];
            let station = self.nearest_station[v].map(|(k, _)| self.map.stations[k]);
            let me = SelfState {
                position: [2.0 * x / w - 1.0, 2.0 * y / h - 1.0],
                last_action: [
                    self.last_action[v][0] / c.max_speed,
                    self.last_trig[v][0],
                    self.last_trig[v][1],
                ],
                battery: (self.battery[v] / c.battery_capacity).clamp(-1.0, 1.0),
                station: ObservationLayout::station_offset(station, x, y, station_scale),
            };
            ObservationLayout::write_self_state(o, &me);
            ObservationLayout::write_position_features(&mut o[features..id], me.position);
            if layout.agent_id > 0 {
                o[id..hour_at].fill(0.0);
                o[id + v] = 1.0;
            }
            if layout.hour_features > 0 {
                o[hour_at..hour_at + 2].copy_from_slice(&hour);
            }
            if layout.battery_slack > 0 {
                let distance = self.nearest_station[v].map(|(_, d2)| d2.sqrt());
                o[slack_at] = ObservationLayout::slack_value(self.battery[v], distance, c);
            }
            if r > 0 {
                let trail = &self.trail[v * r..(v + 1) * r];
                let out = &mut o[path_at..path_at + 2 * r];
                ObservationLayout::write_recent_path(out, trail, [x, y], c.max_speed);
            }
            o[ObservationLayout::PATCH..features].fill(0.0);
        }
        let grid = PatchGrid {
            width: c.width,
            height: c.height,
            radius: layout.patch_radius,
            sensing_radius2: c.sensing_radius * c.sensing_radius,
        };
        self.coverage.list(&grid, &self.pos, &self.alive);
        let fresh = StepIntensity::new(&self.map, c, self.noise_key, self.hour(), self.t);
        let scale = 1.0 / (MAX_LEVEL as f32 + c.noise_scale);
        let patch = ObservationLayout::PATCH;
        // Share values are written by the share pass, which has the final
        // cover counts; intensities by the visit.
        let share_patch = c.patch_values == PatchValues::Share;
        let visit_scale = (!share_patch).then_some(scale);
        // The seen map adds each point once, when the first vehicle to
        // cover it at this step draws its intensity.
        let g = layout.seen_map;
        let (width, height) = (c.width, c.height);
        let seen_sum = &mut self.seen_sum;
        seen_sum.fill((0.0, 0));
        let intensity = |idx: usize| {
            let tau = fresh.at(idx);
            if g > 0 {
                let cell =
                    &mut seen_sum[layout.seen_map_cell(idx % width, idx / width, width, height)];
                cell.0 += tau;
                cell.1 += 1;
            }
            tau
        };
        let (team, covered_points) =
            self.coverage
                .visit(intensity, visit_scale, &mut self.obs, d, patch);
        if g > 0 {
            for (value, &(sum, count)) in self.seen.iter_mut().zip(&self.seen_sum) {
                if count > 0 {
                    *value = sum / count as f32 * scale;
                }
            }
            let at = layout.seen_map_offset();
            for o in self.obs.chunks_exact_mut(d) {
                o[at..at + g * g].copy_from_slice(&self.seen);
            }
        }
        if share_patch || after_step {
            let shares = after_step.then_some(&mut self.sensing[..]);
            let share_scale = share_patch.then_some(scale);
            self.coverage
                .share(share_scale, shares, &mut self.obs, d, patch);
        }
        (team, covered_points)
    }

    /// Writes all N observations (`N * obs_dim` values, layout in
    /// [`crate::observation`]) into `out`.
    pub fn observe(&self, out: &mut [f32]) -> Result<()> {
        check_len("observations", self.obs.len(), out.len())?;
        out.copy_from_slice(&self.obs);
        Ok(())
    }

    /// The current observations (`N * obs_dim` values), without a copy.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// The dynamic state, for [`World::restore`].
    pub fn snapshot(&self) -> WorldSnapshot {
        let i = &self.info;
        WorldSnapshot {
            noise_key: self.noise_key,
            dropout_key: self.dropout_key,
            t: self.t,
            start_hour: self.start_hour,
            positions: self.pos.clone(),
            batteries: self.battery.clone(),
            last_actions: self.last_action.clone(),
            alive: self.alive.clone(),
            sensing: self.sensing.clone(),
            penalty: self.penalty.clone(),
            info: i.as_f64s(),
            seen_map: self.seen.clone(),
            recent_path: self.trail.clone(),
        }
    }

    /// Continues from a [`WorldSnapshot`] taken of a world with the same
    /// config; checks its sizes first.
    pub fn restore(&mut self, s: &WorldSnapshot) -> Result<()> {
        let n = self.config.num_vehicles;
        let sizes = [
            s.positions.len(),
            s.batteries.len(),
            s.last_actions.len(),
            s.alive.len(),
            s.sensing.len(),
            s.penalty.len(),
        ];
        let names = [
            "snapshot positions",
            "snapshot batteries",
            "snapshot last_actions",
            "snapshot alive",
            "snapshot sensing",
            "snapshot penalty",
        ];
        // Name the list that is wrong (regression: a short battery list said
        // "expected 12 values, got 12", the length of the positions).
        if let Some((what, &got)) = names.iter().zip(&sizes).find(|(_, &k)| k != n) {
            return Err(EnvError::Shape {
                what,
                expected: n,
                got,
            });
        }
        let cap = self.config.battery_capacity;
        if let Some((v, b)) = s
            .batteries
            .iter()
            .enumerate()
            .find(|(_, b)| !(b.is_finite() && (0.0..=cap).contains(*b)))
        {
            return Err(EnvError::config(
                "snapshot batteries",
                format!("vehicle {v} has battery {b}, expected a number in [0, {cap}] (battery_capacity)"),
            ));
        }
        let s_max = self.config.max_speed;
        if let Some((v, a)) =
            s.last_actions.iter().enumerate().find(|(_, a)| {
                !(a[0].is_finite() && a[1].is_finite() && (0.0..=s_max).contains(&a[0]))
            })
        {
            return Err(EnvError::config(
                "snapshot last_actions",
                format!("vehicle {v} has last action {a:?}, expected a speed in [0, {s_max}] and a finite angle"),
            ));
        }
        let [w, h] = self.map_extent();
        for (v, p) in s.positions.iter().enumerate() {
            if !self.on_map(*p) {
                return Err(EnvError::config(
                    "snapshot positions",
                    format!("vehicle {v} is at {p:?}, expected a point inside [0, {w}] x [0, {h}]"),
                ));
            }
        }
        if s.start_hour >= 24 {
            return Err(EnvError::config(
                "start_hour",
                format!("snapshot start hour {} is not in 0..=23", s.start_hour),
            ));
        }
        check_len("snapshot seen_map", self.seen.len(), s.seen_map.len())?;
        if let Some((k, x)) = s
            .seen_map
            .iter()
            .enumerate()
            .find(|(_, x)| !(x.is_finite() && (0.0..=1.0).contains(*x)))
        {
            return Err(EnvError::config(
                "snapshot seen_map",
                format!("cell {k} holds {x}, expected a number in [0, 1]"),
            ));
        }
        check_len(
            "snapshot recent_path",
            self.trail.len(),
            s.recent_path.len(),
        )?;
        if let Some((k, p)) = s
            .recent_path
            .iter()
            .enumerate()
            .find(|(_, &p)| !self.on_map(p))
        {
            return Err(EnvError::config(
                "snapshot recent_path",
                format!(
                    "position {k} is {p:?}, expected a point of the map, in [0, {w}] x [0, {h}]"
                ),
            ));
        }
        self.noise_key = s.noise_key;
        self.dropout_key = s.dropout_key;
        self.t = s.t;
        self.start_hour = s.start_hour;
        self.pos.copy_from_slice(&s.positions);
        self.battery.copy_from_slice(&s.batteries);
        self.last_action.copy_from_slice(&s.last_actions);
        for (trig, a) in self.last_trig.iter_mut().zip(&s.last_actions) {
            let (sn, cs) = sin_cos(wrap_angle(a[1]));
            *trig = [sn, cs];
        }
        self.alive.copy_from_slice(&s.alive);
        self.sensing.copy_from_slice(&s.sensing);
        self.penalty.copy_from_slice(&s.penalty);
        self.info = StepInfo::from_f64s(&s.info);
        self.seen.copy_from_slice(&s.seen_map);
        self.trail.copy_from_slice(&s.recent_path);
        self.sense(false);
        Ok(())
    }

    /// Writes the global state (`N * obs_dim` values: the N observations
    /// concatenated in vehicle order) into `out`.
    pub fn state(&self, out: &mut [f32]) -> Result<()> {
        self.observe(out)
    }

    /// Length of the global state vector.
    pub fn state_dim(&self) -> usize {
        self.config.num_vehicles * self.layout.obs_dim
    }

    /// Aggregates broadcast messages: `messages` holds `dim` values per
    /// vehicle (`N * dim`); `out[i]` becomes the mean of the messages that
    /// vehicle i receives at this step: its own, plus every other running
    /// vehicle's that is in range (`comm.receivers`) and not lost
    /// (`comm.dropout`, drawn from the episode seed, the step and the pair).
    /// A stopped vehicle (hard mode) broadcasts nothing. With
    /// `comm.aggregation = "directional"` each `out[i]` holds
    /// [`World::received_dim`] values: that mean, then the means weighted by
    /// the x and the y direction to each sender.
    pub fn aggregate_messages(&self, messages: &[f32], dim: usize, out: &mut [f32]) -> Result<()> {
        self.aggregate(messages, dim, out, None)
    }

    /// Length of one vehicle's aggregate for messages of length `dim`.
    pub fn received_dim(&self, dim: usize) -> usize {
        self.config.comm.received_dim(dim)
    }

    /// Like [`World::aggregate_messages`], and also writes, per receiver,
    /// what learners need to pass gradients from m_g to the messages in it
    /// (see [`LearnerView`]): its weight on its own message, one sender
    /// drawn uniformly among the messages it heard (its own included) and
    /// that sender's direction weights. The draws are counter-based
    /// (episode seed, step, receiver, sender), like the dropout.
    pub fn aggregate_messages_weighted(
        &self,
        messages: &[f32],
        dim: usize,
        out: &mut [f32],
        learner: LearnerView,
    ) -> Result<()> {
        let n = self.config.num_vehicles;
        check_len("self weights", n, learner.self_weight.len())?;
        check_len("sampled senders", n, learner.sampled_sender.len())?;
        check_len("sampled directions", 2 * n, learner.sampled_direction.len())?;
        self.aggregate(messages, dim, out, Some(learner))
    }

    fn aggregate(
        &self,
        messages: &[f32],
        dim: usize,
        out: &mut [f32],
        learner: Option<LearnerView>,
    ) -> Result<()> {
        let channel = Channel {
            config: &self.config.comm,
            positions: &self.pos,
            alive: &self.alive,
            dropout_key: self.dropout_key,
            step: self.t,
        };
        channel.aggregate(messages, dim, out, learner)
    }

    /// Writes the current intensity tau_e(t) of every event point into `out`
    /// (`W * H` values, row-major: index j * W + i).
    pub fn intensity_grid(&self, out: &mut [f32]) -> Result<()> {
        check_len("intensity grid", self.cells, out.len())?;
        let fresh =
            StepIntensity::new(&self.map, &self.config, self.noise_key, self.hour(), self.t);
        for (idx, o) in out.iter_mut().enumerate() {
            *o = self
                .coverage
                .cached_intensity(idx)
                .unwrap_or_else(|| fresh.at(idx));
        }
        Ok(())
    }

    /// Moves vehicle `v` to (x, y), e.g. to set up an experiment by hand
    /// (its recent path keeps where it was before: a placing is no step).
    pub fn place_vehicle(&mut self, v: usize, x: f32, y: f32) -> Result<()> {
        self.check_vehicle(v)?;
        let [w, h] = self.map_extent();
        if !self.on_map([x, y]) {
            return Err(EnvError::InvalidAction {
                vehicle: v,
                message: format!("position ({x}, {y}) is outside the map [0, {w}] x [0, {h}]"),
            });
        }
        self.pos[v] = [x, y];
        self.sense(false);
        Ok(())
    }

    /// The largest coordinates a vehicle can hold, (W - 1, H - 1).
    fn map_extent(&self) -> [f32; 2] {
        [
            (self.config.width - 1) as f32,
            (self.config.height - 1) as f32,
        ]
    }

    /// Whether `p` is a point of the map, in [0, W - 1] x [0, H - 1] (NaN
    /// is not).
    fn on_map(&self, p: [f32; 2]) -> bool {
        let [w, h] = self.map_extent();
        (0.0..=w).contains(&p[0]) && (0.0..=h).contains(&p[1])
    }

    /// Sets vehicle `v`'s battery (finite, at most `battery_capacity`).
    pub fn set_battery(&mut self, v: usize, battery: f32) -> Result<()> {
        self.check_vehicle(v)?;
        if !(battery.is_finite() && battery <= self.config.battery_capacity) {
            return Err(EnvError::InvalidAction {
                vehicle: v,
                message: format!(
                    "battery {battery} is not a finite number <= {}",
                    self.config.battery_capacity
                ),
            });
        }
        self.battery[v] = battery;
        self.sense(false);
        Ok(())
    }

    fn check_vehicle(&self, v: usize) -> Result<()> {
        let n = self.config.num_vehicles;
        if v >= n {
            return Err(EnvError::InvalidAction {
                vehicle: v,
                message: format!("no such vehicle; expected an index below {n}"),
            });
        }
        Ok(())
    }

    /// Hour of the day (0..=23) at the current step.
    pub fn hour(&self) -> u32 {
        (self.start_hour + self.t / self.config.steps_per_hour) % 24
    }

    /// The fleet's seen map (`seen_map`^2 values, row-major from y = 0;
    /// empty when it is off), as every vehicle observes it.
    pub fn seen_map(&self) -> &[f32] {
        &self.seen
    }

    /// Where each vehicle was at the last `recent_path` steps (N R
    /// positions, R per vehicle, newest first; empty when it is off).
    pub fn recent_path(&self) -> &[[f32; 2]] {
        &self.trail
    }

    /// Steps since reset.
    pub fn step_count(&self) -> u32 {
        self.t
    }
    /// The config this world runs.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }
    /// The event map.
    pub fn map(&self) -> &Arc<EventMap> {
        &self.map
    }
    /// The observation layout.
    pub fn layout(&self) -> ObservationLayout {
        self.layout
    }
    /// Length of one vehicle's observation.
    pub fn obs_dim(&self) -> usize {
        self.layout.obs_dim
    }
    /// Number of vehicles N.
    pub fn num_vehicles(&self) -> usize {
        self.config.num_vehicles
    }
    /// Vehicle positions (x, y).
    pub fn positions(&self) -> &[[f32; 2]] {
        &self.pos
    }
    /// Vehicle batteries.
    pub fn batteries(&self) -> &[f32] {
        &self.battery
    }
    /// Which vehicles are still running (all, in relaxed mode).
    pub fn alive(&self) -> &[bool] {
        &self.alive
    }
    /// Last clipped action (speed, angle) of each vehicle.
    pub fn last_actions(&self) -> &[[f32; 2]] {
        &self.last_action
    }
    /// Each vehicle's sensing share at the last step (eq. 7).
    pub fn last_sensing(&self) -> &[f32] {
        &self.sensing
    }
    /// Each vehicle's cost at the last step: 1 on a depletion event (its
    /// battery would have fallen below 0), else 0, whatever
    /// `depletion_penalty` is: the cost signal of constrained RL
    /// (Safety-Gymnasium's convention).
    pub fn last_cost(&self) -> &[f32] {
        &self.cost
    }
    /// Whether the shield (`shield = "reserve"`) replaced each vehicle's
    /// move at the last step.
    pub fn last_shielded(&self) -> &[bool] {
        &self.shielded
    }
    /// Each vehicle's battery penalty at the last step.
    pub fn last_penalty(&self) -> &[f32] {
        &self.penalty
    }
    /// The info of the last step (or of the reset).
    pub fn last_info(&self) -> StepInfo {
        self.info
    }
}

/// The event intensities tau_e(t) of one step: each point's level at the
/// hour plus its noise draw, a pure function of the episode's noise key, t
/// and the point (so the per-point cache only saves time).
struct StepIntensity<'a> {
    levels: &'a [u8],
    noise_key: u64,
    noise_scale: f32,
    /// Counter of point 0 at this step, t W H.
    first_counter: u64,
}

impl<'a> StepIntensity<'a> {
    fn new(map: &'a EventMap, c: &WorldConfig, noise_key: u64, hour: u32, t: u32) -> Self {
        Self {
            levels: map.hour_levels(hour as usize),
            noise_key,
            noise_scale: c.noise_scale,
            first_counter: t as u64 * (c.width * c.height) as u64,
        }
    }

    /// tau_e(t) of point `idx` (row-major, j W + i).
    #[inline(always)]
    fn at(&self, idx: usize) -> f32 {
        self.levels[idx] as f32
            + self.noise_scale * counter_uniform(self.noise_key, self.first_counter + idx as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_path_holds_the_offsets_to_the_last_positions() {
        let cfg = WorldConfig {
            num_vehicles: 2,
            seen_map: 2,
            recent_path: 3,
            ..WorldConfig::paper()
        };
        let s = cfg.max_speed;
        let mut w = World::new(cfg.clone()).unwrap();
        w.reset(5);
        let (d, at) = (w.obs_dim(), w.layout().recent_path_offset());
        assert_eq!((at, d), (w.layout().seen_map_offset() + 4, at + 6));
        // After a reset every step back is the start: no offset.
        for o in w.observations().chunks_exact(d) {
            assert_eq!(&o[at..], &[0.0; 6]);
        }
        // Where each vehicle was 1, 2, 3 steps back: the start position
        // until it has taken that many steps (a placing is no step).
        let mut back: Vec<Vec<[f32; 2]>> = w.positions().iter().map(|&p| vec![p; 3]).collect();
        let mut rewards = vec![0.0; 2];
        // A stop, then two full-speed moves along angle 0 (+y) from the
        // middle of the map, then a turn.
        w.place_vehicle(0, 20.0, 10.0).unwrap();
        for (t, action) in [[0.0, 0.0], [s, 0.0], [s, 0.0], [s, 1.5]]
            .iter()
            .enumerate()
        {
            for (b, &p) in back.iter_mut().zip(w.positions()) {
                b.insert(0, p);
                b.truncate(3);
            }
            w.step(&[action[0], action[1], 0.3, 2.0], &mut rewards)
                .unwrap();
            let t = t + 1;
            for (v, o) in w.observations().chunks_exact(d).enumerate() {
                let now = w.positions()[v];
                for k in 1..=3 {
                    let then = back[v][k - 1];
                    let reach = k as f32 * s;
                    let expected = [
                        ((then[0] - now[0]) / reach).clamp(-1.0, 1.0),
                        ((then[1] - now[1]) / reach).clamp(-1.0, 1.0),
                    ];
                    assert_eq!(
                        o[at + 2 * (k - 1)..at + 2 * k],
                        expected,
                        "t {t} v {v} k {k}"
                    );
                }
            }
            if t == 3 {
                // After the two straight moves vehicle 0 is S_max and
                // 2 S_max past where it was one and two steps back, and
                // the stop left it 2 S_max past where it was three back.
                let path = &w.observations()[at..at + 6];
                for (got, want) in path.iter().zip([0.0, -1.0, 0.0, -1.0, 0.0, -2.0 / 3.0]) {
                    assert!((got - want).abs() < 1e-5, "{path:?}");
                }
            }
        }
        // A snapshot carries the path; a wrong one is refused by name.
        let snap = w.snapshot();
        let mut copy = World::new(cfg.clone()).unwrap();
        copy.restore(&snap).unwrap();
        assert_eq!(copy.observations(), w.observations());
        assert_eq!(copy.recent_path(), w.recent_path());
        let mut short = snap.clone();
        short.recent_path.pop();
        let err = copy.restore(&short).unwrap_err().to_string();
        assert!(err.contains("recent_path"), "{err}");
        let mut outside = snap.clone();
        outside.recent_path[1] = [f32::NAN, 3.0];
        let err = copy.restore(&outside).unwrap_err().to_string();
        assert!(
            err.contains("recent_path") && err.contains("position 1"),
            "{err}"
        );
        // A reset starts a fresh path: as a fresh world's.
        w.reset(6);
        let mut fresh = World::new(cfg).unwrap();
        fresh.reset(6);
        assert_eq!(w.observations(), fresh.observations());
    }

    #[test]
    fn seen_map_holds_the_latest_mean_of_each_cell_the_fleet_covered() {
        let cfg = WorldConfig {
            num_vehicles: 2,
            battery_slack: true,
            seen_map: 4,
            ..WorldConfig::paper()
        };
        let mut w = World::new(cfg.clone()).unwrap();
        w.reset(3);
        let (d, at) = (w.obs_dim(), w.layout().seen_map_offset());
        assert_eq!((at, d), (w.layout().slack_offset() + 1, at + 16));
        // The cells the reset's start positions covered hold their reads.
        let at_reset = w.observations()[at..d].to_vec();
        assert!(at_reset.iter().any(|&x| x > 0.0), "{at_reset:?}");
        // Vehicle 0 in cell (row 0, column 0), vehicle 1 in cell (row 2,
        // column 3): cells of 10 x 10 points on the 40 x 40 map.
        w.place_vehicle(0, 4.0, 4.0).unwrap();
        w.place_vehicle(1, 35.0, 25.0).unwrap();
        let scale = 1.0 / (MAX_LEVEL as f32 + cfg.noise_scale);
        let mean_seen = |w: &World, v: usize| {
            let mut grid = vec![0.0; 40 * 40];
            w.intensity_grid(&mut grid).unwrap();
            let [x, y] = w.positions()[v];
            let near: Vec<f32> = (0..40 * 40)
                .filter(|k| {
                    let (i, j) = ((k % 40) as f32, (k / 40) as f32);
                    (i - x).powi(2) + (j - y).powi(2) <= 4.0
                })
                .map(|k| grid[k])
                .collect();
            near.iter().sum::<f32>() / near.len() as f32 * scale
        };
        let first = [mean_seen(&w, 0), mean_seen(&w, 1)];
        for o in w.observations().chunks_exact(d) {
            let map = &o[at..];
            assert!((map[0] - first[0]).abs() < 1e-6, "{map:?}");
            assert!((map[2 * 4 + 3] - first[1]).abs() < 1e-6, "{map:?}");
            for k in (1..16).filter(|&k| k != 11) {
                assert_eq!(map[k], at_reset[k], "cell {k}: {map:?}");
            }
        }
        // Vehicle 1 moves on to cell (row 1, column 3); cell 11 keeps what
        // it read there, cell 0 reads this step's intensities.
        w.place_vehicle(1, 35.0, 15.0).unwrap();
        let actions = vec![0.0; 4];
        let mut rewards = vec![0.0; 2];
        w.step(&actions, &mut rewards).unwrap();
        let map = &w.observations()[at..d];
        assert!((map[11] - first[1]).abs() < 1e-6, "{map:?}");
        assert!((map[7] - mean_seen(&w, 1)).abs() < 1e-6, "{map:?}");
        assert!((map[0] - mean_seen(&w, 0)).abs() < 1e-6, "{map:?}");
        assert_ne!(map[0], first[0], "fresh noise at the new step");
        // A snapshot carries the map; a reset clears it.
        let snap = w.snapshot();
        let mut copy = World::new(cfg.clone()).unwrap();
        copy.restore(&snap).unwrap();
        assert_eq!(copy.observations(), w.observations());
        let mut short = snap.clone();
        short.seen_map.pop();
        let err = copy.restore(&short).unwrap_err().to_string();
        assert!(err.contains("seen_map"), "{err}");
        // A reset starts from an empty map: as a fresh world's.
        w.reset(4);
        let mut fresh = World::new(cfg).unwrap();
        fresh.reset(4);
        assert_eq!(w.observations(), fresh.observations());
    }

    #[test]
    fn battery_slack_is_the_battery_over_the_shields_reserve() {
        let cfg = WorldConfig {
            hour_features: true,
            battery_slack: true,
            ..WorldConfig::paper()
        };
        let mut w = World::new(cfg.clone()).unwrap();
        w.reset(0);
        let d = w.obs_dim();
        let at = w.layout().slack_offset();
        assert_eq!((at, d), (w.layout().hour_offset() + 2, at + 1));
        // Station (20, 20); 10.5 cells east: 9.5 to the disc, 5 steps at
        // S_max 2, each costing 3; the arriving step charges 20, so the
        // vehicle must survive the 4 before it.
        w.place_vehicle(0, 30.5, 20.0).unwrap();
        let reserve = crate::shield::reserve(10.5, &cfg);
        assert!((reserve - 12.0).abs() < 1e-4, "reserve {reserve}");
        for battery in [40.0, 12.0, 5.0, 0.0] {
            w.set_battery(0, battery).unwrap();
            let want = ((battery - reserve) / 40.0).clamp(-1.0, 1.0);
            assert_eq!(w.observations()[at], want, "battery {battery}");
        }
        // At a station the whole battery is slack.
        w.place_vehicle(0, 20.0, 20.0).unwrap();
        w.set_battery(0, 10.0).unwrap();
        assert_eq!(w.observations()[at], 0.25);
        // It follows the battery through a step: one full-speed step east
        // from (20, 20) costs 3 and ends 2 cells out, inside one step's
        // reach of the disc (the arriving step charges 20, so no reserve).
        let n = w.num_vehicles();
        let mut actions = vec![0.0; 2 * n];
        actions[0] = 2.0;
        actions[1] = std::f32::consts::FRAC_PI_2;
        let mut rewards = vec![0.0; n];
        w.step(&actions, &mut rewards).unwrap();
        let [x, y] = w.positions()[0];
        assert!((x - 22.0).abs() < 1e-4 && (y - 20.0).abs() < 1e-4);
        assert_eq!(w.batteries()[0], 7.0);
        assert_eq!(w.observations()[at], 7.0 / 40.0);
    }

    #[test]
    fn hour_features_follow_the_index_and_the_clock() {
        let cfg = WorldConfig {
            agent_id: true,
            hour_features: true,
            steps_per_hour: 2,
            start_hour: crate::config::StartHour::Fixed(23),
            ..WorldConfig::paper()
        };
        let mut w = World::new(cfg).unwrap();
        w.reset(0);
        let (d, n) = (w.obs_dim(), w.num_vehicles());
        let layout = w.layout();
        assert_eq!(layout.hour_offset(), layout.agent_id_offset() + n);
        assert_eq!(layout.hour_offset() + 2, d);
        let still = vec![0.0; 2 * n];
        let mut rewards = vec![0.0; n];
        for (t, hour) in [(0, 23), (1, 23), (2, 0), (3, 0), (4, 1)] {
            assert_eq!(w.step_count(), t);
            for v in 0..n {
                let o = &w.observations()[v * d..(v + 1) * d];
                assert_eq!(o[d - 2..], ObservationLayout::hour_values(hour), "step {t}");
                // The index before it is still one-hot.
                assert_eq!(o[layout.agent_id_offset() + v], 1.0);
                assert_eq!(o[layout.agent_id_offset()..d - 2].iter().sum::<f32>(), 1.0);
            }
            w.step(&still, &mut rewards).unwrap();
        }
        assert_eq!(
            ObservationLayout::hour_values(6),
            [1.0, (std::f32::consts::FRAC_PI_2).cos()]
        );
    }

    #[test]
    fn step_info_values_follow_their_field_names() {
        let info = StepInfo {
            step: 1,
            hour: 2,
            team_sensing_reward: 3.0,
            penalty_total: 4.0,
            covered_events: 5,
            coverage_fraction: 6.0,
            alive_vehicles: 7,
            terminated: true,
            truncated: false,
        };
        let by_name: Vec<(&str, f64)> = StepInfo::FIELDS.into_iter().zip(info.as_f64s()).collect();
        assert_eq!(
            by_name,
            [
                ("step", 1.0),
                ("hour", 2.0),
                ("team_sensing_reward", 3.0),
                ("penalty_total", 4.0),
                ("covered_events", 5.0),
                ("coverage_fraction", 6.0),
                ("alive_vehicles", 7.0),
                ("terminated", 1.0),
                ("truncated", 0.0),
            ]
        );
        assert_eq!(StepInfo::from_f64s(&info.as_f64s()), info);
    }
}
