//! `message_gradient`: whose Q trains a message (the paper's eq. 10, or the
//! receivers'), its replay columns and its checkpoints, with the mean and
//! the directional aggregation.

mod common;

use env_core::Aggregation;
use learners::config::MessageGradient;
use learners::train::Trainer;
use learners::{Algo, TrainConfig};

fn config(dir: &std::path::Path, gradient: MessageGradient, steps: u64) -> TrainConfig {
    with_aggregation(dir, gradient, Aggregation::Mean, steps)
}

fn with_aggregation(
    dir: &std::path::Path,
    gradient: MessageGradient,
    aggregation: Aggregation,
    steps: u64,
) -> TrainConfig {
    let mut c = common::tiny_config(dir, Algo::Concomm, steps);
    c.world.comm.aggregation = aggregation;
    c.world.num_vehicles = 4;
    c.warmup_steps = 50;
    c.batch_size = 16;
    c.eval_every = 40;
    c.checkpoint_every = 60;
    c.message_gradient = gradient;
    c
}

/// Every weight of network `name`.
fn net_weights(t: &Trainer, name: &str) -> Vec<f32> {
    let named = t.state.agent.nets.named();
    let (_, p) = named
        .iter()
        .find(|(n, _)| *n == name)
        .expect("network exists");
    (0..p.tensor_count())
        .flat_map(|k| p.tensor(k).to_vec())
        .collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_receivers_gradient_changes_only_the_communication_actors_update() {
    for aggregation in [Aggregation::Mean, Aggregation::Directional] {
        one_update_with_each_gradient(aggregation);
    }
}

fn one_update_with_each_gradient(aggregation: Aggregation) {
    let dir = common::temp_dir("message-gradient-one-update");
    // Warm-up plus one step: exactly one update, from the same replay.
    let cfg = |gradient| with_aggregation(&dir, gradient, aggregation, 51);
    let mut own = Trainer::new(cfg(MessageGradient::Own)).unwrap();
    own.run(None, false).unwrap();
    let mut receivers = Trainer::new(cfg(MessageGradient::Receivers)).unwrap();
    receivers.run(None, false).unwrap();
    assert_eq!(own.state.agent.updates, 1);
    assert_eq!(receivers.state.agent.updates, 1);
    // The replayed aggregate is the same in both (re-computing any one
    // message with unchanged weights gives it back), so the critic and the
    // moving actor take the same step, up to rounding of the batched forward.
    for net in ["critic", "actor", "variation"] {
        let d = max_abs_diff(&net_weights(&own, net), &net_weights(&receivers, net));
        assert!(d < 1e-6, "{aggregation:?}: {net} differs by {d}");
    }
    // The message is trained from other vehicles' observations: a
    // different first Adam step (about lr = 1e-3 per weight).
    let d = max_abs_diff(&net_weights(&own, "comm"), &net_weights(&receivers, "comm"));
    assert!(
        d > 1e-4,
        "{aggregation:?}: the communication actor moved the same way ({d})"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_replay_stores_senders_each_receiver_heard() {
    let dir = common::temp_dir("message-gradient-replay");
    let mut t = Trainer::new(config(&dir, MessageGradient::Receivers, 60)).unwrap();
    t.run(None, false).unwrap();
    let replay = &t.state.replay;
    let n = replay.dims.vehicles;
    let filled = &replay.sampled_sender[..replay.len * n];
    assert!(filled
        .iter()
        .all(|&j| j.fract() == 0.0 && (0.0..n as f32).contains(&j)));
    // Everyone hears everyone here: most draws are another vehicle.
    let others = filled
        .iter()
        .enumerate()
        .filter(|&(i, &j)| j as usize != i % n)
        .count();
    assert!(others > filled.len() / 2, "{others} of {}", filled.len());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_receivers_gradient_resumes_bit_for_bit_with_either_aggregation() {
    for aggregation in [Aggregation::Mean, Aggregation::Directional] {
        resume_with(aggregation);
    }
}

fn resume_with(aggregation: Aggregation) {
    let dir = common::temp_dir("message-gradient-resume");
    let cfg = |steps| with_aggregation(&dir, MessageGradient::Receivers, aggregation, steps);
    let (full, resumed) = common::full_and_resumed(&dir, cfg);
    assert_eq!(
        resumed.state.cfg.message_gradient,
        MessageGradient::Receivers
    );
    for net in ["comm", "actor", "critic", "variation"] {
        let (a, b) = (net_weights(&full, net), net_weights(&resumed, net));
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{aggregation:?}: {net} differs after resume"
        );
    }
    assert_eq!(full.state.replay, resumed.state.replay);
    let r = full.state.agent.nets.received_dim();
    assert_eq!(r, full.state.world.received_dim(full.state.cfg.message_dim));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn directional_aggregates_reach_the_actor_and_the_replay_holds_sender_directions() {
    let dir = common::temp_dir("message-gradient-directional");
    let cfg = with_aggregation(
        &dir,
        MessageGradient::Receivers,
        Aggregation::Directional,
        60,
    );
    let k = cfg.message_dim;
    let mut t = Trainer::new(cfg).unwrap();
    t.run(None, false).unwrap();
    let nets = &t.state.agent.nets;
    assert_eq!(nets.received_dim(), 3 * k);
    assert_eq!(nets.actor.fc.inputs(), nets.obs_dim() + 3 * k);
    let replay = &t.state.replay;
    let n = replay.dims.vehicles;
    for i in 0..replay.len * n {
        let j = replay.sampled_sender[i] as usize;
        let dir = &replay.sampled_direction[2 * i..2 * i + 2];
        let len = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        // The receiver itself has no direction; another sender one of length
        // at most 1 (its offset divided by max(distance, 1)).
        if j == i % n {
            assert_eq!(dir, [0.0, 0.0]);
        } else {
            assert!(len <= 1.0 + 1e-6, "{dir:?}");
        }
    }
    assert!(replay.sampled_direction.iter().any(|&x| x != 0.0));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_corrupted_sampled_sender_is_refused_by_name() {
    let dir = common::temp_dir("message-gradient-corrupt");
    let mut t = Trainer::new(config(&dir, MessageGradient::Receivers, 60)).unwrap();
    t.run(Some(&dir), false).unwrap();
    drop(t);
    // Rewrite one stored sender as vehicle 9 of 4.
    let mut state = learners::checkpoint::load(&dir).unwrap();
    state.acting.sampled_sender[1] = 9;
    learners::checkpoint::save(&state, &dir, 0.0).unwrap();
    let err = Trainer::resume(&dir)
        .err()
        .expect("a bad sender is refused");
    let text = err.to_string();
    assert!(
        text.contains("state.sampled_sender") && text.contains("expected a vehicle index 0..4"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
