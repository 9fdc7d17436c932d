//! The execution phase's message modes and diagnostics: cutting or
//! shuffling the channel changes what a message-reading policy does, a
//! normal evaluation is repeatable, and the diagnostics describe the fleet.

use std::sync::Arc;

use env_core::{EventMap, WorldConfig};
use learners::eval::{evaluate, evaluate_reference, EvalSetup, MessageMode, ReferenceFleet};
use learners::networks::Networks;
use learners::train::Trainer;
use learners::TrainConfig;

fn setup(messages: MessageMode) -> EvalSetup {
    let cfg = TrainConfig {
        eval_seeds: vec![5, 6],
        eval_steps: 40,
        ..TrainConfig::default()
    };
    let map = Arc::new(EventMap::build(&cfg.world).unwrap());
    EvalSetup {
        messages,
        ..EvalSetup::from_config(&cfg, map).unwrap()
    }
}

fn fresh_policy(k: usize) -> Networks {
    let obs = env_core::ObservationLayout::for_config(&WorldConfig::paper()).obs_dim;
    Networks::new(obs, k, k, 16, 3)
}

#[test]
fn zeroed_and_shuffled_messages_change_a_message_reading_policy() {
    // Fresh random weights: the actor's first layer reads m_g, so another m_g
    // must move the vehicles elsewhere.
    let nets = fresh_policy(6);
    let pool = Trainer::pool_for(2).unwrap();
    let normal = evaluate(&nets, &setup(MessageMode::Normal), &pool).unwrap();
    let again = evaluate(&nets, &setup(MessageMode::Normal), &pool).unwrap();
    let zero = evaluate(&nets, &setup(MessageMode::Zero), &pool).unwrap();
    let shuffle = evaluate(&nets, &setup(MessageMode::Shuffle), &pool).unwrap();
    assert_eq!(normal, again, "a normal evaluation must be repeatable");
    // Speeds are means of every move's exact speed: any changed move shows.
    assert_ne!(
        normal.mean_speed, zero.mean_speed,
        "zeroed messages left every move unchanged"
    );
    assert_ne!(
        normal.mean_speed, shuffle.mean_speed,
        "shuffled messages left every move unchanged"
    );
    assert_ne!(zero.mean_speed, shuffle.mean_speed);
    assert!(normal.message_std_vehicles > 0.0 && normal.message_std_time > 0.0);
}

#[test]
fn message_modes_do_not_change_a_policy_without_messages() {
    let nets = fresh_policy(0);
    let pool = Trainer::pool_for(1).unwrap();
    let normal = evaluate(&nets, &setup(MessageMode::Normal), &pool).unwrap();
    for mode in [MessageMode::Zero, MessageMode::Shuffle] {
        assert_eq!(evaluate(&nets, &setup(mode), &pool).unwrap(), normal);
    }
    assert_eq!(normal.message_std_vehicles, 0.0);
}

#[test]
fn diagnostics_describe_the_reference_fleets() {
    let pool = Trainer::pool_for(2).unwrap();
    let s = EvalSetup {
        steps: 100,
        ..setup(MessageMode::Normal)
    };
    let greedy = evaluate_reference(ReferenceFleet::Greedy, &s, &pool).unwrap();
    let random = evaluate_reference(ReferenceFleet::Random, &s, &pool).unwrap();
    for r in [&greedy, &random] {
        let headings: f64 = r.heading_hist.iter().sum();
        assert!(
            (headings - 1.0).abs() < 1e-9,
            "heading shares sum to {headings}"
        );
        let stations: f64 = r.station_use.iter().sum();
        assert!(r.charging_share == 0.0 || (stations - 1.0).abs() < 1e-9);
        assert!((0.0..=1.0).contains(&r.mean_speed));
        assert!(r.reward_spread >= 0.0);
        assert_eq!((r.q_mean, r.return_mean), (0.0, 0.0), "no critic, no Q");
    }
    // Random speeds are uniform in [0, S_max]: a mean near one half.
    assert!(
        (random.mean_speed - 0.5).abs() < 0.05,
        "{}",
        random.mean_speed
    );
    // The greedy fleet recharges and so charges far more often than random moves.
    assert!(greedy.charging_share > 2.0 * random.charging_share);
    assert!(greedy.penalty < random.penalty);
}
