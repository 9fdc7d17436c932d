//! The mapping from the unit box [-1, 1]^2, the action space of the Python
//! environment and of most MARL libraries (the native actors' (0, 1)^2
//! outputs u enter as 2 u - 1), to the world's (speed, angle). The one place
//! that maps actions; `WorldConfig::action_mapping` chooses the mapping and
//! `WorldConfig::action_deadzone` the share of it that stands still.

use crate::config::{ActionMapping, WorldConfig};

/// Maps u in [-1, 1]^2 (clipped first) to (v, phi) with v in [0, S_max]
/// and phi in [0, 2 pi], under `world.action_mapping`:
/// - polar: speed share s = (u0 + 1) / 2, phi = (u1 + 1) pi (both ends of u1
///   give the same direction);
/// - cartesian: s = min(|u|, 1), phi = atan2(u0, u1), so u0 points east and
///   u1 north (x += v sin phi, y += v cos phi);
///
/// then v = S_max deadzone(s, `world.action_deadzone`).
#[inline]
pub fn unit_to_physical(u: [f32; 2], world: &WorldConfig) -> [f32; 2] {
    let a = u[0].clamp(-1.0, 1.0);
    let b = u[1].clamp(-1.0, 1.0);
    let (share, angle) = match world.action_mapping {
        ActionMapping::Polar => ((a + 1.0) * 0.5, (b + 1.0) * std::f32::consts::PI),
        ActionMapping::Cartesian => (
            (a * a + b * b).sqrt().min(1.0),
            crate::math::wrap_angle(a.atan2(b)),
        ),
    };
    [
        deadzone(share, world.action_deadzone) * world.max_speed,
        angle,
    ]
}

/// A speed share `s` in [0, 1] with the bottom `zone` of it read as
/// standing still and the rest stretched back over [0, 1]:
/// max(0, (s - zone) / (1 - zone)), so S_max stays reachable. With zone 0 it
/// is `s` itself, bit for bit.
#[inline]
pub fn deadzone(s: f32, zone: f32) -> f32 {
    if zone <= 0.0 {
        return s;
    }
    ((s - zone) / (1.0 - zone)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(mapping: ActionMapping, zone: f32) -> WorldConfig {
        WorldConfig {
            max_speed: 2.0,
            action_mapping: mapping,
            action_deadzone: zone,
            ..WorldConfig::paper()
        }
    }

    #[test]
    fn polar_corners_map_to_the_ends_of_the_ranges() {
        let p = &world(ActionMapping::Polar, 0.0);
        assert_eq!(unit_to_physical([-1.0, -1.0], p), [0.0, 0.0]);
        assert_eq!(unit_to_physical([1.0, 0.0], p), [2.0, std::f32::consts::PI]);
        assert_eq!(unit_to_physical([5.0, -7.0], p), [2.0, 0.0]);
    }

    #[test]
    fn cartesian_is_a_velocity_capped_at_max_speed() {
        let c = &world(ActionMapping::Cartesian, 0.0);
        assert_eq!(unit_to_physical([0.0, 0.0], c)[0], 0.0);
        // North, east, south: phi 0, pi/2, pi.
        let close = |u: [f32; 2], want: [f32; 2]| {
            let got = unit_to_physical(u, c);
            assert!(
                (got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6,
                "{u:?}: {got:?}, expected {want:?}"
            );
        };
        close([0.0, 0.5], [1.0, 0.0]);
        close([1.0, 0.0], [2.0, std::f32::consts::FRAC_PI_2]);
        close([0.0, -1.0], [2.0, std::f32::consts::PI]);
        // A corner is capped at S_max, pointing north-west.
        close([-1.0, 1.0], [2.0, 1.75 * std::f32::consts::PI]);
    }

    #[test]
    fn cartesian_has_no_seam_at_north() {
        // Just west and just east of north are close in u and in direction.
        let c = &world(ActionMapping::Cartesian, 0.0);
        let west = unit_to_physical([-1e-3, 1.0], c)[1];
        let east = unit_to_physical([1e-3, 1.0], c)[1];
        let gap = (west - east)
            .abs()
            .min(std::f32::consts::TAU - (west - east).abs());
        assert!(gap < 1e-2, "west {west}, east {east}");
    }

    #[test]
    fn deadzone_stands_still_inside_and_keeps_full_speed_reachable() {
        for mapping in [ActionMapping::Polar, ActionMapping::Cartesian] {
            let w = &world(mapping, 0.25);
            // A short action stands still: cartesian |u| = 0.2; polar share 0.2.
            let short = match mapping {
                ActionMapping::Polar => [-0.6, 0.3],
                ActionMapping::Cartesian => [0.12, -0.16],
            };
            assert_eq!(unit_to_physical(short, w)[0], 0.0, "{mapping:?}");
            assert_eq!(unit_to_physical([1.0, 0.0], w)[0], 2.0, "{mapping:?}");
            // The angle does not depend on the zone.
            let plain = &world(mapping, 0.0);
            assert_eq!(
                unit_to_physical([0.7, -0.4], w)[1],
                unit_to_physical([0.7, -0.4], plain)[1]
            );
        }
        // Above the zone, speed grows linearly from 0 to S_max.
        assert!((deadzone(0.625, 0.25) - 0.5).abs() < 1e-6);
        assert_eq!(deadzone(0.3, 0.0), 0.3);
    }
}
