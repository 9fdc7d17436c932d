//! The execution phase (the paper's "Performance during Execution"): fixed
//! parameters, no exploration, a fixed set of evaluation seeds. Episodes run
//! in parallel; results are summed in seed order, so they do not depend on
//! the thread count.
//!
//! What the world did (the paper's sensing / penalty / average reward, and
//! the charging, station-use, speed, heading, reward-spread and visit
//! diagnostics) is recorded by `env_core::execution`, the one
//! implementation every learner's numbers come from, Python's included.
//! This module adds what only a native policy has: the critic's Q against
//! the returns it predicts, message statistics, and the messages zeroed or
//! shuffled to measure how much of the reward they carry.

use std::sync::Arc;

use rayon::prelude::*;

use env_core::execution::{std_dev, EpisodeStats, ExecutionStats};
use env_core::{EventMap, ValidConfig, World};

use crate::acting::ActingState;
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::networks::Networks;

pub use env_core::execution::HEADING_BINS;

/// What the moving actors receive as m_g during an evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageMode {
    /// The aggregate of this step's messages (the normal channel).
    Normal,
    /// All zeros: the channel is cut.
    Zero,
    /// The aggregate the same vehicle received T/2 steps away in a normal
    /// run of the same episode: in-distribution values that say nothing
    /// about the present.
    Shuffle,
}

impl MessageMode {
    /// Parses `normal`, `zero` or `shuffle`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "normal" => Ok(Self::Normal),
            "zero" => Ok(Self::Zero),
            "shuffle" => Ok(Self::Shuffle),
            other => Err(LearnError::Usage(format!(
                "--messages `{other}`: expected normal, zero or shuffle"
            ))),
        }
    }
    /// Name in files and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Normal => "normal",
            Self::Zero => "zero",
            Self::Shuffle => "shuffle",
        }
    }
}

/// A reference fleet that needs no learning.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFleet {
    /// Uniformly random moves: the floor every learner must beat.
    Random,
    /// The greedy heuristic of `env_core::policy` (recharge when needed,
    /// else climb to the brightest observed cell, 30% random wandering).
    Greedy,
}

/// The protocol of one evaluation: world, episodes and how actions and
/// messages are produced. Build it from a run's config with
/// [`EvalSetup::from_config`].
#[derive(Clone, Debug)]
pub struct EvalSetup {
    /// The world of every episode, validated once for all of them.
    pub world: ValidConfig,
    /// Its event map.
    pub map: Arc<EventMap>,
    /// One episode per seed.
    pub seeds: Vec<u64>,
    /// Steps per episode.
    pub steps: u32,
    /// What the actors receive as m_g.
    pub messages: MessageMode,
    /// Discount of the returns that Q is compared with.
    pub gamma: f64,
    /// Reward scale of the critic (Q is reported in reward units).
    pub reward_scale: f64,
    /// Weight of the task reward in the critic's reward, 1 - rho.
    pub task_weight: f64,
}

impl EvalSetup {
    /// The execution-phase protocol of a run: its eval seeds and steps,
    /// normal messages. The world config is validated here, once for every
    /// episode the setup runs.
    pub fn from_config(cfg: &TrainConfig, map: Arc<EventMap>) -> Result<Self> {
        Ok(Self {
            world: cfg.world.clone().validated()?,
            map,
            seeds: cfg.eval_seeds.clone(),
            steps: cfg.eval_steps,
            messages: MessageMode::Normal,
            gamma: cfg.gamma,
            reward_scale: cfg.reward_scale,
            task_weight: 1.0 - cfg.effective_rho(),
        })
    }
}

/// Per-vehicle, per-step means over all evaluation episodes: the world's
/// statistics (`env_core::execution`, read through this type: `r.sensing`,
/// `r.visits`, ...) and what only a native policy adds.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalResult {
    /// Sensing, penalty, depletions, coverage, charging, stations, speed,
    /// headings, reward spread and visits, as every learner's are computed.
    pub world: ExecutionStats,
    /// Mean critic value Q / reward_scale over the first half of each
    /// episode, in reward units (0 for reference fleets).
    pub q_mean: f64,
    /// The discounted return the critic should predict at those steps:
    /// (1 - rho) times the observed rewards to the episode's end, plus a
    /// tail of the episode's mean reward / (1 - gamma). For ConComm the
    /// critic also values the MI reward, which this leaves out.
    pub return_mean: f64,
    /// Mean over steps and message dimensions of the standard deviation of
    /// m_i across vehicles (0 without messages).
    pub message_std_vehicles: f64,
    /// Mean over vehicles and dimensions of the standard deviation of the
    /// received m_g over time (0 without messages).
    pub message_std_time: f64,
}

impl std::ops::Deref for EvalResult {
    type Target = ExecutionStats;
    fn deref(&self) -> &ExecutionStats {
        &self.world
    }
}

/// Which moves an evaluation episode makes.
#[derive(Clone, Copy)]
enum Mover<'a> {
    Policy(&'a Networks),
    Reference(ReferenceFleet),
}

/// Sums of one episode: the world's (`env_core::execution`) and the policy's.
struct Episode {
    world: EpisodeStats,
    policy: PolicySums,
    /// The m_g each vehicle received per step, `[steps, N, r]` (for shuffle).
    received_log: Vec<f32>,
}

/// What only a native policy adds to an episode's statistics: its critic's
/// Q against the return it predicts, and how its messages vary.
#[derive(Default)]
struct PolicySums {
    q: f64,
    ret: f64,
    q_count: f64,
    msg_std_vehicles: f64,
    msg_std_time: f64,
}

/// The per-step record behind [`PolicySums`], kept while an episode runs.
struct PolicyLog {
    /// Vehicles, message size k and received length r.
    n: usize,
    k: usize,
    r: usize,
    /// The m_g each vehicle received per step, `[steps, N, r]`.
    received: Vec<f32>,
    msg_std_vehicles: f64,
    /// Q and reward per step and vehicle, for the return comparison.
    q: Vec<f64>,
    rewards: Vec<f64>,
}

impl PolicyLog {
    fn new(n: usize, k: usize, r: usize, steps: usize) -> Self {
        Self {
            n,
            k,
            r,
            received: Vec::with_capacity(steps * n * r),
            msg_std_vehicles: 0.0,
            q: Vec::with_capacity(steps * n),
            rewards: Vec::with_capacity(steps * n),
        }
    }

    /// This step's messages m_i (`[N, k]`) and what each vehicle received.
    fn record_messages(&mut self, messages: &[f32], received: &[f32]) {
        let (n, k) = (self.n, self.k);
        self.received.extend_from_slice(received);
        self.msg_std_vehicles += (0..k)
            .map(|j| std_dev((0..n).map(|v| messages[v * k + j] as f64)))
            .sum::<f64>()
            / k as f64;
    }

    /// The sums over the `taken` steps of an episode of `setup`.
    fn finish(self, taken: usize, setup: &EvalSetup) -> (PolicySums, Vec<f32>) {
        let (n, k, r) = (self.n, self.k, self.r);
        let mut sums = PolicySums {
            msg_std_vehicles: self.msg_std_vehicles,
            ..PolicySums::default()
        };
        if k > 0 && taken > 1 {
            let log = &self.received;
            let mut sum = 0.0;
            // Over the mean block of m_g (its first k values; all of an
            // attention m_g, which is shorter than the message).
            let block = k.min(r);
            for v in 0..n {
                for j in 0..block {
                    sum += std_dev((0..taken).map(|t| log[(t * n + v) * r + j] as f64));
                }
            }
            sums.msg_std_time = sum / (n * block) as f64;
        }
        if !self.q.is_empty() && taken > 0 {
            // Discounted returns to the episode's end, plus a stationary tail.
            let g = setup.gamma;
            let w = setup.task_weight;
            let r_log = &self.rewards;
            let mean_r = r_log.iter().sum::<f64>() / r_log.len() as f64;
            let tail = w * mean_r / (1.0 - g);
            let mut returns = vec![0.0; taken];
            for v in 0..n {
                let mut ret = tail;
                for t in (0..taken).rev() {
                    ret = w * r_log[t * n + v] + g * ret;
                    returns[t] = ret;
                }
                for (t, ret_t) in returns.iter().enumerate().take(taken.div_ceil(2)) {
                    sums.q += self.q[t * n + v] / setup.reward_scale;
                    sums.ret += ret_t;
                    sums.q_count += 1.0;
                }
            }
        }
        (sums, self.received)
    }
}

/// The fleet of an episode: a policy with its acting state, or a reference
/// fleet, which needs none.
enum Fleet<'a> {
    Policy(&'a Networks, Box<ActingState>),
    Reference(ReferenceFleet),
}

impl Fleet<'_> {
    /// Fills `physical` with this step's (speed, angle) per vehicle, given
    /// the observations `obs` at step `t` (a policy also listens, records
    /// its messages in `log` and has them cut or shuffled as `setup` says).
    #[allow(clippy::too_many_arguments)]
    fn act(
        &mut self,
        world: &World,
        obs: &[f32],
        t: usize,
        setup: &EvalSetup,
        shuffled: Option<&[f32]>,
        log: &mut PolicyLog,
        unit: &mut [f32],
        physical: &mut [f32],
        seed: u64,
    ) -> Result<()> {
        match self {
            Fleet::Policy(nets, a) => {
                let nets = *nets;
                a.listen(nets, world)?;
                let (n, r) = (log.n, log.r);
                if log.k > 0 {
                    log.record_messages(&a.messages, &a.received);
                    let received = &mut a.received;
                    match (setup.messages, shuffled) {
                        (MessageMode::Normal, _) => {}
                        (MessageMode::Zero, _) => received.fill(0.0),
                        (MessageMode::Shuffle, Some(past)) if past.len() >= n * r => {
                            // Half the normal run away (it may be shorter in hard mode).
                            let logged = past.len() / (n * r);
                            let from = ((t + logged / 2) % logged) * n * r;
                            received.copy_from_slice(&past[from..from + n * r]);
                        }
                        (MessageMode::Shuffle, Some(_)) => {}
                        (MessageMode::Shuffle, None) => {}
                    }
                }
                a.act(nets, obs, unit, |_| {});
                log.q.extend(a.critic_values().iter().map(|&q| q as f64));
                crate::action::to_physical(&setup.world, unit, physical);
            }
            Fleet::Reference(ReferenceFleet::Random) => {
                env_core::policy::random_actions(world, 0x72616e64 ^ seed, physical)
            }
            Fleet::Reference(ReferenceFleet::Greedy) => {
                env_core::policy::greedy_actions(world, obs, seed, physical)
            }
        }
        Ok(())
    }
}

/// Called with the world after its reset and after each step of a watched
/// episode ([`watch_episode`]).
pub type Watcher<'a> = &'a mut dyn FnMut(&World) -> Result<()>;

/// Runs one execution-phase episode of `nets` (seed `seed`, normal
/// messages) and shows `watch` the world after its reset and after every
/// step: what `concomm eval --gif` draws. The episode is the one
/// [`evaluate`] scores for that seed.
pub fn watch_episode(nets: &Networks, setup: &EvalSetup, seed: u64, watch: Watcher) -> Result<()> {
    run_episode(Mover::Policy(nets), setup, seed, None, Some(watch)).map(|_| ())
}

/// Steps one episode: the fleet acts, the world steps, the world's
/// statistics ([`EpisodeStats`]) and the policy's ([`PolicyLog`]) record.
fn run_episode(
    mover: Mover,
    setup: &EvalSetup,
    seed: u64,
    shuffled: Option<&[f32]>,
    mut watch: Option<Watcher>,
) -> Result<Episode> {
    let mut world = World::from_valid(setup.world.clone(), setup.map.clone())?;
    world.reset(seed);
    if let Some(w) = watch.as_mut() {
        w(&world)?;
    }
    let n = world.num_vehicles();
    let steps = setup.steps as usize;
    let (mut fleet, k, r) = match mover {
        Mover::Policy(nets) => (
            Fleet::Policy(nets, Box::new(ActingState::new(nets, n))),
            nets.message_dim(),
            nets.received_dim(),
        ),
        Mover::Reference(f) => (Fleet::Reference(f), 0, 0),
    };
    let mut log = PolicyLog::new(n, k, r, steps);
    let mut stats = EpisodeStats::new(&world);
    let (mut unit, mut physical, mut rewards) = (vec![0.0; 2 * n], vec![0.0; 2 * n], vec![0.0; n]);
    let mut obs = vec![0.0; n * world.obs_dim()];
    let mut taken = 0usize;
    for t in 0..steps {
        obs.copy_from_slice(world.observations());
        fleet.act(
            &world,
            &obs,
            t,
            setup,
            shuffled,
            &mut log,
            &mut unit,
            &mut physical,
            seed,
        )?;
        let info = world.step(&physical, &mut rewards)?;
        taken += 1;
        if let Some(w) = watch.as_mut() {
            w(&world)?;
        }
        stats.record(&world, &physical, &rewards, &info);
        log.rewards.extend(rewards.iter().map(|&r| r as f64));
        if info.terminated {
            break;
        }
    }
    let (policy, received_log) = log.finish(taken, setup);
    Ok(Episode {
        world: stats,
        policy,
        received_log,
    })
}

/// Runs one deterministic episode per seed of `setup` with the policy
/// `nets` and averages them.
pub fn evaluate(
    nets: &Networks,
    setup: &EvalSetup,
    pool: &rayon::ThreadPool,
) -> Result<EvalResult> {
    evaluate_mover(Mover::Policy(nets), setup, pool)
}

/// The same protocol with a reference fleet (random or greedy moves).
pub fn evaluate_reference(
    fleet: ReferenceFleet,
    setup: &EvalSetup,
    pool: &rayon::ThreadPool,
) -> Result<EvalResult> {
    evaluate_mover(Mover::Reference(fleet), setup, pool)
}

fn evaluate_mover(mover: Mover, setup: &EvalSetup, pool: &rayon::ThreadPool) -> Result<EvalResult> {
    if setup.seeds.is_empty() || setup.steps == 0 {
        // Means over no steps would be NaN.
        return Err(LearnError::Usage(format!(
            "an evaluation needs at least one seed and one step, got {} seeds x {} steps",
            setup.seeds.len(),
            setup.steps
        )));
    }
    let shuffle = setup.messages == MessageMode::Shuffle
        && matches!(mover, Mover::Policy(nets) if nets.message_dim() > 0);
    let episodes: Vec<Result<Episode>> = pool.install(|| {
        setup
            .seeds
            .par_iter()
            .map(|&s| {
                if shuffle {
                    let normal = EvalSetup {
                        messages: MessageMode::Normal,
                        ..setup.clone()
                    };
                    let log = run_episode(mover, &normal, s, None, None)?.received_log;
                    run_episode(mover, setup, s, Some(&log), None)
                } else {
                    run_episode(mover, setup, s, None, None)
                }
            })
            .collect()
    });
    let episodes = episodes.into_iter().collect::<Result<Vec<Episode>>>()?;
    let world = ExecutionStats::from_episodes(
        episodes.iter().map(|ep| &ep.world),
        &setup.world,
        setup.steps,
    )?;
    let (mut q_mean, mut return_mean, mut q_count) = (0.0, 0.0, 0.0);
    let (mut message_std_vehicles, mut message_std_time) = (0.0, 0.0);
    for ep in &episodes {
        q_mean += ep.policy.q;
        return_mean += ep.policy.ret;
        q_count += ep.policy.q_count;
        message_std_vehicles += ep.policy.msg_std_vehicles;
        message_std_time += ep.policy.msg_std_time;
    }
    if q_count > 0.0 {
        q_mean /= q_count;
        return_mean /= q_count;
    }
    let total_steps = setup.seeds.len() as f64 * setup.steps as f64;
    let out = EvalResult {
        world,
        q_mean,
        return_mean,
        message_std_vehicles: message_std_vehicles / total_steps,
        message_std_time: message_std_time / setup.seeds.len() as f64,
    };
    Ok(out)
}

/// The diagnostics of an evaluation as JSON (summary.json, `concomm eval --json`).
pub fn diagnostics_json(r: &EvalResult) -> serde_json::Value {
    serde_json::json!({
        "charging_share": r.charging_share,
        "station_use": r.station_use,
        "stations_used": r.stations_used,
        "mean_speed": r.mean_speed,
        "heading_hist": r.heading_hist,
        "reward_spread": r.reward_spread,
        "q_mean": r.q_mean,
        "return_mean": r.return_mean,
        "message_std_vehicles": r.message_std_vehicles,
        "message_std_time": r.message_std_time,
    })
}

/// The diagnostics of an evaluation as indented lines for a terminal.
pub fn diagnostics_text(r: &EvalResult) -> String {
    let pct = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.0}%", 100.0 * x))
            .collect::<Vec<_>>()
            .join(" ")
    };
    format!(
        "  charging {:.1}% of vehicle-steps; stations used {} of {} (share per station: {})\n  \
         mean speed {:.2} S_max; headings N NE E SE S SW W NW: {}\n  \
         reward spread over vehicles (std) {:.3}\n  \
         critic Q {:.2} against the discounted return {:.2} (reward units, first half of each episode)\n  \
         message std across vehicles {:.4}, over time {:.4}",
        100.0 * r.charging_share,
        r.stations_used,
        r.station_use.len(),
        pct(&r.station_use),
        r.mean_speed,
        pct(&r.heading_hist),
        r.reward_spread,
        r.q_mean,
        r.return_mean,
        r.message_std_vehicles,
        r.message_std_time,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_modes_parse_and_reject_unknown_names() {
        for m in [MessageMode::Normal, MessageMode::Zero, MessageMode::Shuffle] {
            assert_eq!(MessageMode::parse(m.name()).unwrap(), m);
        }
        let err = MessageMode::parse("loud").unwrap_err().to_string();
        assert!(err.contains("normal, zero or shuffle"), "{err}");
    }

    #[test]
    fn an_empty_evaluation_is_an_error_not_nan() {
        let cfg = TrainConfig::default();
        let map = Arc::new(EventMap::build(&cfg.world).unwrap());
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        for (seeds, steps) in [(vec![], 10), (vec![1], 0)] {
            let setup = EvalSetup {
                seeds,
                steps,
                ..EvalSetup::from_config(&cfg, map.clone()).unwrap()
            };
            let err = evaluate_reference(ReferenceFleet::Random, &setup, &pool).unwrap_err();
            assert!(
                err.to_string().contains("at least one seed and one step"),
                "{err}"
            );
        }
    }
}
