//! `update_shards`: an update split into parts of the minibatch gives the
//! same run whatever the thread count. (That its gradients are those of
//! one pass over the whole minibatch, up to the rounding of the sums, is a
//! unit test in `agent.rs`, which sees the gradients.)

mod common;

use learners::train::Trainer;
use learners::{Algo, LearnError, TrainConfig};

fn small(dir: &std::path::Path, algo: Algo, shards: usize, threads: usize) -> TrainConfig {
    let mut c = common::tiny_config(dir, algo, 150);
    c.warmup_steps = 50;
    c.batch_size = 16;
    c.eval_every = 50;
    c.checkpoint_every = 0;
    c.update_shards = shards;
    c.threads = threads;
    c
}

#[test]
fn a_sharded_run_is_bit_identical_with_one_or_two_threads() {
    for (algo, twin) in [
        (Algo::Concomm, false),
        (Algo::Concomm, true),
        (Algo::Ddpg, false),
    ] {
        let dir = common::temp_dir(&format!("shards-threads-{}-{twin}", algo.name()));
        let run = |threads| {
            let mut c = small(&dir, algo, 2, threads);
            c.twin_critics = twin;
            let mut t = Trainer::new(c).unwrap();
            t.run(None, false).unwrap();
            t
        };
        let (one, two) = (run(1), run(2));
        assert!(one.state.agent.updates > 50);
        assert_eq!(
            common::weight_bits(&one),
            common::weight_bits(&two),
            "{} twin={twin}",
            algo.name()
        );
        let rows = |t: &Trainer| {
            t.state
                .rows
                .iter()
                .map(|r| (r.step, r.avg_reward.to_bits(), r.critic_loss.to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(rows(&one), rows(&two));
    }
}

#[test]
fn more_parts_than_minibatch_rows_is_refused_by_name() {
    let c = TrainConfig {
        batch_size: 8,
        update_shards: 9,
        ..TrainConfig::default()
    };
    match c.validate() {
        Err(LearnError::InvalidConfig { field, message }) => {
            assert_eq!(field, "update_shards");
            assert!(message.contains("batch_size = 8"), "{message}");
        }
        other => panic!("expected an InvalidConfig error, got {other:?}"),
    }
}
