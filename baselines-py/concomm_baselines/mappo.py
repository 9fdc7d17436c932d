"""MAPPO (Yu et al. 2022) with parameters shared across vehicles: a Gaussian
actor pi(a | o_i) on local observations and a centralised value function
V(s, onehot(i)) on the global state; GAE, the clipped surrogate, and value
normalisation (running mean and variance of the returns, the MAPPO paper's
ValueNorm). Recurrent networks use the hidden state recorded while
collecting (seq_len 1)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3.common.running_mean_std import RunningMeanStd
from torch import nn

from mobile_sensing.files import check_allocation

from .common import BaseAlgorithm, check
from .networks import Trunk


# The statistics enter as Python floats so that x keeps its dtype (NumPy 2
# promotes float32 with a float64 array, not with a Python float).
def normalise(norm: RunningMeanStd, x: np.ndarray) -> np.ndarray:
    return (x - float(norm.mean)) / np.sqrt(float(norm.var) + 1e-8)


def denormalise(norm: RunningMeanStd, x: np.ndarray) -> np.ndarray:
    return x * np.sqrt(float(norm.var) + 1e-8) + float(norm.mean)


class MAPPO(BaseAlgorithm):
    """``MAPPO(env, **hyperparameters)`` on a ``mobile_sensing.VectorEnv``."""

    algo = "mappo"
    # gamma 0.9 as the native learners: 17.57 +- 0.51 over the last 10 evaluations at 100k
    # steps against 15.23 +- 0.23 at 0.99 (docs/results.md, "Discount").
    DEFAULTS: dict[str, Any] = dict(
        seed=0, policy="gru", hidden=64, gamma=0.9, gae_lambda=0.95, lr=5e-4, n_steps=64,
        n_epochs=5, n_minibatches=4, clip_range=0.2, ent_coef=0.01, vf_coef=0.5, log_std_init=-0.5,
        reward_scale=0.1, max_grad_norm=10.0, eval_every=200, eval_steps=200, eval_seeds=[1000, 1001, 1002],
        checkpoint_every=10_000,
    )  # fmt: skip

    def _validate(self) -> None:
        super()._validate()
        h = self.hp
        check("gae_lambda", h["gae_lambda"], float, 0.0, 1.0)
        check("lr", h["lr"], float, 0.0, 1.0, lo_open=True)
        check("n_steps", h["n_steps"], int, 1, 10**6)
        check("n_epochs", h["n_epochs"], int, 1, 1000)
        check("n_minibatches", h["n_minibatches"], int, 1, 10**6)
        check("clip_range", h["clip_range"], float, 0.0, 10.0, lo_open=True)
        check("ent_coef", h["ent_coef"], float, 0.0, 10.0)
        check("vf_coef", h["vf_coef"], float, 0.0, 100.0)
        check("log_std_init", h["log_std_init"], float, -20.0, 5.0)
        check("reward_scale", h["reward_scale"], float, 0.0, 1e6, lo_open=True)

    def _setup(self) -> None:
        h, n, d, s = self.hp["hidden"], self.n, self.obs_dim, self.state_dim
        kind = self.hp["policy"]
        self.actor = Trunk(d, 2, h, kind)
        self.log_std = nn.Parameter(torch.full((2,), float(self.hp["log_std_init"])))
        self.value = Trunk(s + n, 1, h, kind)
        params = [*self.actor.parameters(), self.log_std, *self.value.parameters()]
        self.opt = torch.optim.Adam(params, lr=self.hp["lr"], eps=1e-5)
        self.norm = RunningMeanStd(shape=())  # ValueNorm: statistics of all returns
        self.eye = np.eye(n, dtype=np.float32)
        m = self.env.num_envs
        per_step = 4 * m * n * (d + s + n + 2 * h + 2 + 1 + 1 + 1 + 1 + 1)  # float32 bytes of one rollout step
        check_allocation("n_steps", "the rollout buffers", self.hp["n_steps"] * per_step)
        self._obs = self.env.reset(seed=self.hp["seed"])
        self._ha = np.zeros((m, n, h), np.float32)
        self._hv = np.zeros((m, n, h), np.float32)

    def _value_input(self, obs: np.ndarray) -> np.ndarray:
        """[M, N, S + N]: the global state with each vehicle's one-hot index."""
        m = obs.shape[0]
        state = np.repeat(obs.reshape(m, 1, -1), self.n, axis=1)
        return np.concatenate([state, np.broadcast_to(self.eye, (m, self.n, self.n))], axis=2)

    def predict(self, obs: np.ndarray, state=None, deterministic: bool = True):
        obs = np.asarray(obs, np.float32)
        m = obs.shape[0]
        h = state if state is not None else np.zeros((m, self.n, self.hp["hidden"]), np.float32)
        with torch.no_grad():
            mean, h2 = self.actor(
                torch.from_numpy(obs.reshape(m * self.n, -1)), torch.from_numpy(h.reshape(m * self.n, -1))
            )
        act = (
            mean
            if deterministic
            else mean
            + torch.exp(self.log_std) * torch.from_numpy(self.rng.standard_normal(mean.shape).astype(np.float32))
        )
        return np.clip(act.numpy(), -1.0, 1.0).reshape(m, self.n, 2), h2.numpy().reshape(m, self.n, -1)

    def _train_steps(self, until: int) -> None:
        while self.num_timesteps < until:
            self._rollout_and_update()

    def _rollout_and_update(self) -> None:
        m, n, T, hsz = self.env.num_envs, self.n, self.hp["n_steps"], self.hp["hidden"]
        d, vin = self.obs_dim, self.state_dim + n
        obs_b = np.zeros((T, m, n, d), np.float32)
        vin_b = np.zeros((T, m, n, vin), np.float32)
        ha_b, hv_b = np.zeros((T, m, n, hsz), np.float32), np.zeros((T, m, n, hsz), np.float32)
        act_b, logp_b = np.zeros((T, m, n, 2), np.float32), np.zeros((T, m, n), np.float32)
        rew_b, val_b = np.zeros((T, m, n), np.float32), np.zeros((T + 1, m, n), np.float32)
        nonterminal_b, boot_b = np.zeros((T, m, n), np.float32), np.zeros((T, m, n), np.float32)
        std = torch.exp(self.log_std.detach())
        for t in range(T):
            obs_b[t], vin_b[t], ha_b[t], hv_b[t] = self._obs, self._value_input(self._obs), self._ha, self._hv
            with torch.no_grad():
                mean, ha2 = self.actor(
                    torch.from_numpy(self._obs.reshape(m * n, -1)), torch.from_numpy(self._ha.reshape(m * n, -1))
                )
                raw = mean + std * torch.from_numpy(self.rng.standard_normal(mean.shape).astype(np.float32))
                logp = torch.distributions.Normal(mean, std).log_prob(raw).sum(-1)
                v, hv2 = self.value(
                    torch.from_numpy(vin_b[t].reshape(m * n, -1)), torch.from_numpy(self._hv.reshape(m * n, -1))
                )
            act_b[t], logp_b[t] = raw.numpy().reshape(m, n, 2), logp.numpy().reshape(m, n)
            val_b[t] = denormalise(self.norm, v.numpy().reshape(m, n))
            obs2, rew, term, trunc, info = self.env.step(np.clip(act_b[t], -1.0, 1.0))
            rew_b[t] = rew * self.hp["reward_scale"]
            self._add_recent(train_reward=float(rew.mean()), train_cost=float(info["cost"].mean()))
            ha2, hv2 = ha2.numpy().reshape(m, n, -1), hv2.numpy().reshape(m, n, -1)
            ended = term | trunc
            # Continue the advantage only for running vehicles of unfinished episodes.
            nonterminal_b[t] = info["alive"].astype(np.float32) * (~ended)[:, None]
            # A truncated episode bootstraps from the value of its final observation.
            with torch.no_grad():
                fin = info["final_observation"]
                vf, _ = self.value(
                    torch.from_numpy(self._value_input(fin).reshape(m * n, -1)),
                    torch.from_numpy(hv2.reshape(m * n, -1)),
                )
            boot_b[t] = np.where(trunc[:, None], denormalise(self.norm, vf.numpy().reshape(m, n)), 0.0)
            ha2[ended] = 0.0
            hv2[ended] = 0.0
            self._obs, self._ha, self._hv = obs2, ha2, hv2
            self.num_timesteps += m
        with torch.no_grad():
            v, _ = self.value(
                torch.from_numpy(self._value_input(self._obs).reshape(m * n, -1)),
                torch.from_numpy(self._hv.reshape(m * n, -1)),
            )
        val_b[T] = denormalise(self.norm, v.numpy().reshape(m, n))
        # GAE; at episode ends the next value is the bootstrap of the final observation.
        adv = np.zeros((T, m, n), np.float32)
        last = np.zeros((m, n), np.float32)
        for t in reversed(range(T)):
            next_v = nonterminal_b[t] * val_b[t + 1] + boot_b[t]
            delta = rew_b[t] + self.hp["gamma"] * next_v - val_b[t]
            last = delta + self.hp["gamma"] * self.hp["gae_lambda"] * nonterminal_b[t] * last
            adv[t] = last
        returns = adv + val_b[:T]
        self.norm.update(returns.reshape(-1))
        self._ppo_epochs(obs_b, vin_b, ha_b, hv_b, act_b, logp_b, adv, normalise(self.norm, returns).astype(np.float32))

    def _ppo_epochs(self, obs, vin, ha, hv, act, logp_old, adv, ret_n) -> None:
        def flat(x: np.ndarray) -> torch.Tensor:
            """[T, M, N, ...] -> [T * M * N, ...]."""
            return torch.from_numpy(np.ascontiguousarray(x.reshape(-1, *x.shape[3:])))

        obs, vin, ha, hv, act = flat(obs), flat(vin), flat(ha), flat(hv), flat(act)
        logp_old, adv, ret_n = flat(logp_old), flat(adv), flat(ret_n)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        size = obs.shape[0]
        mb = max(size // self.hp["n_minibatches"], 1)
        clip = self.hp["clip_range"]
        for _ in range(self.hp["n_epochs"]):
            perm = torch.from_numpy(self.rng.permutation(size))
            for start in range(0, size, mb):
                i = perm[start : start + mb]
                mean, _ = self.actor(obs[i], ha[i])
                dist = torch.distributions.Normal(mean, torch.exp(self.log_std))
                logp = dist.log_prob(act[i]).sum(-1)
                ratio = torch.exp(logp - logp_old[i])
                pg = -torch.min(ratio * adv[i], torch.clamp(ratio, 1 - clip, 1 + clip) * adv[i]).mean()
                v, _ = self.value(vin[i], hv[i])
                v_loss = ((v.squeeze(-1) - ret_n[i]) ** 2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = pg + self.hp["vf_coef"] * v_loss - self.hp["ent_coef"] * entropy
                self._check_finite("policy and value", loss)
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(
                    [*self.actor.parameters(), self.log_std, *self.value.parameters()], self.hp["max_grad_norm"]
                )
                self.opt.step()
                self.updates += 1
                self._add_recent(critic_loss=v_loss.item(), actor_loss=pg.item())

    def _state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "value": self.value.state_dict(), "log_std": self.log_std.detach().clone(),
            "opt": self.opt.state_dict(), "norm": (float(self.norm.mean), float(self.norm.var), float(self.norm.count)),
        }  # fmt: skip

    def _load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.value.load_state_dict(state["value"])
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])
        self.opt.load_state_dict(state["opt"])
        mean, var, count = state["norm"]
        # As RunningMeanStd holds them, so that the next update computes alike.
        self.norm.mean, self.norm.var, self.norm.count = np.float64(mean), np.float64(var), float(count)

    def _training_state(self) -> dict:
        return {
            "obs": torch.from_numpy(self._obs.copy()), "ha": torch.from_numpy(self._ha.copy()),
            "hv": torch.from_numpy(self._hv.copy()),
        }  # fmt: skip

    def _load_training_state(self, state: dict) -> None:
        self._obs, self._ha, self._hv = state["obs"].numpy(), state["ha"].numpy(), state["hv"].numpy()
