//! The battery shield's guarantee (`world.shield = "reserve"`,
//! env_core::shield): over random maps, station layouts, battery settings
//! and random or adversarial moves, no vehicle ever has a depletion event;
//! a world the guarantee cannot cover is refused when it is built.

use env_core::rng::SplitMix64;
use env_core::{Shield, World, WorldConfig};

/// Steps per case: random cases run until a million vehicle-steps.
const STEPS: usize = 1_800;

#[derive(Clone, Copy, Debug)]
enum Mover {
    /// Uniform speed and angle.
    Random,
    /// Full speed straight away from the nearest station: the move that
    /// strands a vehicle soonest.
    AwayFromStation,
    /// Full speed, always north (into the map's edge, then along it).
    North,
}

fn moves(w: &World, mover: Mover, t: usize, out: &mut [f32]) {
    let c = w.config();
    for (v, p) in w.positions().iter().enumerate() {
        let (speed, angle) = match mover {
            Mover::Random => {
                let u = env_core::rng::counter_uniform(v as u64 ^ 0x5eed, t as u64);
                let a = env_core::rng::counter_uniform(v as u64 ^ 0xa91e, t as u64);
                (u * c.max_speed * 1.5, a * 20.0 - 10.0)
            }
            Mover::AwayFromStation => {
                let (s, _) = w.map().nearest_station(*p).unwrap();
                let st = w.map().stations[s];
                let (dx, dy) = (p[0] - st[0], p[1] - st[1]);
                (c.max_speed, dx.atan2(dy))
            }
            Mover::North => (c.max_speed, 0.0),
        };
        out[2 * v] = speed;
        out[2 * v + 1] = angle;
    }
}

/// Random settings from `rng`: map seed and size, vehicles, stations,
/// battery and speed.
fn random_config(rng: &mut SplitMix64) -> WorldConfig {
    let mut pick = |lo: f64, hi: f64| rng.range(lo, hi);
    let idle = pick(0.0, 2.0) as f32;
    let mut cfg = WorldConfig {
        width: pick(12.0, 48.0) as usize,
        height: pick(12.0, 48.0) as usize,
        num_vehicles: pick(1.0, 13.0) as usize,
        random_stations: pick(1.0, 7.0) as usize,
        battery_capacity: pick(20.0, 60.0) as f32,
        battery_per_speed: pick(0.5, 3.0) as f32,
        battery_idle: idle,
        charge_amount: idle + pick(0.0, 8.0) as f32,
        max_speed: pick(0.5, 3.0) as f32,
        shield: Shield::Reserve,
        episode_steps: STEPS as u32,
        ..WorldConfig::paper()
    };
    cfg.map.seed = pick(0.0, 1e6) as u64;
    cfg
}

#[test]
fn no_vehicle_ever_runs_dry_behind_the_shield() {
    let mut rng = SplitMix64::new(2026);
    let movers = [Mover::Random, Mover::AwayFromStation, Mover::North];
    let (mut vehicle_steps, mut cases, mut refused, mut replaced) =
        (0usize, 0usize, 0usize, 0usize);
    while vehicle_steps < 1_000_000 {
        let cfg = random_config(&mut rng);
        let mut w = match World::new(cfg.clone()) {
            Ok(w) => w,
            // The guarantee cannot cover this map: refused by name, not run.
            Err(e) => {
                assert!(e.to_string().contains("shield"), "{e}");
                refused += 1;
                continue;
            }
        };
        let mover = movers[cases % movers.len()];
        w.reset(rng.next_u64());
        let n = cfg.num_vehicles;
        let (mut actions, mut rewards) = (vec![0.0; 2 * n], vec![0.0; n]);
        for t in 0..STEPS {
            moves(&w, mover, t, &mut actions);
            w.step(&actions, &mut rewards).unwrap();
            assert!(
                w.last_cost().iter().all(|&c| c == 0.0),
                "case {cases} ({mover:?}, {cfg:?}) step {t}: batteries {:?}",
                w.batteries()
            );
            replaced += w.last_shielded().iter().filter(|&&s| s).count();
        }
        vehicle_steps += n * STEPS;
        cases += 1;
    }
    eprintln!("{vehicle_steps} vehicle-steps in {cases} cases ({refused} refused), {replaced} moves replaced");
    assert!(
        cases >= 30 && replaced > 0,
        "{cases} cases, {refused} refused, {replaced} moves replaced"
    );
}

#[test]
fn without_the_shield_the_same_moves_do_run_vehicles_dry() {
    // The control: the adversarial mover is a real test of the shield.
    let mut w = World::new(WorldConfig::paper()).unwrap();
    let n = w.num_vehicles();
    let (mut actions, mut rewards) = (vec![0.0; 2 * n], vec![0.0; n]);
    let mut events = 0.0;
    for t in 0..200 {
        moves(&w, Mover::AwayFromStation, t, &mut actions);
        w.step(&actions, &mut rewards).unwrap();
        events += w.last_cost().iter().sum::<f32>();
    }
    assert!(events > 100.0, "{events} depletion events");
    assert!(w.last_shielded().iter().all(|&s| !s));
}

#[test]
fn the_shield_replaces_moves_only_when_they_would_strand_a_vehicle() {
    let cfg = WorldConfig {
        shield: Shield::Reserve,
        ..WorldConfig::paper()
    };
    let mut w = World::new(cfg).unwrap();
    let n = w.num_vehicles();
    let (mut actions, mut rewards) = (vec![0.0; 2 * n], vec![0.0; n]);
    moves(&w, Mover::AwayFromStation, 0, &mut actions);
    w.step(&actions, &mut rewards).unwrap();
    assert!(
        w.last_shielded().iter().all(|&s| !s),
        "full batteries: every move is free"
    );
    let mut replaced = 0;
    for t in 1..200 {
        moves(&w, Mover::AwayFromStation, t, &mut actions);
        w.step(&actions, &mut rewards).unwrap();
        replaced += w.last_shielded().iter().filter(|&&s| s).count();
    }
    assert!(replaced > 0);
}

#[test]
fn a_shield_that_cannot_keep_its_promise_is_refused() {
    let cfg = WorldConfig {
        shield: Shield::Reserve,
        charge_amount: 0.5,
        battery_idle: 1.0,
        ..WorldConfig::paper()
    };
    let err = World::new(cfg).unwrap_err().to_string();
    assert!(err.contains("charge_amount >= battery_idle"), "{err}");
    let far = WorldConfig {
        shield: Shield::Reserve,
        stations: vec![[0.0, 0.0]],
        ..WorldConfig::paper()
    };
    let err = World::new(far).unwrap_err().to_string();
    assert!(
        err.contains("cannot keep a vehicle near") && err.contains("battery_capacity"),
        "{err}"
    );
}
