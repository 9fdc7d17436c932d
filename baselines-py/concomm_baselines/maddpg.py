"""MADDPG (Lowe et al. 2017) with parameters shared across vehicles, as the
paper does for every algorithm: one deterministic actor mu(o_i) on local
observations, one centralised critic Q(o_i, a_i, s, a_1..a_N, onehot(i)) on
vehicle i's own observation and move, the global state and all vehicles'
moves, target networks, a replay buffer. ``critic_own_input=False`` drops
(o_i, a_i): the critic must then find vehicle i's part of s and of the joint
move by the one-hot alone, and at 30,000 steps it never learned to recharge
(docs/results.md).

Recurrent networks train on the stored hidden state (seq_len 1), like the
native learners."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from mobile_sensing.files import check_allocation

from .common import BaseAlgorithm, check
from .networks import Trunk


class MADDPG(BaseAlgorithm):
    """``MADDPG(env, **hyperparameters)`` on a ``mobile_sensing.VectorEnv``."""

    algo = "maddpg"
    # gamma 0.9 as the native learners; train_freq 8 is one update per env step with the
    # default 8 worlds, the native learners' ratio: with the own-input critic it learns to
    # recharge (penalty 0.6), with one update per 8 env steps it does not (docs/results.md,
    # "MADDPG's critic and update ratio").
    DEFAULTS: dict[str, Any] = dict(
        seed=0, policy="gru", hidden=64, gamma=0.9, tau=0.01, actor_lr=1e-3, critic_lr=1e-3,
        batch_size=256, buffer_size=400_000, learning_starts=1_000, exploration_std=0.2,
        reward_scale=0.1, preact_penalty=1e-3, max_grad_norm=10.0, train_freq=8,
        critic_own_input=True,
        eval_every=200, eval_steps=200, eval_seeds=[1000, 1001, 1002], checkpoint_every=10_000,
    )  # fmt: skip
    # Checkpoints written before the own-input critic: the critic they hold.
    ADDED_SINCE_FORMAT_2 = {"critic_own_input": False}

    def _validate(self) -> None:
        super()._validate()
        h = self.hp
        check("tau", h["tau"], float, 0.0, 1.0, lo_open=True)
        check("actor_lr", h["actor_lr"], float, 0.0, 1.0, lo_open=True)
        check("critic_lr", h["critic_lr"], float, 0.0, 1.0, lo_open=True)
        check("batch_size", h["batch_size"], int, 1, 65536)
        check("buffer_size", h["buffer_size"], int, 1, 10**8)
        check("learning_starts", h["learning_starts"], int, 0, 2**40)
        check("exploration_std", h["exploration_std"], float, 0.0, 10.0)
        check("reward_scale", h["reward_scale"], float, 0.0, 1e6, lo_open=True)
        check("preact_penalty", h["preact_penalty"], float, 0.0, 1e3)
        check("train_freq", h["train_freq"], int, 1, 10**6)
        if not isinstance(h["critic_own_input"], bool):
            raise ValueError(f"critic_own_input must be true or false, got {h['critic_own_input']!r}")

    def _setup(self) -> None:
        h, n, d, s = self.hp["hidden"], self.n, self.obs_dim, self.state_dim
        kind = self.hp["policy"]
        self.actor, self.actor_target = Trunk(d, 2, h, kind), Trunk(d, 2, h, kind)
        critic_in = (d + 2 if self.hp["critic_own_input"] else 0) + s + 2 * n + n
        self.critic, self.critic_target = Trunk(critic_in, 1, h, kind), Trunk(critic_in, 1, h, kind)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.hp["actor_lr"])
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.hp["critic_lr"])
        m = self.env.num_envs
        cap = max(self.hp["buffer_size"] // n, 2)  # slots of one world-step (N transitions)
        per_slot = 4 * (2 * s + n * (2 * d + 2 + 1 + 1 + 4 * h))  # float32 bytes of the arrays below
        check_allocation("buffer_size", "the replay buffer", cap * per_slot)
        self.buf = {
            "state": np.zeros((cap, s), np.float32), "next_state": np.zeros((cap, s), np.float32),
            "obs": np.zeros((cap, n, d), np.float32), "next_obs": np.zeros((cap, n, d), np.float32),
            "act": np.zeros((cap, n, 2), np.float32), "rew": np.zeros((cap, n), np.float32),
            "done": np.zeros((cap, n), np.float32),
            "ha": np.zeros((cap, n, h), np.float32), "ha_next": np.zeros((cap, n, h), np.float32),
            "hc": np.zeros((cap, n, h), np.float32), "hc_next": np.zeros((cap, n, h), np.float32),
        }  # fmt: skip
        self.cap, self.head, self.size = cap, 0, 0
        self.eye = torch.eye(n)
        self._obs = self.env.reset(seed=self.hp["seed"])
        self._ha = np.zeros((m, n, h), np.float32)
        self._hc = np.zeros((m, n, h), np.float32)

    # ----- acting -----------------------------------------------------------
    def predict(self, obs: np.ndarray, state=None, deterministic: bool = True):
        obs = np.asarray(obs, np.float32)
        m = obs.shape[0]
        h = state if state is not None else np.zeros((m, self.n, self.hp["hidden"]), np.float32)
        with torch.no_grad():
            y, h2 = self.actor(
                torch.from_numpy(obs.reshape(m * self.n, -1)), torch.from_numpy(h.reshape(m * self.n, -1))
            )
        act = torch.tanh(y).numpy().reshape(m, self.n, 2)
        if not deterministic:
            noise = self.rng.normal(0.0, self.hp["exploration_std"], act.shape)
            act = np.clip(act + noise, -1.0, 1.0).astype(np.float32)
        return act, h2.numpy().reshape(m, self.n, -1)

    def _critic_input(self, state: torch.Tensor, joint: torch.Tensor, agent: torch.Tensor) -> torch.Tensor:
        """[B, (D + 2) + S + 2N + N]: (o_i, a_i), the state, the joint move, onehot(i)."""
        b = joint.shape[0]
        parts = [state, joint.reshape(b, -1), self.eye[agent]]
        if self.hp["critic_own_input"]:
            rows = torch.arange(b)
            parts = [state.reshape(b, self.n, -1)[rows, agent], joint[rows, agent], *parts]
        return torch.cat(parts, dim=1)

    def _train_steps(self, until: int) -> None:
        m, n = self.env.num_envs, self.n
        while self.num_timesteps < until:
            if self.num_timesteps < self.hp["learning_starts"]:
                act = self.rng.uniform(-1, 1, (m, n, 2)).astype(np.float32)
                _, ha_next = self.predict(self._obs, self._ha)
            else:
                act, ha_next = self.predict(self._obs, self._ha, deterministic=False)
            # Track the critic's memory on the taken joint action, for every vehicle.
            with torch.no_grad():
                st = torch.from_numpy(np.repeat(self._obs.reshape(m, -1), n, axis=0))
                joint = torch.from_numpy(np.repeat(act, n, axis=0))
                agent = torch.arange(n).repeat(m)
                _, hc_next = self.critic(
                    self._critic_input(st, joint, agent), torch.from_numpy(self._hc.reshape(m * n, -1))
                )
            hc_next = hc_next.numpy().reshape(m, n, -1)
            obs2, rew, term, trunc, info = self.env.step(act)
            done = (~info["alive"]).astype(np.float32)  # a stopped vehicle (hard mode) gets no bootstrap
            self._store(act, rew, info["final_observation"], done, ha_next, hc_next)
            self._add_recent(train_reward=float(rew.mean()), train_cost=float(info["cost"].mean()))
            ended = term | trunc
            ha_next[ended] = 0.0
            hc_next[ended] = 0.0
            self._obs, self._ha, self._hc = obs2, ha_next, hc_next
            self.num_timesteps += m
            if self.num_timesteps >= self.hp["learning_starts"] and self.size * n >= self.hp["batch_size"]:
                for _ in range(self.hp["train_freq"]):
                    self._update()

    def _store(self, act, rew, final_obs, done, ha_next, hc_next) -> None:
        """One slot per world: the global state is the N observations concatenated."""
        m = act.shape[0]
        i = (self.head + np.arange(m)) % self.cap
        b = self.buf
        b["state"][i], b["next_state"][i] = self._obs.reshape(m, -1), final_obs.reshape(m, -1)
        b["obs"][i], b["next_obs"][i] = self._obs, final_obs
        b["act"][i], b["rew"][i], b["done"][i] = act, rew, done
        b["ha"][i], b["ha_next"][i] = self._ha, ha_next
        b["hc"][i], b["hc_next"][i] = self._hc, hc_next
        self.head = (self.head + m) % self.cap
        self.size = min(self.size + m, self.cap)

    # ----- learning ---------------------------------------------------------
    def _update(self) -> None:
        n, bs, b = self.n, self.hp["batch_size"], self.buf
        slots = self.rng.integers(0, self.size, bs)
        agent = torch.from_numpy(self.rng.integers(0, n, bs))
        t = {k: torch.from_numpy(v[slots]) for k, v in b.items()}
        idx = torch.arange(bs)
        with torch.no_grad():
            y_next, _ = self.actor_target(t["next_obs"].reshape(bs * n, -1), t["ha_next"].reshape(bs * n, -1))
            joint_next = torch.tanh(y_next).reshape(bs, n, 2)
            q_next, _ = self.critic_target(
                self._critic_input(t["next_state"], joint_next, agent), t["hc_next"][idx, agent]
            )
            r = t["rew"][idx, agent].unsqueeze(1) * self.hp["reward_scale"]
            target = r + self.hp["gamma"] * (1.0 - t["done"][idx, agent].unsqueeze(1)) * q_next
        q, _ = self.critic(self._critic_input(t["state"], t["act"], agent), t["hc"][idx, agent])
        critic_loss = ((q - target) ** 2).mean()
        self._check_finite("critic", critic_loss)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), self.hp["max_grad_norm"])
        self.critic_opt.step()
        # Actor: vehicle i's action from the current policy, the others' from the data.
        logits, _ = self.actor(t["obs"][idx, agent], t["ha"][idx, agent])
        joint = t["act"].clone()
        joint[idx, agent] = torch.tanh(logits)
        q_pi, _ = self.critic(self._critic_input(t["state"], joint, agent), t["hc"][idx, agent])
        actor_loss = -q_pi.mean() + self.hp["preact_penalty"] * (logits**2).mean()
        self._check_finite("actor", actor_loss)
        self.actor_opt.zero_grad()
        actor_loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.hp["max_grad_norm"])
        self.actor_opt.step()
        tau = self.hp["tau"]
        with torch.no_grad():
            for tgt, src in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
                for pt, p in zip(tgt.parameters(), src.parameters(), strict=True):
                    pt.mul_(1 - tau).add_(tau * p)
        self.updates += 1
        self._add_recent(critic_loss=critic_loss.item(), actor_loss=-q_pi.mean().item())

    # ----- saving -----------------------------------------------------------
    def _state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
        }  # fmt: skip

    def _load_state_dict(self, state: dict) -> None:
        for name in ("actor", "actor_target", "critic", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])

    def _training_state(self) -> dict:
        return {
            # Only the filled slots: a 400,000-transition buffer is mostly empty early on.
            "buffer": {k: torch.from_numpy(v[: self.size].copy()) for k, v in self.buf.items()},
            "head": self.head, "size": self.size,
            "obs": torch.from_numpy(self._obs.copy()), "ha": torch.from_numpy(self._ha.copy()),
            "hc": torch.from_numpy(self._hc.copy()),
        }  # fmt: skip

    def _load_training_state(self, state: dict) -> None:
        size, cap = int(state["size"]), len(self.buf["obs"])
        for k, v in state["buffer"].items():
            # Earlier checkpoints hold every slot, filled or not.
            expected = [(n, *self.buf[k].shape[1:]) for n in (size, cap)]
            if size > cap or tuple(v.shape) not in expected:
                raise ValueError(f"replay `{k}` has shape {tuple(v.shape)} with {size} filled, expected {expected[0]}")
            self.buf[k][: len(v)] = v.numpy()
        self.head, self.size = int(state["head"]), size
        self._obs, self._ha, self._hc = state["obs"].numpy(), state["ha"].numpy(), state["hc"].numpy()
