//! Invariants over random seeds, sizes and action sequences (proptest).

mod common;

use env_core::{Depletion, World, WorldConfig};
use proptest::prelude::*;

fn small_config(width: usize, height: usize, n: usize, hard: bool, radius: f32) -> WorldConfig {
    let mut cfg = WorldConfig {
        width,
        height,
        num_vehicles: n,
        sensing_radius: radius,
        stations: vec![[0.0, 0.0], [(width - 1) as f32, (height - 1) as f32]],
        depletion: if hard {
            Depletion::Hard
        } else {
            Depletion::Relaxed
        },
        ..WorldConfig::paper()
    };
    cfg.map.seed = (width * 31 + height) as u64;
    cfg
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn invariants_hold_over_random_rollouts(
        seed in any::<u64>(),
        width in 4usize..24,
        height in 4usize..24,
        n in 1usize..10,
        hard in any::<bool>(),
        radius in 0.5f32..3.5,
        actions in prop::collection::vec((-1.0f32..4.0, -10.0f32..10.0), 30),
    ) {
        let cfg = small_config(width, height, n, hard, radius);
        let mut w = World::new(cfg.clone()).unwrap();
        w.reset(seed);
        let mut rewards = vec![0.0; n];
        let mut obs = vec![0.0; n * w.obs_dim()];
        for (t, &(speed, angle)) in actions.iter().enumerate() {
            let before = w.batteries().to_vec();
            let act: Vec<f32> = (0..n).flat_map(|v| [speed + v as f32 * 0.1, angle + v as f32]).collect();
            let info = w.step(&act, &mut rewards).unwrap();
            for (v, &was) in before.iter().enumerate() {
                let [x, y] = w.positions()[v];
                prop_assert!((0.0..=(width - 1) as f32).contains(&x) && (0.0..=(height - 1) as f32).contains(&y));
                let b = w.batteries()[v];
                prop_assert!(b <= cfg.battery_capacity);
                if b > was {
                    let near = w.map().stations.iter().any(|s| {
                        (s[0] - x).powi(2) + (s[1] - y).powi(2) <= cfg.charge_radius.powi(2)
                    });
                    prop_assert!(near, "battery rose away from a station at step {t}");
                }
            }
            let sum: f32 = rewards.iter().sum();
            let want = info.team_sensing_reward - info.penalty_total;
            prop_assert!((sum - want).abs() <= 1e-4 * (1.0 + want.abs()), "{sum} vs {want}");
            prop_assert!(info.covered_events as usize <= width * height);
            w.observe(&mut obs).unwrap();
            prop_assert!(obs.iter().all(|o| o.is_finite() && (-1.0..=1.0).contains(o)));
            if hard {
                prop_assert_eq!(info.alive_vehicles as usize, w.alive().iter().filter(|&&a| a).count());
            }
        }
    }

    #[test]
    fn same_seed_gives_identical_rollouts(seed in any::<u64>()) {
        let mut a = World::new(WorldConfig::paper()).unwrap();
        let mut b = World::new(WorldConfig::paper()).unwrap();
        let ta = common::rollout(&mut a, seed, 20);
        let tb = common::rollout(&mut b, seed, 20);
        prop_assert!(ta.iter().zip(&tb).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
