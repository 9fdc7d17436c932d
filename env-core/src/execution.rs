//! The execution phase's statistics: what a fleet did in an episode, whatever
//! moved it (a native policy, a Python baseline, an external library, a
//! reference fleet). The paper's sensing, penalty and average reward per
//! vehicle and step, and the diagnostics of docs/metrics.md that the world
//! alone determines (charging and station use, speed and heading, the spread
//! of rewards over vehicles, visits per grid point, depletion events).
//!
//! One implementation for every front end: `concomm eval` and training's
//! evaluations (learners/src/eval.rs) record their episodes here, and
//! Python's `mobile_sensing.evaluation.execution_phase` steps its worlds
//! through [`ExecutionPhase`] (py-env's `_core.ExecutionPhase`), so a number
//! from any learner means the same thing because it is the same code.
//!
//! Sums run in a fixed order (steps, then vehicles, then episodes in seed
//! order), so the means do not depend on the thread that ran an episode.

use std::sync::Arc;

use crate::action::unit_to_physical;
use crate::error::{EnvError, Result};
use crate::{EventMap, StepInfo, World, WorldConfig};

/// Number of heading bins in [`ExecutionStats::heading_hist`] (45 degrees
/// each, bin 0 centred on north, clockwise).
pub const HEADING_BINS: usize = 8;

/// A station that holds at least this share of the charging vehicle-steps
/// counts in [`ExecutionStats::stations_used`].
pub const STATION_USED_SHARE: f64 = 0.05;

/// The sums of one episode, step by step ([`EpisodeStats::record`]).
#[derive(Clone, Debug)]
pub struct EpisodeStats {
    sensing: f64,
    penalty: f64,
    depletions: f64,
    coverage: f64,
    charging: f64,
    station_use: Vec<f64>,
    speed: f64,
    heading: [f64; HEADING_BINS],
    vehicle_reward: Vec<f64>,
    visits: Vec<u64>,
    steps: usize,
}

impl EpisodeStats {
    /// Empty sums for an episode of `world` (its vehicles, stations and grid).
    pub fn new(world: &World) -> Self {
        let cfg = world.config();
        Self {
            sensing: 0.0,
            penalty: 0.0,
            depletions: 0.0,
            coverage: 0.0,
            charging: 0.0,
            station_use: vec![0.0; world.map().stations.len()],
            speed: 0.0,
            heading: [0.0; HEADING_BINS],
            vehicle_reward: vec![0.0; world.num_vehicles()],
            visits: vec![0; cfg.width * cfg.height],
            steps: 0,
        }
    }

    /// Records the step `world` has just taken: `physical` the (speed, angle)
    /// per vehicle it was given (`[N, 2]`), `rewards` and `info` what it
    /// returned.
    pub fn record(&mut self, world: &World, physical: &[f32], rewards: &[f32], info: &StepInfo) {
        let cfg = world.config();
        let map = world.map();
        let charge_r2 = cfg.charge_radius * cfg.charge_radius;
        self.steps += 1;
        self.sensing += world.last_sensing().iter().map(|&s| s as f64).sum::<f64>();
        self.penalty += info.penalty_total as f64;
        self.depletions += world.last_cost().iter().map(|&c| c as f64).sum::<f64>();
        self.coverage += info.coverage_fraction as f64;
        for (v, &r) in rewards.iter().enumerate() {
            self.vehicle_reward[v] += r as f64;
        }
        for (v, p) in world.positions().iter().enumerate() {
            let (i, j) = ((p[0] + 0.5) as usize, (p[1] + 0.5) as usize);
            self.visits[j.min(cfg.height - 1) * cfg.width + i.min(cfg.width - 1)] += 1;
            // Charging where the world charges: within the radius of the
            // nearest station.
            let nearest = map.nearest_station(*p);
            if let Some((s, _)) = nearest.filter(|&(_, d2)| d2 <= charge_r2) {
                self.charging += 1.0;
                self.station_use[s] += 1.0;
            }
            let speed = physical[2 * v].clamp(0.0, cfg.max_speed);
            self.speed += (speed / cfg.max_speed) as f64;
            if speed > 0.1 * cfg.max_speed {
                let turns =
                    physical[2 * v + 1].rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU;
                let bin = ((turns * HEADING_BINS as f32 + 0.5) as usize) % HEADING_BINS;
                self.heading[bin] += 1.0;
            }
        }
    }

    /// Steps recorded so far.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// Per-vehicle, per-step means over the episodes of an execution phase.
#[derive(Clone, Debug, PartialEq)]
pub struct ExecutionStats {
    /// Sensing reward per vehicle and step (eq. 7).
    pub sensing: f64,
    /// Battery penalty per vehicle and step.
    pub penalty: f64,
    /// Depletion events (a step whose battery use would take a vehicle
    /// below zero: the cost signal) per million vehicle-steps.
    pub depletions_per_million: f64,
    /// Average step reward per vehicle: sensing - penalty (the paper's y-axis).
    pub avg_reward: f64,
    /// Mean share of event points covered.
    pub coverage: f64,
    /// Share of vehicle-steps that end within `charge_radius` of a station.
    pub charging_share: f64,
    /// Per station (map order), its share of all charging vehicle-steps.
    pub station_use: Vec<f64>,
    /// Stations that hold at least [`STATION_USED_SHARE`] of the charging
    /// vehicle-steps.
    pub stations_used: usize,
    /// Mean speed as a share of S_max.
    pub mean_speed: f64,
    /// Share of moving steps (speed above 10% of S_max) per heading bin.
    pub heading_hist: [f64; HEADING_BINS],
    /// Standard deviation over vehicles of each vehicle's mean reward per
    /// step (averaged over episodes): 0 when every vehicle earns the same.
    pub reward_spread: f64,
    /// Visits per grid point, `[H * W]` row-major (the paper's Fig. 7).
    pub visits: Vec<u64>,
}

/// The population standard deviation of `values` (0 for fewer than two).
pub fn std_dev(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = values.clone().count() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let mean = values.clone().sum::<f64>() / n;
    (values.map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

impl ExecutionStats {
    /// The means over `episodes` (summed in the order given) of episodes of
    /// `steps` steps each on `world`. An episode that ended early (hard
    /// depletion) still counts `steps` steps: its missing steps earned
    /// nothing, as in the paper's per-step average.
    pub fn from_episodes<'a>(
        episodes: impl IntoIterator<Item = &'a EpisodeStats>,
        world: &WorldConfig,
        steps: u32,
    ) -> Result<Self> {
        let mut out = Self {
            sensing: 0.0,
            penalty: 0.0,
            depletions_per_million: 0.0,
            avg_reward: 0.0,
            coverage: 0.0,
            charging_share: 0.0,
            station_use: Vec::new(),
            stations_used: 0,
            mean_speed: 0.0,
            heading_hist: [0.0; HEADING_BINS],
            reward_spread: 0.0,
            visits: vec![0; world.width * world.height],
        };
        let (mut count, mut spread) = (0usize, 0.0);
        for ep in episodes {
            count += 1;
            out.sensing += ep.sensing;
            out.penalty += ep.penalty;
            out.depletions_per_million += ep.depletions;
            out.coverage += ep.coverage;
            out.charging_share += ep.charging;
            if out.station_use.is_empty() {
                out.station_use = vec![0.0; ep.station_use.len()];
            }
            for (a, b) in out.station_use.iter_mut().zip(&ep.station_use) {
                *a += b;
            }
            out.mean_speed += ep.speed;
            for (a, b) in out.heading_hist.iter_mut().zip(&ep.heading) {
                *a += b;
            }
            spread += std_dev(ep.vehicle_reward.iter().map(|r| r / steps as f64));
            for (a, b) in out.visits.iter_mut().zip(&ep.visits) {
                *a += b;
            }
        }
        if count == 0 || steps == 0 {
            // Means over no steps would be NaN.
            return Err(EnvError::config(
                "eval_seeds, eval_steps",
                format!(
                    "an execution phase needs at least one episode and one step, got {count} episodes x {steps} steps"
                ),
            ));
        }
        let n = world.num_vehicles as f64;
        let total_steps = count as f64 * steps as f64;
        out.sensing /= n * total_steps;
        out.penalty /= n * total_steps;
        out.depletions_per_million *= 1e6 / (n * total_steps);
        out.coverage /= total_steps;
        out.avg_reward = out.sensing - out.penalty;
        let charging = out.charging_share;
        out.charging_share /= n * total_steps;
        for s in out.station_use.iter_mut() {
            *s = if charging > 0.0 { *s / charging } else { 0.0 };
        }
        out.stations_used = out
            .station_use
            .iter()
            .filter(|&&s| s >= STATION_USED_SHARE)
            .count();
        out.mean_speed /= n * total_steps;
        let moving: f64 = out.heading_hist.iter().sum();
        if moving > 0.0 {
            out.heading_hist.iter_mut().for_each(|b| *b /= moving);
        }
        out.reward_spread = spread / count as f64;
        Ok(out)
    }
}

/// The execution phase for a fleet that acts from outside Rust: one world
/// per seed, stepped together with unit-box actions (the env's action
/// space, mapped by the world's own [`unit_to_physical`]), each episode
/// recorded by [`EpisodeStats`] until it ends (`steps` steps, or every
/// vehicle stopped in hard mode). What py-env's `_core.ExecutionPhase`
/// wraps for `mobile_sensing.evaluation.execution_phase`.
pub struct ExecutionPhase {
    worlds: Vec<World>,
    episodes: Vec<EpisodeStats>,
    running: Vec<bool>,
    steps: u32,
    physical: Vec<f32>,
    rewards: Vec<f32>,
}

impl ExecutionPhase {
    /// One fresh world of `config` per seed (the map built once), reset with
    /// its seed, for episodes of `steps` steps.
    pub fn new(config: WorldConfig, seeds: &[u64], steps: u32) -> Result<Self> {
        if seeds.is_empty() {
            return Err(EnvError::config(
                "eval_seeds",
                "an execution phase needs at least one seed, got none",
            ));
        }
        if steps == 0 {
            return Err(EnvError::config(
                "eval_steps",
                "an execution phase needs at least one step per episode, got 0",
            ));
        }
        let config = WorldConfig {
            episode_steps: steps,
            ..config
        }
        .validated()?;
        let map = Arc::new(EventMap::build(&config)?);
        // One world built and checked; the others are its copies, each
        // reset with its seed (as a VecWorld does).
        let first = World::from_valid(config.clone(), map)?;
        let mut worlds = vec![first; seeds.len()];
        for (world, &seed) in worlds.iter_mut().zip(seeds) {
            world.reset(seed);
        }
        let episodes = worlds.iter().map(EpisodeStats::new).collect();
        let n = config.num_vehicles;
        Ok(Self {
            running: vec![true; worlds.len()],
            worlds,
            episodes,
            steps,
            physical: vec![0.0; 2 * n],
            rewards: vec![0.0; n],
        })
    }

    /// The worlds, one per seed in the order given.
    pub fn worlds(&self) -> &[World] {
        &self.worlds
    }

    /// Whether world `m`'s episode is still running.
    pub fn running(&self) -> &[bool] {
        &self.running
    }

    /// Whether every episode has ended.
    pub fn done(&self) -> bool {
        !self.running.iter().any(|&r| r)
    }

    /// Steps every running world with its vehicles' unit-box actions
    /// (`[M, N, 2]`, M the number of seeds; the actions of a world whose
    /// episode has ended are not read).
    pub fn step(&mut self, unit: &[f32]) -> Result<()> {
        let n = self.rewards.len();
        crate::error::check_len(
            "execution-phase actions",
            self.worlds.len() * n * 2,
            unit.len(),
        )?;
        for (m, world) in self.worlds.iter_mut().enumerate() {
            if !self.running[m] {
                continue;
            }
            let u = &unit[m * n * 2..(m + 1) * n * 2];
            if let Some(k) = u.iter().position(|a| !a.is_finite()) {
                return Err(EnvError::InvalidAction {
                    vehicle: k / 2,
                    message: format!(
                        "world {m}: unit action component {} is {}; expected a finite number",
                        k % 2,
                        u[k]
                    ),
                });
            }
            for (p, a) in self.physical.chunks_exact_mut(2).zip(u.chunks_exact(2)) {
                p.copy_from_slice(&unit_to_physical([a[0], a[1]], world.config()));
            }
            let info = world.step(&self.physical, &mut self.rewards)?;
            self.episodes[m].record(world, &self.physical, &self.rewards, &info);
            if info.terminated || self.episodes[m].steps() >= self.steps as usize {
                self.running[m] = false;
            }
        }
        Ok(())
    }

    /// The means over every episode so far (call it when [`Self::done`]).
    pub fn stats(&self) -> Result<ExecutionStats> {
        ExecutionStats::from_episodes(&self.episodes, self.worlds[0].config(), self.steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn std_dev_of_constant_values_is_zero() {
        assert_eq!(std_dev([2.0, 2.0, 2.0].into_iter()), 0.0);
        assert!((std_dev([0.0, 2.0].into_iter()) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_empty_execution_phase_is_an_error_not_nan() {
        for (seeds, steps) in [(vec![], 10), (vec![1], 0)] {
            let err = ExecutionPhase::new(WorldConfig::paper(), &seeds, steps)
                .err()
                .expect("refused");
            assert!(
                err.to_string()
                    .contains("an execution phase needs at least one"),
                "{err}"
            );
        }
        let none: [EpisodeStats; 0] = [];
        assert!(ExecutionStats::from_episodes(&none, &WorldConfig::paper(), 10).is_err());
    }

    #[test]
    fn the_phase_records_what_a_hand_stepped_world_earns() {
        // The same fleet stepped by hand and through the phase: equal sums.
        let cfg = WorldConfig::paper();
        let seeds = [7u64, 8];
        let steps = 30;
        let mut phase = ExecutionPhase::new(cfg.clone(), &seeds, steps).unwrap();
        let n = cfg.num_vehicles;
        let unit: Vec<f32> = (0..seeds.len() * n * 2)
            .map(|i| ((i * 37 % 11) as f32 / 5.0) - 1.0)
            .collect();
        while !phase.done() {
            phase.step(&unit).unwrap();
        }
        let got = phase.stats().unwrap();
        let (mut sensing, mut penalty) = (0.0f64, 0.0f64);
        for (m, &seed) in seeds.iter().enumerate() {
            let mut world = World::new(WorldConfig {
                episode_steps: steps,
                ..cfg.clone()
            })
            .unwrap();
            world.reset(seed);
            let mut rewards = vec![0.0; n];
            for _ in 0..steps {
                let info = world
                    .step_unit(&unit[m * n * 2..(m + 1) * n * 2], 2, &mut rewards)
                    .unwrap();
                sensing += world.last_sensing().iter().map(|&s| s as f64).sum::<f64>();
                penalty += info.penalty_total as f64;
            }
        }
        let per = (seeds.len() * steps as usize * n) as f64;
        assert!((got.sensing - sensing / per).abs() < 1e-9);
        assert!((got.penalty - penalty / per).abs() < 1e-9);
        assert_eq!(got.avg_reward, got.sensing - got.penalty);
        assert_eq!(got.visits.iter().sum::<u64>(), per as u64);
        assert!(got.mean_speed > 0.0 && got.mean_speed <= 1.0);
    }

    #[test]
    fn a_non_finite_action_is_named_with_its_world_and_vehicle() {
        let cfg = WorldConfig::paper();
        let mut phase = ExecutionPhase::new(cfg.clone(), &[1, 2], 5).unwrap();
        let mut unit = vec![0.0; 2 * cfg.num_vehicles * 2];
        unit[2 * cfg.num_vehicles + 3] = f32::NAN;
        let err = phase.step(&unit).unwrap_err().to_string();
        assert!(
            err.contains("world 1") && err.contains("vehicle 1"),
            "{err}"
        );
        let err = phase.step(&unit[..3]).unwrap_err().to_string();
        assert!(err.contains("execution-phase actions"), "{err}");
    }
}
