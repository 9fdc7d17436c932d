//! From the moving actor's outputs u in (0, 1)^2 to the world's (speed,
//! angle), and the exploration noise on those outputs. The mapping itself is
//! the world's (`env_core::action`, chosen by `world.action_mapping`): the
//! actors' u enters it as 2 u - 1, so native and Python learners move alike.

use env_core::action::unit_to_physical;
use env_core::rng::SplitMix64;
use env_core::{ActionMapping, WorldConfig};

/// Physical (speed, angle) per vehicle (`out`, `[N, 2]`) from the actor's
/// (0, 1)^2 outputs (`unit`, `[N, 2]`).
pub fn to_physical(world: &WorldConfig, unit: &[f32], out: &mut [f32]) {
    for (o, u) in out.chunks_exact_mut(2).zip(unit.chunks_exact(2)) {
        let p = unit_to_physical([2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0], world);
        o.copy_from_slice(&p);
    }
}

/// Adds Gaussian noise of standard deviation `std` to one vehicle's (0, 1)^2
/// outputs, keeping them in range: clipped, except the polar angle, which
/// wraps round the circle.
pub fn explore(mapping: ActionMapping, a: &mut [f32], std: f64, rng: &mut SplitMix64) {
    let (n0, n1) = ((std * rng.normal()) as f32, (std * rng.normal()) as f32);
    add_noise(mapping, a, [n0, n1]);
}

/// Adds `noise` to one vehicle's (0, 1)^2 outputs, keeping them in range:
/// clipped, except the polar angle, which wraps round the circle. The one
/// rule for exploration and for target policy smoothing (`target_noise`).
pub fn add_noise(mapping: ActionMapping, a: &mut [f32], noise: [f32; 2]) {
    a[0] = (a[0] + noise[0]).clamp(0.0, 1.0);
    a[1] = match mapping {
        ActionMapping::Polar => (a[1] + noise[1]).rem_euclid(1.0),
        ActionMapping::Cartesian => (a[1] + noise[1]).clamp(0.0, 1.0),
    };
}

/// Target policy smoothing's noise for one move: Gaussian of standard
/// deviation `std`, each value clipped to +-2.5 `std` (TD3's 0.5 at 0.2).
pub fn target_noise(std: f32, rng: &mut SplitMix64) -> [f32; 2] {
    let clip = 2.5 * std;
    let mut draw = || (std * rng.normal() as f32).clamp(-clip, clip);
    [draw(), draw()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polar_outputs_scale_to_speed_and_a_full_turn() {
        let world = WorldConfig {
            action_mapping: ActionMapping::Polar,
            ..WorldConfig::paper()
        };
        let mut out = [0.0; 4];
        to_physical(&world, &[0.0, 0.0, 1.0, 0.5], &mut out);
        assert!((out[0]).abs() < 1e-6 && (out[1]).abs() < 1e-6);
        assert!((out[2] - 2.0).abs() < 1e-6 && (out[3] - std::f32::consts::PI).abs() < 1e-5);
    }

    #[test]
    fn cartesian_half_is_standing_still() {
        let world = WorldConfig::paper();
        assert_eq!(world.action_mapping, ActionMapping::Cartesian);
        let mut out = [9.0; 2];
        to_physical(&world, &[0.5, 0.5], &mut out);
        assert_eq!(out[0], 0.0);
    }

    #[test]
    fn noise_keeps_outputs_in_range() {
        let mut rng = SplitMix64::new(7);
        for mapping in [ActionMapping::Polar, ActionMapping::Cartesian] {
            for _ in 0..1000 {
                let mut a = [0.99, 0.01];
                explore(mapping, &mut a, 0.5, &mut rng);
                assert!(
                    a.iter().all(|x| (0.0..=1.0).contains(x)),
                    "{mapping:?}: {a:?}"
                );
            }
        }
    }

    #[test]
    fn target_noise_is_clipped_at_two_and_a_half_standard_deviations() {
        let mut rng = SplitMix64::new(3);
        let draws: Vec<f32> = (0..20_000)
            .flat_map(|_| target_noise(0.1, &mut rng))
            .collect();
        let largest = draws.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(largest <= 0.25 + 1e-7, "largest {largest}");
        // The clip binds (about 1.2% of normal draws lie beyond 2.5 sd).
        let clipped = draws.iter().filter(|x| x.abs() >= 0.25).count();
        assert!(clipped > 100 && clipped < 1000, "clipped {clipped}");
        let mean = draws.iter().sum::<f32>() / draws.len() as f32;
        assert!(mean.abs() < 0.005, "mean {mean}");
    }
}
