//! `message_gradient`: whose Q trains a message (the paper's eq. 10, or the
//! receivers'), its replay column, and its checkpoints.

mod common;

use learners::config::MessageGradient;
use learners::train::Trainer;
use learners::{Algo, TrainConfig};

fn config(dir: &std::path::Path, gradient: MessageGradient, steps: u64) -> TrainConfig {
    let mut c = common::tiny_config(dir, Algo::Concomm, steps);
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
    let dir = common::temp_dir("message-gradient-one-update");
    // Warm-up plus one step: exactly one update, from the same replay.
    let mut own = Trainer::new(config(&dir, MessageGradient::Own, 51)).unwrap();
    own.run(None, false).unwrap();
    let mut receivers = Trainer::new(config(&dir, MessageGradient::Receivers, 51)).unwrap();
    receivers.run(None, false).unwrap();
    assert_eq!(own.state.agent.updates, 1);
    assert_eq!(receivers.state.agent.updates, 1);
    // The replayed aggregate is the same in both (re-computing any one
    // message with unchanged weights gives it back), so the critic and the
    // moving actor take the same step, up to rounding of the batched forward.
    for net in ["critic", "actor", "variation"] {
        let d = max_abs_diff(&net_weights(&own, net), &net_weights(&receivers, net));
        assert!(d < 1e-6, "{net} differs by {d}");
    }
    // The message is trained from other vehicles' observations: a
    // different first Adam step (about lr = 1e-3 per weight).
    let d = max_abs_diff(&net_weights(&own, "comm"), &net_weights(&receivers, "comm"));
    assert!(d > 1e-4, "the communication actor moved the same way ({d})");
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
fn the_receivers_gradient_resumes_bit_for_bit() {
    let dir = common::temp_dir("message-gradient-resume");
    let (full_dir, part_dir) = (dir.join("full"), dir.join("part"));
    let mut full = Trainer::new(config(&dir, MessageGradient::Receivers, 180)).unwrap();
    full.run(Some(&full_dir), false).unwrap();
    let mut part = Trainer::new(config(&dir, MessageGradient::Receivers, 120)).unwrap();
    part.run(Some(&part_dir), false).unwrap();
    drop(part);
    let mut resumed = Trainer::resume(&part_dir).unwrap();
    assert_eq!(
        resumed.state.cfg.message_gradient,
        MessageGradient::Receivers
    );
    resumed.state.cfg.total_steps = 180;
    resumed.run(Some(&part_dir), false).unwrap();
    for net in ["comm", "actor", "critic", "variation"] {
        let (a, b) = (net_weights(&full, net), net_weights(&resumed, net));
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{net} differs after resume"
        );
    }
    assert_eq!(full.state.replay, resumed.state.replay);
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
