//! The mapping from the unit box [-1, 1]^2, the action space of the Python
//! environment and of most MARL libraries, to the world's (speed, angle).

/// Maps u in [-1, 1]^2 (clipped first) to (v, phi):
/// v = (u0 + 1) / 2 * S_max in [0, S_max], phi = (u1 + 1) * pi in [0, 2 pi].
/// Both ends of u1 give the same direction, so the map is continuous on the
/// circle of directions.
#[inline]
pub fn unit_to_physical(u: [f32; 2], max_speed: f32) -> [f32; 2] {
    let a = u[0].clamp(-1.0, 1.0);
    let b = u[1].clamp(-1.0, 1.0);
    [
        (a + 1.0) * 0.5 * max_speed,
        (b + 1.0) * std::f32::consts::PI,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_map_to_the_ends_of_the_ranges() {
        assert_eq!(unit_to_physical([-1.0, -1.0], 2.0), [0.0, 0.0]);
        assert_eq!(
            unit_to_physical([1.0, 0.0], 2.0),
            [2.0, std::f32::consts::PI]
        );
        assert_eq!(unit_to_physical([5.0, -7.0], 2.0), [2.0, 0.0]);
    }
}
