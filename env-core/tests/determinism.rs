//! Same seed, same config: bit-identical results, whatever the thread count.

mod common;

use env_core::{VecStepBuffers, VecWorld, World, WorldConfig};

fn vec_trace(threads: usize, cfg: &WorldConfig, m: usize, steps: u32) -> Vec<u32> {
    let mut vw = VecWorld::new(cfg.clone(), m, Some(threads)).unwrap();
    let n = cfg.num_vehicles;
    let mut b = VecStepBuffers::new(&vw);
    vw.reset(99, &mut b.observations).unwrap();
    let mut trace: Vec<u32> = b.observations.iter().map(|v| v.to_bits()).collect();
    for t in 0..steps {
        let actions: Vec<f32> = (0..m)
            .flat_map(|k| common::actions_for(t * 7 + k as u32, n, 2.0))
            .collect();
        vw.step_into(&actions, b.out()).unwrap();
        trace.extend(b.observations.iter().chain(&b.rewards).map(|v| v.to_bits()));
        trace.extend(b.truncated.iter().map(|&x| x as u32));
    }
    trace
}

#[test]
fn vec_world_is_bit_identical_with_1_to_8_threads() {
    let mut cfg = WorldConfig {
        episode_steps: 7,
        ..WorldConfig::paper()
    };
    cfg.comm.dropout = 0.2;
    let one = vec_trace(1, &cfg, 6, 20);
    // Uneven runs of worlds (4 threads), and more threads than worlds.
    for threads in [2, 3, 4, 8] {
        assert_eq!(one, vec_trace(threads, &cfg, 6, 20), "{threads} threads");
    }
}

#[test]
fn different_seeds_give_different_rollouts() {
    let mut w = World::new(WorldConfig::paper()).unwrap();
    let a = common::rollout(&mut w, 1, 5);
    let b = common::rollout(&mut w, 2, 5);
    assert_ne!(a, b);
    assert_eq!(
        a,
        common::rollout(&mut w, 1, 5),
        "reset(seed) must fully restart the episode"
    );
}

#[test]
fn vec_world_matches_separately_stepped_worlds_with_auto_reset() {
    let cfg = WorldConfig {
        episode_steps: 4,
        ..WorldConfig::paper()
    };
    let (m, n) = (3, cfg.num_vehicles);
    let mut vw = VecWorld::new(cfg.clone(), m, Some(2)).unwrap();
    let d = vw.worlds()[0].obs_dim();
    let mut b = VecStepBuffers::new(&vw);
    vw.reset(5, &mut b.observations).unwrap();
    let mut singles: Vec<World> = (0..m)
        .map(|k| {
            let mut w = World::new(cfg.clone()).unwrap();
            w.reset(VecWorld::episode_seed(5, k, 0));
            w
        })
        .collect();
    let mut episode = vec![0u64; m];
    for t in 0..10u32 {
        let actions: Vec<f32> = (0..m)
            .flat_map(|k| common::actions_for(t + 100 * k as u32, n, 2.0))
            .collect();
        vw.step_into(&actions, b.out()).unwrap();
        let (obs, fin, rew, trunc, infos) = (
            &b.observations,
            &b.final_observations,
            &b.rewards,
            &b.truncated,
            &b.infos,
        );
        for (k, w) in singles.iter_mut().enumerate() {
            let mut r = vec![0.0; n];
            let info = w
                .step(&actions[k * 2 * n..(k + 1) * 2 * n], &mut r)
                .unwrap();
            assert_eq!(&rew[k * n..(k + 1) * n], &r[..]);
            assert_eq!(infos[k], info);
            let mut o = vec![0.0; n * d];
            w.observe(&mut o).unwrap();
            assert_eq!(&fin[k * n * d..(k + 1) * n * d], &o[..]);
            if info.truncated {
                episode[k] += 1;
                w.reset(VecWorld::episode_seed(5, k, episode[k]));
                w.observe(&mut o).unwrap();
            }
            assert_eq!(
                &obs[k * n * d..(k + 1) * n * d],
                &o[..],
                "world {k} step {t}"
            );
            assert_eq!(trunc[k], info.truncated);
        }
    }
    assert!(
        episode.iter().all(|&e| e == 2),
        "each world auto-reset twice in 10 steps"
    );
}

#[test]
fn vec_world_rejects_bad_actions_before_moving_any_world() {
    let cfg = WorldConfig::paper();
    let mut vw = VecWorld::new(cfg, 2, Some(1)).unwrap();
    let before: Vec<_> = vw.worlds().iter().map(|w| w.positions().to_vec()).collect();
    let mut actions = vec![0.5; 2 * 12 * 2];
    actions[2 * 12 + 5] = f32::NAN; // world 1, vehicle 2, angle
    let mut b = VecStepBuffers::new(&vw);
    let err = vw.step_into(&actions, b.out()).unwrap_err().to_string();
    assert!(
        err.contains("vehicle 2") && err.contains("world 1"),
        "{err}"
    );
    let after: Vec<_> = vw.worlds().iter().map(|w| w.positions().to_vec()).collect();
    assert_eq!(before, after);
}

#[test]
fn unit_actions_step_a_vec_world_exactly_like_mapped_ones_on_any_thread_count() {
    let cfg = WorldConfig {
        episode_steps: 7,
        ..WorldConfig::paper()
    };
    let (m, n, stride) = (5, cfg.num_vehicles, 4);
    let run = |threads: usize, unit_path: bool| {
        let mut vw = VecWorld::new(cfg.clone(), m, Some(threads)).unwrap();
        let mut b = VecStepBuffers::new(&vw);
        vw.reset(3, &mut b.observations).unwrap();
        let mut trace = Vec::new();
        for t in 0..20u32 {
            // Unit actions with values outside [-1, 1], and a NaN message
            // part, which the unit path must not read.
            let unit = common::unit_actions_for(t, m * n, stride);
            if unit_path {
                vw.step_unit_into(&unit, stride, b.out()).unwrap();
            } else {
                let physical: Vec<f32> = unit
                    .chunks_exact(stride)
                    .flat_map(|u| env_core::action::unit_to_physical([u[0], u[1]], &cfg))
                    .collect();
                vw.step_into(&physical, b.out()).unwrap();
            }
            trace.extend(common::bits(&b.observations));
            trace.extend(common::bits(&b.final_observations));
            trace.extend(common::bits(&b.rewards));
            trace.extend(b.truncated.iter().map(|&x| x as u32));
        }
        trace
    };
    let mapped = run(1, false);
    assert_eq!(mapped, run(1, true));
    assert_eq!(mapped, run(2, true));
}

#[test]
fn vec_world_rejects_bad_unit_actions_before_moving_any_world() {
    let mut vw = VecWorld::new(WorldConfig::paper(), 2, Some(2)).unwrap();
    let before: Vec<_> = vw.worlds().iter().map(|w| w.positions().to_vec()).collect();
    let mut unit = vec![0.5; 2 * 12 * 3];
    unit[3 * 12 + 3 * 7] = f32::NAN; // world 1, vehicle 7, component 0
    let mut b = VecStepBuffers::new(&vw);
    let err = vw
        .step_unit_into(&unit, 3, b.out())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("world 1") && err.contains("vehicle 7") && err.contains("component 0 is NaN"),
        "{err}"
    );
    let err = vw
        .step_unit_into(&unit, 1, b.out())
        .unwrap_err()
        .to_string();
    assert!(err.contains("stride"), "{err}");
    let after: Vec<_> = vw.worlds().iter().map(|w| w.positions().to_vec()).collect();
    assert_eq!(before, after);
}

#[test]
fn reset_with_seeds_seeds_each_world_exactly_like_world_reset() {
    let cfg = WorldConfig::paper();
    let mut vw = VecWorld::new(cfg.clone(), 2, Some(1)).unwrap();
    let mut b = VecStepBuffers::new(&vw);
    vw.reset_with_seeds(&[1000, 1001], &mut b.observations)
        .unwrap();
    for (k, seed) in [1000u64, 1001].into_iter().enumerate() {
        let mut w = World::new(cfg.clone()).unwrap();
        w.reset(seed);
        assert_eq!(vw.worlds()[k].positions(), w.positions());
        assert_eq!(
            &b.observations[k * 12 * 33..(k + 1) * 12 * 33],
            w.observations()
        );
    }
    assert!(vw.reset_with_seeds(&[1], &mut b.observations).is_err());
}

/// Regression guard for the point cache's 16-bit epoch: its value repeats
/// every 65,535 senses, so points sensed once and then left alone that
/// long would look fresh again unless the stamps are cleared at the wrap.
/// The world must sense them exactly like a world restored from its
/// snapshot, whose cache is new.
#[test]
fn points_sensed_again_after_the_epoch_wraps_are_not_stale() {
    let cfg = WorldConfig {
        num_vehicles: 1,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg.clone()).unwrap();
    let mut r = [0.0];
    w.place_vehicle(0, 2.0, 2.0).unwrap(); // sensed at some epoch e
    w.place_vehicle(0, 30.0, 30.0).unwrap(); // e + 1
    for _ in 0..65_533 {
        w.step(&[0.0, 0.0], &mut r).unwrap();
    }
    w.place_vehicle(0, 2.0, 2.0).unwrap(); // e again, 65,535 senses later
    let mut restored = World::new(cfg).unwrap();
    restored.restore(&w.snapshot()).unwrap();
    assert_eq!(
        common::bits(w.observations()),
        common::bits(restored.observations())
    );
}
