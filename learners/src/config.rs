//! The training configuration: one typed struct, every field documented,
//! loaded from TOML (`[world]` holds the env-core world config), overridable
//! key by key with `--set`, and validated field by field.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use env_core::WorldConfig;

use crate::error::{LearnError, Result};

/// Which learner to train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Learned messages plus the mutual-information reward (rho > 0).
    Concomm,
    /// ConComm with rho = 0: messages, no MI reward.
    ConcommNomi,
    /// Independent DDPG: no messages.
    Ddpg,
}

impl Algo {
    /// Whether vehicles exchange messages.
    pub fn communicates(self) -> bool {
        self != Algo::Ddpg
    }
    /// Name used in files and logs.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Concomm => "concomm",
            Algo::ConcommNomi => "concomm-nomi",
            Algo::Ddpg => "ddpg",
        }
    }
}

/// How the communication actor is trained (eq. 10 of the paper, or the
/// gradient through every receiver).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MessageGradient {
    /// The paper's eq. 10: vehicle i's message m_i is trained by its effect
    /// on its own Q_i (through its own share 1/N of m_g), as a vehicle
    /// training alone could.
    Own,
    /// A message is trained by its effect on the receivers' Q, as the
    /// shared parameters allow: each replayed receiver re-computes one
    /// sender drawn uniformly among the messages it heard (the world's
    /// `sampled_sender`) and passes its gradient to that message, scaled by
    /// the number heard (an unbiased estimate of the sum over senders).
    Receivers,
}

/// What the Lagrangian learner's multiplier reads (`crate::lagrangian`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MultiplierSignal {
    /// The training fleet's cost, one dual-ascent step per environment
    /// step: the exploring policy's, which stays above small limits
    /// whatever the price (its noise drives vehicles dry), so the
    /// multiplier keeps rising.
    Training,
    /// The deterministic policy's cost on the `constraint_seeds` episodes
    /// (held out from the evaluation's), one multiplicative step per
    /// evaluation (`multiplier_log_lr`): the policy the constraint is
    /// stated for, so the multiplier can settle.
    Execution,
}

/// Which snapshot of the policy a run deploys: the one its summary, its
/// checkpoint's `concomm eval` and every policy read of the checkpoint use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Deploy {
    /// The networks as training left them (every run before this option).
    Last,
    /// The networks at the latest evaluation whose constraint-episode cost
    /// met the aim (`cost_aim * cost_limit`), under the Lagrangian
    /// learner's execution signal; the last networks where none did. A
    /// primal-dual learner's last policy oscillates about the aim: the run
    /// of experiment 11 at d = 0.001 whose cost stayed under it from 41,000
    /// to 48,000 steps, and whose price fell meanwhile, ended on a policy
    /// at 2.7 x the aim (docs/choices.md).
    LastWithinAim,
}

/// Every training parameter. Defaults follow the paper (section 6.1) where
/// it gives a value; `docs/choices.md` lists the others with their reasons.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Learner. Default `concomm`.
    pub algo: Algo,
    /// Seed of weights, exploration, replay sampling and episodes.
    pub seed: u64,
    /// Environment steps to train for. Default 30,000: about a minute and a
    /// half on two cores for the main job (configs/directional.toml, the
    /// update in two parts); with env v1 our runs learn to recharge by about 8,000 steps and
    /// level off from about 15,000 (docs/ablations.md); the paper trains 100,000+.
    pub total_steps: u64,
    /// Hidden width of every network. Paper: 64.
    pub hidden: usize,
    /// Message size k. Paper: 6.
    pub message_dim: usize,
    /// Weight rho of the MI reward (eq. 12). Paper: 0.5. Forced to 0 for
    /// `concomm-nomi` and unused by `ddpg`.
    pub rho: f64,
    /// Discount factor. Not given by the paper; 0.9 (a horizon of about 10
    /// steps; a battery cycle of the default world lasts 13 to 40): against
    /// 0.99, 0.97 and 0.95 it raised every native learner on both maps (3
    /// seeds, docs/ablations.md "Discount"), ConComm over the last 10
    /// evaluations from 16.41 to 19.35 (procedural) and from 15.79 to 18.51
    /// (Vienna).
    pub gamma: f64,
    /// Target-network averaging rate. Not given; 0.01 as in common DDPG setups.
    pub tau: f64,
    /// Learning rate of the moving actor.
    pub actor_lr: f64,
    /// Learning rate of the communication actor.
    pub comm_lr: f64,
    /// Learning rate of the critic.
    pub critic_lr: f64,
    /// Learning rate of the variation network q.
    pub variation_lr: f64,
    /// Gradients of each network are scaled to at most this global L2 norm
    /// (0 = off). Not in the paper; a guard against single huge updates
    /// (added while tuning, not measured on its own).
    pub max_grad_norm: f64,
    /// Weight of lambda * mean(logits^2) added to the actors' losses, so
    /// that their sigmoid outputs do not saturate (the MADDPG reference
    /// implementation uses 1e-3; without it our actors got stuck at 0 or 1).
    pub preact_penalty: f64,
    /// Logits within [-margin, margin] are free of `preact_penalty`, which
    /// then weighs only max(0, |logit| - margin)^2: the outputs are kept off
    /// their saturated ends without being pulled to the middle (with the
    /// cartesian mapping the middle is standing still). Default 0: the plain
    /// penalty. Not in the paper; measured in docs/ablations.md.
    pub preact_margin: f64,
    /// Clipped double Q (TD3): train a second critic and bootstrap from the
    /// smaller of the two target values, against the over-estimation the
    /// evaluation diagnostics measure (Q about 1.3 to 1.45 times the
    /// return). Not in the paper. Off by default (at the paper's settings
    /// it cost reward); on in `configs/directional.toml`, where it helped
    /// every learner (docs/ablations.md, "Clipped double Q at the best
    /// settings").
    pub twin_critics: bool,
    /// Delayed policy updates (TD3): the actors and the target networks
    /// step on every `policy_delay`-th update only, the critics on every
    /// one, so that the actors climb a critic that has settled a little
    /// further. 1, the paper's Algorithm 1, steps everything each update.
    /// The logged `actor_loss` is the mean over the updates that stepped
    /// the actors. Not in the paper: with 2 at the best settings the reward
    /// was level on both maps (3 seeds, docs/ablations.md, "Delayed policy
    /// updates"), so the default is the paper's 1.
    pub policy_delay: usize,
    /// Target policy smoothing (TD3): Gaussian noise of this standard
    /// deviation (in the actor's (0, 1) output units; TD3's 0.2 on
    /// [-1, 1] is 0.1 here), clipped to +-2.5 times it, is added to the
    /// target actor's move in each TD target, so that the target is an
    /// average over nearby moves rather than the peak of a sharp Q. 0, the
    /// paper's, adds none (and draws nothing, so runs repeat bit for bit).
    /// Not in the paper: with 0.1 at the best settings the reward was not
    /// resolved on either map (+0.45 [-0.07, 0.67] procedural, +0.10
    /// Vienna, 5 seeds, docs/ablations.md, "Target policy smoothing"), so
    /// the default is the paper's 0.
    pub target_noise: f64,
    /// Whose Q trains a message: `own` (the paper's eq. 10) or
    /// `receivers` (see [`MessageGradient`]). Default `own`: with the
    /// paper's mean `receivers` changed neither the reward nor the messages'
    /// use (3 seeds, both maps, docs/ablations.md "Whose Q trains a
    /// message"). Unused by `ddpg`.
    pub message_gradient: MessageGradient,
    /// Minibatch size K. Paper: 256.
    pub batch_size: usize,
    /// Parts the minibatch is split into for an update: each part's
    /// forward and backward passes run on their own thread (up to
    /// `threads`), and their gradients are added in a fixed order. Results
    /// depend on this number (a sum in two halves rounds differently from
    /// one sum), never on `threads`. Default 1, one pass over the whole
    /// minibatch, so that earlier runs repeat bit for bit; 2 lets an update
    /// use both cores of a 2-core machine (docs/performance.md).
    pub update_shards: usize,
    /// Updates of all networks after each environment step (after warm-up),
    /// each on a fresh minibatch: the update-to-data ratio. The paper's
    /// Algorithm 1 updates once per step, the default; more replays each
    /// transition more often for the same samples, at that many times the
    /// update cost (measured in docs/ablations.md).
    pub updates_per_step: usize,
    /// Replay capacity in vehicle transitions, one buffer shared by the
    /// fleet (one environment step stores N). The paper's "10^5" belongs to
    /// its per-vehicle Algorithm 1; 400,000 (a 30,000-step run's whole
    /// history with 12 vehicles) raised the last-10 reward of all three
    /// learners on both maps over 100,000 (docs/ablations.md, "Replay
    /// capacity"). Memory: about 1.6 KB per transition on `paper`.
    pub replay_capacity: usize,
    /// Environment steps of uniform random moves before learning starts.
    pub warmup_steps: u64,
    /// Standard deviation of the Gaussian exploration noise added to the
    /// actor's outputs in [0, 1] (clipped; the polar angle wraps instead).
    pub exploration_std: f64,
    /// Exploration noise at the end of the schedule: the standard deviation
    /// goes linearly from `exploration_std` at the end of warm-up to this
    /// over `exploration_decay_steps` steps, then stays. Used only when
    /// `exploration_decay_steps > 0`. Not in the paper (constant noise);
    /// measured in docs/ablations.md.
    pub exploration_final_std: f64,
    /// Steps after warm-up over which the noise decays to
    /// `exploration_final_std`. Default 0: constant noise, as in the paper.
    pub exploration_decay_steps: u64,
    /// Length of the replayed sequences the GRUs are trained on, starting
    /// from the stored hidden state (1 = the stored state only). Default 1:
    /// on the tiny test world it learned on both seeds tried, 4 on one of
    /// them at a third of the speed (docs/choices.md).
    pub seq_len: usize,
    /// Steps of reward summed before the critic bootstraps (the n-step TD
    /// target of D4PG): the target is `r_t + gamma r_t+1 + ... +
    /// gamma^(n-1) r_t+n-1 + gamma^n Q'(o_t+n, mu'(o_t+n))`. The window
    /// stops early at a termination, an episode boundary or the newest
    /// stored step; the MI reward enters for step t only. Not in the paper
    /// (n = 1, the default); measured in docs/ablations.md (n = 3 and 5 did
    /// worse).
    pub n_step: usize,
    /// Rewards are multiplied by this before the critic sees them, so that
    /// Q-values stay near 1 in magnitude (rewards here are tens per step).
    pub reward_scale: f64,
    /// Environment steps between evaluations. Paper: 200.
    pub eval_every: u64,
    /// Seeds of the evaluation episodes (execution phase), fixed so that
    /// every evaluation and every algorithm sees the same episodes.
    pub eval_seeds: Vec<u64>,
    /// Steps of each evaluation episode.
    pub eval_steps: u32,
    /// Environment steps between checkpoints (0: only at the end).
    pub checkpoint_every: u64,
    /// Worker threads for evaluation episodes and for the minibatch parts
    /// of an update (`update_shards`); results do not depend on it.
    pub threads: usize,
    /// The Lagrangian learner (the paper's future work, hard battery
    /// constraints; `crate::lagrangian`): the battery penalty of the
    /// training reward becomes a learned multiplier on the cost (1 on a
    /// depletion event), raised while the training fleet's cost per
    /// vehicle-step exceeds `cost_limit` and lowered below it. The world's
    /// `depletion_penalty` still prices the evaluations, so their rewards
    /// compare with every other run's. Default false.
    pub lagrangian: bool,
    /// The constraint `d` of the Lagrangian learner: depletion events per
    /// vehicle-step it aims to stay below (0.001: 1,000 per million, about
    /// the rate of the best penalty-trained policies at execution,
    /// docs/ablations.md).
    pub cost_limit: f64,
    /// The share of `cost_limit` the multiplier steers the cost to: its
    /// updates read `cost - cost_aim * d`. 1 (the default) aims at the limit
    /// itself, where a controller that works leaves about half of unseen
    /// episodes' costs above d; below 1 keeps a margin, for a bound that
    /// must hold on episodes the price was not fitted to (docs/choices.md).
    pub cost_aim: f64,
    /// Step size of the multiplier's dual ascent, per environment step:
    /// `lambda += multiplier_lr * (fleet cost - cost_limit)`. 0.05 lifts it
    /// from 0 to about the default penalty (40) within the warm-up, when
    /// random moves deplete on most vehicle-steps.
    pub multiplier_lr: f64,
    /// The multiplier at step 0 (0: no price until costs are seen).
    pub multiplier_init: f64,
    /// Which cost the multiplier's dual ascent reads. Default `training`,
    /// the textbook per-step update (the `full` campaign's runs);
    /// `execution` reads the deterministic policy at each evaluation.
    pub multiplier_signal: MultiplierSignal,
    /// Step of `log lambda` per evaluation under `multiplier_signal =
    /// "execution"`, times the relative error (cost - d) / d clipped to
    /// [-1, 1]: 0.05 changes the price by at most 5% per evaluation, a
    /// factor of 2 in 14 evaluations (2,800 steps at `eval_every = 200`),
    /// slow beside the noise of one evaluation's cost (about 7 events at
    /// d = 0.001 on 3 x 200 steps of 12 vehicles).
    pub multiplier_log_lr: f64,
    /// Evaluations whose constraint-episode costs the execution signal
    /// averages before it steps: the error relative to d of the mean cost
    /// over the last `multiplier_window` evaluations, clipped to [-1, 1].
    /// 1 (the default, the `full` campaign's first runs) steps on each
    /// evaluation's cost alone; the clip then makes the multiplier settle
    /// where the *median* evaluation meets the aim, and a policy's cost is
    /// skewed (most evaluations a few events, some ten times more), so its
    /// mean stayed 1.2 to 1.8 x the aim at d = 0.0003 (docs/choices.md).
    /// The mean over a window rarely reaches the clip, so the price settles
    /// where the mean cost meets the aim; a window forgets the young
    /// fleet's costs after `multiplier_window` evaluations, where a moving
    /// average took 50 to forget costs 200 times the aim.
    pub multiplier_window: usize,
    /// Seeds of the episodes (`eval_steps` long) whose cost the multiplier
    /// reads under `multiplier_signal = "execution"`: apart from
    /// `eval_seeds`, so the reported execution phase is not the one the
    /// multiplier was fitted to.
    pub constraint_seeds: Vec<u64>,
    /// Which snapshot the run deploys ([`Deploy`]). Default `last`;
    /// `last-within-aim` needs `lagrangian = true` and `multiplier_signal =
    /// "execution"`, whose constraint episodes it reads.
    pub deploy: Deploy,
    /// The world.
    pub world: WorldConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Concomm,
            seed: 0,
            total_steps: 30_000,
            hidden: 64,
            message_dim: 6,
            rho: 0.5,
            gamma: 0.9,
            tau: 0.01,
            actor_lr: 1e-3,
            comm_lr: 1e-3,
            critic_lr: 1e-3,
            variation_lr: 1e-3,
            max_grad_norm: 10.0,
            preact_penalty: 1e-3,
            preact_margin: 0.0,
            twin_critics: false,
            policy_delay: 1,
            target_noise: 0.0,
            message_gradient: MessageGradient::Own,
            batch_size: 256,
            update_shards: 1,
            updates_per_step: 1,
            replay_capacity: 400_000,
            warmup_steps: 1_000,
            exploration_std: 0.1,
            exploration_final_std: 0.0,
            exploration_decay_steps: 0,
            seq_len: 1,
            n_step: 1,
            reward_scale: 0.1,
            eval_every: 200,
            eval_seeds: vec![1000, 1001, 1002],
            eval_steps: 200,
            checkpoint_every: 5_000,
            threads: 2,
            lagrangian: false,
            cost_limit: 0.001,
            cost_aim: 1.0,
            multiplier_lr: 0.05,
            multiplier_init: 0.0,
            multiplier_signal: MultiplierSignal::Training,
            multiplier_log_lr: 0.05,
            multiplier_window: 1,
            constraint_seeds: vec![2000, 2001, 2002],
            deploy: Deploy::Last,
            world: WorldConfig::paper(),
        }
    }
}

impl TrainConfig {
    /// Whether training plays the `constraint_seeds` episodes: only the
    /// Lagrangian learner's execution signal reads them.
    pub fn plays_constraint_seeds(&self) -> bool {
        self.lagrangian && self.multiplier_signal == MultiplierSignal::Execution
    }

    /// The cost the multiplier steers to, `cost_aim * cost_limit` (both
    /// signals read their error against it).
    pub fn cost_target(&self) -> f64 {
        self.cost_aim * self.cost_limit
    }

    /// Parses TOML text: every key overrides the defaults; `[world]` may
    /// name a `scenario`.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let v = env_core::config::toml_to_value(text).map_err(|e| match e {
            env_core::EnvError::ConfigParse(m) => LearnError::Config(m),
            env_core::EnvError::InvalidConfig { field, message } => {
                LearnError::InvalidConfig { field, message }
            }
            other => LearnError::Env(other),
        })?;
        Self::from_value(v)
    }

    /// The dotted key of the first value in a config tree `v` (as read from
    /// a file) that does not deserialize on its own into its field, e.g.
    /// `rho` for `rho = "high"`, `world.comm.range` for a string range: what
    /// a type error names, since serde's own message has no key.
    pub fn first_bad_value(v: &Value) -> Option<String> {
        let base = Self::default().to_value();
        for (k, val) in v.as_object()? {
            if k == "world" {
                continue;
            }
            let mut tree = base.clone();
            tree[k.as_str()] = val.clone();
            if serde_json::from_value::<Self>(tree).is_err() {
                return Some(k.clone());
            }
        }
        let world = v.get("world")?;
        let mut leaves = Vec::new();
        env_core::config::collect_leaves(world, "", &mut leaves);
        let paper = WorldConfig::paper().to_value();
        leaves.into_iter().find_map(|(path, leaf)| {
            let mut tree = paper.clone();
            let mut node = &mut tree;
            for part in path.split('.') {
                node = node.as_object_mut()?.get_mut(part)?;
            }
            *node = leaf;
            serde_json::from_value::<WorldConfig>(tree)
                .is_err()
                .then(|| format!("world.{path}"))
        })
    }

    /// Builds a config from a JSON-like tree over the defaults.
    pub fn from_value(mut v: Value) -> Result<Self> {
        let world = match v.as_object_mut().and_then(|o| o.remove("world")) {
            None => WorldConfig::paper(),
            Some(w) => WorldConfig::from_value(w)?,
        };
        let mut tree = Self::default().to_value();
        if let (Some(t), Some(o)) = (tree.as_object_mut(), v.as_object()) {
            for (k, val) in o {
                t.insert(k.clone(), val.clone());
            }
            t.insert("world".into(), world.to_value());
        }
        let cfg: Self =
            serde_json::from_value(tree).map_err(|e| LearnError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config as a JSON tree.
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).expect("TrainConfig always serialises")
    }

    /// The config as TOML text (the `config.toml` of a run).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("TrainConfig always serialises to TOML")
    }

    /// Sets one dotted key from a TOML value (`world.comm.dropout=0.1`),
    /// then validates.
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        self.set_all(&[(key, value)])
    }

    /// Applies `key=value` overrides in order and validates once, after the
    /// last (so `world.map.source` and `world.map.path` may come in either
    /// order). On an error nothing is changed.
    pub fn set_all<K: AsRef<str>, V: AsRef<str>>(&mut self, sets: &[(K, V)]) -> Result<()> {
        let mut cfg = self.clone();
        for (k, v) in sets {
            cfg.set_unvalidated(k.as_ref(), v.as_ref())?;
        }
        cfg.validate()?;
        *self = cfg;
        Ok(())
    }

    /// Whether `key` is a training key (a top-level field other than the
    /// world table).
    pub fn is_key(key: &str) -> bool {
        key != "world"
            && Self::default()
                .to_value()
                .as_object()
                .is_some_and(|o| o.contains_key(key))
    }

    fn set_unvalidated(&mut self, key: &str, value: &str) -> Result<()> {
        if let Some(rest) = key.strip_prefix("world.") {
            if !WorldConfig::is_key(rest) {
                // Named as the user types it, with the prefix.
                let keys: Vec<String> = WorldConfig::keys()
                    .iter()
                    .map(|k| format!("world.{k}"))
                    .collect();
                return Err(LearnError::Config(format!(
                    "unknown config key `{key}`{}; world keys are typed with `world.`: {}",
                    env_core::config::did_you_mean(key, &keys),
                    keys.join(", ")
                )));
            }
            let parsed = env_core::config::parse_override_value(rest, value)?;
            self.world.set_value_unvalidated(rest, parsed)?;
            return Ok(());
        }
        let parsed = env_core::config::parse_override_value(key, value)?;
        let mut tree = self.to_value();
        let known = tree
            .as_object()
            .map(|o| o.contains_key(key) && key != "world")
            .unwrap_or(false);
        if !known {
            let mut keys: Vec<String> = tree
                .as_object()
                .map(|o| o.keys().cloned().collect())
                .unwrap_or_default();
            keys.retain(|k| k != "world");
            // A world key typed without its prefix is the likeliest slip.
            let hint = if WorldConfig::is_key(key) {
                format!("; did you mean `world.{key}`?")
            } else {
                let mut near = keys.clone();
                near.extend(WorldConfig::keys().iter().map(|k| format!("world.{k}")));
                env_core::config::did_you_mean(key, &near)
            };
            return Err(LearnError::Config(format!(
                "unknown config key `{key}`{hint}; known keys: {}, and world.* (see `concomm keys`)",
                keys.join(", ")
            )));
        }
        tree[key] = parsed;
        *self = serde_json::from_value(tree)
            .map_err(|e| LearnError::Config(format!("`{key}`: {e}")))?;
        Ok(())
    }

    /// Checks every field ([`TrainConfig::validate`]) and returns the
    /// world's config as validated: what builds the run's world and its
    /// evaluation worlds without checking again.
    pub fn validated_world(&self) -> Result<env_core::ValidConfig> {
        self.validate_training_fields()?;
        let world = self.world.clone().validated()?;
        self.validate_with_world()?;
        Ok(world)
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.validate_training_fields()?;
        self.world.validate()?;
        self.validate_with_world()
    }

    /// The training fields' own ranges (checked before the world's).
    fn validate_training_fields(&self) -> Result<()> {
        let bad = |field: &str, msg: String| {
            Err(LearnError::InvalidConfig {
                field: field.into(),
                message: msg,
            })
        };
        let in_range = |field: &str, v: f64, lo: f64, hi: f64, lo_open: bool| -> Result<()> {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                bad(
                    field,
                    format!(
                        "expected a number in {}{lo}, {hi}], got {v}",
                        if lo_open { "(" } else { "[" }
                    ),
                )
            }
        };
        let int_in = |field: &str, v: u64, lo: u64, hi: u64| -> Result<()> {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                bad(
                    field,
                    format!("expected an integer in [{lo}, {hi}], got {v}"),
                )
            }
        };
        int_in("total_steps", self.total_steps, 1, 1 << 40)?;
        int_in("hidden", self.hidden as u64, 1, 4096)?;
        int_in("message_dim", self.message_dim as u64, 1, 256)?;
        in_range("rho", self.rho, 0.0, 1.0, false)?;
        in_range("gamma", self.gamma, 0.0, 1.0, false)?;
        if self.gamma >= 1.0 {
            return bad(
                "gamma",
                format!("expected a number in [0, 1), got {}", self.gamma),
            );
        }
        in_range("tau", self.tau, 0.0, 1.0, true)?;
        in_range("actor_lr", self.actor_lr, 0.0, 1.0, true)?;
        in_range("comm_lr", self.comm_lr, 0.0, 1.0, true)?;
        in_range("critic_lr", self.critic_lr, 0.0, 1.0, true)?;
        in_range("variation_lr", self.variation_lr, 0.0, 1.0, true)?;
        in_range("preact_penalty", self.preact_penalty, 0.0, 1e3, false)?;
        in_range("preact_margin", self.preact_margin, 0.0, 20.0, false)?;
        in_range("max_grad_norm", self.max_grad_norm, 0.0, 1e9, false)?;
        int_in("batch_size", self.batch_size as u64, 1, 1 << 16)?;
        int_in("update_shards", self.update_shards as u64, 1, 64)?;
        if self.update_shards > self.batch_size {
            return bad(
                "update_shards",
                format!(
                    "expected at most batch_size = {} parts of the minibatch, got {}",
                    self.batch_size, self.update_shards
                ),
            );
        }
        int_in("updates_per_step", self.updates_per_step as u64, 1, 64)?;
        int_in("policy_delay", self.policy_delay as u64, 1, 64)?;
        int_in("seq_len", self.seq_len as u64, 1, 64)?;
        int_in("n_step", self.n_step as u64, 1, 64)?;
        let n = self.world.num_vehicles;
        let min_capacity = (self.seq_len + 1) * n;
        if self.replay_capacity < min_capacity.max(self.batch_size)
            || self.replay_capacity > 100_000_000
        {
            return bad(
                "replay_capacity",
                format!(
                    "expected at least max(batch_size, (seq_len + 1) * num_vehicles) = {} transitions and at most 1e8, got {}",
                    min_capacity.max(self.batch_size),
                    self.replay_capacity
                ),
            );
        }
        int_in("warmup_steps", self.warmup_steps, 0, 1 << 40)?;
        in_range("exploration_std", self.exploration_std, 0.0, 10.0, false)?;
        in_range("target_noise", self.target_noise, 0.0, 1.0, false)?;
        in_range(
            "exploration_final_std",
            self.exploration_final_std,
            0.0,
            10.0,
            false,
        )?;
        int_in(
            "exploration_decay_steps",
            self.exploration_decay_steps,
            0,
            1 << 40,
        )?;
        in_range("reward_scale", self.reward_scale, 0.0, 1e6, true)?;
        int_in("eval_every", self.eval_every, 1, 1 << 40)?;
        if self.eval_seeds.is_empty() || self.eval_seeds.len() > 1000 {
            return bad(
                "eval_seeds",
                format!("expected 1 to 1000 seeds, got {}", self.eval_seeds.len()),
            );
        }
        int_in("eval_steps", self.eval_steps as u64, 1, 1 << 24)?;
        int_in("threads", self.threads as u64, 1, 256)?;
        in_range("cost_limit", self.cost_limit, 0.0, 1.0, false)?;
        if !(self.cost_aim > 0.0 && self.cost_aim <= 1.0) {
            return bad(
                "cost_aim",
                format!(
                    "expected a share of cost_limit in (0, 1] (1: aim at the limit), got {}",
                    self.cost_aim
                ),
            );
        }
        in_range("multiplier_lr", self.multiplier_lr, 0.0, 1e3, true)?;
        in_range("multiplier_log_lr", self.multiplier_log_lr, 0.0, 10.0, true)?;
        int_in("multiplier_window", self.multiplier_window as u64, 1, 1000)?;
        if self.plays_constraint_seeds() {
            if self.multiplier_init <= 0.0 {
                return bad(
                    "multiplier_init",
                    format!(
                        "expected a price above 0 with multiplier_signal = \"execution\", whose steps multiply it \
                         (e.g. the world's depletion_penalty), got {}",
                        self.multiplier_init
                    ),
                );
            }
            if self.cost_limit <= 0.0 {
                return bad(
                    "cost_limit",
                    "expected a limit above 0 with multiplier_signal = \"execution\", whose steps read the \
                     error relative to it, got 0"
                        .into(),
                );
            }
        }
        if self.deploy == Deploy::LastWithinAim && !self.plays_constraint_seeds() {
            return bad(
                "deploy",
                "expected \"last\" unless lagrangian = true and multiplier_signal = \"execution\": \
                 \"last-within-aim\" reads the cost of the constraint episodes, which only that signal plays"
                    .into(),
            );
        }
        if self.constraint_seeds.is_empty() || self.constraint_seeds.len() > 1000 {
            return bad(
                "constraint_seeds",
                format!(
                    "expected 1 to 1000 seeds, got {}",
                    self.constraint_seeds.len()
                ),
            );
        }
        // A config that never plays these episodes (a tuning run scored on
        // seeds 2000-2002) may share them.
        if let Some(s) = self
            .constraint_seeds
            .iter()
            .find(|s| self.plays_constraint_seeds() && self.eval_seeds.contains(s))
        {
            return bad(
                "constraint_seeds",
                format!(
                    "seed {s} is also an eval seed: the multiplier would be fitted to the episodes it is judged on"
                ),
            );
        }
        in_range(
            "multiplier_init",
            self.multiplier_init,
            0.0,
            crate::lagrangian::MAX_MULTIPLIER,
            false,
        )?;
        Ok(())
    }

    /// What the training fields must agree on with a valid world (checked
    /// after the world's own fields).
    fn validate_with_world(&self) -> Result<()> {
        let bad = |field: &str, msg: String| {
            Err(LearnError::InvalidConfig {
                field: field.into(),
                message: msg,
            })
        };
        self.world
            .comm
            .check_message_dim(self.effective_message_dim())?;
        if self.world.comm.aggregation == env_core::Aggregation::Attention
            && self.message_gradient == MessageGradient::Receivers
            && self.algo.communicates()
        {
            return bad(
                "message_gradient",
                "the attention aggregate re-computes the receiver's own message only (eq. 10); \
                 expected \"own\" with world.comm.aggregation = \"attention\", got \"receivers\""
                    .into(),
            );
        }
        Ok(())
    }

    /// The exploration noise's standard deviation at env step `step` (see
    /// `exploration_final_std`).
    pub fn exploration_std_at(&self, step: u64) -> f64 {
        if self.exploration_decay_steps == 0 {
            return self.exploration_std;
        }
        let done =
            step.saturating_sub(self.warmup_steps) as f64 / self.exploration_decay_steps as f64;
        let t = done.min(1.0);
        self.exploration_std + (self.exploration_final_std - self.exploration_std) * t
    }

    /// Message size actually used (0 for DDPG).
    pub fn effective_message_dim(&self) -> usize {
        if self.algo.communicates() {
            self.message_dim
        } else {
            0
        }
    }

    /// Length of one received aggregate m_g actually used: the message size,
    /// times 3 with `world.comm.aggregation = "directional"`, less the query
    /// and signature with `"attention"` (0 for DDPG).
    pub fn effective_received_dim(&self) -> usize {
        self.world.comm.received_dim(self.effective_message_dim())
    }

    /// MI weight actually used (0 unless ConComm).
    pub fn effective_rho(&self) -> f64 {
        if self.algo == Algo::Concomm {
            self.rho
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let c = TrainConfig::default();
        c.validate().unwrap();
        let back = TrainConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn attention_settings_that_cannot_work_are_refused_by_name() {
        let attention = |extra: &str| {
            TrainConfig::from_toml_str(&format!(
                "{extra}\n[world.comm]\naggregation = \"attention\"\n"
            ))
        };
        // configs/attention.toml's shape: 10 = query 2 + signature 2 + value 6.
        let ok = attention("message_dim = 10").unwrap();
        assert_eq!(ok.effective_received_dim(), 6);
        let err = attention("message_dim = 4").unwrap_err().to_string();
        assert!(
            err.contains("comm.attention_dim") && err.contains("length 4"),
            "{err}"
        );
        let err = attention("message_dim = 10\nmessage_gradient = \"receivers\"")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("message_gradient") && err.contains("\"own\""),
            "{err}"
        );
        // DDPG sends no messages: no message length to check.
        attention("algo = \"ddpg\"\nmessage_dim = 4").unwrap();
    }

    #[test]
    fn world_scenario_and_overrides_in_toml() {
        let c = TrainConfig::from_toml_str(
            "algo = \"ddpg\"\n[world]\nscenario = \"scale\"\nnum_vehicles = 9\n",
        )
        .unwrap();
        assert_eq!(c.algo, Algo::Ddpg);
        assert_eq!((c.world.width, c.world.num_vehicles), (80, 9));
    }

    #[test]
    fn exploration_noise_decays_linearly_after_warmup_then_stays() {
        let constant = TrainConfig::default();
        assert_eq!(constant.exploration_std_at(0), 0.1);
        assert_eq!(constant.exploration_std_at(1_000_000), 0.1);
        let c = TrainConfig {
            warmup_steps: 1_000,
            exploration_std: 0.1,
            exploration_final_std: 0.02,
            exploration_decay_steps: 10_000,
            ..TrainConfig::default()
        };
        assert_eq!(c.exploration_std_at(500), 0.1);
        assert_eq!(c.exploration_std_at(1_000), 0.1);
        assert!((c.exploration_std_at(6_000) - 0.06).abs() < 1e-12);
        assert!((c.exploration_std_at(11_000) - 0.02).abs() < 1e-12);
        assert!((c.exploration_std_at(50_000) - 0.02).abs() < 1e-12);
    }

    #[test]
    fn bad_values_and_unknown_keys_name_the_field() {
        let mut c = TrainConfig::default();
        for (key, value, want) in [
            ("gamma", "1.0", "gamma"),
            ("rho", "-0.1", "rho"),
            ("batch_size", "0", "batch_size"),
            ("updates_per_step", "0", "updates_per_step"),
            ("policy_delay", "0", "policy_delay"),
            ("update_shards", "0", "update_shards"),
            ("seq_len", "0", "seq_len"),
            ("n_step", "0", "n_step"),
            ("exploration_final_std", "-0.1", "exploration_final_std"),
            ("exploration_final_std", "nan", "exploration_final_std"),
            ("target_noise", "-0.1", "target_noise"),
            ("target_noise", "nan", "target_noise"),
            ("tau", "0", "tau"),
            ("eval_seeds", "[]", "eval_seeds"),
            ("world.num_vehicles", "0", "num_vehicles"),
            ("learning_rate", "0.1", "unknown config key `learning_rate`"),
            // The nearest key, as the user must type it.
            ("rhoo", "0.2", "unknown config key `rhoo`; did you mean `rho`?"),
            ("comm.range", "3", "did you mean `world.comm.range`?"),
            (
                "world.comm.rnage",
                "3",
                "unknown config key `world.comm.rnage`; did you mean `world.comm.range`?; world keys are typed with `world.`: ",
            ),
            ("algo", "\"ppo\"", "unknown variant `ppo`"),
            ("constraint_seeds", "[]", "constraint_seeds"),
            ("multiplier_log_lr", "0", "multiplier_log_lr"),
            ("multiplier_window", "0", "multiplier_window"),
            ("multiplier_window", "1001", "multiplier_window"),
            ("cost_aim", "0", "cost_aim"),
            ("cost_aim", "1.5", "cost_aim"),
            ("multiplier_signal", "\"eval\"", "unknown variant `eval`"),
            ("deploy", "\"best\"", "unknown variant `best`"),
            // It reads the constraint episodes, which only the execution
            // signal plays.
            ("deploy", "\"last-within-aim\"", "deploy"),
        ] {
            let err = c.set(key, value).unwrap_err().to_string();
            assert!(err.contains(want), "{key}={value}: {err}");
        }
        // The execution signal multiplies the price by a step relative to d.
        let mut lag = TrainConfig::default();
        lag.set("lagrangian", "true").unwrap();
        let err = lag
            .set("multiplier_signal", "\"execution\"")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("multiplier_init") && err.contains("got 0"),
            "{err}"
        );
        lag.set("multiplier_init", "40").unwrap();
        lag.set("multiplier_signal", "\"execution\"").unwrap();
        lag.set("deploy", "\"last-within-aim\"").unwrap();
        let err = lag.set("cost_limit", "0").unwrap_err().to_string();
        assert!(err.contains("cost_limit"), "{err}");
        let err = lag
            .set("constraint_seeds", "[7, 1001]")
            .unwrap_err()
            .to_string();
        assert!(err.contains("seed 1001 is also an eval seed"), "{err}");
        // Without the execution signal the seeds are never played, so a
        // tuning run's eval seeds may equal the defaults.
        let mut tuning = TrainConfig::default();
        tuning.set("eval_seeds", "[2000, 2001, 2002]").unwrap();
        let err = TrainConfig::from_toml_str("gama = 0.9")
            .unwrap_err()
            .to_string();
        assert!(err.contains("gama"), "{err}");
    }
}
