//! What a training run holds between two steps, and nothing else: the
//! config, the world, the networks and optimisers, the replay, the random
//! stream, the counters and the metrics so far. A checkpoint saves and
//! restores exactly this ([`crate::checkpoint`]); the training loop that
//! advances it is [`crate::train`]. Neither imports the other's I/O.

use std::sync::Arc;

use env_core::rng::{stream_key, SplitMix64};
use env_core::{EventMap, World};

use crate::acting::ActingState;
use crate::agent::{Agent, UpdateStats};
use crate::config::TrainConfig;
use crate::error::Result;
use crate::lagrangian::Multiplier;
use crate::metrics::MetricsRow;
use crate::networks::Networks;
use crate::replay::{Dims, Replay};

/// Sums since the last metrics row (stored in checkpoints by field name).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Recent {
    /// Sum of per-vehicle rewards per step.
    pub reward: f64,
    /// Steps summed.
    pub steps: u64,
    /// Sums of update statistics.
    pub critic_loss: f64,
    /// Sum of actor losses.
    pub actor_loss: f64,
    /// Sum of variation losses.
    pub variation_loss: f64,
    /// Sum of cross entropies.
    pub cross_entropy: f64,
    /// Sum of MI estimates.
    pub mutual_information: f64,
    /// Updates summed.
    pub updates: u64,
    /// Sum over steps of the training fleet's depletion events per vehicle
    /// (the world's cost; absent from checkpoints before it was kept).
    pub cost: f64,
}

impl Recent {
    /// Adds one update's statistics.
    pub fn add(&mut self, s: &UpdateStats) {
        self.critic_loss += s.critic_loss;
        self.actor_loss += s.actor_loss;
        self.variation_loss += s.variation_loss;
        self.cross_entropy += s.cross_entropy;
        self.mutual_information += s.mutual_information;
        self.updates += 1;
    }
}

/// Everything a run holds between steps; checkpoints save and restore all
/// of it, so a resumed run continues bit for bit.
pub struct TrainState {
    /// The resolved config.
    pub cfg: TrainConfig,
    /// The training world.
    pub world: World,
    /// The shared event map (also used by evaluation worlds).
    pub map: Arc<EventMap>,
    /// Networks, optimisers and buffers.
    pub agent: Agent,
    /// Replay buffer.
    pub replay: Replay,
    /// Exploration and minibatch sampling.
    pub rng: SplitMix64,
    /// Environment steps taken.
    pub step: u64,
    /// Training episodes finished.
    pub episode: u64,
    /// The fleet's memories and current messages (the acting step's state).
    pub acting: ActingState,
    /// Sums since the last metrics row.
    pub recent: Recent,
    /// Wall time of earlier segments of this run (resumes), seconds.
    pub wall_time_before: f64,
    /// Metrics rows written so far.
    pub rows: Vec<MetricsRow>,
    /// Names this run in its checkpoint and replay files, so that files of
    /// two runs are never mixed on resume. Not used by training (two runs
    /// with one seed still train bit for bit alike).
    pub run_id: String,
    /// The Lagrangian learner's multiplier (`lagrangian = true`), else `None`.
    pub multiplier: Option<Multiplier>,
    /// The snapshot the run deploys under `deploy = "last-within-aim"`,
    /// once an evaluation met the aim; `None`: the last networks.
    pub deployed: Option<DeployedSnapshot>,
}

/// The networks of one evaluation, kept as the policy a run deploys
/// ([`crate::config::Deploy::LastWithinAim`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DeployedSnapshot {
    /// The step of the evaluation they played.
    pub step: u64,
    /// The networks as they were then.
    pub nets: Networks,
}

impl TrainState {
    /// The networks the run deploys: its kept snapshot if it has one, else
    /// the last.
    pub fn deployed_nets(&self) -> &Networks {
        self.deployed.as_ref().map_or(&self.agent.nets, |d| &d.nets)
    }

    /// The step of the policy the run deploys.
    pub fn deployed_step(&self) -> u64 {
        self.deployed.as_ref().map_or(self.step, |d| d.step)
    }

    /// The state of a fresh run at step 0: the world reset to the first
    /// training episode, fresh networks, an empty replay, and the messages
    /// for the first observation.
    pub fn new(cfg: TrainConfig) -> Result<Self> {
        let world_cfg = cfg.validated_world()?;
        let map = Arc::new(EventMap::build(&world_cfg)?);
        let mut world = World::from_valid(world_cfg, map.clone())?;
        world.reset(episode_seed(cfg.seed, 0));
        let n = world.num_vehicles();
        let k = cfg.effective_message_dim();
        let agent = Agent::new(&cfg, world.obs_dim());
        let mut acting = ActingState::new(&agent.nets, n);
        acting.listen(&agent.nets, &world)?;
        let dims = Dims {
            vehicles: n,
            obs: world.obs_dim(),
            msg: k,
            received: cfg.effective_received_dim(),
            hidden: cfg.hidden,
        };
        // Regression: replay_capacity = 100000000 aborted the process
        // (`memory allocation of 25.6 GB failed`) instead of naming the field.
        env_core::memory::check_allocation(
            "replay_capacity",
            "the replay buffer",
            Replay::bytes_needed(cfg.replay_capacity, dims, cfg.lagrangian),
        )?;
        let replay = Replay::with_costs(cfg.replay_capacity, dims, cfg.lagrangian);
        Ok(Self {
            rng: SplitMix64::new(stream_key(cfg.seed, 0x7270_6c79)), // "rply"
            world,
            map,
            agent,
            replay,
            step: 0,
            episode: 0,
            acting,
            recent: Recent::default(),
            wall_time_before: 0.0,
            rows: Vec::new(),
            run_id: new_run_id(cfg.seed),
            multiplier: cfg.lagrangian.then(|| Multiplier::new(cfg.multiplier_init)),
            deployed: None,
            cfg,
        })
    }
}

/// A fresh run id: the clock, the process and the seed, hashed to 16 hex
/// digits (unique enough to tell runs apart; never part of training).
fn new_run_id(seed: u64) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let key = stream_key(nanos ^ u64::from(std::process::id()).rotate_left(40), seed);
    format!("{key:016x}")
}

/// Seed of training episode `e`.
pub fn episode_seed(seed: u64, e: u64) -> u64 {
    stream_key(seed ^ 0x7472_6169_6e00_0000, e) // "train"
}
