"""stable-baselines3 on ``mobile_sensing_v1``, through SuperSuit.

Every vehicle is one entry of an SB3 vector env, so one SB3 policy is shared
by the whole fleet (parameter sharing, as the paper does for every learner).
Two things SuperSuit 3.11 gets wrong for this env are fixed here:

- **Seeding**: SuperSuit's SB3 wrapper has no ``seed()``, so ``PPO(seed=...)``
  fails. :func:`vec_env` returns a wrapper whose ``seed(s)`` makes the next
  reset draw copy ``i`` from seed ``s + i``: same seed, same worlds.
- **Hard-mode episodes**: ``black_death_v3`` ends an episode only when every
  agent is terminated *and* truncated, so with ``depletion="hard"`` an
  episode that ends because every vehicle stopped never ends.
  :class:`BlackDeath` keeps a stopped vehicle in the dicts (zero
  observation, reward 0, terminated) and lets the episode end when every
  vehicle is terminated *or* truncated.

Use it as a library::

    from concomm_integrations import sb3 as ms_sb3
    from stable_baselines3 import PPO
    venv = ms_sb3.vec_env(copies=2)
    model = PPO("MlpPolicy", venv, seed=0).learn(10_000)
    ms_sb3.evaluate(model, venv.env_config)   # the native execution phase

or train and write a run folder (docs/metrics.md) from the shell::

    python -m concomm_integrations.sb3 --steps 20000 --seed 0 --out runs/sb3-ppo/0

"Env steps" are world steps, as for every learner here: one step of one
world moves all N vehicles (SB3 counts N timesteps for it).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

try:
    import supersuit
    from pettingzoo.utils.wrappers import BaseParallelWrapper
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        "concomm_integrations.sb3 needs stable-baselines3 and supersuit "
        f'({err}); install them with: pip install ./py-env "./integrations-py[sb3]"'
    ) from err

from mobile_sensing.evaluation import (
    EVAL_SEEDS,
    EVAL_STEPS,
    execution_phase,
)
from mobile_sensing.mobile_sensing_v1 import parallel_env

from . import _cli
from ._run import RunLog


class BlackDeath(BaseParallelWrapper):
    """Keeps every vehicle in the dicts until the episode ends: a stopped one
    (``depletion="hard"``) gets a zero observation, reward 0 and
    ``terminated=True`` on every later step, so vector wrappers see a fixed
    set of agents, and the episode ends once every vehicle is terminated or
    truncated."""

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        return obs, infos

    def step(self, actions: dict):
        live = {a: actions[a] for a in self.env.agents}
        obs, rewards, terms, truncs, infos = self.env.step(live)
        for a in self.agents:
            if a not in obs:
                obs[a] = np.zeros(self.observation_space(a).shape, np.float32)
                rewards[a], terms[a], truncs[a], infos[a] = 0.0, True, False, {}
        if not self.env.agents:
            self.agents = []
        return obs, rewards, terms, truncs, infos


class SeededSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 vector env with the ``seed()`` that SB3 calls: the
    next reset seeds copy ``i`` of the world with ``seed + i``.
    ``env_config`` is the resolved world config (for :func:`evaluate`)."""

    def __init__(self, venv, env_config: dict, num_vehicles: int) -> None:
        super().__init__(venv)
        self.env_config = env_config
        self.num_vehicles = num_vehicles
        self._pending_seed: int | None = None

    def seed(self, seed: int | None = None):
        self._pending_seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed, self._pending_seed = self._pending_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations


def vec_env(copies: int = 1, scenario: str | None = None, *, config: Any = None, **overrides: Any) -> SeededSB3VecEnv:
    """An SB3 vector env of ``copies`` worlds x N vehicles (one entry per
    vehicle), built like ``mobile_sensing.parallel_env(scenario,
    config=config, **overrides)``. Messages are off (``comm_dim=0``): SB3's
    policies do not communicate."""
    if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
        raise ValueError(f"copies must be a positive integer, got {copies!r}")
    par = parallel_env(scenario, config=config, **overrides)
    env_config, n = dict(par.config), len(par.possible_agents)
    venv = supersuit.pettingzoo_env_to_vec_env_v1(BlackDeath(par))
    venv = supersuit.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="gymnasium")
    return SeededSB3VecEnv(venv, env_config, n)


def fleet_policy(model):
    """An SB3 model as a policy of :mod:`mobile_sensing.evaluation`: every
    vehicle of every world acts through ``model.predict`` without
    exploration."""

    def policy(obs: np.ndarray, state):
        m, n, d = obs.shape
        actions, _ = model.predict(obs.reshape(m * n, d), deterministic=True)
        return np.asarray(actions, np.float32).reshape(m, n, -1), state

    return policy


def evaluate(
    model, env_config: dict, *, eval_seeds: tuple[int, ...] = EVAL_SEEDS, eval_steps: int = EVAL_STEPS
) -> dict:
    """The native execution phase of ``model`` on the world ``env_config``."""
    return execution_phase(fleet_policy(model), env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)


class RunFolderCallback(BaseCallback):
    """Evaluates the policy after the first update at or past every
    ``eval_every`` env steps and writes ``metrics.csv`` rows
    (docs/metrics.md), with a progress line on stderr."""

    def __init__(self, log: RunLog, env_config: dict, num_vehicles: int, eval_every: int, **eval_kw):
        super().__init__()
        self.log, self.env_config, self.n = log, env_config, num_vehicles
        self.eval_every, self.eval_kw = eval_every, eval_kw
        self.rows = log.rows
        self.next_eval = eval_every
        self.reward_sum, self.reward_count = 0.0, 0

    def env_steps(self) -> int:
        return self.num_timesteps // self.n

    def _on_step(self) -> bool:
        rewards = self.locals.get("rewards")
        if rewards is not None:
            self.reward_sum += float(np.sum(rewards))
            self.reward_count += int(np.size(rewards))
        return True

    def _on_rollout_start(self) -> None:
        # The policy changes only between rollouts: evaluating here scores each
        # update once, even when a rollout passes several eval points.
        if self.env_steps() >= self.next_eval:
            self.add_row()
            self.next_eval = (self.env_steps() // self.eval_every + 1) * self.eval_every

    def gradient_steps(self) -> int:
        model = self.model
        batches = math.ceil(model.n_steps * model.n_envs / model.batch_size)
        return int(model._n_updates) * batches

    def add_row(self) -> None:
        values = self.model.logger.name_to_value
        self.log.row(
            self.env_steps(),
            evaluate(self.model, self.env_config, **self.eval_kw),
            train_reward=self.reward_sum / max(self.reward_count, 1),
            critic_loss=float(values.get("train/value_loss", 0.0)),
            actor_loss=float(values.get("train/policy_gradient_loss", 0.0)),
            updates=self.gradient_steps(),
        )
        self.reward_sum, self.reward_count = 0.0, 0


def train_ppo(
    total_steps: int,
    *,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    copies: int = 2,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    ppo_kwargs: dict | None = None,
    **env_kwargs: Any,
) -> tuple[Any, list[dict]]:
    """Trains SB3 PPO (``MlpPolicy``, shared by every vehicle) for
    ``total_steps`` env steps on ``copies`` worlds and returns the model and
    its metrics rows; with ``out``, writes the run folder: ``config.toml``,
    ``metrics.csv``, ``summary.json`` and ``model.zip`` (SB3's own format).
    ``env_kwargs`` go to :func:`vec_env` (``scenario``, ``config``, fields)."""
    if isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps < 1:
        raise ValueError(f"total_steps must be a positive integer, got {total_steps!r}")
    if isinstance(eval_every, bool) or not isinstance(eval_every, int) or eval_every < 1:
        raise ValueError(f"eval_every must be a positive integer, got {eval_every!r}")
    venv = vec_env(copies, **env_kwargs)
    n = venv.num_vehicles
    kwargs = {"n_steps": 256, "batch_size": 256, "verbose": 0, **(ppo_kwargs or {})}
    model = PPO("MlpPolicy", venv, seed=seed, **kwargs)
    log = RunLog(
        out,
        algo="sb3-ppo",
        seed=seed,
        total_steps=total_steps,
        hyper=dict(sorted(kwargs.items())),
        world_config=venv.env_config,
        head=(f"copies = {copies}",),
    )
    callback = RunFolderCallback(log, venv.env_config, n, eval_every, eval_seeds=eval_seeds, eval_steps=eval_steps)
    # SB3 counts one timestep per vehicle: N per world step.
    model.learn(total_timesteps=total_steps * n, callback=callback)
    if not callback.rows or callback.rows[-1]["step"] != callback.env_steps():
        callback.add_row()
    if log.out is not None:
        tmp = log.out / ".model.tmp.zip"
        model.save(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, log.out / "model.zip")
        final = evaluate(model, venv.env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)
        log.finish(steps=callback.env_steps(), updates=callback.gradient_steps(), eval_seeds=eval_seeds, result=final)
    venv.close()
    return model, callback.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.sb3",
        "Train stable-baselines3 PPO (one policy shared by every vehicle) on mobile_sensing_v1 "
        "and write a run folder scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument("--copies", type=int, default=2, help="worlds stepped side by side (default 2)")
    args = ap.parse_args(argv)
    return _cli.run(train_ppo, args, hp_into="ppo_kwargs", copies=args.copies)


if __name__ == "__main__":
    raise SystemExit(main())
