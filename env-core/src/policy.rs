//! Simple reference policies: uniform random actions, and a greedy
//! heuristic that recharges when it must and otherwise heads for the
//! brightest events it sees. They give learners a floor to beat.

use crate::observation::ObservationLayout;
use crate::rng::{counter_uniform, stream_key};
use crate::world::World;

/// Uniform random (speed, angle) for every vehicle.
pub fn random_actions(world: &World, seed: u64, out: &mut [f32]) {
    let key = stream_key(seed, world.step_count() as u64);
    let s_max = world.config().max_speed;
    for (k, a) in out.chunks_exact_mut(2).enumerate() {
        a[0] = s_max * counter_uniform(key, 2 * k as u64);
        a[1] = std::f32::consts::TAU * counter_uniform(key, 2 * k as u64 + 1);
    }
}

/// Greedy heuristic: go to the nearest station when the battery would not
/// last the trip back plus a margin, else move towards the brightest cell of
/// the observed patch (or wander when the patch is dark). `obs` is the
/// world's current observation buffer.
pub fn greedy_actions(world: &World, obs: &[f32], seed: u64, out: &mut [f32]) {
    let c = world.config();
    let layout = world.layout();
    let d = layout.obs_dim;
    let key = stream_key(seed ^ 0x6772_6565, world.step_count() as u64);
    let cost_per_cell = c.battery_per_speed + c.battery_idle / c.max_speed;
    for (v, a) in out.chunks_exact_mut(2).enumerate() {
        let o = &obs[v * d..(v + 1) * d];
        // The unclipped offset to the nearest station: what the observation's
        // station offset shows, whatever its scale.
        let [x, y] = world.positions()[v];
        let (sx, sy) = world
            .map()
            .stations
            .iter()
            .map(|s| (s[0] - x, s[1] - y))
            .min_by(|a, b| (a.0 * a.0 + a.1 * a.1).total_cmp(&(b.0 * b.0 + b.1 * b.1)))
            .unwrap_or((0.0, 0.0));
        let dist = (sx * sx + sy * sy).sqrt();
        let battery = world.batteries()[v];
        let charging =
            dist <= c.charge_radius && battery < c.battery_capacity - c.charge_amount / 2.0;
        if charging {
            a[0] = 0.0;
            a[1] = 0.0;
        } else if battery < dist * cost_per_cell + 4.0 * (c.battery_idle + c.battery_per_speed) {
            a[0] = dist.min(c.max_speed);
            a[1] = sx.atan2(sy); // x = sin(phi), y = cos(phi)
        } else {
            let patch = &o[ObservationLayout::PATCH..];
            let side = layout.patch_side;
            let r = layout.patch_radius as f32;
            let (best, value) =
                patch.iter().enumerate().fold(
                    (0, 0.0f32),
                    |acc, (k, &p)| if p > acc.1 { (k, p) } else { acc },
                );
            let (dx, dy) = ((best % side) as f32 - r, (best / side) as f32 - r);
            let wander =
                counter_uniform(key, v as u64) < 0.3 || value <= 0.0 || (dx == 0.0 && dy == 0.0);
            if wander {
                a[0] = c.max_speed;
                a[1] = std::f32::consts::TAU * counter_uniform(key, 1000 + v as u64);
            } else {
                a[0] = (dx * dx + dy * dy).sqrt().min(c.max_speed);
                a[1] = dx.atan2(dy);
            }
        }
    }
}
