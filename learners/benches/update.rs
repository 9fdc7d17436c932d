//! One full ConComm training update (all four networks, batch 256) and one
//! acting step for 12 vehicles (communication actor, aggregation, moving
//! actor). `scripts/bench_learners.py` runs the PyTorch peer in the same run.

use criterion::{criterion_group, criterion_main, Criterion};
use env_core::rng::SplitMix64;
use learners::acting::ActingState;
use learners::train::Trainer;
use learners::{Algo, TrainConfig};

fn trainer(algo: Algo) -> Trainer {
    let cfg = TrainConfig {
        algo,
        warmup_steps: 300,
        total_steps: 1_000_000,
        ..TrainConfig::default()
    };
    let mut t = Trainer::new(cfg).unwrap();
    for _ in 0..300 {
        t.step_once().unwrap();
    }
    t
}

fn update(c: &mut Criterion) {
    for algo in [Algo::Concomm, Algo::Ddpg] {
        let mut t = trainer(algo);
        let mut rng = SplitMix64::new(1);
        c.bench_function(&format!("update/{}/batch256", algo.name()), |b| {
            b.iter(|| t.state.agent.update(&t.state.replay, &mut rng).unwrap())
        });
    }
}

fn acting(c: &mut Criterion) {
    let t = trainer(Algo::Concomm);
    let n = t.state.world.num_vehicles();
    let obs = t.state.world.observations().to_vec();
    let mut acting = ActingState::new(&t.state.agent.nets, n);
    let mut unit = vec![0.0; 2 * n];
    c.bench_function("act/concomm/12 vehicles", |b| {
        b.iter(|| {
            acting.listen(&t.state.agent.nets, &t.state.world).unwrap();
            acting.act(&t.state.agent.nets, &obs, &mut unit, |_| {});
        })
    });
}

fn training_loop(c: &mut Criterion) {
    let mut t = trainer(Algo::Concomm);
    let mut group = c.benchmark_group("training loop");
    group.sample_size(20);
    group.bench_function("concomm/paper/env step + update", |b| {
        b.iter(|| t.step_once().unwrap())
    });
    group.finish();
}

criterion_group!(benches, update, acting, training_loop);
criterion_main!(benches);
