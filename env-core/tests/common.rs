//! Helpers shared by the integration tests.
#![allow(dead_code)]

use env_core::{World, WorldConfig};

/// A world whose noise is switched off, so intensities equal levels.
pub fn quiet_world(mut cfg: WorldConfig) -> World {
    cfg.noise_scale = 0.0;
    cfg.start_hour = env_core::StartHour::Fixed(17);
    World::new(cfg).unwrap()
}

/// The bit patterns of `xs`, for bit-for-bit comparisons.
pub fn bits(xs: &[f32]) -> Vec<u32> {
    xs.iter().map(|x| x.to_bits()).collect()
}

/// Unit-box actions for step `t`: `stride` values for each of `count`
/// vehicles, the first two in [-1.2, 1.2] (some outside [-1, 1], clipped by
/// the mapping), the rest NaN (a message part the step must not read).
pub fn unit_actions_for(t: u32, count: usize, stride: usize) -> Vec<f32> {
    (0..count)
        .flat_map(|v| {
            let h = env_core::rng::mix64(((t as u64) << 20) ^ v as u64);
            let u = |bits: u64| (bits & 0xffff) as f32 / 65535.0 * 2.4 - 1.2;
            let mut a = vec![f32::NAN; stride];
            a[..2].copy_from_slice(&[u(h), u(h >> 16)]);
            a
        })
        .collect()
}

/// Deterministic pseudo-random actions for step `t` (speed, angle pairs).
pub fn actions_for(t: u32, n: usize, max_speed: f32) -> Vec<f32> {
    (0..n)
        .flat_map(|v| {
            let h = env_core::rng::mix64(((t as u64) << 20) ^ v as u64);
            let speed = (h & 0xffff) as f32 / 65535.0 * max_speed * 1.2;
            let angle = ((h >> 16) & 0xffff) as f32 / 65535.0 * 7.0 - 0.3;
            [speed, angle]
        })
        .collect()
}

/// Runs `steps` steps and returns every reward, observation and info as numbers.
pub fn rollout(world: &mut World, seed: u64, steps: u32) -> Vec<f32> {
    world.reset(seed);
    let n = world.num_vehicles();
    let mut rewards = vec![0.0; n];
    let mut obs = vec![0.0; n * world.obs_dim()];
    let mut trace = Vec::new();
    for t in 0..steps {
        let info = world
            .step(&actions_for(t, n, world.config().max_speed), &mut rewards)
            .unwrap();
        world.observe(&mut obs).unwrap();
        trace.extend_from_slice(&rewards);
        trace.extend_from_slice(&obs);
        trace.extend_from_slice(world.batteries());
        trace.push(info.team_sensing_reward);
        trace.push(info.hour as f32);
        trace.push(info.alive_vehicles as f32);
    }
    trace
}
