//! Helpers of the learner tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use env_core::{EventMap, WorldConfig};
use learners::train::Trainer;
use learners::{Algo, TrainConfig};

/// A fresh temporary folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("learners-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 10 x 10 world with 2 vehicles, a station inside one bright
/// event region (level 4 in the north-east corner, 0 elsewhere), saved as a
/// map file in `dir`.
pub fn tiny_world(dir: &Path) -> WorldConfig {
    let mut world = WorldConfig {
        width: 10,
        height: 10,
        num_vehicles: 2,
        stations: vec![[7.5, 7.5]],
        charge_radius: 2.5,
        episode_steps: 100,
        ..WorldConfig::paper()
    };
    let base = EventMap::build(&world).unwrap();
    let mut levels = vec![0u8; 24 * 100];
    for h in 0..24 {
        for j in 6..10 {
            for i in 6..10 {
                levels[h * 100 + j * 10 + i] = 4;
            }
        }
    }
    let map = EventMap {
        levels,
        provenance: "tiny test map: one bright corner".into(),
        ..base
    };
    let path = dir.join("tiny_map.json");
    map.save(&path).unwrap();
    world.map.source = env_core::MapSource::File;
    world.map.path = path.display().to_string();
    world
}

/// A small, fast training config on the tiny world.
pub fn tiny_config(dir: &Path, algo: Algo, steps: u64) -> TrainConfig {
    TrainConfig {
        algo,
        total_steps: steps,
        batch_size: 64,
        replay_capacity: 20_000,
        warmup_steps: 200,
        eval_every: 500,
        eval_seeds: vec![1, 2],
        eval_steps: 100,
        checkpoint_every: 0,
        actor_lr: 1e-3,
        comm_lr: 1e-3,
        world: tiny_world(dir),
        ..TrainConfig::default()
    }
}

/// A run of 180 steps straight through, and the same run stopped at 120 and
/// resumed from its checkpoint to 180, both from `cfg(steps)`.
pub fn full_and_resumed(dir: &Path, cfg: impl Fn(u64) -> TrainConfig) -> (Trainer, Trainer) {
    let (full_dir, part_dir) = (dir.join("full"), dir.join("part"));
    let mut full = Trainer::new(cfg(180)).unwrap();
    full.run(Some(&full_dir), false).unwrap();
    let mut part = Trainer::new(cfg(120)).unwrap();
    part.run(Some(&part_dir), false).unwrap();
    drop(part);
    let mut resumed = Trainer::resume(&part_dir).unwrap();
    resumed.state.cfg.total_steps = 180;
    resumed.run(Some(&part_dir), false).unwrap();
    (full, resumed)
}

/// Every network weight of a run, as bits, in checkpoint order.
pub fn weight_bits(t: &Trainer) -> Vec<u32> {
    t.state
        .agent
        .nets
        .named()
        .iter()
        .flat_map(|(_, p)| {
            (0..p.tensor_count())
                .flat_map(|k| p.tensor(k).iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        })
        .collect()
}
