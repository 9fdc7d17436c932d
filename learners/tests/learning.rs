//! On a tiny world (2 vehicles, 10 x 10, one bright corner) every learner
//! beats random moves clearly within a small budget.

mod common;

use learners::eval::{evaluate, evaluate_random};
use learners::train::Trainer;
use learners::Algo;

fn learns(algo: Algo) {
    let dir = common::temp_dir(&format!("learn-{}", algo.name()));
    let cfg = common::tiny_config(&dir, algo, 6_000);
    let mut t = Trainer::new(cfg.clone()).unwrap();
    t.run(None, false).unwrap();
    let pool = Trainer::pool_for(2).unwrap();
    let seeds = [11, 12, 13];
    let trained = evaluate(&t.agent.nets, &cfg.world, &t.map, &seeds, 100, &pool).unwrap();
    let random = evaluate_random(&cfg.world, &t.map, &seeds, 100, &pool).unwrap();
    eprintln!(
        "{}: trained {:?} random {:?}",
        algo.name(),
        (trained.sensing, trained.penalty),
        (random.sensing, random.penalty)
    );
    assert!(
        trained.avg_reward > random.avg_reward + 15.0,
        "{}: trained {:.2} vs random {:.2} per vehicle-step",
        algo.name(),
        trained.avg_reward,
        random.avg_reward
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn concomm_beats_random_moves() {
    learns(Algo::Concomm);
}

#[test]
fn concomm_without_mi_beats_random_moves() {
    learns(Algo::ConcommNomi);
}

#[test]
fn ddpg_beats_random_moves() {
    learns(Algo::Ddpg);
}
