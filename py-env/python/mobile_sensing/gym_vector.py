"""The batched worlds as a ``gymnasium.vector.VectorEnv``: one sub-environment
per vehicle, for code written against Gymnasium's vector API (CleanRL-style
loops, ``gymnasium.wrappers.vector`` wrappers) with one policy shared by
every vehicle.

``GymVectorEnv(num_worlds, scenario="paper", **config)`` steps
``num_worlds`` worlds of N vehicles in Rust (:class:`mobile_sensing.VectorEnv`)
and shows them as ``num_envs = num_worlds * N`` sub-environments, world by
world (sub-environment ``m * N + i`` is vehicle i of world m):

- ``single_observation_space`` / ``single_action_space``: one vehicle's
  ``Box(-1, 1, (obs_dim,))`` and ``Box(-1, 1, (2 + comm_dim,))``;
  ``observation_space`` / ``action_space`` their batches.
- ``reset(seed=None, options=None) -> (obs[num_envs, obs_dim], infos)``.
- ``step(actions[num_envs, act_dim]) -> (obs, rewards, terminations,
  truncations, infos)``, each of length ``num_envs``. A world's episode ends
  for all its vehicles at once.
- ``metadata["autoreset_mode"]``: ``NEXT_STEP`` by default, Gymnasium's
  own default and the mode its observation wrappers require: the step that
  ends an episode returns its last observation, and the next ``step``
  ignores its actions and returns the new episode's first observation
  (reward 0). Every world's episode then ends at the same step (relaxed
  depletion, fixed episode length), which this mode needs: a world config
  with ``depletion = "hard"`` is refused with it. ``autoreset_mode =
  "same_step"`` instead resets inside the step that ends an episode and
  returns the new episode's first observation, with the finished episode's
  last one in ``infos["final_obs"]`` (masked by ``infos["_final_obs"]``) and
  ``infos["final_info"]``; it works in either depletion mode.
- ``infos`` in Gymnasium's vector layout: one array of length ``num_envs``
  per key with a boolean mask ``_key``: per vehicle ``battery``,
  ``sensing``, ``penalty``; per world, repeated for each of its vehicles,
  ``team_sensing_reward``, ``coverage_fraction``, ``hour``, ``step``,
  ``alive_vehicles``.

The arrays are those of :class:`mobile_sensing.VectorEnv` reshaped (no
copies where NumPy allows), so the speed is that of the batched API
(docs/performance.md). Rollouts are deterministic under ``reset(seed=...)``,
whatever ``threads``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import AutoresetMode
from gymnasium.vector import VectorEnv as GymnasiumVectorEnv
from gymnasium.vector.utils import batch_space

from .vector import VectorEnv

#: ``infos`` keys of :class:`VectorEnv` that hold one value per vehicle.
PER_VEHICLE = ("battery", "sensing", "penalty", "cost")
#: ``infos`` keys that hold one value per world.
PER_WORLD = ("team_sensing_reward", "coverage_fraction", "hour", "step", "alive_vehicles")


class GymVectorEnv(GymnasiumVectorEnv):
    """``GymVectorEnv(num_worlds, scenario=None, *, config=None, comm_dim=0,
    threads=None, **overrides)``: see the module documentation."""

    def __init__(
        self,
        num_worlds: int,
        scenario: str | None = None,
        *,
        config: Any = None,
        comm_dim: int = 0,
        threads: int | None = None,
        autoreset_mode: str = "next_step",
        **overrides: Any,
    ) -> None:
        modes = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
        if autoreset_mode not in modes:
            raise ValueError(f"autoreset_mode must be one of {sorted(modes)}, got {autoreset_mode!r}")
        self.worlds = VectorEnv(num_worlds, scenario, config=config, comm_dim=comm_dim, threads=threads, **overrides)
        if autoreset_mode == "next_step" and self.worlds.config.get("depletion") == "hard":
            raise ValueError(
                'autoreset_mode = "next_step" needs every world to end its episode at the same step, and with '
                'depletion = "hard" a world ends when its last vehicle stops; use autoreset_mode = "same_step"'
            )
        self.metadata = {"autoreset_mode": modes[autoreset_mode], "render_modes": []}
        # NEXT_STEP: the first observations of the episodes that the last step
        # ended (the worlds reset inside that step), returned by the next one.
        self._pending_reset: np.ndarray | None = None
        self.num_worlds = self.worlds.num_envs
        self.num_vehicles = self.worlds.num_vehicles
        self.num_envs = self.num_worlds * self.num_vehicles
        self.single_observation_space = Box(-1.0, 1.0, (self.worlds.obs_dim,), np.float32)
        self.single_action_space = Box(-1.0, 1.0, (self.worlds.act_dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """``(obs[num_envs, obs_dim], {})``; ``seed`` seeds every world's
        episodes (world m's episode e from (seed, m, e)); ``options`` may hold
        ``world_seeds`` (one seed per world, as the execution phase uses)."""
        options = dict(options or {})
        world_seeds = options.pop("world_seeds", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; expected none or 'world_seeds'")
        if world_seeds is not None and seed is not None:
            raise ValueError("give seed or options['world_seeds'], not both")
        obs = self.worlds.reset(seed, world_seeds=world_seeds)
        self._pending_reset = None
        return obs.reshape(self.num_envs, -1), {}

    def step(self, actions: Any):
        """One step of every world (see the module documentation)."""
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs, self.worlds.act_dim):
            raise ValueError(
                f"actions have shape {acts.shape}; expected (num_envs, act_dim) = "
                f"({self.num_envs}, {self.worlds.act_dim}): one row per vehicle, world by world"
            )
        if self._pending_reset is not None:
            # NEXT_STEP: this step only starts the new episodes.
            obs, self._pending_reset = self._pending_reset, None
            nothing = np.zeros(self.num_envs, dtype=bool)
            return obs, np.zeros(self.num_envs, np.float32), nothing, nothing.copy(), {}
        obs, rewards, terminated, truncated, world_infos = self.worlds.step(
            acts.reshape(self.num_worlds, self.num_vehicles, -1)
        )
        n = self.num_vehicles
        every = np.ones(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for key in PER_VEHICLE:
            infos[key], infos[f"_{key}"] = np.asarray(world_infos[key]).reshape(-1), every
        for key in PER_WORLD:
            infos[key], infos[f"_{key}"] = np.repeat(np.asarray(world_infos[key]), n), every
        done = np.repeat(np.logical_or(terminated, truncated), n)
        obs = obs.reshape(self.num_envs, -1)
        if done.any() and self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP:
            # Relaxed worlds end together (checked in __init__).
            self._pending_reset = obs
            obs = np.asarray(world_infos["final_observation"]).reshape(self.num_envs, -1)
        elif done.any():
            infos["final_obs"] = np.asarray(world_infos["final_observation"]).reshape(self.num_envs, -1)
            infos["_final_obs"] = done
            infos["final_info"] = {key: infos[key] for key in PER_VEHICLE + PER_WORLD}
            infos["_final_info"] = done
        return (
            obs,
            np.asarray(rewards, dtype=np.float32).reshape(-1),
            np.repeat(np.asarray(terminated, dtype=bool), n),
            np.repeat(np.asarray(truncated, dtype=bool), n),
            infos,
        )

    def close(self, **kwargs: Any) -> None:
        self.worlds.close()
