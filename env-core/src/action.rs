//! The mapping from the unit box [-1, 1]^2, the action space of the Python
//! environment and of most MARL libraries (the native actors' (0, 1)^2
//! outputs u enter as 2 u - 1), to the world's (speed, angle). The one place
//! that maps actions; `WorldConfig::action_mapping` chooses the mapping.

use crate::config::ActionMapping;

/// Maps u in [-1, 1]^2 (clipped first) to (v, phi) with v in [0, S_max]
/// and phi in [0, 2 pi]:
/// - polar: v = (u0 + 1) / 2 S_max, phi = (u1 + 1) pi (both ends of u1 give
///   the same direction);
/// - cartesian: v = S_max min(|u|, 1), phi = atan2(u0, u1), so u0 points
///   east and u1 north (x += v sin phi, y += v cos phi).
#[inline]
pub fn unit_to_physical(u: [f32; 2], max_speed: f32, mapping: ActionMapping) -> [f32; 2] {
    let a = u[0].clamp(-1.0, 1.0);
    let b = u[1].clamp(-1.0, 1.0);
    match mapping {
        ActionMapping::Polar => [
            (a + 1.0) * 0.5 * max_speed,
            (b + 1.0) * std::f32::consts::PI,
        ],
        ActionMapping::Cartesian => [
            (a * a + b * b).sqrt().min(1.0) * max_speed,
            a.atan2(b).rem_euclid(std::f32::consts::TAU),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polar_corners_map_to_the_ends_of_the_ranges() {
        let p = ActionMapping::Polar;
        assert_eq!(unit_to_physical([-1.0, -1.0], 2.0, p), [0.0, 0.0]);
        assert_eq!(
            unit_to_physical([1.0, 0.0], 2.0, p),
            [2.0, std::f32::consts::PI]
        );
        assert_eq!(unit_to_physical([5.0, -7.0], 2.0, p), [2.0, 0.0]);
    }

    #[test]
    fn cartesian_is_a_velocity_capped_at_max_speed() {
        let c = ActionMapping::Cartesian;
        assert_eq!(unit_to_physical([0.0, 0.0], 2.0, c)[0], 0.0);
        // North, east, south: phi 0, pi/2, pi.
        let close = |u: [f32; 2], want: [f32; 2]| {
            let got = unit_to_physical(u, 2.0, c);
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
        let c = ActionMapping::Cartesian;
        let west = unit_to_physical([-1e-3, 1.0], 2.0, c)[1];
        let east = unit_to_physical([1e-3, 1.0], 2.0, c)[1];
        let gap = (west - east)
            .abs()
            .min(std::f32::consts::TAU - (west - east).abs());
        assert!(gap < 1e-2, "west {west}, east {east}");
    }
}
