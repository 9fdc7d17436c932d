//! The training loop, top to bottom: observation -> message -> aggregate ->
//! action -> reward -> replay -> update, with evaluation every `eval_every`
//! steps, metrics rows and atomic checkpoints. One [`Trainer`] holds all
//! the state that a resumed run needs to continue bit for bit.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

use ndarray::Array2;

use crate::agent::UpdateStats;
use crate::config::{Deploy, MultiplierSignal, TrainConfig};
use crate::error::{LearnError, Result};
use crate::eval::{evaluate, evaluate_reference, EvalResult, EvalSetup, ReferenceFleet};
use crate::metrics::MetricsRow;
use crate::networks::{ACTOR, COMM, CRITIC, NETS};
use crate::plot::Reference;
use crate::replay::StepRecord;
use crate::state::{episode_seed, DeployedSnapshot, Recent, TrainState};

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
    sampled_sender: Vec<f32>,
    sampled_direction: Vec<f32>,
    hidden_in: [Array2<f32>; NETS],
    comm_out: Array2<f32>,
}

impl StepScratch {
    fn new(n: usize, obs_dim: usize, (k, r): (usize, usize), hidden: usize) -> Self {
        let h = || Array2::zeros((n, hidden));
        Self {
            obs: vec![0.0; n * obs_dim],
            unit: vec![0.0; 2 * n],
            physical: vec![0.0; 2 * n],
            rewards: vec![0.0; n],
            done: vec![0.0; n],
            messages: vec![0.0; n * k],
            received: vec![0.0; n * r],
            self_weight: vec![0.0; n],
            sampled_sender: vec![0.0; n],
            sampled_direction: vec![0.0; 2 * n],
            hidden_in: [h(), h(), h()],
            comm_out: h(),
        }
    }
}

/// A hidden state as a flat slice (our arrays are always contiguous).
fn flat(a: &Array2<f32>) -> &[f32] {
    a.as_slice().expect("hidden states are contiguous")
}

/// A run in progress: its [`TrainState`] (everything a checkpoint saves)
/// plus what is rebuilt on load (threads, per-step buffers).
pub struct Trainer {
    /// Everything a resumed run needs to continue bit for bit.
    pub state: TrainState,
    pool: rayon::ThreadPool,
    scratch: StepScratch,
    /// The greedy and random fleets' execution-phase rewards under this
    /// run's protocol, measured once for the learning curve's reference
    /// lines (they touch no training state).
    references: Option<[Reference; 2]>,
    /// The run's execution-phase protocol, its world validated once.
    eval_setup: EvalSetup,
}

impl Trainer {
    /// A fresh run.
    pub fn new(cfg: TrainConfig) -> Result<Self> {
        Self::from_state(TrainState::new(cfg)?)
    }

    /// Continues a run from the checkpoint in its folder, exactly.
    pub fn resume(dir: &Path) -> Result<Self> {
        Self::from_state(crate::checkpoint::load(dir)?)
    }

    /// A trainer around a state (fresh, or restored by a checkpoint): only
    /// the thread pool and the per-step buffers are new.
    pub fn from_state(state: TrainState) -> Result<Self> {
        let pool = Self::pool_for(state.cfg.threads)?;
        let scratch = StepScratch::new(
            state.cfg.world.num_vehicles,
            state.world.obs_dim(),
            (
                state.agent.nets.message_dim(),
                state.agent.nets.received_dim(),
            ),
            state.cfg.hidden,
        );
        let eval_setup = EvalSetup::from_config(&state.cfg, state.map.clone())?;
        Ok(Self {
            state,
            pool,
            scratch,
            references: None,
            eval_setup,
        })
    }

    /// A pool of `threads` threads for the evaluation episodes and the
    /// minibatch's parts of an update.
    pub fn pool_for(threads: usize) -> Result<rayon::ThreadPool> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| LearnError::Usage(format!("could not start {threads} threads: {e}")))
    }

    /// One environment step and (after warm-up) `updates_per_step` updates
    /// of all networks; returns the last update's statistics.
    pub fn step_once(&mut self) -> Result<Option<UpdateStats>> {
        let n = self.state.world.num_vehicles();
        let sc = &mut self.scratch;
        let st = &mut self.state;
        // observation (messages and aggregates were computed for it already)
        sc.obs.copy_from_slice(st.world.observations());
        sc.hidden_in[COMM].assign(&st.acting.comm_hidden_in);
        sc.hidden_in[ACTOR].assign(&st.acting.hidden[ACTOR]);
        sc.hidden_in[CRITIC].assign(&st.acting.hidden[CRITIC]);
        sc.comm_out.assign(&st.acting.hidden[COMM]);
        // action, explored: uniform during warm-up, then Gaussian noise
        let (step, cfg, rng) = (st.step, &st.cfg, &mut st.rng);
        st.acting
            .act(&st.agent.nets, &sc.obs, &mut sc.unit, |unit| {
                if step < cfg.warmup_steps {
                    unit.iter_mut().for_each(|u| *u = rng.next_f64() as f32);
                } else {
                    let std = cfg.exploration_std_at(step);
                    for a in unit.chunks_exact_mut(2) {
                        crate::action::explore(cfg.world.action_mapping, a, std, rng);
                    }
                }
            });
        // reward
        crate::action::to_physical(&st.cfg.world, &sc.unit, &mut sc.physical);
        let info = st.world.step(&sc.physical, &mut sc.rewards)?;
        st.recent.reward += sc.rewards.iter().map(|&r| r as f64).sum::<f64>() / n as f64;
        st.recent.steps += 1;
        let cost = st.world.last_cost();
        st.recent.cost += cost.iter().map(|&c| c as f64).sum::<f64>() / n as f64;
        // next messages, from the observation after the step
        sc.messages.copy_from_slice(&st.acting.messages);
        sc.received.copy_from_slice(&st.acting.received);
        sc.self_weight.copy_from_slice(&st.acting.self_weight);
        for (dst, &j) in sc.sampled_sender.iter_mut().zip(&st.acting.sampled_sender) {
            *dst = j as f32;
        }
        sc.sampled_direction
            .copy_from_slice(&st.acting.sampled_direction);
        st.acting.listen(&st.agent.nets, &st.world)?;
        for (d, &alive) in sc.done.iter_mut().zip(st.world.alive()) {
            *d = if alive { 0.0 } else { 1.0 };
        }
        // replay: the Lagrangian learner keeps the sensing reward and the
        // cost apart, and prices the cost at each update (crate::lagrangian)
        let lagrangian = st.multiplier.is_some();
        st.replay.push(&StepRecord {
            obs: &sc.obs,
            actions: &sc.unit,
            messages: &sc.messages,
            received: &sc.received,
            self_weight: &sc.self_weight,
            sampled_sender: &sc.sampled_sender,
            sampled_direction: &sc.sampled_direction,
            rewards: if lagrangian {
                st.world.last_sensing()
            } else {
                &sc.rewards
            },
            next_obs: st.world.observations(),
            next_received: &st.acting.received,
            done: &sc.done,
            hidden_in: [
                flat(&sc.hidden_in[COMM]),
                flat(&sc.hidden_in[ACTOR]),
                flat(&sc.hidden_in[CRITIC]),
            ],
            hidden_out: [
                flat(&sc.comm_out),
                flat(&st.acting.hidden[ACTOR]),
                flat(&st.acting.hidden[CRITIC]),
            ],
            costs: if lagrangian {
                st.world.last_cost()
            } else {
                &[]
            },
            episode: st.episode,
        });
        // The warm-up's uniform moves are not the policy the constraint is
        // on: the multiplier starts to move with the learner's own moves.
        if let Some(m) = st
            .multiplier
            .as_mut()
            .filter(|_| st.step >= st.cfg.warmup_steps)
        {
            match st.cfg.multiplier_signal {
                MultiplierSignal::Training => {
                    m.observe(
                        st.world.last_cost(),
                        st.cfg.cost_target(),
                        st.cfg.multiplier_lr,
                    );
                }
                MultiplierSignal::Execution => m.observe_only(st.world.last_cost()),
            }
        }
        st.step += 1;
        if info.truncated || info.terminated {
            st.episode += 1;
            st.world.reset(episode_seed(st.cfg.seed, st.episode));
            st.acting.forget();
            st.acting.listen(&st.agent.nets, &st.world)?;
        }
        // update
        if st.step > st.cfg.warmup_steps && st.replay.len >= st.cfg.seq_len {
            if let Some(m) = &st.multiplier {
                st.agent.set_cost_price(m.value);
            }
            let (agent, replay, rng) = (&mut st.agent, &st.replay, &mut st.rng);
            // The pool runs the minibatch's parts (`update_shards`); one
            // part runs here, which spares a hand-over to a pool thread
            // and back per update (about 7% of the loop).
            let pool = (st.cfg.update_shards > 1).then_some(&self.pool);
            let mut update = || match pool {
                Some(pool) => pool.install(|| agent.update(replay, rng)),
                None => agent.update(replay, rng),
            };
            let mut stats = update()?;
            st.recent.add(&stats);
            for _ in 1..st.cfg.updates_per_step {
                stats = update()?;
                st.recent.add(&stats);
            }
            return Ok(Some(stats));
        }
        Ok(None)
    }

    /// Evaluates the current policy on the fixed seeds.
    pub fn evaluate(&self) -> Result<EvalResult> {
        evaluate(&self.state.agent.nets, &self.eval_setup, &self.pool)
    }

    /// The deterministic policy's depletion events per vehicle-step on the
    /// `constraint_seeds` episodes, where the multiplier reads them
    /// (`multiplier_signal = "execution"`), else `None`.
    fn constraint_cost(&self) -> Result<Option<f64>> {
        let cfg = &self.state.cfg;
        if self.state.multiplier.is_none() || !cfg.plays_constraint_seeds() {
            return Ok(None);
        }
        let setup = EvalSetup {
            seeds: cfg.constraint_seeds.clone(),
            ..self.eval_setup.clone()
        };
        let r = evaluate(&self.state.agent.nets, &setup, &self.pool)?;
        Ok(Some(r.depletions_per_million / 1e6))
    }

    /// The greedy heuristic's and random moves' rewards under this run's
    /// execution-phase protocol (measured on the first call).
    pub fn references(&mut self) -> Result<[Reference; 2]> {
        if let Some(r) = self.references {
            return Ok(r);
        }
        let score =
            |fleet| evaluate_reference(fleet, &self.eval_setup, &self.pool).map(|r| r.avg_reward);
        let r = [
            Reference {
                name: "greedy heuristic",
                avg_reward: score(ReferenceFleet::Greedy)?,
            },
            Reference {
                name: "random moves",
                avg_reward: score(ReferenceFleet::Random)?,
            },
        ];
        self.references = Some(r);
        Ok(r)
    }

    /// Writes `dir/learning_curve.png` from the rows so far, titled with
    /// the algorithm, map, seed and steps, the reference fleets as lines.
    pub fn write_learning_curve(&mut self, dir: &Path) -> Result<()> {
        let references = self.references()?;
        let cfg = &self.state.cfg;
        let title = format!(
            "{}, {}, training seed {}, {} of {} env steps",
            cfg.algo.name(),
            self.state.map.provenance,
            cfg.seed,
            self.state.step,
            cfg.total_steps
        );
        let png = crate::plot::learning_curve_png(&self.state.rows, &title, &references)?;
        env_core::files::write_atomically(&dir.join("learning_curve.png"), &png)?;
        Ok(())
    }

    fn metrics_row(&mut self, eval: &EvalResult, wall: f64) -> MetricsRow {
        let r = &self.state.recent;
        let per = |x: f64, k: u64| if k == 0 { 0.0 } else { x / k as f64 };
        let row = MetricsRow {
            step: self.state.step,
            wall_time_s: wall,
            sensing: eval.sensing,
            penalty: eval.penalty,
            avg_reward: eval.avg_reward,
            coverage: eval.coverage,
            train_reward: per(r.reward, r.steps),
            train_cost: per(r.cost, r.steps),
            critic_loss: per(r.critic_loss, r.updates),
            actor_loss: per(r.actor_loss, r.updates),
            variation_loss: per(r.variation_loss, r.updates),
            cross_entropy: per(r.cross_entropy, r.updates),
            mutual_information: per(r.mutual_information, r.updates),
            updates: self.state.agent.updates,
            charging_share: eval.charging_share,
            stations_used: eval.stations_used as u64,
            mean_speed: eval.mean_speed,
            reward_spread: eval.reward_spread,
            q_mean: eval.q_mean,
            return_mean: eval.return_mean,
            message_std: eval.message_std_vehicles,
        };
        self.state.recent = Recent::default();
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
        // A sitting that resumes says so, so TensorBoard drops what an
        // earlier one logged past the checkpoint's step.
        let mut events = match out {
            Some(dir) => Some(env_core::tensorboard::EventWriter::create(
                dir,
                (self.state.step > 0).then_some(self.state.step),
            )?),
            None => None,
        };
        let started = Instant::now();
        let total = self.state.cfg.total_steps;
        let mut bar = Progress::new(progress, self.state.step, total, self.state.cfg.algo.name());
        while self.state.step < total {
            self.step_once()?;
            if self.state.step.is_multiple_of(self.state.cfg.eval_every) || self.state.step == total
            {
                let eval = self.evaluate()?;
                let wall = self.state.wall_time_before + started.elapsed().as_secs_f64();
                let row = self.metrics_row(&eval, wall);
                bar.eval(row.avg_reward);
                self.state.rows.push(row);
                if let Some(dir) = out {
                    write_metrics(dir, &self.state.rows)?;
                }
                let constraint_cost = self.constraint_cost()?;
                if let Some(m) = self.state.multiplier.as_mut() {
                    if let Some(cost) = constraint_cost {
                        m.step_on_execution(
                            cost,
                            self.state.cfg.cost_target(),
                            self.state.cfg.multiplier_log_lr,
                            self.state.cfg.multiplier_window,
                        );
                    }
                    m.record_with(
                        self.state.step,
                        eval.depletions_per_million / 1e6,
                        constraint_cost,
                    );
                    if let Some(dir) = out {
                        m.write_csv(dir)?;
                    }
                }
                if self.state.cfg.deploy == Deploy::LastWithinAim
                    && constraint_cost.is_some_and(|c| c <= self.state.cfg.cost_target())
                {
                    self.state.deployed = Some(DeployedSnapshot {
                        step: self.state.step,
                        nets: self.state.agent.nets.clone(),
                    });
                }
                if let (Some(w), Some(row)) = (events.as_mut(), self.state.rows.last()) {
                    w.write_scalars(row.step, &row.scalars())?;
                }
            }
            let every = self.state.cfg.checkpoint_every;
            if let Some(dir) = out {
                if (every > 0 && self.state.step.is_multiple_of(every)) || self.state.step == total
                {
                    let wall = self.state.wall_time_before + started.elapsed().as_secs_f64();
                    crate::checkpoint::save(&self.state, dir, wall)?;
                    self.write_learning_curve(dir)?;
                }
            }
            bar.tick(self.state.step);
        }
        bar.finish();
        Ok(())
    }

    /// Final evaluation summary (written as `summary.json`) and the
    /// evaluation it came from (its visit counts make `visits.png`).
    pub fn summary(&self) -> Result<(serde_json::Value, EvalResult)> {
        let eval = evaluate(self.state.deployed_nets(), &self.eval_setup, &self.pool)?;
        let mut json = serde_json::json!({
            "algo": self.state.cfg.algo.name(),
            "steps": self.state.step,
            "updates": self.state.agent.updates,
            "eval_seeds": self.state.cfg.eval_seeds,
            "sensing_per_vehicle_step": eval.sensing,
            "penalty_per_vehicle_step": eval.penalty,
            "avg_reward_per_vehicle_step": eval.avg_reward,
            "coverage": eval.coverage,
            "diagnostics": crate::eval::diagnostics_json(&eval),
            "note": "our world and maps; these are not the paper's numbers",
        });
        if let Some(m) = &self.state.multiplier {
            json["lagrange_multiplier"] = m.value.into();
            json["cost_limit"] = self.state.cfg.cost_limit.into();
            json["depletions_per_million_vehicle_steps"] = eval.depletions_per_million.into();
        }
        if self.state.cfg.deploy != Deploy::Last {
            json["deployed_step"] = self.state.deployed_step().into();
        }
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
