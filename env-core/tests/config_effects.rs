//! Every config field changes what the world does, and the real street
//! graph builds a sensible map. Needs `shared/data/vienna_street_edges.csv`
//! beside the repository (or `CONCOMM_DATA_DIR` pointing at its folder).

mod common;

use std::path::PathBuf;

use env_core::{EventMap, MapSource, StartHour, World, WorldConfig};

fn vienna_csv() -> PathBuf {
    let dir = std::env::var("CONCOMM_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    let path = dir.join("vienna_street_edges.csv");
    assert!(
        path.exists(),
        "{} not found: these tests need the shared data folder (set CONCOMM_DATA_DIR)",
        path.display()
    );
    path
}

/// A rollout that exercises charging, depletion, messages and the clock.
fn trace(cfg: &WorldConfig) -> Vec<u32> {
    let mut w = World::new(cfg.clone()).unwrap();
    w.reset(4);
    let n = w.num_vehicles();
    w.place_vehicle(0, 20.0, 21.5).unwrap(); // 1.5 from station (20, 20)
    w.set_battery(0, 5.0).unwrap();
    let mut rewards = vec![0.0; n];
    let mut obs = vec![0.0; n * w.obs_dim()];
    // Six values per message: with the attention aggregate's default
    // attention_dim 2, a query and a signature from the position, its
    // coordinates as the value.
    const K: usize = 6;
    let mut agg = vec![0.0; n * w.received_dim(K)];
    let mut out = Vec::new();
    for t in 0..60 {
        let mut actions = common::actions_for(t, n, 2.0);
        actions[0] = 0.0;
        let msgs: Vec<f32> = w
            .positions()
            .iter()
            .flat_map(|p| [0.1 * p[0], 0.1 * p[1], 0.1 * p[1], 0.1 * p[0], p[0], p[1]])
            .collect();
        w.aggregate_messages(&msgs, K, &mut agg).unwrap();
        let info = w.step(&actions, &mut rewards).unwrap();
        w.observe(&mut obs).unwrap();
        out.extend(
            rewards
                .iter()
                .chain(&obs)
                .chain(&agg)
                .chain(w.batteries())
                .map(|v| v.to_bits()),
        );
        out.extend([
            info.hour,
            info.truncated as u32,
            info.alive_vehicles,
            info.team_sensing_reward.to_bits(),
        ]);
    }
    // What unit-box actions (the Python action space) become.
    for u in [[0.3f32, -0.6], [-0.9, 0.2]] {
        let p = env_core::action::unit_to_physical(u, cfg);
        out.extend(p.map(f32::to_bits));
    }
    let mut grid = vec![0.0; cfg.width * cfg.height];
    w.intensity_grid(&mut grid).unwrap();
    out.extend(grid.iter().map(|v| v.to_bits()));
    out.extend(
        w.map()
            .stations
            .iter()
            .flat_map(|s| [s[0].to_bits(), s[1].to_bits()]),
    );
    out
}

#[test]
fn every_config_field_has_an_effect() {
    let csv = vienna_csv();
    let mut base = WorldConfig::paper();
    base.start_hour = StartHour::Fixed(8);
    let mut street = base.clone();
    street.map.source = MapSource::StreetGraph;
    street.map.path = csv.display().to_string();
    let mut ranged = base.clone();
    ranged.comm.receivers = env_core::Receivers::Range;
    let mut attentive = base.clone();
    attentive.comm.aggregation = env_core::Aggregation::Attention;

    let subset = std::env::temp_dir().join(format!("vienna-subset-{}.csv", std::process::id()));
    let text = std::fs::read_to_string(&csv).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(k, _)| k % 3 != 1)
        .map(|(_, l)| l)
        .collect();
    std::fs::write(&subset, kept.join("\n")).unwrap();

    // (base, key, new value)
    let cases: Vec<(&WorldConfig, &str, String)> = vec![
        (&base, "width", "41".into()),
        (&base, "height", "39".into()),
        (&base, "num_vehicles", "13".into()),
        (&base, "max_speed", "1.0".into()),
        (&base, "sensing_radius", "3.0".into()),
        (&base, "battery_capacity", "30.0".into()),
        (&base, "battery_per_speed", "2.0".into()),
        (&base, "battery_idle", "2.0".into()),
        (&base, "charge_amount", "3.0".into()),
        (&base, "charge_radius", "2.0".into()),
        (&base, "depletion_penalty", "10.0".into()),
        (&base, "depletion", "\"hard\"".into()),
        (&base, "noise_scale", "0.5".into()),
        (&base, "steps_per_hour", "1".into()),
        (&base, "start_hour", "17".into()),
        (&base, "episode_steps", "10".into()),
        (&base, "stations", "[[20.0, 20.0], [1.0, 1.0]]".into()),
        (&base, "random_stations", "3".into()),
        (&base, "map.source", "\"street_graph\"".into()),
        (&base, "map.seed", "5".into()),
        (&base, "map.centres", "3".into()),
        (
            &base,
            "map.hourly_profile",
            format!("[{}]", vec!["1.0"; 24].join(",")),
        ),
        (&street, "map.path", format!("\"{}\"", subset.display())),
        (&street, "map.centre_lat", "48.2".into()),
        (&street, "map.centre_lon", "16.36".into()),
        (&street, "map.side_km", "8.0".into()),
        (&street, "map.weight_local", "0.2".into()),
        (&street, "map.weight_main", "10.0".into()),
        (&street, "map.weight_federal", "1.0".into()),
        (&base, "comm.receivers", "\"range\"".into()),
        (&ranged, "comm.range", "3.0".into()),
        (&base, "comm.dropout", "0.5".into()),
        (&base, "comm.aggregation", "\"directional\"".into()),
        (&base, "comm.aggregation", "\"attention\"".into()),
        (&attentive, "comm.attention_dim", "1".into()),
        (&base, "action_mapping", "\"polar\"".into()),
        (&base, "action_deadzone", "0.5".into()),
        (&base, "station_offset_cells", "3.0".into()),
        (&base, "patch_values", "\"intensity\"".into()),
        (&base, "position_features", "2".into()),
        (&base, "agent_id", "true".into()),
        (&base, "hour_features", "true".into()),
        (&base, "battery_slack", "true".into()),
        (&base, "seen_map", "4".into()),
        (&base, "recent_path", "2".into()),
        (&base, "shield", "\"reserve\"".into()),
    ];
    let mut tested: Vec<String> = cases.iter().map(|c| c.1.to_string()).collect();
    tested.sort();
    tested.dedup();
    assert_eq!(
        tested,
        WorldConfig::keys(),
        "every config key needs a case here"
    );
    for (cfg, key, value) in &cases {
        let mut changed = (*cfg).clone();
        if *key == "map.source" {
            // A source that reads a file comes with its path (a path with the
            // procedural source is refused).
            let path = format!("\"{}\"", csv.display());
            changed.set_all(&[("map.source", value.as_str()), ("map.path", path.as_str())])
        } else {
            changed.set(key, value)
        }
        .unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_ne!(
            trace(cfg),
            trace(&changed),
            "changing `{key}` to {value} had no effect"
        );
    }
    std::fs::remove_file(&subset).ok();
}

#[test]
fn vienna_street_graph_builds_the_papers_box() {
    let mut cfg = WorldConfig::paper();
    cfg.map.source = MapSource::StreetGraph;
    cfg.map.path = vienna_csv().display().to_string();
    let map = EventMap::build(&cfg).unwrap();
    let peak = map.hour_levels(17);
    let empty = peak.iter().filter(|&&l| l == 0).count();
    // The data README: roughly 330 of 1600 cells hold no street.
    assert!((250..=420).contains(&empty), "{empty} empty cells");
    for level in 1..=4u8 {
        let count = peak.iter().filter(|&&l| l == level).count();
        let quarter = (1600 - empty) / 4;
        assert!(
            count.abs_diff(quarter) <= quarter / 5,
            "level {level}: {count} cells"
        );
    }
    // The south strip of the box lies outside the city: no streets there.
    assert!(
        peak[..40].iter().all(|&l| l == 0),
        "southern row should be empty"
    );
}

#[test]
fn missing_street_graph_file_is_a_clear_error() {
    let mut cfg = WorldConfig::paper();
    cfg.map.source = MapSource::StreetGraph;
    cfg.map.path = "/no/such/edges.csv".into();
    let err = World::new(cfg).unwrap_err().to_string();
    assert!(
        err.contains("could not read street graph") && err.contains("/no/such/edges.csv"),
        "{err}"
    );
}
