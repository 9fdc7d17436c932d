//! One acting step of a policy's fleet, shared by training ([`crate::train`])
//! and the execution phase ([`crate::eval`]): observation -> message ->
//! aggregate ([`ActingState::listen`]) -> action ([`ActingState::act`]), and
//! the critic's memory of that action. The action's mapping to the world's
//! (speed, angle) and its exploration noise are [`crate::action`].

use ndarray::Array2;

use env_core::comm::LearnerView;
use env_core::World;

use crate::error::Result;
use crate::networks::{fill_row, Networks, ACTOR, COMM, CRITIC, NETS};
use crate::nn::RecurrentCache;

/// What a fleet acting with one policy carries from one step to the next:
/// the recurrent memories and the messages for the current observation.
/// Training checkpoints save all of it except the forward buffers.
pub struct ActingState {
    /// Hidden states of the comm actor, moving actor and critic, `[N, H]`.
    pub hidden: [Array2<f32>; NETS],
    /// The comm actor's hidden state before the current messages (the
    /// replay stores it, so updates replay the messages from it).
    pub comm_hidden_in: Array2<f32>,
    /// Current messages m_i, `[N, k]` (computed for the current observation).
    pub messages: Vec<f32>,
    /// Current received aggregates m_g, `[N, r]` (r = k, or 3k with the
    /// directional aggregation).
    pub received: Vec<f32>,
    /// Each receiver's weight on its own message, `[N]` (1 without messages).
    pub self_weight: Vec<f32>,
    /// One sender drawn among the messages each receiver heard, `[N]` (the
    /// receiver itself without messages); see
    /// [`crate::config::MessageGradient`].
    pub sampled_sender: Vec<u32>,
    /// The sampled senders' direction weights, `[N, 2]`.
    pub sampled_direction: Vec<f32>,
    caches: ActingCaches,
}

impl ActingState {
    /// Zero memories and no messages for `n` vehicles acting with `nets`.
    pub fn new(nets: &Networks, n: usize) -> Self {
        let (k, r) = (nets.message_dim(), nets.received_dim());
        let zeros = || Array2::zeros((n, nets.hidden()));
        Self {
            hidden: [zeros(), zeros(), zeros()],
            comm_hidden_in: zeros(),
            messages: vec![0.0; n * k],
            received: vec![0.0; n * r],
            self_weight: vec![1.0; n],
            sampled_sender: (0..n as u32).collect(),
            sampled_direction: vec![0.0; 2 * n],
            caches: ActingCaches::new(nets, n),
        }
    }

    /// Forgets every memory, as at the start of an episode (the messages
    /// are recomputed by the next [`Self::listen`]).
    pub fn forget(&mut self) {
        self.hidden.iter_mut().for_each(|h| h.fill(0.0));
    }

    /// observation -> message -> aggregate: every vehicle's message m_i for
    /// the world's current observation, and what each receiver hears, m_g
    /// (with its weight on its own message). Without messages (DDPG) only
    /// the self weights are set, to 1.
    pub fn listen(&mut self, nets: &Networks, world: &World) -> Result<()> {
        self.comm_hidden_in.assign(&self.hidden[COMM]);
        let k = nets.message_dim();
        if k == 0 {
            self.self_weight.fill(1.0);
            for (i, s) in self.sampled_sender.iter_mut().enumerate() {
                *s = i as u32;
            }
            self.sampled_direction.fill(0.0);
            return Ok(());
        }
        self.caches.messages(
            nets,
            world.observations(),
            &mut self.hidden[COMM],
            &mut self.messages,
        );
        let view = LearnerView {
            self_weight: &mut self.self_weight,
            sampled_sender: &mut self.sampled_sender,
            sampled_direction: &mut self.sampled_direction,
        };
        world.aggregate_messages_weighted(&self.messages, k, &mut self.received, view)?;
        Ok(())
    }

    /// aggregate -> action: the moving actor's outputs a_i = mu(o_i, m_g) in
    /// (0, 1)^2 into `unit` (`[N, 2]`), then `perturb` on them (training's
    /// exploration; nothing in the execution phase), then the critic's
    /// memory on the action taken. `obs` is the observation that
    /// [`Self::listen`] saw (`[N, D]`).
    pub fn act(
        &mut self,
        nets: &Networks,
        obs: &[f32],
        unit: &mut [f32],
        perturb: impl FnOnce(&mut [f32]),
    ) {
        self.caches
            .act(nets, obs, &self.received, &mut self.hidden[ACTOR], unit);
        perturb(unit);
        self.caches
            .track_critic(nets, obs, unit, &self.received, &mut self.hidden[CRITIC]);
    }

    /// Q(o_i, a_i, m_g) of every vehicle for the last [`Self::act`] (scaled
    /// reward units, `[N]`).
    pub fn critic_values(&self) -> &[f32] {
        self.caches.critic_values()
    }
}

/// Forward buffers for acting with batch N (one step, no gradients).
struct ActingCaches {
    comm: Option<RecurrentCache<f32>>,
    actor: RecurrentCache<f32>,
    critic: RecurrentCache<f32>,
}

impl ActingCaches {
    /// Buffers for `n` vehicles.
    fn new(nets: &Networks, n: usize) -> Self {
        Self {
            comm: nets.comm.as_ref().map(|c| RecurrentCache::new(c, n, 1)),
            actor: RecurrentCache::new(&nets.actor, n, 1),
            critic: RecurrentCache::new(&nets.critic, n, 1),
        }
    }

    /// Messages m_i = mu_m(o_i) of all vehicles (`obs: [N, D]`) into `out`
    /// (`[N, k]`), advancing the hidden state `h`.
    fn messages(&mut self, nets: &Networks, obs: &[f32], h: &mut Array2<f32>, out: &mut [f32]) {
        let (Some(net), Some(cache)) = (&nets.comm, &mut self.comm) else {
            return;
        };
        let d = net.fc.inputs();
        for (v, o) in obs.chunks_exact(d).enumerate() {
            fill_row(&mut cache.x[0], v, &[o]);
        }
        net.forward(cache, h.view());
        out.copy_from_slice(cache.y.as_slice().expect("contiguous"));
        h.assign(cache.hidden());
    }

    /// Moves a_i = mu(o_i, m_g) in (0, 1)^2 into `out` (`[N, 2]`), advancing `h`.
    fn act(
        &mut self,
        nets: &Networks,
        obs: &[f32],
        received: &[f32],
        h: &mut Array2<f32>,
        out: &mut [f32],
    ) {
        let r = nets.received_dim();
        let d = nets.obs_dim();
        for v in 0..h.nrows() {
            fill_row(
                &mut self.actor.x[0],
                v,
                &[&obs[v * d..(v + 1) * d], &received[v * r..(v + 1) * r]],
            );
        }
        nets.actor.forward(&mut self.actor, h.view());
        out.copy_from_slice(self.actor.y.as_slice().expect("contiguous"));
        h.assign(self.actor.hidden());
    }

    /// Advances the critic's hidden state on (o_i, a_i, m_g), so that replayed
    /// transitions carry the critic's memory too.
    fn track_critic(
        &mut self,
        nets: &Networks,
        obs: &[f32],
        actions: &[f32],
        received: &[f32],
        h: &mut Array2<f32>,
    ) {
        let r = nets.received_dim();
        let d = nets.obs_dim();
        for v in 0..h.nrows() {
            let parts: [&[f32]; 3] = [
                &obs[v * d..(v + 1) * d],
                &actions[2 * v..2 * v + 2],
                &received[v * r..(v + 1) * r],
            ];
            fill_row(&mut self.critic.x[0], v, &parts);
        }
        nets.critic.forward(&mut self.critic, h.view());
        h.assign(self.critic.hidden());
    }

    /// Q(o_i, a_i, m_g) of every vehicle from the last [`Self::track_critic`]
    /// (scaled reward units, `[N]`).
    fn critic_values(&self) -> &[f32] {
        self.critic.y.as_slice().expect("contiguous")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use env_core::WorldConfig;

    fn world_and_nets(k: usize) -> (World, Networks) {
        let mut world = World::new(WorldConfig::paper()).expect("the paper world builds");
        world.reset(3);
        let nets = Networks::new(world.obs_dim(), k, k, 16, 5);
        (world, nets)
    }

    #[test]
    fn the_critic_remembers_the_perturbed_action_not_the_actors_output() {
        let (world, nets) = world_and_nets(4);
        let n = world.num_vehicles();
        let obs = world.observations().to_vec();
        let (mut plain, mut explored) = (ActingState::new(&nets, n), ActingState::new(&nets, n));
        let (mut u_plain, mut u_explored) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
        for (state, unit, shift) in [
            (&mut plain, &mut u_plain, 0.0),
            (&mut explored, &mut u_explored, 0.3),
        ] {
            state.listen(&nets, &world).unwrap();
            state.act(&nets, &obs, unit, |u| {
                u.iter_mut().for_each(|x| *x = (*x + shift).min(1.0))
            });
        }
        assert_eq!(plain.messages, explored.messages);
        assert_eq!(plain.hidden[ACTOR], explored.hidden[ACTOR]);
        assert_ne!(u_plain, u_explored);
        assert_ne!(plain.hidden[CRITIC], explored.hidden[CRITIC]);
        assert_ne!(plain.critic_values(), explored.critic_values());
    }

    #[test]
    fn listen_keeps_the_memory_before_the_message_and_forget_clears_it() {
        let (world, nets) = world_and_nets(4);
        let mut state = ActingState::new(&nets, world.num_vehicles());
        state.listen(&nets, &world).unwrap();
        let after_one = state.hidden[COMM].clone();
        assert!(after_one.iter().any(|&h| h != 0.0));
        state.listen(&nets, &world).unwrap();
        assert_eq!(state.comm_hidden_in, after_one);
        assert!(state.messages.iter().all(|m| (0.0..=1.0).contains(m)));
        state.forget();
        assert!(state.hidden.iter().all(|h| h.iter().all(|&x| x == 0.0)));
    }

    #[test]
    fn without_messages_every_vehicle_weighs_only_itself() {
        let (world, nets) = world_and_nets(0);
        let mut state = ActingState::new(&nets, world.num_vehicles());
        state.self_weight.fill(0.25);
        state.listen(&nets, &world).unwrap();
        assert!(state.messages.is_empty() && state.received.is_empty());
        assert!(state.self_weight.iter().all(|&w| w == 1.0));
    }
}
