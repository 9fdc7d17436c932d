"""A batch of M worlds stepped in Rust, in parallel, with the GIL released.

The fast path for Python learners: arrays in, arrays out, no per-agent dicts.
Finished worlds reset themselves; their last observation is in
``infos["final_observation"]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.spaces import Box

from . import _core
from ._config import as_batch_actions, check_int, config_tree, explain_bad_batch, resolve
from ._threads import OneThreadAtATime


class VectorEnv:
    """``VectorEnv(num_envs, scenario="paper", *, config=None, comm_dim=0, threads=None, **overrides)``.

    - ``reset(seed=None) -> obs`` of shape ``[M, N, obs_dim]``.
    - ``step(actions[M, N, act_dim]) -> (obs, rewards[M, N], terminated[M],
      truncated[M], infos)``. ``terminated``/``truncated`` are per world (a
      whole episode ends at once). ``infos`` holds numpy arrays: per world
      ``team_sensing_reward``, ``penalty_total``, ``coverage_fraction``,
      ``covered_events``, ``hour``, ``step``, ``alive_vehicles``; per vehicle
      ``battery``, ``sensing``, ``penalty``, ``cost`` ([M, N]; ``cost`` is 1
      on a depletion event, the constrained-RL signal); and
      ``final_observation`` ([M, N, obs_dim]), the observation before any
      auto-reset.

    Actions, observations and messages follow ``mobile_sensing_v1`` exactly
    (see its docs); world m's episode e is seeded from (seed, m, e).
    ``threads``: threads a step runs on, the calling thread included
    (default: all cores); results do not depend on it.

    The observation arrays a step returns are new, or arrays of earlier steps
    that the caller has let go of (no reference, view or tensor left), which
    saves allocating and zeroing them: an array you still hold is never
    written again.
    """

    def __init__(
        self,
        num_envs: int,
        scenario: str | None = None,
        *,
        config: Any = None,
        comm_dim: int = 0,
        threads: int | None = None,
        **overrides: Any,
    ) -> None:
        self.num_envs = check_int("num_envs", num_envs, 1, 65536)
        comm_dim = check_int("comm_dim", comm_dim, 0, 64)
        if threads is not None:
            threads = check_int("threads", threads, 1, 1024)
        self._config_json, self.config = resolve(config_tree(scenario, config, overrides))
        self._batch = OneThreadAtATime(_core.Batch(self._config_json, self.num_envs, comm_dim, True, threads))
        self.comm_dim = comm_dim
        self.num_vehicles = self._batch.num_vehicles
        self.obs_dim = self._batch.obs_dim
        self.act_dim = self._batch.act_dim
        self.state_dim = self.num_vehicles * self._batch.world_obs_dim
        self.observation_space = Box(-1.0, 1.0, (self.obs_dim,), np.float32)
        self.action_space = Box(-1.0, 1.0, (self.act_dim,), np.float32)
        self._shape = (self.num_envs, self.num_vehicles, self.act_dim)
        self._rng: np.random.Generator | None = None
        self._was_reset = False

    def reset(self, seed: int | None = None, *, world_seeds: list[int] | None = None) -> np.ndarray:
        """Observations ``[M, N, obs_dim]``. ``world_seeds`` resets world m with
        exactly ``world_seeds[m]``, as the native learners' evaluation does."""
        if world_seeds is not None:
            seeds = [check_int("world_seeds[]", s, 0, 2**64 - 1) for s in world_seeds]
            if len(seeds) != self.num_envs:
                raise ValueError(f"world_seeds has {len(seeds)} seeds, expected num_envs = {self.num_envs}")
            obs = self._batch.reset_with_seeds(seeds)
            self._was_reset = True
            return obs
        if seed is None:
            if self._rng is None:
                self._rng = np.random.default_rng()
            seed = int(self._rng.integers(0, 2**63))
        else:
            seed = check_int("seed", seed, 0, 2**64 - 1)
        obs = self._batch.reset(seed)
        self._was_reset = True
        return obs

    def step(self, actions: Any):
        if not self._was_reset:
            # As the parallel env: rewards before any reset would come from unseeded worlds.
            raise RuntimeError("VectorEnv.step() called before reset(); call reset() first")
        acts = as_batch_actions(actions, self._shape)
        try:
            obs, rewards, terminated, truncated, final, infos = self._batch.step(acts)
        except ValueError:
            explain_bad_batch(acts)  # Rust refused a NaN: name its entry as the wrapper does
            raise
        infos["final_observation"] = final
        return obs, rewards, terminated, truncated, infos

    def snapshot(self) -> str:
        """The dynamic state of every world (JSON text): with
        :meth:`restore`, a training run continues exactly where it stopped."""
        return self._batch.snapshot_json()

    def restore(self, snapshot: str) -> None:
        """Restores a :meth:`snapshot` of a VectorEnv with the same config and
        ``num_envs``; every restored field is checked against the config."""
        if not isinstance(snapshot, str):
            raise TypeError(f"snapshot must be the str from VectorEnv.snapshot(), got {type(snapshot).__name__}")
        self._batch.restore_json(snapshot)
        self._was_reset = True

    def state(self) -> np.ndarray:
        """Global states ``[M, N * world_obs_dim]``."""
        return np.stack([self._batch.state(m) for m in range(self.num_envs)])

    def world_state(self, env: int = 0) -> dict:
        return self._batch.world_state(check_int("env", env, 0, self.num_envs - 1))

    def received_messages(self) -> np.ndarray:
        """Messages each vehicle received at the last step, ``[M, N, comm_dim]``."""
        return self._batch.received_messages()

    def close(self) -> None:
        pass
