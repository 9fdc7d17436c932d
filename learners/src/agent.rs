//! The learning vehicles: networks shared by all vehicles (as in the paper)
//! and one update of all networks
//! (the paper's eqs. 9 to 14). ConComm, ConComm (no MI) and DDPG are the
//! same code: DDPG has no message part (k = 0), no-MI sets rho = 0.

use ndarray::Array2;

use env_core::rng::SplitMix64;

use crate::attention;
use crate::config::{MessageGradient, TrainConfig};
use crate::error::{LearnError, Result};
use crate::mi::MiEstimator;
use crate::networks::{fill_row, Grads, Networks, Optimizers, ACTOR, COMM, CRITIC};
use crate::nn::{
    clip_grad_norm, soft_update, Adam, MlpCache, Params, RecurrentCache, RecurrentNet,
};
use crate::replay::{Dims, Replay};
use crate::shards::{add_part_grads, each_part, join_if, part_sizes};

/// Losses and diagnostics of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean squared TD error of the critic (eq. 11).
    pub critic_loss: f64,
    /// -mean Q(o, mu(o, m_g), m_g) (eqs. 9, 10).
    pub actor_loss: f64,
    /// MSE of the variation network.
    pub variation_loss: f64,
    /// E[-log q(m_g | traj_i)] in nats (Fig. 8).
    pub cross_entropy: f64,
    /// Mean MI estimate I(mu_i; m_g) in nats.
    pub mutual_information: f64,
}

/// One part of the minibatch (`update_shards`): the networks' input,
/// activation and gradient buffers for its rows. Every pass over a part
/// reads only its own rows and the shared, unchanged networks, so the parts
/// of one phase can run on different threads.
struct Part {
    buf: TrainBuffers,
    grads: Grads,
    /// Sums over this part's rows, added over the parts in order.
    sums: PartSums,
}

/// Per-part sums behind the update's statistics.
#[derive(Clone, Copy, Default)]
struct PartSums {
    variation_sq: f64,
    critic_sq: f64,
    critic2_sq: f64,
    q: f64,
}

struct TrainBuffers {
    critic: RecurrentCache<f32>,
    critic_pi: RecurrentCache<f32>,
    actor: RecurrentCache<f32>,
    comm: Option<RecurrentCache<f32>>,
    actor_target: RecurrentCache<f32>,
    critic_target: RecurrentCache<f32>,
    variation: Option<MlpCache<f32>>,
    /// Second critic and its target (`twin_critics`).
    twin: Option<(RecurrentCache<f32>, RecurrentCache<f32>)>,
    h0: [Array2<f32>; 3],
    h_next: [Array2<f32>; 2],
    received_last: Array2<f32>,
    message_last: Array2<f32>,
    /// The message of the sender drawn for each row's receiver (the
    /// attention aggregate's query gradient reads it; empty otherwise).
    sampled_message_last: Array2<f32>,
    self_weight: Vec<f32>,
    /// Direction weights of the re-computed message in m_g's blocks.
    sender_direction: Vec<[f32; 2]>,
    /// n-step discounted task reward of each row.
    reward: Vec<f32>,
    /// Factor on each row's target Q (gamma^n, 0 after a termination).
    bootstrap: Vec<f32>,
    mi: Vec<f32>,
    target: Vec<f32>,
    /// Target policy smoothing's noise per row (empty when it is off).
    target_noise: Vec<[f32; 2]>,
    /// (first slot, last slot, vehicle) of each row's window.
    samples: Vec<(usize, usize, usize)>,
}

/// A message's weight in each block of m_g, per unit of its share: 1 in
/// the mean block, then its direction weights (x, y) in the directional
/// aggregation's two further blocks.
fn block_weights(direction: [f32; 2]) -> [f32; 3] {
    [1.0, direction[0], direction[1]]
}

/// What the attention aggregate's re-computation reads of one row
/// ([`crate::attention`]; the receiver's own message, eq. 10).
fn attention_stored<'a>(
    rows: AttentionRows<'a>,
    row: usize,
    attention_dim: usize,
) -> attention::Stored<'a> {
    let (own, sampled, heard, self_weight) = rows;
    attention::Stored {
        attention_dim,
        own: own.row(row).to_slice().expect("contiguous"),
        sampled: sampled.row(row).to_slice().expect("contiguous"),
        heard: heard.row(row).to_slice().expect("contiguous"),
        self_weight: self_weight[row],
    }
}

/// The minibatch's own messages, sampled senders' messages, heard
/// aggregates and self weights (fields of [`TrainBuffers`], borrowed apart
/// from the caches that the passes write).
type AttentionRows<'a> = (&'a Array2<f32>, &'a Array2<f32>, &'a Array2<f32>, &'a [f32]);

/// The update's settings that every part reads.
#[derive(Clone, Copy)]
struct UpdateSettings {
    /// Rows of the whole minibatch (the mean's divisor in every loss).
    batch: usize,
    seq_len: usize,
    n_step: usize,
    gamma: f32,
    rho: f32,
    reward_scale: f32,
    message_gradient: MessageGradient,
    /// The actors and targets step on every this many updates.
    policy_delay: u64,
    /// Target policy smoothing's standard deviation (0: none).
    target_noise: f32,
    /// How the actor's outputs map to moves (for the smoothing's clip).
    action_mapping: env_core::ActionMapping,
    /// The query and signature length d with the attention aggregate, else
    /// `None` (the means, whose m_g is linear in each message).
    attention_dim: Option<usize>,
    /// The Lagrangian multiplier: the price of a stored cost in the TD
    /// target (read only from a replay with costs).
    cost_price: f32,
}

/// Networks, optimisers, MI moments and all buffers of the learner.
pub struct Agent {
    /// The networks.
    pub nets: Networks,
    /// Their optimisers.
    pub opt: Optimizers,
    /// Running moments of the MI estimate (absent for DDPG).
    pub mi: Option<MiEstimator>,
    /// Updates done so far.
    pub updates: u64,
    tau: f32,
    max_grad_norm: f64,
    settings: UpdateSettings,
    /// The minibatch's parts, in row order; their gradients are added into
    /// the first.
    parts: Vec<Part>,
    /// With several parts, the whole minibatch's received aggregates, the
    /// variation network's predictions of them and the MI reward (empty
    /// with one part): the MI estimator's running moments see the
    /// minibatch as one.
    mi_received: Vec<f32>,
    mi_predicted: Vec<f32>,
    mi_reward: Vec<f32>,
}

fn check_finite(update: u64, value: f64, what: &str) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LearnError::NonFinite {
            update,
            what: format!("{what} is {value}"),
        })
    }
}

/// Squared TD error of a critic's outputs (`cache.y`, `[rows, 1]`) against
/// `target`, summed over the rows, writing the gradient of the minibatch's
/// mean (over `batch` rows) into `cache.dy` (eq. 11).
fn td_loss(cache: &mut RecurrentCache<f32>, target: &[f32], batch: usize) -> f64 {
    let mut loss = 0.0f64;
    for (row, &t) in target.iter().enumerate() {
        let e = cache.y[[row, 0]] - t;
        loss += (e * e) as f64;
        cache.dy[[row, 0]] = 2.0 * e / batch as f32;
    }
    loss
}

fn check_grads(update: u64, grads: &dyn Params<f32>, net: &str) -> Result<()> {
    for k in 0..grads.tensor_count() {
        if let Some(bad) = grads.tensor(k).iter().find(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite {
                update,
                what: format!("gradient of {net}.{} holds {bad}", grads.tensor_name(k)),
            });
        }
    }
    Ok(())
}

impl Agent {
    /// A fresh agent for observations of length `obs`.
    pub fn new(cfg: &TrainConfig, obs: usize) -> Self {
        let k = cfg.effective_message_dim();
        let mut nets = Networks::new(
            obs,
            k,
            cfg.effective_received_dim(),
            cfg.hidden,
            env_core::rng::stream_key(cfg.seed, 0x6e6574),
        ); // "net"
        if cfg.twin_critics {
            nets.add_twin_critic(env_core::rng::stream_key(cfg.seed, 0x7477_696e));
            // "twin"
        }
        let opt = Optimizers::new(&nets, cfg);
        let r = cfg.effective_received_dim();
        Self::from_parts(cfg, nets, opt, (k > 0).then(|| MiEstimator::new(r)), 0)
    }

    /// An agent from saved parts (checkpoints).
    pub fn from_parts(
        cfg: &TrainConfig,
        nets: Networks,
        opt: Optimizers,
        mi: Option<MiEstimator>,
        updates: u64,
    ) -> Self {
        let (l, h, k, r) = (
            cfg.seq_len,
            nets.hidden(),
            nets.message_dim(),
            nets.received_dim(),
        );
        // The pre-activation penalty is a mean over a cache's rows: a part
        // weighs it by its share of the minibatch, so that the parts add up
        // to the whole minibatch's mean (a share of exactly 1 with one part).
        let penalised = |mut c: RecurrentCache<f32>, share: f64| {
            c.preact_penalty = (cfg.preact_penalty * share) as f32;
            c.preact_margin = cfg.preact_margin as f32;
            c
        };
        let attention = (cfg.world.comm.aggregation == env_core::Aggregation::Attention && k > 0)
            .then_some(cfg.world.comm.attention_dim);
        let buffers = |b: usize| TrainBuffers {
            critic: RecurrentCache::new(&nets.critic, b, l),
            critic_pi: RecurrentCache::new(&nets.critic, b, l),
            actor: penalised(
                RecurrentCache::new(&nets.actor, b, l),
                b as f64 / cfg.batch_size as f64,
            ),
            comm: nets.comm.as_ref().map(|c| {
                penalised(
                    RecurrentCache::new(c, b, l),
                    b as f64 / cfg.batch_size as f64,
                )
            }),
            actor_target: RecurrentCache::new(&nets.actor_target, b, 1),
            critic_target: RecurrentCache::new(&nets.critic_target, b, 1),
            variation: nets.variation.as_ref().map(|q| MlpCache::new(q, b)),
            twin: nets.twin.as_ref().map(|(c2, c2t)| {
                (
                    RecurrentCache::new(c2, b, l),
                    RecurrentCache::new(c2t, b, 1),
                )
            }),
            h0: [
                Array2::zeros((b, h)),
                Array2::zeros((b, h)),
                Array2::zeros((b, h)),
            ],
            h_next: [Array2::zeros((b, h)), Array2::zeros((b, h))],
            received_last: Array2::zeros((b, r)),
            message_last: Array2::zeros((b, k)),
            sampled_message_last: Array2::zeros((if attention.is_some() { b } else { 0 }, k)),
            self_weight: vec![0.0; b],
            sender_direction: vec![[0.0; 2]; b],
            reward: vec![0.0; b],
            bootstrap: vec![0.0; b],
            mi: vec![0.0; b],
            target: vec![0.0; b],
            target_noise: vec![[0.0; 2]; if cfg.target_noise > 0.0 { b } else { 0 }],
            samples: vec![(0, 0, 0); b],
        };
        // Validated configs have 1 <= update_shards <= batch_size; the clamp
        // keeps an unvalidated one from dividing by zero.
        let shards = cfg.update_shards.clamp(1, cfg.batch_size.max(1));
        let parts = part_sizes(cfg.batch_size, shards)
            .into_iter()
            .map(|rows| Part {
                buf: buffers(rows),
                grads: Grads::zeros_like(&nets),
                sums: PartSums::default(),
            })
            .collect();
        let b = cfg.batch_size;
        Self {
            nets,
            opt,
            mi,
            updates,
            tau: cfg.tau as f32,
            max_grad_norm: cfg.max_grad_norm,
            settings: UpdateSettings {
                batch: b,
                seq_len: cfg.seq_len,
                n_step: cfg.n_step,
                gamma: cfg.gamma as f32,
                rho: cfg.effective_rho() as f32,
                reward_scale: cfg.reward_scale as f32,
                message_gradient: cfg.message_gradient,
                policy_delay: cfg.policy_delay.max(1) as u64,
                target_noise: cfg.target_noise as f32,
                action_mapping: cfg.world.action_mapping,
                attention_dim: attention,
                cost_price: 0.0,
            },
            mi_received: vec![0.0; if shards > 1 { b * r } else { 0 }],
            mi_predicted: vec![0.0; if shards > 1 { b * r } else { 0 }],
            mi_reward: vec![0.0; if shards > 1 { b } else { 0 }],
            parts,
        }
    }

    /// Sets the price of a stored cost in the next updates' targets (the
    /// Lagrangian learner's multiplier, `crate::lagrangian`).
    pub fn set_cost_price(&mut self, price: f64) {
        self.settings.cost_price = price as f32;
    }

    /// One update of every network from a minibatch of `replay`, in the
    /// paper's order: the variation network and the MI reward (eqs. 12-14),
    /// the critic (eq. 11), the moving actor (eq. 9), the communication
    /// actor (eq. 10), then the target networks.
    ///
    /// Each phase's passes run part by part (`update_shards`), on the
    /// current rayon pool; between them, the MI estimate over the whole
    /// minibatch and each network's step: its parts' gradients added in
    /// order, checked, clipped, then Adam. With several parts, steps that
    /// touch different networks run side by side (the variation network's
    /// beside the critics' backward passes, the two actors' beside each
    /// other); each network's arithmetic is the same either way.
    pub fn update(&mut self, replay: &Replay, rng: &mut SplitMix64) -> Result<UpdateStats> {
        let set = self.settings;
        if replay.len < set.seq_len {
            return Err(LearnError::Usage(format!(
                "the replay holds {} steps; an update needs at least seq_len = {}",
                replay.len, set.seq_len
            )));
        }
        self.updates += 1;
        let u = self.updates;
        let dims = replay.dims;
        let parallel = self.parts.len() > 1;
        let mut stats = UpdateStats::default();
        // The windows are drawn in row order from one stream, whatever the
        // parts.
        for part in &mut self.parts {
            for s in part.buf.samples.iter_mut() {
                *s = replay.sample(rng, set.seq_len);
            }
        }
        // Target policy smoothing's noise, after the windows and in row
        // order too; none drawn when it is off.
        if set.target_noise > 0.0 {
            for part in &mut self.parts {
                for e in part.buf.target_noise.iter_mut() {
                    *e = crate::action::target_noise(set.target_noise, rng);
                }
            }
        }
        let nets = &self.nets;
        each_part(&mut self.parts, |p| {
            gather_minibatch(&mut p.buf, replay, set);
            p.sums = PartSums::default();
            variation_pass(p, nets, dims, set);
            forward_critics(p, nets, dims, set);
        });
        self.estimate_mi(dims, &mut stats)?;
        // The variation network's step, beside the critics' backward
        // passes (which read neither it nor its gradients).
        add_part_grads(&mut self.parts, |p| p.grads.variation.as_mut());
        let mut variation_grads = self.parts[0].grads.variation.take();
        let (nets, parts, max_norm) = (&mut self.nets, &mut self.parts, self.max_grad_norm);
        let (critic, twin) = (&nets.critic, &nets.twin);
        let (variation_step, ()) = join_if(
            parallel,
            || match (
                &mut nets.variation,
                &mut variation_grads,
                &mut self.opt.variation,
            ) {
                (Some(q), Some(qg), Some(opt)) => {
                    step_network(u, q, qg, opt, max_norm, "variation")
                }
                _ => Ok(()),
            },
            || each_part(parts, |p| backward_critics(p, critic, twin, set)),
        );
        self.parts[0].grads.variation = variation_grads;
        variation_step?;
        self.step_critics(&mut stats)?;
        // Delayed policy updates: the actors and targets wait
        // `policy_delay` updates. Their loss counts `policy_delay` times on
        // the updates that step them and not on the others, so that a mean
        // over whole cycles of updates is the mean over the actors' steps.
        if !u.is_multiple_of(set.policy_delay) {
            return Ok(stats);
        }
        let nets = &self.nets;
        each_part(&mut self.parts, |p| backward_actors(p, nets, dims, set));
        let q: f64 = self.parts.iter().map(|p| p.sums.q).sum();
        let actor_loss = -(q / set.batch as f64);
        check_finite(u, actor_loss, "actor loss (-Q of the actor's moves)")?;
        stats.actor_loss = actor_loss * set.policy_delay as f64;
        self.step_actors_and_targets()?;
        Ok(stats)
    }

    /// The MI reward of every row from the variation network's predictions
    /// over the whole minibatch (eqs. 12-14); nothing without messages.
    fn estimate_mi(&mut self, dims: Dims, stats: &mut UpdateStats) -> Result<()> {
        let Some(est) = &mut self.mi else {
            return Ok(());
        };
        let r = dims.received;
        let batch = if let [p] = self.parts.as_mut_slice() {
            // One part is the whole minibatch: no copies.
            let Some(qc) = &p.buf.variation else {
                return Ok(());
            };
            est.evaluate(
                p.buf.received_last.as_slice().expect("contiguous"),
                qc.y().as_slice().expect("contiguous"),
                r,
                &mut p.buf.mi,
            )
        } else {
            let mut at = 0;
            for p in &self.parts {
                let (Some(qc), n) = (&p.buf.variation, p.buf.reward.len() * r) else {
                    return Ok(());
                };
                self.mi_predicted[at..at + n]
                    .copy_from_slice(qc.y().as_slice().expect("contiguous"));
                self.mi_received[at..at + n]
                    .copy_from_slice(p.buf.received_last.as_slice().expect("contiguous"));
                at += n;
            }
            let batch = est.evaluate(
                &self.mi_received,
                &self.mi_predicted,
                r,
                &mut self.mi_reward,
            );
            let mut row = 0;
            for p in &mut self.parts {
                let rows = p.buf.mi.len();
                p.buf.mi.copy_from_slice(&self.mi_reward[row..row + rows]);
                row += rows;
            }
            batch
        };
        stats.cross_entropy = batch.cross_entropy;
        stats.mutual_information = batch.mean_mi;
        let sq: f64 = self.parts.iter().map(|p| p.sums.variation_sq).sum();
        stats.variation_loss = sq / (self.settings.batch * r) as f64;
        check_finite(
            self.updates,
            stats.variation_loss,
            "variation-network loss (MSE to the received messages)",
        )
    }

    /// The critic's step (and the second critic's) from the parts' TD
    /// gradients (eq. 11).
    fn step_critics(&mut self, stats: &mut UpdateStats) -> Result<()> {
        let u = self.updates;
        let batch = self.settings.batch as f64;
        let sq: f64 = self.parts.iter().map(|p| p.sums.critic_sq).sum();
        stats.critic_loss = sq / batch;
        check_finite(
            u,
            stats.critic_loss,
            "critic loss (TD error against reward and target Q)",
        )?;
        add_part_grads(&mut self.parts, |p| Some(&mut p.grads.critic));
        let (nets, g) = (&mut self.nets, &mut self.parts[0].grads);
        step_network(
            u,
            &mut nets.critic,
            &mut g.critic,
            &mut self.opt.critic,
            self.max_grad_norm,
            "critic",
        )?;
        if let Some((c2, _)) = &mut self.nets.twin {
            let sq2: f64 = self.parts.iter().map(|p| p.sums.critic2_sq).sum();
            check_finite(u, sq2 / batch, "second critic loss (TD error)")?;
            add_part_grads(&mut self.parts, |p| p.grads.critic2.as_mut());
            if let (Some(g2), Some(opt2)) =
                (&mut self.parts[0].grads.critic2, &mut self.opt.critic2)
            {
                step_network(u, c2, g2, opt2, self.max_grad_norm, "critic2")?;
            }
        }
        Ok(())
    }

    /// The moving actor's step (eq. 9) and the communication actor's (eq.
    /// 10), side by side with several parts, then Polyak averaging of the
    /// target networks.
    fn step_actors_and_targets(&mut self) -> Result<()> {
        let u = self.updates;
        add_part_grads(&mut self.parts, |p| Some(&mut p.grads.actor));
        add_part_grads(&mut self.parts, |p| p.grads.comm.as_mut());
        let parallel = self.parts.len() > 1;
        let (nets, opt, g) = (&mut self.nets, &mut self.opt, &mut self.parts[0].grads);
        let (max_norm, tau) = (self.max_grad_norm, self.tau);
        let (actor_step, comm_step) = join_if(
            parallel,
            || {
                step_network(
                    u,
                    &mut nets.actor,
                    &mut g.actor,
                    &mut opt.actor,
                    max_norm,
                    "actor",
                )
            },
            || match (&mut nets.comm, &mut g.comm, &mut opt.comm) {
                (Some(comm), Some(cg), Some(opt)) => {
                    step_network(u, comm, cg, opt, max_norm, "communication actor")
                }
                _ => Ok(()),
            },
        );
        actor_step?;
        comm_step?;
        soft_update(&mut nets.actor_target, &nets.actor, tau);
        soft_update(&mut nets.critic_target, &nets.critic, tau);
        if let Some((c2, c2t)) = &mut nets.twin {
            soft_update(c2t, c2, tau);
        }
        Ok(())
    }
}

/// One network's step from its (summed) gradients: checked for NaN and
/// infinities, clipped to `max_norm`, then Adam.
fn step_network<P: Params<f32>>(
    update: u64,
    net: &mut P,
    grads: &mut P,
    opt: &mut Adam<f32>,
    max_norm: f64,
    name: &str,
) -> Result<()> {
    check_grads(update, grads, name)?;
    clip_grad_norm(grads, max_norm);
    opt.update(net, grads);
    Ok(())
}

/// Copies a part's sequences (`buf.samples`) from the replay into the
/// networks' input buffers (and the hidden states, rewards and next inputs).
fn gather_minibatch(buf: &mut TrainBuffers, replay: &Replay, set: UpdateSettings) {
    let (d, k, r) = (replay.dims.obs, replay.dims.msg, replay.dims.received);
    let n = replay.dims.vehicles;
    let h = replay.dims.hidden;
    let l = set.seq_len;
    for (row, &(first, last, v)) in buf.samples.iter().enumerate() {
        // Whose message the update re-computes: the receiver's own
        // (eq. 10) or a sender it heard at the window's last step.
        let sender = match set.message_gradient {
            MessageGradient::Own => v,
            MessageGradient::Receivers => replay.sampled_sender[last * n + v] as usize,
        };
        for t in 0..l {
            let slot = (first + t) % replay.slots;
            let i = slot * n + v;
            let o = &replay.obs[i * d..(i + 1) * d];
            let a = &replay.actions[i * 2..i * 2 + 2];
            let mg = &replay.received[i * r..(i + 1) * r];
            fill_row(&mut buf.critic.x[t], row, &[o, a, mg]);
            fill_row(&mut buf.critic_pi.x[t], row, &[o, a, mg]);
            fill_row(&mut buf.actor.x[t], row, &[o, mg]);
            if let Some(c) = &mut buf.comm {
                let i = slot * n + sender;
                fill_row(&mut c.x[t], row, &[&replay.obs[i * d..(i + 1) * d]]);
            }
        }
        for net in [COMM, ACTOR, CRITIC] {
            let i0 = first * n + if net == COMM { sender } else { v };
            fill_row(
                &mut buf.h0[net],
                row,
                &[&replay.hidden_in[net][i0 * h..(i0 + 1) * h]],
            );
        }
        let i = last * n + v;
        let o = &replay.obs[i * d..(i + 1) * d];
        let a = &replay.actions[i * 2..i * 2 + 2];
        if let Some(q) = &mut buf.variation {
            fill_row(&mut q.x, row, &[o, a]);
        }
        fill_row(
            &mut buf.received_last,
            row,
            &[&replay.received[i * r..(i + 1) * r]],
        );
        let from = last * n + sender;
        fill_row(
            &mut buf.message_last,
            row,
            &[&replay.messages[from * k..(from + 1) * k]],
        );
        if set.attention_dim.is_some() {
            let j = replay.sampled_sender[i] as usize;
            let from = last * n + j;
            fill_row(
                &mut buf.sampled_message_last,
                row,
                &[&replay.messages[from * k..(from + 1) * k]],
            );
        }
        buf.self_weight[row] = replay.self_weight[i];
        buf.sender_direction[row] = match set.message_gradient {
            MessageGradient::Own => [0.0; 2],
            MessageGradient::Receivers => [
                replay.sampled_direction[2 * i],
                replay.sampled_direction[2 * i + 1],
            ],
        };
        let ret = replay.n_step_return(last, v, set.n_step, set.gamma, set.cost_price);
        buf.reward[row] = ret.reward;
        buf.bootstrap[row] = ret.bootstrap;
        // The target reads the state after the window's last step.
        let i = ret.bootstrap_slot * n + v;
        let next_o = &replay.next_obs[i * d..(i + 1) * d];
        let next_mg = &replay.next_received[i * r..(i + 1) * r];
        fill_row(&mut buf.actor_target.x[0], row, &[next_o, next_mg]);
        fill_row(
            &mut buf.critic_target.x[0],
            row,
            &[next_o, &[0.0, 0.0], next_mg],
        );
        fill_row(
            &mut buf.h_next[0],
            row,
            &[&replay.hidden_out[ACTOR][i * h..(i + 1) * h]],
        );
        fill_row(
            &mut buf.h_next[1],
            row,
            &[&replay.hidden_out[CRITIC][i * h..(i + 1) * h]],
        );
    }
}

/// The variation network q(m_g | o, a) on a part: its predictions (the MI
/// estimate reads them) and the gradient of its MSE to the received
/// aggregates; nothing without messages.
fn variation_pass(p: &mut Part, nets: &Networks, dims: Dims, set: UpdateSettings) {
    let (buf, g) = (&mut p.buf, &mut p.grads);
    let k = dims.received;
    if let (Some(q), Some(qc), Some(qg)) = (&nets.variation, &mut buf.variation, &mut g.variation) {
        q.forward(qc);
        let (y, qdy) = qc.y_and_dy();
        let pred = y.as_slice().expect("contiguous");
        let mg = buf.received_last.as_slice().expect("contiguous");
        let scale = 2.0 / (set.batch * k) as f32;
        let mut loss = 0.0f64;
        for ((dy, &p), &m) in qdy.iter_mut().zip(pred).zip(mg) {
            let e = p - m;
            loss += (e * e) as f64;
            *dy = scale * e;
        }
        p.sums.variation_sq = loss;
        qg.zero();
        q.backward(qc, qg);
    }
}

/// The target networks' value of the state after each window (clipped
/// double Q with the twin critic) and the online critics' forward pass, on
/// a part; neither reads what the update changes before the critics' step.
fn forward_critics(p: &mut Part, nets: &Networks, dims: Dims, set: UpdateSettings) {
    let buf = &mut p.buf;
    let d = dims.obs;
    let b = buf.reward.len();
    nets.actor_target
        .forward(&mut buf.actor_target, buf.h_next[0].view());
    for row in 0..b {
        let y = buf.actor_target.y.row(row);
        let mut a = [y[0], y[1]];
        if let Some(&noise) = buf.target_noise.get(row) {
            crate::action::add_noise(set.action_mapping, &mut a, noise);
        }
        let mut x = buf.critic_target.x[0].row_mut(row);
        x[d] = a[0];
        x[d + 1] = a[1];
    }
    nets.critic_target
        .forward(&mut buf.critic_target, buf.h_next[1].view());
    if let (Some((c2, c2t)), Some((c2c, c2tc))) = (&nets.twin, &mut buf.twin) {
        c2tc.x[0].assign(&buf.critic_target.x[0]);
        c2t.forward(c2tc, buf.h_next[1].view());
        for row in 0..b {
            let q2 = c2tc.y[[row, 0]];
            let q = &mut buf.critic_target.y[[row, 0]];
            *q = q.min(q2);
        }
        for (x2, x) in c2c.x.iter_mut().zip(&buf.critic.x) {
            x2.assign(x);
        }
        c2.forward(c2c, buf.h0[CRITIC].view());
    }
    nets.critic.forward(&mut buf.critic, buf.h0[CRITIC].view());
}

/// The critics' TD gradients on a part against r_hat = (1 - rho) r + rho
/// MI and the target networks (eq. 11).
fn backward_critics(
    p: &mut Part,
    critic: &RecurrentNet<f32>,
    twin: &Option<(RecurrentNet<f32>, RecurrentNet<f32>)>,
    set: UpdateSettings,
) {
    let (buf, g) = (&mut p.buf, &mut p.grads);
    for row in 0..buf.reward.len() {
        let r_hat = (1.0 - set.rho) * buf.reward[row] + set.rho * buf.mi[row];
        let next_q = buf.critic_target.y[[row, 0]];
        buf.target[row] = set.reward_scale * r_hat + buf.bootstrap[row] * next_q;
    }
    p.sums.critic_sq = td_loss(&mut buf.critic, &buf.target, set.batch);
    g.critic.zero();
    critic.backward(&mut buf.critic, &mut g.critic, false);
    if let (Some((c2, _)), Some((c2c, _)), Some(g2)) = (twin, &mut buf.twin, &mut g.critic2) {
        p.sums.critic2_sq = td_loss(c2c, &buf.target, set.batch);
        g2.zero();
        c2.backward(c2c, g2, false);
    }
}

/// The actors' gradients on a part: the moving actor mu(o, m_g) up the
/// (just stepped) critic's Q (eq. 9), with m_g re-computed from the
/// communication actor's current message, and the communication actor's
/// through that message's share of m_g (eq. 10, see [`MessageGradient`]).
fn backward_actors(p: &mut Part, nets: &Networks, dims: Dims, set: UpdateSettings) {
    let (buf, g) = (&mut p.buf, &mut p.grads);
    let (d, k, r) = (dims.obs, dims.msg, dims.received);
    let b = buf.reward.len();
    // m_g_new = m_g + w c (mu_m(o_j) - m_j): the receiver's aggregate
    // with one message re-computed, its own (j = i, eq. 10) or a
    // sampled sender's (`message_gradient = "receivers"`); with the mean
    // both weigh w = 1 / messages heard, in each block b of m_g times
    // c_b (1, then the direction weights with the directional aggregation).
    let last = set.seq_len - 1;
    if let (Some(comm), Some(cc)) = (&nets.comm, &mut buf.comm) {
        comm.forward(cc, buf.h0[COMM].view());
        if let Some(attention_dim) = set.attention_dim {
            let mut mg_new = vec![0.0; r];
            let rows = (
                &buf.message_last,
                &buf.sampled_message_last,
                &buf.received_last,
                &buf.self_weight[..],
            );
            for row in 0..b {
                attention_stored(rows, row, attention_dim)
                    .forward(cc.y.row(row).as_slice().expect("contiguous"), &mut mg_new);
                for (at, &m) in mg_new.iter().enumerate() {
                    buf.actor.x[last][[row, d + at]] = m;
                    buf.critic_pi.x[last][[row, d + 2 + at]] = m;
                }
            }
        } else {
            for row in 0..b {
                let w = buf.self_weight[row];
                let c = block_weights(buf.sender_direction[row]);
                for (block, &cb) in c.iter().enumerate().take(r / k.max(1)) {
                    for j in 0..k {
                        let at = block * k + j;
                        let mg_new = buf.received_last[[row, at]]
                            + w * cb * (cc.y[[row, j]] - buf.message_last[[row, j]]);
                        buf.actor.x[last][[row, d + at]] = mg_new;
                        buf.critic_pi.x[last][[row, d + 2 + at]] = mg_new;
                    }
                }
            }
        }
    }
    nets.actor.forward(&mut buf.actor, buf.h0[ACTOR].view());
    for row in 0..b {
        buf.critic_pi.x[last][[row, d]] = buf.actor.y[[row, 0]];
        buf.critic_pi.x[last][[row, d + 1]] = buf.actor.y[[row, 1]];
    }
    nets.critic
        .forward(&mut buf.critic_pi, buf.h0[CRITIC].view());
    p.sums.q = buf.critic_pi.y.iter().map(|&q| q as f64).sum::<f64>();
    buf.critic_pi.dy.fill(-1.0 / set.batch as f32);
    nets.critic.backward_input(&mut buf.critic_pi);
    for row in 0..b {
        buf.actor.dy[[row, 0]] = buf.critic_pi.dx[[row, d]];
        buf.actor.dy[[row, 1]] = buf.critic_pi.dx[[row, d + 1]];
    }
    g.actor.zero();
    nets.actor.backward(&mut buf.actor, &mut g.actor, k > 0);
    if let (Some(comm), Some(cc), Some(cg)) = (&nets.comm, &mut buf.comm, &mut g.comm) {
        if let Some(attention_dim) = set.attention_dim {
            let (mut d_mg, mut d_msg) = (vec![0.0; r], vec![0.0; k]);
            let rows = (
                &buf.message_last,
                &buf.sampled_message_last,
                &buf.received_last,
                &buf.self_weight[..],
            );
            for row in 0..b {
                for (at, dm) in d_mg.iter_mut().enumerate() {
                    *dm = buf.critic_pi.dx[[row, d + 2 + at]] + buf.actor.dx[[row, d + at]];
                }
                attention_stored(rows, row, attention_dim).backward(&d_mg, &mut d_msg);
                for (j, &dm) in d_msg.iter().enumerate() {
                    cc.dy[[row, j]] = dm;
                }
            }
        } else {
            for row in 0..b {
                // The re-computed message's weight in m_g is w; a sampled
                // sender stands for all 1 / w that were heard.
                let w = match set.message_gradient {
                    MessageGradient::Own => buf.self_weight[row],
                    MessageGradient::Receivers => 1.0,
                };
                let c = block_weights(buf.sender_direction[row]);
                for j in 0..k {
                    // d m = w sum_b c_b (dQ/dm_g + d(actor)/dm_g) in block b.
                    let mut grad = 0.0;
                    for (block, &cb) in c.iter().enumerate().take(r / k.max(1)) {
                        let at = block * k + j;
                        grad += cb
                            * (buf.critic_pi.dx[[row, d + 2 + at]] + buf.actor.dx[[row, d + at]]);
                    }
                    cc.dy[[row, j]] = w * grad;
                }
            }
        }
        cg.zero();
        comm.backward(cc, cg, false);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::Trainer;
    use crate::Algo;

    /// The gradients of every trained network after the first update of a
    /// fresh run. Learning rates of 1e-12 leave the f32 weights as they
    /// were, so the actors' gradients read the same critic in both runs.
    fn first_gradients(algo: Algo, shards: usize, seq_len: usize) -> Vec<(String, Vec<f32>)> {
        first_gradients_in(algo, shards, seq_len, |_| {})
    }

    /// [`first_gradients`] with `change` applied to the config.
    fn first_gradients_in(
        algo: Algo,
        shards: usize,
        seq_len: usize,
        change: impl Fn(&mut TrainConfig),
    ) -> Vec<(String, Vec<f32>)> {
        let mut cfg = TrainConfig {
            algo,
            warmup_steps: 40,
            batch_size: 24,
            seq_len,
            update_shards: shards,
            threads: 2,
            actor_lr: 1e-12,
            comm_lr: 1e-12,
            critic_lr: 1e-12,
            variation_lr: 1e-12,
            twin_critics: true,
            ..TrainConfig::default()
        };
        change(&mut cfg);
        let mut t = Trainer::new(cfg).unwrap();
        while t.step_once().unwrap().is_none() {}
        gradients(&t.state.agent)
    }

    /// The summed gradients of `agent` after its last update, by name.
    fn gradients(agent: &Agent) -> Vec<(String, Vec<f32>)> {
        let g = &agent.parts[0].grads;
        let mut nets: Vec<(&str, &dyn Params<f32>)> =
            vec![("actor", &g.actor), ("critic", &g.critic)];
        nets.extend(g.comm.as_ref().map(|c| ("comm", c as &dyn Params<f32>)));
        nets.extend(
            g.variation
                .as_ref()
                .map(|q| ("variation", q as &dyn Params<f32>)),
        );
        nets.extend(
            g.critic2
                .as_ref()
                .map(|c| ("critic2", c as &dyn Params<f32>)),
        );
        nets.iter()
            .flat_map(|(net, p)| {
                (0..p.tensor_count())
                    .map(move |k| (format!("{net}.{}", p.tensor_name(k)), p.tensor(k).to_vec()))
            })
            .collect()
    }

    /// Asserts that two gradient sets agree to `tol` relative to each
    /// tensor's largest value.
    fn assert_close(
        whole: &[(String, Vec<f32>)],
        parts: &[(String, Vec<f32>)],
        tol: f32,
        what: &str,
    ) {
        assert_eq!(whole.len(), parts.len());
        assert!(whole.iter().any(|(_, g)| g.iter().any(|&v| v != 0.0)));
        for ((name, a), (_, b)) in whole.iter().zip(parts) {
            let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let worst = a
                .iter()
                .zip(b)
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                worst <= tol * scale + 1e-9,
                "{what}: {name} differs by {worst} (largest {scale})"
            );
        }
    }

    #[test]
    fn a_sharded_update_mid_run_has_the_gradients_of_one_pass() {
        // A trained state (MI moments, Adam moments, a varied replay) with
        // the main job's settings, updated once in one part and once in
        // two from the same state and the same random stream.
        let mut cfg = TrainConfig {
            warmup_steps: 300,
            batch_size: 64,
            rho: 0.1667,
            threads: 2,
            ..TrainConfig::default()
        };
        cfg.world.comm.aggregation = env_core::Aggregation::Directional;
        let mut t = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..900 {
            t.step_once().unwrap();
        }
        let a = &t.state.agent;
        let mut opt = a.opt.clone();
        // Steps too small to move an f32 weight, so that the actors'
        // gradients read the same stepped critic in both.
        for (_, o) in opt.named_mut() {
            o.lr = 1e-12;
        }
        let agent = |shards| {
            let c = TrainConfig {
                update_shards: shards,
                ..cfg.clone()
            };
            Agent::from_parts(&c, a.nets.clone(), opt.clone(), a.mi.clone(), a.updates)
        };
        let (mut whole, mut parts) = (agent(1), agent(2));
        let pool = Trainer::pool_for(2).unwrap();
        let mut rng = t.state.rng.clone();
        whole.update(&t.state.replay, &mut rng).unwrap();
        let mut rng = t.state.rng.clone();
        pool.install(|| parts.update(&t.state.replay, &mut rng))
            .unwrap();
        assert_close(
            &gradients(&whole),
            &gradients(&parts),
            1e-5,
            "mid-run, 2 parts",
        );
    }

    #[test]
    fn a_sharded_update_has_the_gradients_of_one_pass_over_the_minibatch() {
        // Uneven parts (24 rows in 5) and a recurrent window included.
        for (algo, shards, seq_len) in [
            (Algo::Concomm, 2, 1),
            (Algo::Concomm, 5, 2),
            (Algo::ConcommNomi, 3, 1),
            (Algo::Ddpg, 2, 1),
        ] {
            let whole = first_gradients(algo, 1, seq_len);
            let parts = first_gradients(algo, shards, seq_len);
            let what = format!("{} in {shards} parts", algo.name());
            assert_close(&whole, &parts, 1e-5, &what);
        }
    }

    #[test]
    fn a_sharded_attention_update_has_the_gradients_of_one_pass() {
        let attention = |cfg: &mut TrainConfig| {
            cfg.message_dim = 10;
            cfg.world.comm.aggregation = env_core::Aggregation::Attention;
        };
        let whole = first_gradients_in(Algo::Concomm, 1, 1, attention);
        let parts = first_gradients_in(Algo::Concomm, 3, 1, attention);
        assert_close(&whole, &parts, 1e-5, "attention in 3 parts");
        // The message path is live: the comm actor's gradient is not zero.
        let comm: f32 = whole
            .iter()
            .filter(|(name, _)| name.starts_with("comm"))
            .flat_map(|(_, g)| g.iter().map(|x| x.abs()))
            .sum();
        assert!(comm > 0.0, "no gradient reached the comm actor");
    }

    /// Every parameter of `p`, flattened.
    fn values(p: &dyn Params<f32>) -> Vec<f32> {
        (0..p.tensor_count())
            .flat_map(|k| p.tensor(k).to_vec())
            .collect()
    }

    #[test]
    fn delayed_policy_updates_step_the_actors_on_every_second_update() {
        let cfg = TrainConfig {
            algo: Algo::Concomm,
            warmup_steps: 40,
            batch_size: 24,
            policy_delay: 2,
            ..TrainConfig::default()
        };
        let mut t = Trainer::new(cfg).unwrap();
        let nets = |t: &Trainer| {
            let n = &t.state.agent.nets;
            let comm = n.comm.as_ref().unwrap();
            [
                values(&n.actor),
                values(comm),
                values(&n.actor_target),
                values(&n.critic_target),
                values(&n.critic),
            ]
        };
        let mut before = nets(&t);
        while t.step_once().unwrap().is_none() {
            before = nets(&t);
        }
        // Update 1: only the critic moved.
        let after = nets(&t);
        assert_eq!(t.state.agent.updates, 1);
        for (k, name) in ["actor", "comm", "actor target", "critic target"]
            .iter()
            .enumerate()
        {
            assert_eq!(before[k], after[k], "{name} stepped on update 1");
        }
        assert_ne!(before[4], after[4], "the critic did not step on update 1");
        // Update 2: everything moved.
        let stats = t.step_once().unwrap().unwrap();
        let second = nets(&t);
        for (k, name) in ["actor", "comm", "actor target", "critic target", "critic"]
            .iter()
            .enumerate()
        {
            assert_ne!(after[k], second[k], "{name} did not step on update 2");
        }
        assert!(stats.actor_loss != 0.0 && stats.actor_loss.is_finite());
    }

    #[test]
    fn target_smoothing_moves_the_critics_gradient_alike_in_any_parts() {
        let smooth = |cfg: &mut TrainConfig| cfg.target_noise = 0.1;
        let plain = first_gradients(Algo::Concomm, 1, 1);
        let whole = first_gradients_in(Algo::Concomm, 1, 1, smooth);
        let parts = first_gradients_in(Algo::Concomm, 3, 1, smooth);
        // The noise is drawn in row order, whatever the parts.
        assert_close(&whole, &parts, 1e-5, "smoothed targets in 3 parts");
        let critic = |g: &[(String, Vec<f32>)]| -> Vec<f32> {
            g.iter()
                .filter(|(name, _)| name.starts_with("critic."))
                .flat_map(|(_, v)| v.clone())
                .collect()
        };
        assert_ne!(
            critic(&plain),
            critic(&whole),
            "the noise changed no target"
        );
    }
}
