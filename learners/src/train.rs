//! The training loop, top to bottom: observation -> message -> aggregate ->
//! action -> reward -> replay -> update, with evaluation every `eval_every`
//! steps, metrics rows and atomic checkpoints. One [`Trainer`] holds all
//! the state that a resumed run needs to continue bit for bit.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use ndarray::Array2;

use env_core::rng::{stream_key, SplitMix64};
use env_core::{EventMap, World};

use crate::agent::{Agent, UpdateStats};
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::eval::{evaluate, EvalResult, EvalSetup};
use crate::metrics::MetricsRow;
use crate::replay::{Dims, Replay, StepRecord, ACTOR, COMM, CRITIC, NETS};

/// Sums since the last metrics row (stored in checkpoints by field name).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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
}

impl Recent {
    fn add(&mut self, s: &UpdateStats) {
        self.critic_loss += s.critic_loss;
        self.actor_loss += s.actor_loss;
        self.variation_loss += s.variation_loss;
        self.cross_entropy += s.cross_entropy;
        self.mutual_information += s.mutual_information;
        self.updates += 1;
    }
}

/// Per-step buffers of [`Trainer::step_once`], allocated once (no state:
/// every step overwrites them, so checkpoints need not save them).
struct StepScratch {
    obs: Vec<f32>,
    unit: Vec<f32>,
    physical: Vec<f32>,
    rewards: Vec<f32>,
    done: Vec<f32>,
    messages: Vec<f32>,
    received: Vec<f32>,
    self_weight: Vec<f32>,
    hidden_in: [Array2<f32>; NETS],
    comm_out: Array2<f32>,
}

impl StepScratch {
    fn new(n: usize, obs_dim: usize, k: usize, hidden: usize) -> Self {
        let h = || Array2::zeros((n, hidden));
        Self {
            obs: vec![0.0; n * obs_dim],
            unit: vec![0.0; 2 * n],
            physical: vec![0.0; 2 * n],
            rewards: vec![0.0; n],
            done: vec![0.0; n],
            messages: vec![0.0; n * k],
            received: vec![0.0; n * k],
            self_weight: vec![0.0; n],
            hidden_in: [h(), h(), h()],
            comm_out: h(),
        }
    }
}

/// A hidden state as a flat slice (our arrays are always contiguous).
fn flat(a: &Array2<f32>) -> &[f32] {
    a.as_slice().expect("hidden states are contiguous")
}

/// Everything a run holds; checkpoints save and restore all of it.
pub struct Trainer {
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
    /// Hidden states of the comm actor, moving actor and critic, `[N, H]`.
    pub hidden: [Array2<f32>; NETS],
    /// The comm actor's hidden state before the current messages.
    pub comm_hidden_in: Array2<f32>,
    /// Current messages m_i, `[N, k]` (computed for the current observation).
    pub messages: Vec<f32>,
    /// Current received aggregates m_g, `[N, k]`.
    pub received: Vec<f32>,
    /// Current self weights, `[N]`.
    pub self_weight: Vec<f32>,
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
    pool: rayon::ThreadPool,
    scratch: StepScratch,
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

impl Trainer {
    /// A fresh run.
    pub fn new(cfg: TrainConfig) -> Result<Self> {
        cfg.validate()?;
        let map = Arc::new(EventMap::build(&cfg.world)?);
        let mut world = World::with_map(cfg.world.clone(), map.clone())?;
        world.reset(episode_seed(cfg.seed, 0));
        let n = world.num_vehicles();
        let k = cfg.effective_message_dim();
        let world_obs_dim = world.obs_dim();
        let agent = Agent::new(&cfg, world_obs_dim, n);
        let dims = Dims {
            vehicles: n,
            obs: world.obs_dim(),
            msg: k,
            hidden: cfg.hidden,
        };
        // Regression: replay_capacity = 100000000 aborted the process
        // (`memory allocation of 25.6 GB failed`) instead of naming the field.
        env_core::memory::check_allocation(
            "replay_capacity",
            "the replay buffer",
            Replay::bytes_needed(cfg.replay_capacity, dims),
        )?;
        let replay = Replay::new(cfg.replay_capacity, dims);
        let hidden = cfg.hidden;
        let zeros = || Array2::zeros((n, hidden));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .build()
            .map_err(|e| {
                LearnError::Usage(format!("could not start {} threads: {e}", cfg.threads))
            })?;
        let run_id = new_run_id(cfg.seed);
        let mut t = Self {
            rng: SplitMix64::new(stream_key(cfg.seed, 0x7270_6c79)), // "rply"
            cfg,
            world,
            map,
            agent,
            replay,
            step: 0,
            episode: 0,
            hidden: [zeros(), zeros(), zeros()],
            comm_hidden_in: zeros(),
            messages: vec![0.0; n * k],
            received: vec![0.0; n * k],
            self_weight: vec![1.0; n],
            recent: Recent::default(),
            wall_time_before: 0.0,
            rows: Vec::new(),
            run_id,
            pool,
            scratch: StepScratch::new(n, world_obs_dim, k, hidden),
        };
        t.compute_messages()?;
        Ok(t)
    }

    /// Rebuilds the thread pool after a checkpoint load.
    pub fn pool_for(threads: usize) -> Result<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| LearnError::Usage(format!("could not start {threads} threads: {e}")))
    }

    /// Assembles a trainer from restored parts (checkpoints).
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        cfg: TrainConfig,
        world: World,
        map: Arc<EventMap>,
        agent: Agent,
        replay: Replay,
        rng: SplitMix64,
        step: u64,
        episode: u64,
        hidden: [Array2<f32>; NETS],
        comm_hidden_in: Array2<f32>,
        current: (Vec<f32>, Vec<f32>, Vec<f32>),
        recent: Recent,
        wall_time_before: f64,
        rows: Vec<MetricsRow>,
    ) -> Result<Self> {
        let pool = Self::pool_for(cfg.threads)?;
        let (messages, received, self_weight) = current;
        let scratch = StepScratch::new(
            cfg.world.num_vehicles,
            world.obs_dim(),
            agent.nets.message_dim(),
            cfg.hidden,
        );
        Ok(Self {
            cfg,
            world,
            map,
            agent,
            replay,
            rng,
            step,
            episode,
            hidden,
            comm_hidden_in,
            messages,
            received,
            self_weight,
            recent,
            wall_time_before,
            rows,
            run_id: String::new(), // the checkpoint's, set by its loader
            pool,
            scratch,
        })
    }

    /// message -> aggregate for the current observation.
    fn compute_messages(&mut self) -> Result<()> {
        let k = self.agent.nets.message_dim();
        self.comm_hidden_in.assign(&self.hidden[COMM]);
        if k == 0 {
            self.self_weight.fill(1.0);
            return Ok(());
        }
        self.agent.acting.messages(
            &self.agent.nets,
            self.world.observations(),
            &mut self.hidden[COMM],
            &mut self.messages,
        );
        self.world.aggregate_messages_weighted(
            &self.messages,
            k,
            &mut self.received,
            &mut self.self_weight,
        )?;
        Ok(())
    }

    /// One environment step and (after warm-up) one update of all networks.
    pub fn step_once(&mut self) -> Result<Option<UpdateStats>> {
        let n = self.world.num_vehicles();
        let sc = &mut self.scratch;
        // observation (messages and aggregates were computed for it already)
        sc.obs.copy_from_slice(self.world.observations());
        sc.hidden_in[COMM].assign(&self.comm_hidden_in);
        sc.hidden_in[ACTOR].assign(&self.hidden[ACTOR]);
        sc.hidden_in[CRITIC].assign(&self.hidden[CRITIC]);
        sc.comm_out.assign(&self.hidden[COMM]);
        // action
        let nets = &self.agent.nets;
        self.agent.acting.act(
            nets,
            &sc.obs,
            &self.received,
            &mut self.hidden[ACTOR],
            &mut sc.unit,
        );
        let mapping = self.cfg.world.action_mapping;
        if self.step < self.cfg.warmup_steps {
            for u in sc.unit.iter_mut() {
                *u = self.rng.next_f64() as f32;
            }
        } else {
            let std = self.cfg.exploration_std_at(self.step);
            for a in sc.unit.chunks_exact_mut(2) {
                crate::action::explore(mapping, a, std, &mut self.rng);
            }
        }
        self.agent.acting.track_critic(
            nets,
            &sc.obs,
            &sc.unit,
            &self.received,
            &mut self.hidden[CRITIC],
        );
        // reward
        crate::action::to_physical(&self.cfg.world, &sc.unit, &mut sc.physical);
        let info = self.world.step(&sc.physical, &mut sc.rewards)?;
        self.recent.reward += sc.rewards.iter().map(|&r| r as f64).sum::<f64>() / n as f64;
        self.recent.steps += 1;
        // next messages, from the observation after the step
        sc.messages.copy_from_slice(&self.messages);
        sc.received.copy_from_slice(&self.received);
        sc.self_weight.copy_from_slice(&self.self_weight);
        self.compute_messages()?;
        let sc = &mut self.scratch;
        for (d, &alive) in sc.done.iter_mut().zip(self.world.alive()) {
            *d = if alive { 0.0 } else { 1.0 };
        }
        // replay
        self.replay.push(&StepRecord {
            obs: &sc.obs,
            actions: &sc.unit,
            messages: &sc.messages,
            received: &sc.received,
            self_weight: &sc.self_weight,
            rewards: &sc.rewards,
            next_obs: self.world.observations(),
            next_received: &self.received,
            done: &sc.done,
            hidden_in: [
                flat(&sc.hidden_in[COMM]),
                flat(&sc.hidden_in[ACTOR]),
                flat(&sc.hidden_in[CRITIC]),
            ],
            hidden_out: [
                flat(&sc.comm_out),
                flat(&self.hidden[ACTOR]),
                flat(&self.hidden[CRITIC]),
            ],
            episode: self.episode,
        });
        self.step += 1;
        if info.truncated || info.terminated {
            self.episode += 1;
            self.world.reset(episode_seed(self.cfg.seed, self.episode));
            self.hidden.iter_mut().for_each(|h| h.fill(0.0));
            self.compute_messages()?;
        }
        // update
        if self.step > self.cfg.warmup_steps && self.replay.len >= self.cfg.seq_len {
            let stats = self.agent.update(&self.replay, &mut self.rng)?;
            self.recent.add(&stats);
            return Ok(Some(stats));
        }
        Ok(None)
    }

    /// Evaluates the current policy on the fixed seeds.
    pub fn evaluate(&self) -> Result<EvalResult> {
        let setup = EvalSetup::from_config(&self.cfg, self.map.clone());
        evaluate(&self.agent.nets, &setup, &self.pool)
    }

    fn metrics_row(&mut self, eval: &EvalResult, wall: f64) -> MetricsRow {
        let r = &self.recent;
        let per = |x: f64, k: u64| if k == 0 { 0.0 } else { x / k as f64 };
        let row = MetricsRow {
            step: self.step,
            wall_time_s: wall,
            sensing: eval.sensing,
            penalty: eval.penalty,
            avg_reward: eval.avg_reward,
            coverage: eval.coverage,
            train_reward: per(r.reward, r.steps),
            critic_loss: per(r.critic_loss, r.updates),
            actor_loss: per(r.actor_loss, r.updates),
            variation_loss: per(r.variation_loss, r.updates),
            cross_entropy: per(r.cross_entropy, r.updates),
            mutual_information: per(r.mutual_information, r.updates),
            updates: self.agent.updates,
            charging_share: eval.charging_share,
            stations_used: eval.stations_used as u64,
            mean_speed: eval.mean_speed,
            reward_spread: eval.reward_spread,
            q_mean: eval.q_mean,
            return_mean: eval.return_mean,
            message_std: eval.message_std_vehicles,
        };
        self.recent = Recent::default();
        row
    }

    /// Trains until `cfg.total_steps`, evaluating, writing metrics and
    /// checkpoints into `out` (if given). Shows progress on stderr.
    pub fn run(&mut self, out: Option<&Path>, progress: bool) -> Result<()> {
        if let Some(dir) = out {
            std::fs::create_dir_all(dir).map_err(|source| LearnError::Io {
                action: "could not create run folder",
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let started = Instant::now();
        let total = self.cfg.total_steps;
        let mut bar = Progress::new(progress, self.step, total, self.cfg.algo.name());
        while self.step < total {
            self.step_once()?;
            if self.step % self.cfg.eval_every == 0 || self.step == total {
                let eval = self.evaluate()?;
                let wall = self.wall_time_before + started.elapsed().as_secs_f64();
                let row = self.metrics_row(&eval, wall);
                bar.eval(row.avg_reward);
                self.rows.push(row);
                if let Some(dir) = out {
                    write_metrics(dir, &self.rows)?;
                }
            }
            let every = self.cfg.checkpoint_every;
            if let Some(dir) = out {
                if (every > 0 && self.step % every == 0) || self.step == total {
                    let wall = self.wall_time_before + started.elapsed().as_secs_f64();
                    crate::checkpoint::save(self, dir, wall)?;
                    write_learning_curve(dir, &self.rows)?;
                }
            }
            bar.tick(self.step);
        }
        bar.finish();
        Ok(())
    }

    /// Final evaluation summary (written as `summary.json`) and the
    /// evaluation it came from (its visit counts make `visits.png`).
    pub fn summary(&self) -> Result<(serde_json::Value, EvalResult)> {
        let eval = self.evaluate()?;
        let json = serde_json::json!({
            "algo": self.cfg.algo.name(),
            "steps": self.step,
            "updates": self.agent.updates,
            "eval_seeds": self.cfg.eval_seeds,
            "sensing_per_vehicle_step": eval.sensing,
            "penalty_per_vehicle_step": eval.penalty,
            "avg_reward_per_vehicle_step": eval.avg_reward,
            "coverage": eval.coverage,
            "diagnostics": crate::eval::diagnostics_json(&eval),
            "note": "our world and maps; these are not the paper's numbers",
        });
        Ok((json, eval))
    }
}

/// Writes all rows to `dir/metrics.csv` atomically.
pub fn write_metrics(dir: &Path, rows: &[MetricsRow]) -> Result<()> {
    let mut text = MetricsRow::header();
    for r in rows {
        text.push_str(&r.to_csv());
    }
    env_core::files::write_atomically(&dir.join("metrics.csv"), text.as_bytes())?;
    Ok(())
}

/// Writes `dir/learning_curve.png`: execution-phase average reward (blue),
/// sensing (green) and penalty (red) per vehicle and step against steps.
pub fn write_learning_curve(dir: &Path, rows: &[MetricsRow]) -> Result<()> {
    let series = |f: fn(&MetricsRow) -> f64| {
        rows.iter()
            .map(|r| (r.step as f64, f(r)))
            .collect::<Vec<_>>()
    };
    use crate::plot::{Axes, Series};
    let line = |name, f, colour| Series {
        name,
        points: series(f),
        colour,
    };
    let png = crate::plot::line_chart_png(
        &[
            line("SENSING", |r| r.sensing, [40, 160, 60]),
            line("PENALTY", |r| r.penalty, [210, 50, 40]),
            line("REWARD", |r| r.avg_reward, [30, 80, 200]),
        ],
        &Axes {
            x: "ENV STEPS",
            y: "PER VEHICLE STEP",
        },
        800,
        400,
    );
    env_core::files::write_atomically(&dir.join("learning_curve.png"), &png)?;
    Ok(())
}

/// A one-line progress display: redrawn in place on a terminal, a line per
/// tenth of the run otherwise (logs).
struct Progress {
    on: bool,
    tty: bool,
    start_step: u64,
    total: u64,
    name: &'static str,
    started: Instant,
    last_draw: Instant,
    last_eval: Option<f64>,
    next_line: u64,
}

impl Progress {
    fn new(on: bool, start_step: u64, total: u64, name: &'static str) -> Self {
        let tty = std::io::stderr().is_terminal();
        Self {
            on,
            tty,
            start_step,
            total,
            name,
            started: Instant::now(),
            last_draw: Instant::now(),
            last_eval: None,
            next_line: start_step,
        }
    }

    fn eval(&mut self, avg_reward: f64) {
        self.last_eval = Some(avg_reward);
    }

    fn line(&self, step: u64) -> String {
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let rate = (step - self.start_step) as f64 / secs;
        let left = if rate > 0.0 {
            (self.total - step) as f64 / rate
        } else {
            0.0
        };
        let frac = step as f64 / self.total as f64;
        let filled = (frac * 24.0) as usize;
        let eval = self
            .last_eval
            .map(|r| format!("  eval reward {r:.2}"))
            .unwrap_or_default();
        format!(
            "{:<13}[{}{}] {step}/{} steps  {rate:.0} steps/s  ETA {left:.0}s{eval}",
            self.name,
            "#".repeat(filled),
            "-".repeat(24 - filled),
            self.total
        )
    }

    fn tick(&mut self, step: u64) {
        if !self.on {
            return;
        }
        if self.tty {
            if self.last_draw.elapsed().as_millis() >= 200 {
                eprint!("\r{}", self.line(step));
                std::io::stderr().flush().ok();
                self.last_draw = Instant::now();
            }
        } else if step >= self.next_line {
            eprintln!("{}", self.line(step));
            self.next_line = step + (self.total / 10).max(1);
        }
    }

    fn finish(&mut self) {
        if self.on {
            if self.tty {
                eprintln!("\r{}", self.line(self.total));
            } else {
                eprintln!("{}", self.line(self.total));
            }
        }
    }
}
