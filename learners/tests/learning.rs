//! On a tiny world (2 vehicles, 10 x 10, one bright corner) every learner
//! beats random moves clearly within a small budget, and learns to recharge.

mod common;

use learners::eval::{evaluate, evaluate_reference, EvalSetup, ReferenceFleet};
use learners::train::Trainer;
use learners::Algo;

fn learns(algo: Algo) {
    let dir = common::temp_dir(&format!("learn-{}", algo.name()));
    let cfg = common::tiny_config(&dir, algo, 6_000);
    let mut t = Trainer::new(cfg.clone()).unwrap();
    t.run(None, false).unwrap();
    let pool = Trainer::pool_for(2).unwrap();
    let setup = EvalSetup {
        seeds: vec![11, 12, 13],
        steps: 100,
        ..EvalSetup::from_config(&cfg, t.state.map.clone()).unwrap()
    };
    let trained = evaluate(&t.state.agent.nets, &setup, &pool).unwrap();
    let random = evaluate_reference(ReferenceFleet::Random, &setup, &pool).unwrap();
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
    // Random moves run dry often on this map; a learned policy recharges
    // (40 is the penalty of one empty step, so this is under one empty step
    // in 40 vehicle-steps).
    assert!(
        trained.penalty < 1.0 && random.penalty > 5.0,
        "{}: penalty per vehicle-step trained {:.2}, random {:.2}",
        algo.name(),
        trained.penalty,
        random.penalty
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
