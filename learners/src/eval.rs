//! The execution phase (the paper's "Performance during Execution"): fixed
//! parameters, no exploration, a fixed set of evaluation seeds. Episodes run
//! in parallel; results are summed in seed order, so they do not depend on
//! the thread count.

use std::sync::Arc;

use ndarray::Array2;
use rayon::prelude::*;

use env_core::{EventMap, World, WorldConfig};

use crate::agent::{ActingCaches, Networks};
use crate::error::Result;

/// Per-vehicle, per-step means over all evaluation episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalResult {
    /// Sensing reward per vehicle and step (eq. 7).
    pub sensing: f64,
    /// Battery penalty per vehicle and step.
    pub penalty: f64,
    /// Average step reward per vehicle: sensing - penalty (the paper's y-axis).
    pub avg_reward: f64,
    /// Mean share of event points covered.
    pub coverage: f64,
    /// Visits per grid point, `[H * W]` row-major (the paper's Fig. 7).
    pub visits: Vec<u64>,
}

/// Physical (speed, angle) from the actor's (0, 1)^2 output.
pub fn to_physical(unit: &[f32], max_speed: f32, out: &mut [f32]) {
    for (o, u) in out.chunks_exact_mut(2).zip(unit.chunks_exact(2)) {
        o[0] = u[0] * max_speed;
        o[1] = u[1] * std::f32::consts::TAU;
    }
}

/// Which moves an evaluation episode makes.
enum Mover<'a> {
    Policy(&'a Networks),
    Random(u64),
}

struct Episode {
    sensing: f64,
    penalty: f64,
    coverage: f64,
    visits: Vec<u64>,
}

fn run_episode(
    mover: &Mover,
    cfg: &WorldConfig,
    map: Arc<EventMap>,
    seed: u64,
    steps: u32,
) -> Result<Episode> {
    let mut world = World::with_map(cfg.clone(), map)?;
    world.reset(seed);
    let n = world.num_vehicles();
    let random_nets;
    let nets = match mover {
        Mover::Policy(nets) => *nets,
        Mover::Random(_) => {
            random_nets = Networks::new(world.obs_dim(), 0, 1, 0);
            &random_nets
        }
    };
    let (k, h) = (nets.message_dim(), nets.hidden());
    let mut caches = ActingCaches::new(nets, n);
    let (mut h_comm, mut h_actor) = (Array2::zeros((n, h)), Array2::zeros((n, h)));
    let (mut msgs, mut received) = (vec![0.0; n * k], vec![0.0; n * k]);
    let (mut unit, mut physical, mut rewards) = (vec![0.0; 2 * n], vec![0.0; 2 * n], vec![0.0; n]);
    let obs_len = n * world.obs_dim();
    let mut obs = vec![0.0; obs_len];
    let mut ep = Episode {
        sensing: 0.0,
        penalty: 0.0,
        coverage: 0.0,
        visits: vec![0; cfg.width * cfg.height],
    };
    for _ in 0..steps {
        obs.copy_from_slice(world.observations());
        if k > 0 {
            caches.messages(nets, &obs, &mut h_comm, &mut msgs);
            world.aggregate_messages(&msgs, k, &mut received)?;
        }
        match mover {
            Mover::Policy(_) => {
                caches.act(nets, &obs, &received, &mut h_actor, &mut unit);
                to_physical(&unit, cfg.max_speed, &mut physical);
            }
            Mover::Random(s) => env_core::policy::random_actions(&world, *s ^ seed, &mut physical),
        }
        let info = world.step(&physical, &mut rewards)?;
        ep.sensing += world.last_sensing().iter().map(|&s| s as f64).sum::<f64>();
        ep.penalty += info.penalty_total as f64;
        ep.coverage += info.coverage_fraction as f64;
        for p in world.positions() {
            let (i, j) = ((p[0] + 0.5) as usize, (p[1] + 0.5) as usize);
            ep.visits[j.min(cfg.height - 1) * cfg.width + i.min(cfg.width - 1)] += 1;
        }
        if info.terminated {
            break;
        }
    }
    Ok(ep)
}

/// Runs one deterministic episode per seed and averages them.
pub fn evaluate(
    nets: &Networks,
    cfg: &WorldConfig,
    map: &Arc<EventMap>,
    seeds: &[u64],
    steps: u32,
    pool: &rayon::ThreadPool,
) -> Result<EvalResult> {
    evaluate_mover(&Mover::Policy(nets), cfg, map, seeds, steps, pool)
}

/// The same protocol with uniformly random moves: the floor a learner must beat.
pub fn evaluate_random(
    cfg: &WorldConfig,
    map: &Arc<EventMap>,
    seeds: &[u64],
    steps: u32,
    pool: &rayon::ThreadPool,
) -> Result<EvalResult> {
    evaluate_mover(&Mover::Random(0x72616e64), cfg, map, seeds, steps, pool)
}

fn evaluate_mover(
    mover: &Mover,
    cfg: &WorldConfig,
    map: &Arc<EventMap>,
    seeds: &[u64],
    steps: u32,
    pool: &rayon::ThreadPool,
) -> Result<EvalResult> {
    let episodes: Vec<Result<Episode>> = pool.install(|| {
        seeds
            .par_iter()
            .map(|&s| run_episode(mover, cfg, map.clone(), s, steps))
            .collect()
    });
    let n = cfg.num_vehicles as f64;
    let total_steps = seeds.len() as f64 * steps as f64;
    let mut out = EvalResult {
        sensing: 0.0,
        penalty: 0.0,
        avg_reward: 0.0,
        coverage: 0.0,
        visits: vec![0; cfg.width * cfg.height],
    };
    for ep in episodes {
        let ep = ep?;
        out.sensing += ep.sensing;
        out.penalty += ep.penalty;
        out.coverage += ep.coverage;
        for (a, b) in out.visits.iter_mut().zip(&ep.visits) {
            *a += b;
        }
    }
    out.sensing /= n * total_steps;
    out.penalty /= n * total_steps;
    out.coverage /= total_steps;
    out.avg_reward = out.sensing - out.penalty;
    Ok(out)
}
