//! The battery shield (`world.shield = "reserve"`): before a vehicle moves,
//! a move that would leave it unable to reach a station before its battery
//! runs dry is replaced by the move straight to its nearest station. Not in
//! the paper, which prices a flat battery with a penalty and names hard
//! constraints as future work.
//!
//! **The guarantee.** Let C = battery_per_speed * S_max + battery_idle be the
//! cost of a step at full speed, r the charging radius, and, for a vehicle
//! at distance d from its nearest station, m = ceil((d - r) / S_max) the
//! full-speed steps to come within r of it (0 when already within). The
//! vehicle is *safe* with battery b when b >= (m - 1) C (it survives the
//! steps before it arrives) and b + charge_amount >= m C (the arriving
//! step, which charges, leaves it at 0 or more). If it is safe, the move to
//! its nearest station at full speed (standing still when within r) keeps
//! it safe and never depletes it: each such step brings the station S_max
//! closer and costs at most C. So no vehicle ever runs dry, provided
//!
//! 1. charge_amount >= battery_idle (standing at a station does not drain
//!    it; checked by config validation), and
//! 2. every vehicle starts safe: batteries start full, so every point of
//!    the map must be safe with a full battery (checked when a world is
//!    built: [`check_map`]).
//!
//! A move is kept when the vehicle is safe after it; otherwise the shield's
//! move replaces it. A vehicle placed outside the safe set by hand
//! ([`crate::World::place_vehicle`], [`crate::World::set_battery`]) is
//! steered to its station as well, but nothing can promise it arrives.

use crate::config::WorldConfig;
use crate::error::{EnvError, Result};
use crate::map::EventMap;
use crate::math::{sin_cos, wrap_angle};

/// Slack on distances, in cells: the safe set is computed as if every
/// station were this much farther, so f32 rounding of positions never
/// turns a safe state into a depleting one.
const SLACK: f32 = 1e-3;

/// The battery a vehicle at `distance` from its nearest station's centre
/// must hold to be safe (module docs).
pub fn reserve(distance: f32, c: &WorldConfig) -> f32 {
    let to_disc = distance + SLACK - c.charge_radius;
    if to_disc <= 0.0 {
        return 0.0;
    }
    let full = c.battery_per_speed * c.max_speed + c.battery_idle;
    let m = (to_disc / c.max_speed).ceil();
    ((m - 1.0) * full).max(m * full - c.charge_amount)
}

/// Where a move of (speed, angle) takes a vehicle at `p`: the world's own
/// arithmetic (clipped speed, wrapped angle, clamped to the map).
fn moved(p: [f32; 2], action: [f32; 2], c: &WorldConfig) -> ([f32; 2], f32) {
    let speed = action[0].clamp(0.0, c.max_speed);
    let mut phi = wrap_angle(action[1]);
    if phi >= std::f32::consts::TAU {
        phi = 0.0;
    }
    let (s, co) = sin_cos(phi);
    let (w, h) = ((c.width - 1) as f32, (c.height - 1) as f32);
    (
        [
            (p[0] + speed * s).clamp(0.0, w),
            (p[1] + speed * co).clamp(0.0, h),
        ],
        speed,
    )
}

/// Whether the vehicle at `p` with `battery` is safe after the move.
fn safe_after(
    p: [f32; 2],
    battery: f32,
    action: [f32; 2],
    map: &EventMap,
    c: &WorldConfig,
) -> bool {
    let (q, speed) = moved(p, action, c);
    let Some((_, d2)) = map.nearest_station(q) else {
        return false;
    };
    let mut b = battery - (c.battery_per_speed * speed + c.battery_idle);
    if d2 <= c.charge_radius * c.charge_radius {
        b = (b + c.charge_amount).min(c.battery_capacity);
    }
    b >= 0.0 && b >= reserve(d2.sqrt(), c)
}

/// The move the shield lets a vehicle at `p` with `battery` make instead
/// of `action`, and whether it replaced it.
pub fn shield(
    p: [f32; 2],
    battery: f32,
    action: [f32; 2],
    map: &EventMap,
    c: &WorldConfig,
) -> ([f32; 2], bool) {
    if safe_after(p, battery, action, map, c) {
        return (action, false);
    }
    let Some((s, d2)) = map.nearest_station(p) else {
        return (action, false); // a map has stations (validated); nothing to steer to
    };
    if d2 <= c.charge_radius * c.charge_radius {
        return ([0.0, 0.0], true); // charging where it stands
    }
    let st = map.stations[s];
    let (dx, dy) = (st[0] - p[0], st[1] - p[1]);
    // Angle phi with (sin phi, cos phi) = the direction (x east, y north).
    let phi = dx.atan2(dy).rem_euclid(std::f32::consts::TAU);
    ([d2.sqrt().min(c.max_speed), phi], true)
}

/// Refuses a map on which some point is not safe with a full battery: a
/// vehicle starting there could run dry whatever it does.
pub fn check_map(map: &EventMap, c: &WorldConfig) -> Result<()> {
    // Distance to the nearest station is 1-Lipschitz and every point lies
    // within sqrt(2)/2 of a grid point: the grid bounds the whole map.
    let half_diagonal = std::f32::consts::SQRT_2 / 2.0;
    for j in 0..c.height {
        for i in 0..c.width {
            let p = [i as f32, j as f32];
            let Some((_, d2)) = map.nearest_station(p) else {
                continue; // validated: a map has stations
            };
            let need = reserve(d2.sqrt() + half_diagonal, c);
            if need > c.battery_capacity {
                return Err(EnvError::config(
                    "shield",
                    format!(
                        "\"reserve\" cannot keep a vehicle near ({i}, {j}) from running dry: it is {:.1} cells from the nearest station and needs a battery of {need:.1} to reach it, above battery_capacity {}; add a station nearer, raise battery_capacity, or turn the shield off",
                        d2.sqrt(),
                        c.battery_capacity
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> (WorldConfig, EventMap) {
        let c = WorldConfig::paper();
        let map = EventMap::build(&c).unwrap();
        (c, map)
    }

    #[test]
    fn the_reserve_is_what_the_way_to_the_station_costs() {
        let c = WorldConfig::paper();
        let full = c.battery_per_speed * c.max_speed + c.battery_idle;
        assert_eq!(reserve(0.5, &c), 0.0, "within the charging radius");
        // 3 cells away, radius 1, S_max 2: one step to arrive, which charges.
        let want = (full - c.charge_amount).max(0.0);
        assert!((reserve(3.0 - SLACK, &c) - want).abs() < 1e-4);
        // 7 cells: 6 to the disc, 3 steps.
        assert!(
            (reserve(7.0 - SLACK, &c) - (2.0 * full).max(3.0 * full - c.charge_amount)).abs()
                < 1e-4
        );
    }

    #[test]
    fn a_move_that_would_strand_the_vehicle_is_replaced_by_the_way_to_its_station() {
        let (c, map) = world();
        // Station (20, 20); a vehicle 5 cells east of it with little battery
        // that wants to drive east at full speed.
        let p = [25.0, 20.0];
        let low = reserve(5.0, &c) + 0.01;
        let (a, replaced) = shield(p, low, [c.max_speed, std::f32::consts::FRAC_PI_2], &map, &c);
        assert!(replaced);
        assert!((a[0] - c.max_speed).abs() < 1e-6, "full speed");
        assert!(
            (a[1] - 3.0 * std::f32::consts::FRAC_PI_2).abs() < 1e-4,
            "due west: {a:?}"
        );
        // With a full battery the same move is free to go.
        let (a, replaced) = shield(p, c.battery_capacity, [c.max_speed, 1.0], &map, &c);
        assert!(!replaced && a == [c.max_speed, 1.0]);
        // At the station, an unsafe move becomes standing still.
        let (a, replaced) = shield([20.2, 20.0], 0.0, [c.max_speed, 0.0], &map, &c);
        assert!(replaced && a == [0.0, 0.0]);
    }

    #[test]
    fn a_map_with_a_point_out_of_reach_is_refused() {
        let (mut c, map) = world();
        check_map(&map, &c).unwrap();
        c.battery_capacity = 3.0;
        let err = check_map(&map, &c).unwrap_err().to_string();
        assert!(
            err.contains("shield") && err.contains("battery_capacity"),
            "{err}"
        );
    }
}
