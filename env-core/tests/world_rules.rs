//! The rules of the system model, each checked on a hand-built situation.

mod common;

use common::quiet_world;
use env_core::action::unit_to_physical;
use env_core::comm::LearnerView;
use env_core::{
    ActionMapping, Aggregation, Depletion, EnvError, ObservationLayout, World, WorldConfig,
};

fn level_at(world: &World, i: usize, j: usize) -> f32 {
    world.map().level(world.hour() as usize, i, j) as f32
}

/// Sum of levels of the points within distance l of (x, y).
fn disk_sum(world: &World, x: f32, y: f32) -> f32 {
    let c = world.config();
    let mut s = 0.0;
    for j in 0..c.height {
        for i in 0..c.width {
            let (dx, dy) = (i as f32 - x, j as f32 - y);
            if dx * dx + dy * dy <= c.sensing_radius * c.sensing_radius {
                s += level_at(world, i, j);
            }
        }
    }
    s
}

fn one_vehicle() -> WorldConfig {
    WorldConfig {
        num_vehicles: 1,
        ..WorldConfig::paper()
    }
}

#[test]
fn movement_follows_sin_for_x_and_cos_for_y() {
    let mut w = quiet_world(one_vehicle());
    w.place_vehicle(0, 10.0, 10.0).unwrap();
    let mut r = [0.0];
    w.step(&[2.0, std::f32::consts::FRAC_PI_2], &mut r).unwrap(); // phi = 90 deg: +x
    let p = w.positions()[0];
    assert!(
        (p[0] - 12.0).abs() < 1e-5 && (p[1] - 10.0).abs() < 1e-5,
        "{p:?}"
    );
    w.step(&[1.0, 0.0], &mut r).unwrap(); // phi = 0: +y
    let p = w.positions()[0];
    assert!(
        (p[0] - 12.0).abs() < 1e-5 && (p[1] - 11.0).abs() < 1e-5,
        "{p:?}"
    );
}

#[test]
fn out_of_range_actions_are_clipped_and_positions_clamped() {
    let mut w = quiet_world(one_vehicle());
    w.place_vehicle(0, 38.5, 20.0).unwrap();
    let mut r = [0.0];
    // Speed 50 is clipped to S_max = 2; angle 2 pi + pi/2 wraps to pi/2.
    w.step(
        &[50.0, std::f32::consts::TAU + std::f32::consts::FRAC_PI_2],
        &mut r,
    )
    .unwrap();
    assert_eq!(w.positions()[0][0], 39.0);
    assert_eq!(w.last_actions()[0][0], 2.0);
    assert!((w.last_actions()[0][1] - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
    // Battery paid for the clipped speed: 40 - (1 * 2 + 1).
    assert_eq!(w.batteries()[0], 37.0);
    // Negative speed is clipped to 0: only the idle cost.
    w.step(&[-3.0, 0.0], &mut r).unwrap();
    assert_eq!(w.batteries()[0], 36.0);
    assert_eq!(w.positions()[0], [39.0, 20.0]);
}

#[test]
fn nan_and_infinite_actions_are_errors_that_leave_the_world_unchanged() {
    let mut w = World::new(WorldConfig::paper()).unwrap();
    let before = (
        w.positions().to_vec(),
        w.batteries().to_vec(),
        w.step_count(),
    );
    let mut r = vec![0.0; 12];
    let mut a = vec![1.0; 24];
    a[7] = f32::NAN;
    let err = w.step(&a, &mut r).unwrap_err();
    assert!(
        matches!(err, EnvError::InvalidAction { vehicle: 3, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("angle is NaN"), "{err}");
    a[7] = f32::INFINITY;
    assert!(w.step(&a, &mut r).is_err());
    let err = w.step(&a[..10], &mut r).unwrap_err();
    assert!(
        err.to_string().contains("expected 24 values, got 10"),
        "{err}"
    );
    assert_eq!(
        before,
        (
            w.positions().to_vec(),
            w.batteries().to_vec(),
            w.step_count()
        )
    );
}

#[test]
fn unit_actions_step_exactly_like_their_mapped_physical_actions() {
    for mapping in [ActionMapping::Cartesian, ActionMapping::Polar] {
        let cfg = WorldConfig {
            action_mapping: mapping,
            action_deadzone: 0.1,
            ..WorldConfig::paper()
        };
        let (mut by_unit, mut by_physical) = (
            World::new(cfg.clone()).unwrap(),
            World::new(cfg.clone()).unwrap(),
        );
        let (mut r1, mut r2) = (vec![0.0; 12], vec![0.0; 12]);
        for t in 0..40 {
            let unit = common::unit_actions_for(t, 12, 3);
            let physical: Vec<f32> = unit
                .chunks_exact(3)
                .flat_map(|u| unit_to_physical([u[0], u[1]], &cfg))
                .collect();
            let i1 = by_unit.step_unit(&unit, 3, &mut r1).unwrap();
            let i2 = by_physical.step(&physical, &mut r2).unwrap();
            assert_eq!(i1, i2);
            assert_eq!(common::bits(&r1), common::bits(&r2));
            assert_eq!(
                common::bits(by_unit.observations()),
                common::bits(by_physical.observations())
            );
        }
    }
}

#[test]
fn bad_unit_actions_are_errors_that_name_the_vehicle_and_component() {
    let mut w = World::new(WorldConfig::paper()).unwrap();
    let mut r = vec![0.0; 12];
    let mut unit = vec![0.5; 36];
    unit[3 * 4 + 1] = f32::INFINITY;
    let err = w.step_unit(&unit, 3, &mut r).unwrap_err();
    assert!(
        matches!(err, EnvError::InvalidAction { vehicle: 4, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("component 1 is inf"), "{err}");
    let err = w.step_unit(&unit[..24], 1, &mut r).unwrap_err().to_string();
    assert!(err.contains("stride") && err.contains("got 1"), "{err}");
    let err = w.step_unit(&unit[..30], 3, &mut r).unwrap_err().to_string();
    assert!(err.contains("expected 36 values, got 30"), "{err}");
    assert_eq!(w.step_count(), 0);
}

#[test]
fn a_vehicle_alone_under_an_event_gets_its_whole_intensity() {
    let mut w = quiet_world(one_vehicle());
    let (x, y) = (14.3, 22.6);
    w.place_vehicle(0, x, y).unwrap();
    let mut r = [0.0];
    let info = w.step(&[0.0, 0.0], &mut r).unwrap();
    let expected = disk_sum(&w, x, y);
    assert!(expected > 0.0, "pick a spot with events");
    assert!((r[0] - expected).abs() < 1e-4, "{} vs {expected}", r[0]);
    assert!((info.team_sensing_reward - expected).abs() < 1e-4);
}

#[test]
fn two_vehicles_on_the_same_event_split_it() {
    let cfg = WorldConfig {
        num_vehicles: 2,
        ..WorldConfig::paper()
    };
    let mut w = quiet_world(cfg);
    // Find a point with a positive level, put both vehicles on it.
    let (i, j) = (0..40 * 40)
        .map(|k| (k % 40, k / 40))
        .find(|&(i, j)| i > 2 && j > 2 && i < 37 && j < 37 && level_at(&w, i, j) > 0.0)
        .unwrap();
    w.place_vehicle(0, i as f32, j as f32).unwrap();
    w.place_vehicle(1, i as f32, j as f32).unwrap();
    let mut r = [0.0; 2];
    let info = w.step(&[0.0; 4], &mut r).unwrap();
    let whole = disk_sum(&w, i as f32, j as f32);
    assert!(
        (r[0] - whole / 2.0).abs() < 1e-4 && (r[1] - whole / 2.0).abs() < 1e-4,
        "{r:?}"
    );
    assert!((info.team_sensing_reward - whole).abs() < 1e-4);
}

#[test]
fn partly_overlapping_vehicles_split_only_the_shared_points() {
    let cfg = WorldConfig {
        num_vehicles: 2,
        noise_scale: 1.0,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg).unwrap();
    w.reset(3);
    w.place_vehicle(0, 20.0, 20.0).unwrap();
    w.place_vehicle(1, 22.5, 20.0).unwrap();
    let mut r = [0.0; 2];
    let info = w.step(&[0.0; 4], &mut r).unwrap();
    let mut grid = vec![0.0; 1600];
    w.intensity_grid(&mut grid).unwrap();
    let (mut r0, mut r1, mut team) = (0.0f32, 0.0f32, 0.0f32);
    for j in 0..40 {
        for i in 0..40 {
            let tau = grid[j * 40 + i];
            let c0 = ((i as f32 - 20.0).powi(2) + (j as f32 - 20.0).powi(2)) <= 4.0;
            let c1 = ((i as f32 - 22.5).powi(2) + (j as f32 - 20.0).powi(2)) <= 4.0;
            let k = c0 as u32 + c1 as u32;
            if k > 0 {
                team += tau;
                if c0 {
                    r0 += tau / k as f32;
                }
                if c1 {
                    r1 += tau / k as f32;
                }
            }
        }
    }
    assert!(
        (r[0] - r0).abs() < 1e-4 && (r[1] - r1).abs() < 1e-4,
        "{r:?} vs {r0} {r1}"
    );
    assert!((info.team_sensing_reward - team).abs() < 1e-4);
}

#[test]
fn charging_adds_b0_capped_at_capacity_only_within_the_radius() {
    let mut w = quiet_world(one_vehicle());
    w.place_vehicle(0, 8.0, 8.5).unwrap(); // 0.5 from station (8, 8)
    w.set_battery(0, 10.0).unwrap();
    let mut r = [0.0];
    w.step(&[0.0, 0.0], &mut r).unwrap();
    assert_eq!(w.batteries()[0], 10.0 - 1.0 + 20.0);
    w.step(&[0.0, 0.0], &mut r).unwrap();
    assert_eq!(w.batteries()[0], 40.0); // 29 - 1 + 20 = 48, capped
    w.place_vehicle(0, 8.0, 9.5).unwrap(); // 1.5 away: no charge
    w.step(&[0.0, 0.0], &mut r).unwrap();
    assert_eq!(w.batteries()[0], 39.0);
}

#[test]
fn relaxed_depletion_pays_every_step_and_keeps_moving() {
    let mut w = quiet_world(one_vehicle());
    w.place_vehicle(0, 1.0, 20.0).unwrap();
    w.set_battery(0, 0.5).unwrap();
    let mut r = [0.0];
    for k in 0..3 {
        let info = w.step(&[1.0, std::f32::consts::FRAC_PI_2], &mut r).unwrap();
        assert_eq!(info.penalty_total, 40.0, "step {k}");
        assert_eq!(w.last_penalty()[0], 40.0);
        assert!((r[0] - (w.last_sensing()[0] - 40.0)).abs() < 1e-5);
    }
    assert_eq!(w.positions()[0][0], 4.0);
    assert_eq!(w.batteries()[0], 0.0, "an empty battery stays at 0");
    assert!(w.alive()[0]);
}

#[test]
fn hard_depletion_stops_the_vehicle_for_good_and_pays_once() {
    let cfg = WorldConfig {
        num_vehicles: 2,
        depletion: Depletion::Hard,
        ..WorldConfig::paper()
    };
    let mut w = quiet_world(cfg);
    w.place_vehicle(0, 1.0, 20.0).unwrap();
    w.place_vehicle(1, 30.0, 20.0).unwrap();
    w.set_battery(0, 0.5).unwrap();
    let mut r = [0.0; 2];
    let info = w
        .step(&[1.0, std::f32::consts::FRAC_PI_2, 0.0, 0.0], &mut r)
        .unwrap();
    assert_eq!(r[0], -40.0, "pays c once and senses nothing");
    assert_eq!(info.alive_vehicles, 1);
    assert!(!w.alive()[0]);
    let stopped_at = w.positions()[0];
    for _ in 0..5 {
        w.step(&[2.0, 1.0, 0.0, 0.0], &mut r).unwrap();
        assert_eq!(r[0], 0.0);
        assert_eq!(w.positions()[0], stopped_at);
    }
    let mut obs = vec![0.0; 2 * w.obs_dim()];
    w.observe(&mut obs).unwrap();
    assert!(obs[ObservationLayout::PATCH..w.obs_dim()]
        .iter()
        .all(|&v| v == 0.0));
    // Once the other one stops too, the episode terminates.
    w.set_battery(1, 0.1).unwrap();
    let info = w.step(&[0.0; 4], &mut r).unwrap();
    assert!(info.terminated);
}

#[test]
fn observation_patch_holds_exactly_the_sensed_intensities() {
    let mut w = World::new(one_vehicle()).unwrap();
    w.reset(11);
    w.place_vehicle(0, 17.4, 9.7).unwrap();
    let mut r = [0.0];
    w.step(&[0.0, 0.0], &mut r).unwrap();
    let mut obs = vec![0.0; w.obs_dim()];
    w.observe(&mut obs).unwrap();
    let patch = &obs[ObservationLayout::PATCH..];
    let scale = 4.0 + w.config().noise_scale;
    let total: f32 = patch.iter().sum::<f32>() * scale;
    assert!((total - r[0]).abs() < 1e-3, "{total} vs {}", r[0]);
    // The centre cell is the vehicle's nearest grid point (17, 10).
    let mut grid = vec![0.0; 1600];
    w.intensity_grid(&mut grid).unwrap();
    assert!((patch[12] * scale - grid[10 * 40 + 17]).abs() < 1e-5);
    // Layout: position, last action, battery, station offset.
    assert!((obs[0] - (2.0 * 17.4 / 39.0 - 1.0)).abs() < 1e-5);
    assert_eq!(&obs[2..5], &[0.0, 0.0, 1.0]);
    assert_eq!(obs[5], 39.0 / 40.0);
    // Nearest station is (8, 8): the offset in units of 8 cells, clipped.
    assert!(obs[6] == -1.0 && (obs[7] - (8.0 - 9.7) / 8.0).abs() < 1e-5);
    assert!(obs.iter().all(|v| (-1.0..=1.0).contains(v)));
}

/// The world keeps each vehicle's nearest station between steps, so the
/// observation's offset must follow every way a vehicle can move.
#[test]
fn station_offset_follows_placing_stepping_and_restoring() {
    let mut w = World::new(one_vehicle()).unwrap();
    let offset = |w: &World| [w.observations()[6], w.observations()[7]];
    w.place_vehicle(0, 9.0, 31.0).unwrap(); // near (8, 32)
    assert_eq!(offset(&w), [-1.0 / 8.0, 1.0 / 8.0]);
    let snapshot = w.snapshot();
    w.place_vehicle(0, 21.0, 19.0).unwrap(); // near (20, 20)
    assert_eq!(offset(&w), [-1.0 / 8.0, 1.0 / 8.0]);
    // Speed 2 at angle 0 moves +2 in y: (21, 21), still nearest (20, 20).
    let mut r = [0.0];
    w.step(&[2.0, 0.0], &mut r).unwrap();
    assert_eq!(offset(&w), [-1.0 / 8.0, -1.0 / 8.0]);
    // Five more: (21, 31), now nearest (32, 32).
    for _ in 0..5 {
        w.step(&[2.0, 0.0], &mut r).unwrap();
    }
    assert_eq!(w.positions()[0], [21.0, 31.0]);
    assert_eq!(offset(&w), [1.0, 1.0 / 8.0]);
    w.restore(&snapshot).unwrap();
    assert_eq!(offset(&w), [-1.0 / 8.0, 1.0 / 8.0]);
    w.reset(3);
    let [x, y] = w.positions()[0];
    let mut fresh = World::new(one_vehicle()).unwrap();
    fresh.place_vehicle(0, x, y).unwrap();
    assert_eq!(offset(&w), offset(&fresh));
}

#[test]
fn station_offset_scale_zero_divides_by_the_map_side_as_in_v0() {
    let mut w = World::new(WorldConfig {
        station_offset_cells: 0.0,
        ..one_vehicle()
    })
    .unwrap();
    w.place_vehicle(0, 17.4, 9.7).unwrap();
    let o = w.observations();
    assert!((o[6] - (8.0 - 17.4) / 39.0).abs() < 1e-5 && (o[7] - (8.0 - 9.7) / 39.0).abs() < 1e-5);
}

#[test]
fn share_patch_divides_each_event_among_the_vehicles_covering_it() {
    let two = WorldConfig {
        num_vehicles: 2,
        ..one_vehicle()
    };
    let observe = |patch_values| {
        let mut w = World::new(WorldConfig {
            patch_values,
            ..two.clone()
        })
        .unwrap();
        w.reset(3);
        // Vehicle 1 sits one cell east of vehicle 0: they share part of the disk.
        w.place_vehicle(0, 17.0, 10.0).unwrap();
        w.place_vehicle(1, 18.0, 10.0).unwrap();
        let mut r = [0.0; 2];
        w.step(&[0.0; 4], &mut r).unwrap();
        (w.observations()[..w.obs_dim()].to_vec(), r[0])
    };
    let (share, reward) = observe(env_core::PatchValues::Share);
    let (full, _) = observe(env_core::PatchValues::Intensity);
    let p = ObservationLayout::PATCH;
    // The centre (17, 10) and its east neighbour are covered twice, the far
    // west cell (15, 10) once.
    assert!((share[p + 12] - full[p + 12] / 2.0).abs() < 1e-6);
    assert!((share[p + 13] - full[p + 13] / 2.0).abs() < 1e-6);
    assert_eq!(share[p + 10], full[p + 10]);
    // The shares add up to the reward, exactly the terms of eq. 7.
    let scale = 4.0 + two.noise_scale;
    let total: f32 = share[p..].iter().sum::<f32>() * scale;
    assert!((total - reward).abs() < 1e-3, "{total} vs {reward}");
}

#[test]
fn observation_patch_is_zero_outside_the_map() {
    let mut w = quiet_world(one_vehicle());
    w.place_vehicle(0, 0.0, 0.0).unwrap();
    let mut obs = vec![0.0; w.obs_dim()];
    w.observe(&mut obs).unwrap();
    let patch = &obs[ObservationLayout::PATCH..];
    // Rows dy < 0 and columns dx < 0 lie outside the map.
    for dj in 0..5 {
        for di in 0..5 {
            if dj < 2 || di < 2 {
                assert_eq!(patch[dj * 5 + di], 0.0);
            }
        }
    }
}

#[test]
fn hour_advances_every_steps_per_hour_and_wraps() {
    let cfg = WorldConfig {
        start_hour: env_core::StartHour::Fixed(23),
        steps_per_hour: 3,
        num_vehicles: 1,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg).unwrap();
    let mut r = [0.0];
    let mut hours = vec![w.hour()];
    for _ in 0..6 {
        hours.push(w.step(&[0.0, 0.0], &mut r).unwrap().hour);
    }
    assert_eq!(hours, vec![23, 23, 23, 0, 0, 0, 1]);
}

#[test]
fn episode_truncates_at_episode_steps() {
    let cfg = WorldConfig {
        episode_steps: 3,
        num_vehicles: 1,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg).unwrap();
    let mut r = [0.0];
    let flags: Vec<bool> = (0..3)
        .map(|_| w.step(&[0.0, 0.0], &mut r).unwrap().truncated)
        .collect();
    assert_eq!(flags, vec![false, false, true]);
}

#[test]
fn noise_is_fresh_every_step_and_within_zero_one() {
    let mut w = World::new(WorldConfig {
        start_hour: env_core::StartHour::Fixed(3),
        ..WorldConfig::paper()
    })
    .unwrap();
    let mut a = vec![0.0; 1600];
    let mut b = vec![0.0; 1600];
    w.intensity_grid(&mut a).unwrap();
    let mut r = vec![0.0; 12];
    w.step(&[0.0; 24], &mut r).unwrap();
    w.intensity_grid(&mut b).unwrap();
    assert_ne!(a, b);
    for (k, &tau) in a.iter().enumerate() {
        let level = w.map().hour_levels(3)[k] as f32;
        assert!(tau >= level && tau < level + 1.0);
    }
}

#[test]
fn messages_mean_over_all_vehicles_by_default() {
    let cfg = WorldConfig {
        num_vehicles: 3,
        ..WorldConfig::paper()
    };
    let w = World::new(cfg).unwrap();
    let msgs = [1.0, 0.0, 2.0, 0.0, 3.0, 6.0];
    let mut out = [0.0; 6];
    w.aggregate_messages(&msgs, 2, &mut out).unwrap();
    assert_eq!(out, [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]);
    let err = w
        .aggregate_messages(&[f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], 2, &mut out)
        .unwrap_err();
    assert!(err.to_string().contains("vehicle 0"), "{err}");
}

/// Three vehicles with a reception range of 5 and message loss `dropout`:
/// 0 and 1 are 3 apart, 2 is far from both.
fn two_neighbours_and_a_loner(dropout: f32) -> World {
    let mut cfg = WorldConfig {
        num_vehicles: 3,
        ..WorldConfig::paper()
    };
    cfg.comm.receivers = env_core::Receivers::Range;
    cfg.comm.range = 5.0;
    cfg.comm.dropout = dropout;
    let mut w = World::new(cfg).unwrap();
    w.reset(1);
    w.place_vehicle(0, 10.0, 10.0).unwrap();
    w.place_vehicle(1, 13.0, 10.0).unwrap();
    w.place_vehicle(2, 30.0, 30.0).unwrap();
    w
}

#[test]
fn messages_in_range_mode_reach_only_neighbours() {
    let w = two_neighbours_and_a_loner(0.0);
    let mut out = [0.0; 3];
    w.aggregate_messages(&[1.0, 3.0, 8.0], 1, &mut out).unwrap();
    assert_eq!(out, [2.0, 2.0, 8.0]);
}

#[test]
fn message_dropout_loses_about_the_configured_share() {
    let mut cfg = WorldConfig {
        num_vehicles: 40,
        ..WorldConfig::paper()
    };
    cfg.comm.dropout = 0.3;
    let mut w = World::new(cfg).unwrap();
    // Each receiver gets its own 0 plus ones from the others it hears.
    let mut msgs = vec![1.0f32; 40];
    let mut heard = 0.0f64;
    let mut r = vec![0.0; 40];
    for _ in 0..20 {
        for i in 0..40 {
            msgs.fill(1.0);
            msgs[i] = 0.0;
            let mut out = vec![0.0; 40];
            w.aggregate_messages(&msgs, 1, &mut out).unwrap();
            // out[i] = k / (k + 1) where k others were heard.
            let k = out[i] / (1.0 - out[i]);
            heard += k as f64;
        }
        w.step(&vec![0.0; 80], &mut r).unwrap();
    }
    let share = heard / (20.0 * 40.0 * 39.0);
    assert!((share - 0.7).abs() < 0.03, "heard {share}");
}

/// What `aggregate_messages_weighted` tells a learner at the world's
/// current step, per receiver: self weight, sampled sender, its direction.
fn learner_view(w: &World) -> (Vec<f32>, Vec<u32>, Vec<f32>) {
    let n = w.num_vehicles();
    let (mut weight, mut sender, mut direction) = (vec![0.0; n], vec![0u32; n], vec![0.0; 2 * n]);
    let mut out = vec![0.0; n * w.received_dim(1)];
    let view = LearnerView {
        self_weight: &mut weight,
        sampled_sender: &mut sender,
        sampled_direction: &mut direction,
    };
    w.aggregate_messages_weighted(&vec![0.0; n], 1, &mut out, view)
        .unwrap();
    (weight, sender, direction)
}

/// Draws of `sampled_sender` for every receiver over `steps` steps: counts
/// `[receiver][sender]`, and whether each draw was a sender the receiver heard
/// (its self weight is 1 / heard, so a message of 1 from the drawn sender and
/// 0 from all others gives an aggregate of exactly the self weight).
fn sender_draws(w: &mut World, steps: usize) -> (Vec<Vec<u32>>, bool) {
    let n = w.num_vehicles();
    let mut counts = vec![vec![0u32; n]; n];
    let mut all_heard = true;
    let mut r = vec![0.0; n];
    for _ in 0..steps {
        let (weight, sender, _) = learner_view(w);
        for (i, &j) in sender.iter().enumerate() {
            counts[i][j as usize] += 1;
            let mut msgs = vec![0.0; n];
            msgs[j as usize] = 1.0;
            let mut heard = vec![0.0; n];
            w.aggregate_messages(&msgs, 1, &mut heard).unwrap();
            all_heard &= heard[i] == weight[i];
        }
        w.step(&vec![0.0; 2 * n], &mut r).unwrap();
    }
    (counts, all_heard)
}

#[test]
fn sampled_senders_are_uniform_over_everyone_when_all_hear_all() {
    let cfg = WorldConfig {
        num_vehicles: 4,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg).unwrap();
    w.reset(5);
    let (counts, all_heard) = sender_draws(&mut w, 2000);
    assert!(all_heard);
    for row in &counts {
        for &c in row {
            // 500 expected per pair; 5 standard deviations is about 97.
            assert!((c as i64 - 500).abs() < 100, "{counts:?}");
        }
    }
}

#[test]
fn sampled_senders_are_only_ones_the_receiver_heard() {
    let mut w = two_neighbours_and_a_loner(0.2);
    // Standing still: the same neighbours at every step.
    let (counts, all_heard) = sender_draws(&mut w, 400);
    assert!(
        all_heard,
        "a sampled sender was one the receiver did not hear"
    );
    assert_eq!(counts[2], [0, 0, 400], "vehicle 2 hears only itself");
    // Vehicles 0 and 1 hear each other 80% of the time: the other is drawn
    // with probability 0.8 * 1/2 = 0.4.
    for (i, other) in [(0, 1), (1, 0)] {
        let share = counts[i][other] as f64 / 400.0;
        assert!((share - 0.4).abs() < 0.1, "{counts:?}");
    }
}

/// A `paper` world of `n` vehicles with the directional aggregation, reset.
fn directional_world(n: usize, seed: u64) -> World {
    let mut cfg = WorldConfig {
        num_vehicles: n,
        ..WorldConfig::paper()
    };
    cfg.comm.aggregation = Aggregation::Directional;
    let mut w = World::new(cfg).unwrap();
    w.reset(seed);
    w
}

#[test]
fn directional_aggregates_weigh_each_message_by_the_direction_to_its_sender() {
    let mut w = directional_world(3, 1);
    w.place_vehicle(0, 10.0, 10.0).unwrap();
    w.place_vehicle(1, 14.0, 10.0).unwrap(); // 4 east of vehicle 0
    w.place_vehicle(2, 10.0, 10.5).unwrap(); // 0.5 south: weighted by 0.5, not 1
    assert_eq!(w.received_dim(1), 3);
    let mut out = [0.0; 9];
    w.aggregate_messages(&[3.0, 6.0, 9.0], 1, &mut out).unwrap();
    // Vehicle 0: mean 6, x-weighted (0 + 6 * 1 + 9 * 0) / 3, y-weighted 9 * 0.5 / 3.
    assert_eq!(&out[..3], &[6.0, 2.0, 1.5]);
    // Vehicle 1 hears 0 and 2 from the west: x weights -1 and -4 / |(-4, 0.5)|.
    let west2 = -4.0 / (16.25f32).sqrt();
    assert!(
        (out[4] - (-3.0 + 9.0 * west2) / 3.0).abs() < 1e-6,
        "{out:?}"
    );
    // The mean block is the plain mean, the same for everyone.
    assert_eq!([out[0], out[3], out[6]], [6.0, 6.0, 6.0]);
    // A plain-length output is refused by name.
    let err = w
        .aggregate_messages(&[3.0, 6.0, 9.0], 1, &mut [0.0; 3])
        .unwrap_err();
    assert!(err.to_string().contains("aggregated messages"), "{err}");
}

#[test]
fn a_sampled_senders_direction_is_its_weight_in_the_directional_blocks() {
    let n = 5;
    let w = directional_world(n, 4);
    let (weight, sender, direction) = learner_view(&w);
    for i in 0..n {
        // A message of 1 from the sampled sender alone: m_g = w (1, x, y).
        let mut msgs = vec![0.0; n];
        msgs[sender[i] as usize] = 1.0;
        let mut heard = vec![0.0; 3 * n];
        w.aggregate_messages(&msgs, 1, &mut heard).unwrap();
        let expected = [
            weight[i],
            weight[i] * direction[2 * i],
            weight[i] * direction[2 * i + 1],
        ];
        for (got, want) in heard[3 * i..3 * i + 3].iter().zip(expected) {
            assert!(
                (got - want).abs() < 1e-6,
                "vehicle {i}: {heard:?} {expected:?}"
            );
        }
    }
}

/// A `paper` world of `n` vehicles with the attention aggregate of
/// attention_dim 1 (messages: query, signature, then values), reset.
fn attention_world(n: usize, seed: u64) -> World {
    let mut cfg = WorldConfig {
        num_vehicles: n,
        ..WorldConfig::paper()
    };
    cfg.comm.aggregation = Aggregation::Attention;
    cfg.comm.attention_dim = 1;
    let mut w = World::new(cfg).unwrap();
    w.reset(seed);
    w
}

#[test]
fn attention_aggregates_are_the_softmax_of_query_times_signature_over_the_values() {
    let w = attention_world(3, 1);
    assert_eq!(w.received_dim(4), 2);
    // (query, signature, value, value) per vehicle.
    let msgs = [
        1.0, 0.0, 10.0, 1.0, 0.5, 2.0, 20.0, 2.0, -1.0, 1.0, 30.0, 3.0,
    ];
    let mut out = [0.0; 6];
    w.aggregate_messages(&msgs, 4, &mut out).unwrap();
    for i in 0..3 {
        // Scores q_i * s_j (d = 1), in a softmax over all three senders.
        let scores: Vec<f32> = (0..3).map(|j| msgs[4 * i] * msgs[4 * j + 1]).collect();
        let total: f32 = scores.iter().map(|s| s.exp()).sum();
        for c in 0..2 {
            let want: f32 = (0..3)
                .map(|j| scores[j].exp() / total * msgs[4 * j + 2 + c])
                .sum();
            assert!((out[2 * i + c] - want).abs() < 1e-4, "vehicle {i}: {out:?}");
        }
    }
    // A query of 0 listens to everyone alike: the plain mean of the values.
    let mut flat = msgs;
    flat[0] = 0.0;
    w.aggregate_messages(&flat, 4, &mut out).unwrap();
    assert!(
        (out[0] - 20.0).abs() < 1e-4 && (out[1] - 2.0).abs() < 1e-5,
        "{out:?}"
    );
    // Huge scores do not overflow the softmax.
    flat[0] = 1e30;
    w.aggregate_messages(&flat, 4, &mut out).unwrap();
    assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
    // Messages too short for a query, a signature and a value are refused.
    let err = w
        .aggregate_messages(&[0.0; 6], 2, &mut [0.0; 0])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("comm.attention_dim") && err.contains("length 2"),
        "{err}"
    );
}

#[test]
fn attention_draws_senders_in_proportion_to_their_weights() {
    let n = 4;
    let mut w = attention_world(n, 2);
    // Receiver i's query is i; sender j's signature j / 2: higher receivers
    // listen more to higher senders.
    let msgs: Vec<f32> = (0..n)
        .flat_map(|j| [j as f32, 0.5 * j as f32, 1.0])
        .collect();
    let weights = |i: usize| -> Vec<f64> {
        let s: Vec<f64> = (0..n).map(|j| (i as f64 * 0.5 * j as f64).exp()).collect();
        let t: f64 = s.iter().sum();
        s.iter().map(|x| x / t).collect()
    };
    let steps = 4000;
    let mut counts = vec![vec![0u32; n]; n];
    let (mut weight, mut sender, mut direction) = (vec![0.0; n], vec![0u32; n], vec![0.0; 2 * n]);
    let mut out = vec![0.0; n];
    for _ in 0..steps {
        let view = LearnerView {
            self_weight: &mut weight,
            sampled_sender: &mut sender,
            sampled_direction: &mut direction,
        };
        w.aggregate_messages_weighted(&msgs, 3, &mut out, view)
            .unwrap();
        for (i, &j) in sender.iter().enumerate() {
            counts[i][j as usize] += 1;
            assert!(
                (weight[i] as f64 - weights(i)[i]).abs() < 1e-5,
                "self weight of {i}"
            );
        }
        assert!(direction.iter().all(|&d| d == 0.0));
        w.step(&vec![0.5; 2 * n], &mut vec![0.0; n]).unwrap();
    }
    for (i, row) in counts.iter().enumerate() {
        for (j, &c) in row.iter().enumerate() {
            let share = c as f64 / steps as f64;
            assert!(
                (share - weights(i)[j]).abs() < 0.03,
                "receiver {i}: {row:?} against {:?}",
                weights(i)
            );
        }
    }
}

#[test]
fn restoring_a_snapshot_checks_every_vehicle_field_and_names_the_bad_one() {
    let mut w = World::new(WorldConfig::paper()).unwrap();
    w.reset(2);
    let good = w.snapshot();
    // Regression: batteries of 1e30 or -1e6 restored without complaint.
    for bad in [1e30f32, -1e6, f32::NAN] {
        let mut s = good.clone();
        s.batteries[3] = bad;
        let err = w.restore(&s).unwrap_err().to_string();
        assert!(
            err.contains("snapshot batteries")
                && err.contains("vehicle 3")
                && err.contains("[0, 40]"),
            "{bad}: {err}"
        );
    }
    // Regression: a short list said "expected 12 values, got 12".
    let mut s = good.clone();
    s.batteries.pop();
    let err = w.restore(&s).unwrap_err().to_string();
    assert!(
        err.contains("snapshot batteries") && err.contains("12") && err.contains("11"),
        "{err}"
    );
    let mut s = good.clone();
    s.positions[0] = [-3.0, 5.0];
    let err = w.restore(&s).unwrap_err().to_string();
    assert!(
        err.contains("snapshot positions") && err.contains("vehicle 0"),
        "{err}"
    );
    let mut s = good.clone();
    s.last_actions[1] = [7.0, 0.0];
    let err = w.restore(&s).unwrap_err().to_string();
    assert!(
        err.contains("snapshot last_actions") && err.contains("vehicle 1"),
        "{err}"
    );
    // A failed restore leaves the world as it was, and a good snapshot restores.
    assert_eq!(w.snapshot(), good);
    w.restore(&good).unwrap();
}
