//! Determinism, checkpoint round trips, exact resume, and clear errors for
//! missing, corrupted or future-version checkpoints.

mod common;

use learners::checkpoint::{self, CHECKPOINT_FILE};
use learners::config::{Deploy, MultiplierSignal};
use learners::eval::{evaluate, EvalSetup};
use learners::nn::Params;
use learners::train::Trainer;
use learners::{Algo, LearnError, TrainConfig};

fn small(dir: &std::path::Path, algo: Algo, steps: u64, threads: usize) -> TrainConfig {
    let mut c = common::tiny_config(dir, algo, steps);
    c.warmup_steps = 50;
    c.batch_size = 16;
    c.eval_every = 40;
    c.checkpoint_every = 60;
    c.threads = threads;
    c
}

fn rows_without_wall_time(t: &Trainer) -> Vec<String> {
    t.state
        .rows
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.wall_time_s = 0.0;
            r.to_csv()
        })
        .collect()
}

#[test]
fn same_seed_same_run_with_one_or_two_threads() {
    for algo in [Algo::Concomm, Algo::Ddpg] {
        let dir = common::temp_dir(&format!("det-{}", algo.name()));
        let mut a = Trainer::new(small(&dir, algo, 150, 1)).unwrap();
        a.run(None, false).unwrap();
        let mut b = Trainer::new(small(&dir, algo, 150, 2)).unwrap();
        b.run(None, false).unwrap();
        assert_eq!(
            common::weight_bits(&a),
            common::weight_bits(&b),
            "{}: weights differ",
            algo.name()
        );
        assert_eq!(rows_without_wall_time(&a), rows_without_wall_time(&b));
        assert!(a.state.agent.updates > 50);
        let mut c = Trainer::new(TrainConfig {
            seed: 9,
            ..small(&dir, algo, 150, 1)
        })
        .unwrap();
        c.run(None, false).unwrap();
        assert_ne!(
            common::weight_bits(&a),
            common::weight_bits(&c),
            "another seed must give another run"
        );
    }
}

#[test]
fn resumed_run_equals_an_uninterrupted_one_bit_for_bit() {
    for algo in [Algo::Concomm, Algo::ConcommNomi, Algo::Ddpg] {
        let dir = common::temp_dir(&format!("resume-{}", algo.name()));
        let (full_dir, part_dir) = (dir.join("full"), dir.join("part"));
        let mut full = Trainer::new(small(&dir, algo, 180, 2)).unwrap();
        full.run(Some(&full_dir), false).unwrap();
        // Stop at 120 steps (after the checkpoint at 120), then resume to 180.
        let mut part = Trainer::new(small(&dir, algo, 120, 2)).unwrap();
        part.run(Some(&part_dir), false).unwrap();
        drop(part);
        let mut resumed = Trainer::resume(&part_dir).unwrap();
        assert_eq!(resumed.state.step, 120);
        resumed.state.cfg.total_steps = 180;
        resumed.run(Some(&part_dir), false).unwrap();
        assert_eq!(
            common::weight_bits(&full),
            common::weight_bits(&resumed),
            "{}: weights differ after resume",
            algo.name()
        );
        assert_eq!(
            rows_without_wall_time(&full),
            rows_without_wall_time(&resumed)
        );
        assert_eq!(full.state.agent.opt, resumed.state.agent.opt);
        assert_eq!(full.state.replay, resumed.state.replay);
        assert_eq!(full.state.rng.state(), resumed.state.rng.state());
    }
}

#[test]
fn checkpoint_round_trip_keeps_every_tensor() {
    let dir = common::temp_dir("roundtrip");
    let mut t = Trainer::new(small(&dir, Algo::Concomm, 100, 1)).unwrap();
    t.run(Some(&dir.join("run")), false).unwrap();
    let back = Trainer::resume(&dir.join("run")).unwrap();
    assert_eq!(back.state.agent.nets, t.state.agent.nets);
    assert_eq!(back.state.agent.mi, t.state.agent.mi);
    assert_eq!(back.state.agent.updates, t.state.agent.updates);
    assert_eq!(back.state.acting.hidden, t.state.acting.hidden);
    assert_eq!(back.state.cfg, t.state.cfg);
    assert_eq!(back.state.world.snapshot(), t.state.world.snapshot());
}

#[test]
fn missing_corrupted_and_future_checkpoints_give_clear_errors() {
    let dir = common::temp_dir("badckpt");
    let run = dir.join("run");
    let mut t = Trainer::new(small(&dir, Algo::Ddpg, 60, 1)).unwrap();
    t.run(Some(&run), false).unwrap();
    let path = run.join(CHECKPOINT_FILE);

    let err = checkpoint::load(&dir.join("nowhere"))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("could not read checkpoint"), "{err}");

    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = checkpoint::load(&run).err().unwrap();
    assert!(matches!(err, LearnError::Checkpoint { .. }), "{err}");
    assert!(err.to_string().contains("truncated or corrupted"), "{err}");

    std::fs::write(&path, b"not a checkpoint").unwrap();
    let err = checkpoint::load(&run).err().unwrap().to_string();
    assert!(err.contains("header length"), "{err}");

    // A future format version is refused by name.
    std::fs::write(
        &path,
        replace_bytes(
            &bytes,
            b"\"format_version\":\"3\"",
            b"\"format_version\":\"9\"",
        ),
    )
    .unwrap();
    let err = checkpoint::load(&run).err().unwrap().to_string();
    assert!(
        err.contains("format version 9") && err.contains("reads versions 2 to 3"),
        "{err}"
    );

    // An edited stored config is refused by its checksum, by eval
    // (load_networks) as by resume. Regression: eval reported the edited
    // run (another penalty, another width) without an error.
    std::fs::write(&path, &bytes).unwrap();
    checkpoint::load(&run).unwrap();
    for (from, to) in [
        (&b"hidden = 64"[..], &b"hidden = 32"[..]),
        (b"depletion_penalty = 40.0", b"depletion_penalty = 10.0"),
    ] {
        std::fs::write(&path, replace_bytes(&bytes, from, to)).unwrap();
        for err in [
            checkpoint::load(&run).err().unwrap().to_string(),
            checkpoint::load_networks(&path).err().unwrap().to_string(),
        ] {
            assert!(err.contains("does not match its config checksum"), "{err}");
        }
    }
}

/// Regression: a flipped byte in tensor data, or a NaN written into a
/// weight, was accepted by `eval` and `--resume` (and the NaN saved again).
#[test]
fn flipped_bytes_and_non_finite_weights_are_refused_by_name() {
    let dir = common::temp_dir("integrity");
    let run = dir.join("run");
    let mut t = Trainer::new(small(&dir, Algo::Concomm, 60, 1)).unwrap();
    t.run(Some(&run), false).unwrap();
    let path = run.join(CHECKPOINT_FILE);
    let bytes = std::fs::read(&path).unwrap();
    let mut flipped = bytes.clone();
    let last = flipped.len() - 3; // inside the last tensor's data
    flipped[last] ^= 0x10;
    std::fs::write(&path, &flipped).unwrap();
    for err in [
        checkpoint::load(&run).err().unwrap().to_string(),
        checkpoint::load_networks(&path).err().unwrap().to_string(),
    ] {
        assert!(
            err.contains("checksum") && err.contains("corrupted"),
            "{err}"
        );
    }
    // The replay is checked the same way.
    std::fs::write(&path, &bytes).unwrap();
    let replay = run.join(checkpoint::replay_file(60));
    let mut r = std::fs::read(&replay).unwrap();
    let at = r.len() / 2 + 4;
    r[at] ^= 0x01;
    std::fs::write(&replay, &r).unwrap();
    let err = checkpoint::load(&run).err().unwrap().to_string();
    assert!(
        err.contains("replay-60.safetensors") && err.contains("checksum"),
        "{err}"
    );

    // A NaN weight with a valid checksum (saved by a broken run) is named.
    checkpoint::load_networks(&path).unwrap();
    let mut broken = Trainer::new(small(&dir, Algo::Concomm, 60, 1)).unwrap();
    broken.run(None, false).unwrap();
    broken.state.agent.nets.critic.tensor_mut(0)[5] = f32::NAN;
    let nan_dir = dir.join("nan");
    checkpoint::save(&broken.state, &nan_dir, 0.0).unwrap();
    let err = checkpoint::load(&nan_dir).err().unwrap().to_string();
    assert!(
        err.contains("tensor `critic.") && err.contains("non-finite") && err.contains("index 5"),
        "{err}"
    );
}

/// Regression: another run's replay (same shapes) beside a checkpoint was
/// accepted on resume.
#[test]
fn a_replay_of_another_run_is_refused() {
    let dir = common::temp_dir("mixed");
    let (a, b) = (dir.join("a"), dir.join("b"));
    for (run, seed) in [(&a, 1), (&b, 2)] {
        let cfg = TrainConfig {
            seed,
            ..small(&dir, Algo::Ddpg, 60, 1)
        };
        Trainer::new(cfg).unwrap().run(Some(run), false).unwrap();
    }
    let name = checkpoint::replay_file(60);
    std::fs::copy(b.join(&name), a.join(&name)).unwrap();
    let err = checkpoint::load(&a).err().unwrap().to_string();
    assert!(err.contains("files of two runs are mixed"), "{err}");
}

/// `bytes` with the first `from` replaced by `to` (same length).
fn replace_bytes(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let at = bytes
        .windows(from.len())
        .position(|w| w == from)
        .expect("pattern present");
    let mut out = bytes.to_vec();
    out[at..at + to.len()].copy_from_slice(to);
    out
}

#[test]
fn a_non_finite_loss_stops_training_and_says_where() {
    let dir = common::temp_dir("nan");
    let mut t = Trainer::new(small(&dir, Algo::Concomm, 200, 1)).unwrap();
    for _ in 0..60 {
        t.step_once().unwrap();
    }
    for slot in 0..t.state.replay.len {
        t.state.replay.set_reward(slot, 0, f32::NAN);
        t.state.replay.set_reward(slot, 1, f32::NAN);
    }
    let err = t.step_once().err().unwrap();
    assert!(matches!(err, LearnError::NonFinite { .. }), "{err}");
    assert!(err.to_string().contains("critic loss"), "{err}");
}

#[test]
fn twin_critics_resume_bit_for_bit_and_change_training() {
    let dir = common::temp_dir("resume-twin");
    let twin = |steps| TrainConfig {
        twin_critics: true,
        ..small(&dir, Algo::Concomm, steps, 1)
    };
    let (full, resumed) = common::full_and_resumed(&dir, twin);
    let names: Vec<&str> = full
        .state
        .agent
        .nets
        .named()
        .iter()
        .map(|(n, _)| *n)
        .collect();
    assert!(
        names.contains(&"critic2") && names.contains(&"critic2_target"),
        "{names:?}"
    );
    assert!(resumed.state.cfg.twin_critics && resumed.state.agent.nets.twin.is_some());
    assert_eq!(
        common::weight_bits(&full),
        common::weight_bits(&resumed),
        "weights differ after resume"
    );
    assert_eq!(full.state.agent.opt, resumed.state.agent.opt);
    // The clipped target changes what the first critic learns.
    let mut single = Trainer::new(small(&dir, Algo::Concomm, 180, 1)).unwrap();
    single.run(None, false).unwrap();
    assert_ne!(full.state.agent.nets.critic, single.state.agent.nets.critic);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn two_updates_per_step_resume_bit_for_bit_and_double_the_updates() {
    let dir = common::temp_dir("resume-utd2");
    let utd2 = |steps| TrainConfig {
        updates_per_step: 2,
        ..small(&dir, Algo::Concomm, steps, 1)
    };
    let (full, resumed) = common::full_and_resumed(&dir, utd2);
    assert_eq!(resumed.state.cfg.updates_per_step, 2);
    assert_eq!(
        common::weight_bits(&full),
        common::weight_bits(&resumed),
        "weights differ after resume"
    );
    let mut single = Trainer::new(small(&dir, Algo::Concomm, 180, 1)).unwrap();
    single.run(None, false).unwrap();
    // Updates start after the 50 warm-up steps: 130 steps with updates.
    assert_eq!(single.state.agent.updates, 130);
    assert_eq!(full.state.agent.updates, 260);
    assert_ne!(common::weight_bits(&full), common::weight_bits(&single));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_lagrangian_learner_resumes_bit_for_bit_and_prices_depletion_by_its_multiplier() {
    let dir = common::temp_dir("resume-lagrangian");
    // A tiny battery: random warm-up moves deplete often, so the multiplier rises.
    let lagrangian = |steps| {
        let mut c = TrainConfig {
            lagrangian: true,
            cost_limit: 0.01,
            multiplier_lr: 0.5,
            ..small(&dir, Algo::Concomm, steps, 1)
        };
        c.world.battery_capacity = 3.0;
        c
    };
    let (full, resumed) = common::full_and_resumed(&dir, lagrangian);
    assert_eq!(
        common::weight_bits(&full),
        common::weight_bits(&resumed),
        "weights differ after resume"
    );
    assert_eq!(full.state.multiplier, resumed.state.multiplier);
    assert_eq!(full.state.replay, resumed.state.replay);
    let m = full.state.multiplier.as_ref().unwrap();
    assert!(
        m.value > 0.0,
        "depletions above the limit raise the multiplier"
    );
    assert_eq!(
        m.rows.len(),
        full.state.rows.len(),
        "a multiplier row per metrics row"
    );
    // The replay keeps the sensing reward and the cost apart.
    let stored = full.state.replay.len * 2;
    let costs = &full.state.replay.costs[..stored];
    assert!(costs.contains(&1.0) && costs.iter().all(|&c| c == 0.0 || c == 1.0));
    assert!(
        full.state.replay.rewards[..stored]
            .iter()
            .all(|&r| r >= 0.0),
        "no penalty in the stored rewards"
    );
    let csv = std::fs::read_to_string(dir.join("part").join("lagrangian.csv")).unwrap();
    assert_eq!(
        csv.lines().next(),
        Some("step,multiplier,train_cost,eval_cost,constraint_cost")
    );
    assert_eq!(csv.lines().count(), 1 + m.rows.len());
    // The training fleet's rate is in every run's metrics too, the same sums.
    let last = (full.state.rows.last().unwrap(), m.rows.last().unwrap());
    assert_eq!(last.0.train_cost, last.1.train_cost);
    assert!(full.state.rows.iter().any(|r| r.train_cost > 0.0));
    // Without it the same config trains otherwise (the world's penalty in
    // the replay's rewards, no costs kept).
    let mut plain = Trainer::new(TrainConfig {
        lagrangian: false,
        ..lagrangian(180)
    })
    .unwrap();
    plain.run(None, false).unwrap();
    assert!(plain.state.multiplier.is_none() && plain.state.replay.costs.is_empty());
    assert_ne!(common::weight_bits(&full), common::weight_bits(&plain));
    assert!(
        plain.state.rows.iter().any(|r| r.train_cost > 0.0),
        "a penalty run's rate too"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_execution_signal_moves_the_multiplier_only_at_evaluations_and_resumes_bit_for_bit() {
    // At the limit itself and with a margin (`cost_aim`): the price reads the
    // error relative to the aim, cost_aim x d; with a window, of the mean of
    // the last costs read, which a resumed run must carry on with.
    // A limit near the tiny run's cost (about 0.99 with a 3-unit battery),
    // so the errors at the two aims fall on either side of the clip.
    const LIMIT: f64 = 0.9;
    let mut paths = Vec::new();
    for (aim, window) in [(1.0, 1), (0.5, 1), (1.0, 3)] {
        let dir = common::temp_dir(&format!("resume-lagrangian-execution-{aim}-{window}"));
        let execution = |steps| {
            let mut c = TrainConfig {
                lagrangian: true,
                cost_limit: LIMIT,
                cost_aim: aim,
                multiplier_signal: MultiplierSignal::Execution,
                multiplier_init: 40.0,
                multiplier_log_lr: 0.5,
                multiplier_window: window,
                ..small(&dir, Algo::Ddpg, steps, 1)
            };
            c.world.battery_capacity = 3.0;
            c
        };
        let (full, resumed) = common::full_and_resumed(&dir, execution);
        assert_eq!(common::weight_bits(&full), common::weight_bits(&resumed));
        assert_eq!(full.state.multiplier, resumed.state.multiplier);
        let m = full.state.multiplier.as_ref().unwrap();
        // The warm-up's evaluation (step 40) leaves the price alone; each later
        // one moves it by the factor its cost on the held-out seeds gives.
        assert_eq!(m.rows[0].multiplier, 40.0);
        let target = aim * LIMIT;
        let mut price = 40.0;
        let costs: Vec<f64> = m.rows[1..]
            .iter()
            .map(|row| {
                row.constraint_cost
                    .expect("each row records what the multiplier read")
            })
            .collect();
        for (i, row) in m.rows[1..].iter().enumerate() {
            let read = &costs[(i + 1).saturating_sub(window)..=i];
            let cost = read.iter().sum::<f64>() / read.len() as f64;
            let error = ((cost - target) / target).clamp(-1.0, 1.0);
            price *= (0.5 * error).exp();
            assert!(
                (row.multiplier - price).abs() < 1e-9 * price,
                "aim {aim}: {row:?}"
            );
        }
        assert!(
            m.rows
                .iter()
                .skip(1)
                .any(|r| r.constraint_cost != Some(r.eval_cost)),
            "the held-out seeds are other episodes than the evaluation's"
        );
        paths.push(m.rows.iter().map(|r| r.multiplier).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).ok();
    }
    assert_ne!(paths[0], paths[1], "the margin moves the price");
    assert_ne!(paths[0], paths[2], "the window moves the price");
}

#[test]
fn the_deployed_policy_is_the_last_evaluation_within_the_aim_and_resumes_bit_for_bit() {
    // With a 22-unit battery the tiny run's constraint costs are about 0.08
    // (the warm-up's evaluation), 0.84, then 0.93 to the end: at a limit of
    // 0.88 the second evaluation is the last that meets it.
    const LIMIT: f64 = 0.88;
    let dir = common::temp_dir("deploy-last-within-aim");
    let config = |steps| {
        let mut c = TrainConfig {
            lagrangian: true,
            cost_limit: LIMIT,
            multiplier_signal: MultiplierSignal::Execution,
            multiplier_init: 40.0,
            multiplier_log_lr: 0.5,
            deploy: Deploy::LastWithinAim,
            ..small(&dir, Algo::Ddpg, steps, 1)
        };
        c.world.battery_capacity = 22.0;
        c
    };
    let (full, resumed) = common::full_and_resumed(&dir, config);
    assert_eq!(full.state.deployed, resumed.state.deployed);
    assert_eq!(common::weight_bits(&full), common::weight_bits(&resumed));
    let rows = &full.state.multiplier.as_ref().unwrap().rows;
    let within: Vec<u64> = rows
        .iter()
        .filter(|r| r.constraint_cost.unwrap() <= LIMIT)
        .map(|r| r.step)
        .collect();
    let deployed = full
        .state
        .deployed
        .as_ref()
        .expect("an evaluation met the aim");
    assert_eq!(Some(&deployed.step), within.last(), "{rows:?}");
    assert!(
        within.len() > 1 && deployed.step < full.state.step,
        "the case tells the last evaluation within the aim from the first and from the end: {rows:?}"
    );
    assert_ne!(deployed.nets, full.state.agent.nets);
    // The snapshot is the policy that evaluation played: it meets the aim
    // again on the same episodes, to the bit.
    let mut setup = EvalSetup::from_config(&full.state.cfg, full.state.map.clone()).unwrap();
    setup.seeds = full.state.cfg.constraint_seeds.clone();
    let pool = Trainer::pool_for(1).unwrap();
    let replayed = evaluate(&deployed.nets, &setup, &pool).unwrap();
    let recorded = rows.iter().find(|r| r.step == deployed.step).unwrap();
    assert_eq!(
        Some(replayed.depletions_per_million / 1e6),
        recorded.constraint_cost
    );
    // What `concomm eval` plays is the snapshot; resuming keeps training the
    // last networks.
    let file = dir.join("full").join(CHECKPOINT_FILE);
    let (_, played, _) = checkpoint::load_deployed_networks(&file).unwrap();
    assert_eq!(played, deployed.nets);
    let (_, last, _) = checkpoint::load_networks(&file).unwrap();
    assert_eq!(last, full.state.agent.nets);
    let (summary, _) = full.summary().unwrap();
    assert_eq!(summary["deployed_step"], deployed.step);

    // No evaluation within the aim: the run deploys its last networks.
    let none_dir = dir.join("none");
    let mut c = config(100);
    c.cost_limit = 0.01;
    let mut none = Trainer::new(c).unwrap();
    none.run(Some(&none_dir), false).unwrap();
    assert_eq!(none.state.deployed, None);
    let (summary, _) = none.summary().unwrap();
    assert_eq!(summary["deployed_step"], 100);
    let (_, played, _) =
        checkpoint::load_deployed_networks(&none_dir.join(CHECKPOINT_FILE)).unwrap();
    assert_eq!(played, none.state.agent.nets);
    std::fs::remove_dir_all(&dir).ok();
}
