//! Throughput of `World::step` (with observations) and `VecWorld::step_into`
//! on the `paper` and `scale` scenarios, reported as agent-steps per second
//! (criterion's "elements").

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use env_core::{VecStepBuffers, VecWorld, World, WorldConfig};

fn actions(n: usize, t: u64) -> Vec<f32> {
    (0..n)
        .flat_map(|v| {
            let h = env_core::rng::mix64((t << 16) ^ v as u64);
            [
                (h & 0xff) as f32 / 128.0,
                ((h >> 8) & 0xffff) as f32 / 10000.0,
            ]
        })
        .collect()
}

fn world_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("World::step+observe");
    for name in ["paper", "scale"] {
        let cfg = WorldConfig::scenario(name).unwrap();
        let mut world = World::new(cfg).unwrap();
        let n = world.num_vehicles();
        let batch: Vec<Vec<f32>> = (0..64).map(|t| actions(n, t)).collect();
        let mut rewards = vec![0.0; n];
        let mut obs = vec![0.0; n * world.obs_dim()];
        group.throughput(Throughput::Elements(n as u64));
        let mut t = 0usize;
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                t += 1;
                let info = world.step(&batch[t % 64], &mut rewards).unwrap();
                world.observe(&mut obs).unwrap();
                if info.truncated {
                    world.reset(t as u64);
                }
            })
        });
    }
    group.finish();
}

fn vec_world_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("VecWorld::step_into");
    for name in ["paper", "scale"] {
        for threads in [1usize, 2] {
            let m = 64;
            let cfg = WorldConfig::scenario(name).unwrap();
            let n = cfg.num_vehicles;
            let mut vw = VecWorld::new(cfg, m, Some(threads)).unwrap();
            let mut out = VecStepBuffers::new(&vw);
            vw.reset(0, &mut out.observations).unwrap();
            let batch: Vec<Vec<f32>> = (0..16).map(|t| actions(m * n, t)).collect();
            group.throughput(Throughput::Elements((m * n) as u64));
            let mut t = 0usize;
            group.bench_function(
                BenchmarkId::new(format!("{name}/M=64"), format!("threads={threads}")),
                |b| {
                    b.iter(|| {
                        t += 1;
                        vw.step_into(&batch[t % 16], out.out()).unwrap()
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, world_step, vec_world_step);
criterion_main!(benches);
