//! Throughput of `World::step` (with observations), `VecWorld::step_into`
//! on the `paper` and `scale` scenarios, and `VecWorld::step_unit_into` (the
//! work behind `VectorEnv.step`) on `paper`, reported as agent-steps per
//! second (criterion's "elements").

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use env_core::{VecStepBuffers, VecWorld, World, WorldConfig};

/// Unit-box actions of `n` vehicles at draw `t`, uniform in [-1, 1]^2, the
/// kind of actions `scripts/bench_env.py` steps through `VectorEnv`.
fn unit_actions(n: usize, t: u64) -> Vec<f32> {
    (0..n)
        .flat_map(|v| {
            let h = env_core::rng::mix64((t << 16) ^ v as u64);
            let unit = |bits: u64| (bits & 0xffff) as f32 / 32767.5 - 1.0;
            [unit(h), unit(h >> 16)]
        })
        .collect()
}

/// The same actions in physical units, mapped by the world's own mapping
/// before the clock starts.
fn actions(n: usize, t: u64, cfg: &WorldConfig) -> Vec<f32> {
    unit_actions(n, t)
        .chunks_exact(2)
        .flat_map(|u| env_core::action::unit_to_physical([u[0], u[1]], cfg))
        .collect()
}

fn world_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("World::step+observe");
    for name in ["paper", "scale"] {
        let cfg = WorldConfig::scenario(name).unwrap();
        let batch: Vec<Vec<f32>> = (0..64)
            .map(|t| actions(cfg.num_vehicles, t, &cfg))
            .collect();
        let mut world = World::new(cfg).unwrap();
        let n = world.num_vehicles();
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
    // `step_unit_into` is the work `VectorEnv(64).step` asks of Rust: each
    // world maps its own unit-box actions on the thread that steps it.
    let cases = [
        ("VecWorld::step_into", "paper", false),
        ("VecWorld::step_into", "scale", false),
        ("VecWorld::step_unit_into", "paper", true),
    ];
    for (group_name, name, unit) in cases {
        let mut group = c.benchmark_group(group_name);
        for threads in [1usize, 2] {
            let m = 64;
            let cfg = WorldConfig::scenario(name).unwrap();
            let n = cfg.num_vehicles;
            // Eight action arrays cycled, as scripts/bench_env.py does.
            let batch: Vec<Vec<f32>> = (0..8)
                .map(|t| match unit {
                    true => unit_actions(m * n, t),
                    false => actions(m * n, t, &cfg),
                })
                .collect();
            let mut vw = VecWorld::new(cfg, m, Some(threads)).unwrap();
            let mut out = VecStepBuffers::new(&vw);
            vw.reset(0, &mut out.observations).unwrap();
            group.throughput(Throughput::Elements((m * n) as u64));
            let mut t = 0usize;
            group.bench_function(
                BenchmarkId::new(format!("{name}/M=64"), format!("threads={threads}")),
                |b| {
                    b.iter(|| {
                        t += 1;
                        let a = &batch[t % 8];
                        match unit {
                            true => vw.step_unit_into(a, 2, out.out()),
                            false => vw.step_into(a, out.out()),
                        }
                        .unwrap()
                    })
                },
            );
        }
        group.finish();
    }
}

criterion_group!(benches, world_step, vec_world_step);
criterion_main!(benches);
