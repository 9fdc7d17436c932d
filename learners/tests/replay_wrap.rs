//! The `full` budget's replay change rests on this: until the smaller of
//! two replays wraps, both sample the same transitions from the same draws
//! (sampling reads only the filled part), so a larger capacity changes a
//! run only after that step; after it the smaller one no longer holds the
//! oldest steps. Regression: at 400,000 transitions the replay wrapped at
//! step 33,333 of 50,000, and ConComm at the paper's settings then forgot
//! running dry (docs/ablations.md, "At 50,000 steps").

use env_core::rng::SplitMix64;
use learners::replay::{Dims, Replay, StepRecord};

const DIMS: Dims = Dims {
    vehicles: 2,
    obs: 3,
    msg: 1,
    received: 1,
    hidden: 2,
};

/// Pushes one step whose every value is `v`.
fn push_filled(r: &mut Replay, v: f32, episode: u64) {
    let n = DIMS.vehicles;
    let w = |k: usize| vec![v; n * k];
    let (obs, msg, one, hid) = (w(DIMS.obs), w(DIMS.msg), w(1), w(DIMS.hidden));
    r.push(&StepRecord {
        obs: &obs,
        actions: &w(2),
        messages: &msg,
        received: &msg,
        self_weight: &one,
        sampled_sender: &vec![0.0; n],
        sampled_direction: &w(2),
        rewards: &one,
        next_obs: &obs,
        next_received: &msg,
        done: &vec![0.0; n],
        hidden_in: [&hid, &hid, &hid],
        hidden_out: [&hid, &hid, &hid],
        costs: &[],
        episode,
    });
}

/// The observation value of a sampled (first, last, vehicle).
fn value(r: &Replay, (_, last, v): (usize, usize, usize)) -> f32 {
    r.obs[(last * DIMS.vehicles + v) * DIMS.obs]
}

#[test]
fn a_larger_replay_samples_alike_until_the_smaller_one_wraps() {
    let (mut small, mut large) = (Replay::new(20, DIMS), Replay::new(200, DIMS)); // 10 and 100 steps
    let (mut rng_small, mut rng_large) = (SplitMix64::new(7), SplitMix64::new(7));
    for step in 0..30u64 {
        push_filled(&mut small, step as f32, step / 25);
        push_filled(&mut large, step as f32, step / 25);
        let drawn: Vec<(f32, f32)> = (0..20)
            .map(|_| {
                let a = small.sample(&mut rng_small, 1);
                let b = large.sample(&mut rng_large, 1);
                (value(&small, a), value(&large, b))
            })
            .collect();
        if step < 10 {
            assert!(drawn.iter().all(|(a, b)| a == b), "step {step}: {drawn:?}");
        } else {
            // The small replay holds only the last 10 steps.
            assert!(
                drawn.iter().all(|&(a, _)| a > (step - 10) as f32),
                "step {step}: {drawn:?}"
            );
        }
    }
    let oldest_drawn = (0..200)
        .map(|_| value(&large, large.sample(&mut rng_large, 1)))
        .fold(f32::INFINITY, f32::min);
    assert!(
        oldest_drawn < 20.0,
        "the large replay still holds the first steps"
    );
}
