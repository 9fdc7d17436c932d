//! The learnable state shared by all vehicles (as in the paper): the
//! communication actor, the moving actor, the critic and the variation
//! network with their targets ([`Networks`]), their Adam states
//! ([`Optimizers`]), their gradient accumulators, and the indices of the
//! recurrent networks whose hidden states the replay stores.

use ndarray::Array2;

use crate::config::TrainConfig;
use crate::nn::{Activation, Adam, Init, Mlp, Params, RecurrentNet};

/// The recurrent networks whose hidden states are stored.
pub const NETS: usize = 3;
/// Index of the communication actor's hidden state.
pub const COMM: usize = 0;
/// Index of the moving actor's hidden state.
pub const ACTOR: usize = 1;
/// Index of the critic's hidden state.
pub const CRITIC: usize = 2;

/// The learnable state: online and target networks.
#[derive(Clone, Debug, PartialEq)]
pub struct Networks {
    /// Communication actor mu_m(o_i) -> m_i in (0, 1)^k (absent for DDPG).
    pub comm: Option<RecurrentNet<f32>>,
    /// Moving actor mu(o_i, m_g) -> (speed, angle) in (0, 1)^2.
    pub actor: RecurrentNet<f32>,
    /// Critic Q(o_i, a_i, m_g).
    pub critic: RecurrentNet<f32>,
    /// Variation network q(m_g | o_i, a_i) (absent for DDPG).
    pub variation: Option<Mlp<f32>>,
    /// Target moving actor.
    pub actor_target: RecurrentNet<f32>,
    /// Target critic.
    pub critic_target: RecurrentNet<f32>,
    /// Second critic for clipped double Q (`twin_critics`), and its target.
    /// It reads the first critic's tracked memory, so the replay needs no
    /// hidden-state stream of its own.
    pub twin: Option<(RecurrentNet<f32>, RecurrentNet<f32>)>,
}

impl Networks {
    /// Fresh networks for observation length `obs`, message size `k` and
    /// received aggregates of length `received` (k, or 3k with the
    /// directional aggregation).
    pub fn new(obs: usize, k: usize, received: usize, hidden: usize, seed: u64) -> Self {
        let mut init = Init::new(seed);
        let comm =
            (k > 0).then(|| RecurrentNet::new(obs, hidden, k, Activation::Sigmoid, &mut init));
        let actor = RecurrentNet::new(obs + received, hidden, 2, Activation::Sigmoid, &mut init);
        let critic = RecurrentNet::new(
            obs + 2 + received,
            hidden,
            1,
            Activation::Identity,
            &mut init,
        );
        let variation = (k > 0).then(|| {
            Mlp::new(
                &[obs + 2, hidden, hidden, hidden, received],
                Activation::Identity,
                &mut init,
            )
        });
        Self {
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            comm,
            actor,
            critic,
            variation,
            twin: None,
        }
    }

    /// Adds the second critic of clipped double Q (TD3), with weights of its
    /// own from `seed`, and its target.
    pub fn add_twin_critic(&mut self, seed: u64) {
        let mut init = Init::new(seed);
        let c = &self.critic;
        let twin = RecurrentNet::new(
            c.fc.inputs(),
            c.gru.hidden(),
            1,
            Activation::Identity,
            &mut init,
        );
        self.twin = Some((twin.clone(), twin));
    }

    /// Message size k.
    pub fn message_dim(&self) -> usize {
        self.comm.as_ref().map(|c| c.head.outputs()).unwrap_or(0)
    }

    /// Length of one received aggregate m_g (0 without messages).
    pub fn received_dim(&self) -> usize {
        self.actor.fc.inputs() - self.obs_dim()
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        match &self.comm {
            Some(c) => c.fc.inputs(),
            None => self.actor.fc.inputs(),
        }
    }

    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.actor.gru.hidden()
    }

    /// Every network with its checkpoint prefix, for saving and loading.
    pub fn named(&self) -> Vec<(&'static str, &dyn Params<f32>)> {
        networks_by_name!(self)
    }

    /// Mutable version of [`Networks::named`].
    pub fn named_mut(&mut self) -> Vec<(&'static str, &mut dyn Params<f32>)> {
        networks_by_name!(self, mut)
    }
}

/// The networks' checkpoint names and order, written once for
/// [`Networks::named`] and [`Networks::named_mut`].
macro_rules! networks_by_name {
    ($nets:expr $(, $m:tt)?) => {{
        let nets = $nets;
        let mut v: Vec<(&'static str, &$($m)? dyn Params<f32>)> = vec![
            ("actor", &$($m)? nets.actor),
            ("critic", &$($m)? nets.critic),
            ("actor_target", &$($m)? nets.actor_target),
            ("critic_target", &$($m)? nets.critic_target),
        ];
        if let Some(c) = &$($m)? nets.comm {
            v.push(("comm", c));
        }
        if let Some(q) = &$($m)? nets.variation {
            v.push(("variation", q));
        }
        if let Some((c2, c2t)) = &$($m)? nets.twin {
            v.push(("critic2", c2));
            v.push(("critic2_target", c2t));
        }
        v
    }};
}
use networks_by_name;

/// Adam states of the trained networks.
#[derive(Clone, Debug, PartialEq)]
pub struct Optimizers {
    /// Of the communication actor.
    pub comm: Option<Adam<f32>>,
    /// Of the moving actor.
    pub actor: Adam<f32>,
    /// Of the critic.
    pub critic: Adam<f32>,
    /// Of the variation network.
    pub variation: Option<Adam<f32>>,
    /// Of the second critic (`twin_critics`).
    pub critic2: Option<Adam<f32>>,
}

impl Optimizers {
    /// Fresh states with the config's learning rates.
    pub fn new(nets: &Networks, cfg: &TrainConfig) -> Self {
        Self {
            comm: nets.comm.as_ref().map(|c| Adam::new(c, cfg.comm_lr)),
            actor: Adam::new(&nets.actor, cfg.actor_lr),
            critic: Adam::new(&nets.critic, cfg.critic_lr),
            variation: nets
                .variation
                .as_ref()
                .map(|q| Adam::new(q, cfg.variation_lr)),
            critic2: nets
                .twin
                .as_ref()
                .map(|(c2, _)| Adam::new(c2, cfg.critic_lr)),
        }
    }

    /// Every optimiser with its checkpoint prefix.
    pub fn named(&self) -> Vec<(&'static str, &Adam<f32>)> {
        optimizers_by_name!(self)
    }

    /// Mutable version of [`Optimizers::named`].
    pub fn named_mut(&mut self) -> Vec<(&'static str, &mut Adam<f32>)> {
        optimizers_by_name!(self, mut)
    }
}

/// The optimisers' checkpoint names (those of their networks) and order,
/// written once for [`Optimizers::named`] and [`Optimizers::named_mut`].
macro_rules! optimizers_by_name {
    ($opt:expr $(, $m:tt)?) => {{
        let opt = $opt;
        let mut v = vec![("actor", &$($m)? opt.actor), ("critic", &$($m)? opt.critic)];
        if let Some(c) = &$($m)? opt.comm {
            v.push(("comm", c));
        }
        if let Some(q) = &$($m)? opt.variation {
            v.push(("variation", q));
        }
        if let Some(c2) = &$($m)? opt.critic2 {
            v.push(("critic2", c2));
        }
        v
    }};
}
use optimizers_by_name;

pub(crate) fn fill_row(dst: &mut Array2<f32>, row: usize, parts: &[&[f32]]) {
    let r = dst
        .row_mut(row)
        .into_slice()
        .expect("rows of our arrays are contiguous");
    let mut at = 0;
    for p in parts {
        r[at..at + p.len()].copy_from_slice(p);
        at += p.len();
    }
}

/// Gradient accumulators, one per trained network.
pub(crate) struct Grads {
    pub(crate) comm: Option<RecurrentNet<f32>>,
    pub(crate) actor: RecurrentNet<f32>,
    pub(crate) critic: RecurrentNet<f32>,
    pub(crate) variation: Option<Mlp<f32>>,
    pub(crate) critic2: Option<RecurrentNet<f32>>,
}

impl Grads {
    pub(crate) fn zeros_like(nets: &Networks) -> Self {
        Self {
            comm: nets.comm.as_ref().map(RecurrentNet::zeros_like),
            actor: nets.actor.zeros_like(),
            critic: nets.critic.zeros_like(),
            variation: nets.variation.as_ref().map(Mlp::zeros_like),
            critic2: nets.twin.as_ref().map(|(c2, _)| c2.zeros_like()),
        }
    }
}
