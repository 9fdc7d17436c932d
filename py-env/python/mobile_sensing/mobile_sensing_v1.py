"""mobile_sensing_v1: cooperative mobile sensing with battery-powered vehicles.

A fleet of ``N`` vehicles moves over a ``W x H`` grid of event points (a city)
whose intensities follow an hour-of-day traffic profile plus fresh noise. Each
vehicle sees only its surroundings. The fleet maximises the sensing coverage
of events over time while keeping batteries alive. The world is the system
model of "Consensual Communication for Mobile Sensing" (ConComm), simulated
in Rust (``env-core``).

=================  ==========================================================
Import             ``from mobile_sensing import parallel_env, env``
Actions            continuous
Parallel API       yes
Manual control     no
Agents             ``vehicle_0 ... vehicle_{N-1}`` (default N = 12)
Action shape       ``(2 + comm_dim,)``
Action values      ``Box(-1, 1, (2 + comm_dim,), float32)``
Observation shape  ``(33 + comm_dim,)`` with the default sensing radius 2
Observation values ``Box(-1, 1, float32)``
State shape        ``(N * 33,)``
=================  ==========================================================

Agents
------
``vehicle_i`` for ``i < num_vehicles``. In the default relaxed mode every
vehicle runs for the whole episode; with ``depletion="hard"`` a vehicle whose
battery falls below zero stops for good, is reported terminated and leaves
``env.agents``.

Action space
------------
``a = (u_speed, u_angle, m_1 .. m_k)`` in ``[-1, 1]``; out-of-range finite
values are clipped (as Gymnasium does), NaN or infinite values raise
``ValueError``. Mapping (``action_mapping``): ``"cartesian"`` (default) reads
``(u_east, u_north)`` as a velocity, ``v = max_speed * min(|u|, 1)``, angle
``phi = atan2(u_east, u_north)``, so ``u = 0`` stands still and no direction
has a seam; ``"polar"`` is the paper's projection, speed
``v = (u_speed + 1) / 2 * max_speed``, angle ``phi = (u_angle + 1) * pi``.
With ``action_deadzone = z > 0`` (default 0, not in the paper) the speed
share ``s`` (``min(|u|, 1)`` or ``(u_speed + 1) / 2``) becomes
``max(0, (s - z) / (1 - z))``: every action within ``z`` of standing still
stands still, and ``max_speed`` stays reachable.
The vehicle moves by ``(v sin phi, v cos phi)`` (x east, y north).
The ``k = comm_dim`` message values (only when ``comm_dim > 0``) are broadcast
before the vehicles move and aggregated by the world (mean over the vehicles
each one hears: everybody by default, see ``comm``). The native learners'
``comm.aggregation = "directional"`` (3k received values) and ``"attention"``
(k - 2 ``comm.attention_dim``) are refused here with ``comm_dim > 0``: this env
delivers k received values per vehicle.

Observation space
-----------------
float32, each part in ``[-1, 1]``:

======  =====  ===============================================================
offset  size   content
======  =====  ===============================================================
0       2      position ``2 x / (W-1) - 1``, ``2 y / (H-1) - 1``
2       3      last action: ``v / max_speed``, ``sin phi``, ``cos phi``
5       1      battery / capacity, in [0, 1]
6       2      offset to the nearest charging station, ``dx / s``, ``dy / s`` clipped to
               [-1, 1], ``s = station_offset_cells`` (default 8; 0 divides by
               ``W-1``, ``H-1`` as in v0)
8       P      event patch, ``P = (2 ceil(l) + 1)^2`` (25 for ``l = 2``): the vehicle's
               share ``tau / k / (4 + noise_scale)`` of each event covered by ``k``
               vehicles (``patch_values="share"``, default: the terms of its reward)
               or the intensity ``tau / (4 + noise_scale)`` (``"intensity"``, v0),
               around the vehicle's nearest grid point, row-major (dy, then dx),
               0 outside the sensing disk or the map
8 + P   4 K    (``position_features = K > 0``, default 0) Fourier features of the
               position: ``sin, cos`` of ``2^k pi x`` and of ``2^k pi y`` for
               ``k = 0 .. K-1`` (x, y the position above)
8+P+4K  N      (``agent_id=True``, default False) one-hot of the vehicle's index
...     2      (``hour_features=True``, default False) ``sin, cos`` of
               ``2 pi h / 24``, ``h`` the hour of the day
...     1      (``battery_slack=True``, default False) ``(b - reserve) / capacity``
               clipped to [-1, 1]: the battery over what the battery shield
               requires to reach the nearest station (0 without a station)
...     G^2    (``seen_map = G > 0``, default 0) the fleet's map of what it has
               sensed, the same for every vehicle: a G x G cut of the map
               (rows of cells from y = 0, row-major), each cell the mean
               ``tau / (4 + noise_scale)`` of the points the fleet covered in it
               at the latest step it covered any, 0 before that in the episode
...     2 R    (``recent_path = R > 0``, default 0) the vehicle's recent path:
               for k = 1 .. R, ``(p(t-k) - p(t)) / (k max_speed)`` (x then
               y, clipped to [-1, 1]), the start position standing in for
               steps before the episode's first
...     k      (``comm_dim > 0``) the aggregated message this vehicle received at
               the *previous* step; zeros after reset
======  =====  ===============================================================

The message part is delayed by one step because a PettingZoo step takes all
actions at once: a vehicle can only react to messages in its next
observation. The native ConComm learner (``concomm``) communicates within the
step instead, as the paper does: messages first, then moves.

State
-----
``state()`` is the N world observations concatenated (without the message
part), shape ``(N * (8 + P),)``, for centralised critics.

Rewards
-------
Vehicle ``i`` gets its share of the events it covers (an event covered by
``k`` vehicles gives each ``tau / k``; the paper's eq. 7) minus
``depletion_penalty`` (40) on every step whose battery use would take the
battery below zero (eq. 8); the battery then stays at 0 until a station
charges it. The sum over
vehicles equals the team sensing reward minus the penalties.

Episodes
--------
The paper's task is continuing; episodes are truncated after ``episode_steps``
(200) steps, when ``env.agents`` empties. With ``depletion="hard"`` an
episode also ends when every vehicle has stopped.

Infos
-----
Every agent's info holds the same keys, all numbers: ``team_sensing_reward``,
``penalty_total``, ``coverage_fraction``, ``covered_events``, ``hour``,
``step``, ``battery`` (own), ``sensing`` (own share), ``penalty`` (own) and
``cost`` (own: 1 on a step whose battery use would take it below zero, a
depletion event, else 0, whatever the penalty; Safety-Gymnasium's cost
convention, for constrained-RL libraries). With ``shield="reserve"`` no
vehicle ever has a depletion event: a move after which it could not reach a
station in time is replaced by the move to its nearest station (the world's
``shield`` field; env_core/src/shield.rs states the guarantee).

Arguments
---------
``parallel_env(scenario=None, *, config=None, comm_dim=0, render_mode=None,
render_cell_px=12, max_cycles=None, **overrides)``

- ``scenario``: ``"paper"`` (12 vehicles, 40 x 40, 5 stations) or ``"scale"``
  (128 vehicles, 80 x 80, 16 random stations); default: the ``config``'s own
  ``scenario``, else ``"paper"``.
- ``config``: a TOML/JSON file or a dict of config fields applied before
  ``overrides``.
- ``overrides``: any config field of the world, e.g. ``num_vehicles=4``,
  ``depletion="hard"``, ``comm={"receivers": "range", "range": 8.0}`` or
  ``comm__dropout=0.1``, ``map={"source": "street_graph", "path": ...}``.
  Unknown fields and bad values raise ``ValueError`` naming the field. The
  full list with defaults and reasons: ``docs/choices.md`` and
  ``mobile_sensing.default_config()``.
- ``comm_dim``: number of message values per action (0 to 64).
- ``render_mode``: ``None``, ``"rgb_array"`` (an ``H x W x 3`` uint8 picture
  drawn in Rust: heat map of intensities, white stations, vehicles coloured
  from red (empty) to green (full) with their sensing circles) or
  ``"human"`` (the same picture in a matplotlib window; matplotlib is a
  dependency, so every listed render mode works after a plain install).
- ``render_cell_px``: pixels per grid cell of the picture.
- ``max_cycles``: PettingZoo's name for ``episode_steps`` (what
  ``pettingzoo.test.max_cycles_test`` and BenchMARL pass); giving both with
  different values is an error.

``env.unwrapped.world_state()`` returns numpy arrays of the current world
(positions, batteries, alive, intensities, levels, stations, step, hour,
last actions, sensing, penalty, cost, the ``[G, G]`` seen map and the
``[N, R, 2]`` recent path, newest first), for independent checks.

The paper's own event data (Google traffic volumes) is not available; the
default map is a procedural city and ``map.source="street_graph"`` reads the
real Vienna street graph of the paper's area.

Version history
---------------
- v1: seam-free ``"cartesian"`` action mapping, station offset in units of 8
  cells, event patch showing the vehicle's share of each event. Each raised
  the execution reward of the native learners (``docs/results.md``);
  ``action_mapping="polar"``, ``station_offset_cells=0``,
  ``patch_values="intensity"`` give v0's dynamics and observations.
- v0: first release.

Within v1, without a change of dynamics: ``max_cycles`` accepted as the alias
of ``episode_steps``; matplotlib became a dependency so ``"human"`` always works;
``VectorEnv`` maps each world's actions on the thread that steps it, and
``step`` builds its dicts in Rust when every agent is alive and every action
a finite float32 vector (the same results, value for value and type for type).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium.spaces import Box
from pettingzoo import ParallelEnv
from pettingzoo.utils import conversions

from . import _core
from ._config import as_action, check_int, config_tree, resolve
from ._threads import OneThreadAtATime

INFO_KEYS = (
    "team_sensing_reward",
    "penalty_total",
    "coverage_fraction",
    "covered_events",
    "hour",
    "step",
    "battery",
    "sensing",
    "penalty",
    "cost",
)
#: The per-world part of every agent's info (the same values for all agents).
_WORLD_INFO_KEYS = INFO_KEYS[:6]


_FLOAT32 = {np.dtype(np.float32)}


class MobileSensingParallelEnv(ParallelEnv):
    """The mobile-sensing world as a PettingZoo parallel environment (see the module docs)."""

    metadata = {
        "name": "mobile_sensing_v1",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        scenario: str | None = None,
        *,
        config: Any = None,
        comm_dim: int = 0,
        render_mode: str | None = None,
        render_cell_px: int = 12,
        max_cycles: int | None = None,
        **overrides: Any,
    ) -> None:
        if max_cycles is not None:
            max_cycles = check_int("max_cycles", max_cycles, 1, 2**31 - 1)
            if overrides.get("episode_steps", max_cycles) != max_cycles:
                raise ValueError(
                    f"max_cycles={max_cycles} and episode_steps={overrides['episode_steps']} disagree; "
                    "max_cycles is PettingZoo's name for episode_steps: give one"
                )
            overrides["episode_steps"] = max_cycles
        self._init_args = dict(
            scenario=scenario,
            config=config,
            comm_dim=comm_dim,
            render_mode=render_mode,
            render_cell_px=render_cell_px,
            overrides=dict(overrides),
        )
        comm_dim = check_int("comm_dim", comm_dim, 0, 64)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self._cell_px = check_int("render_cell_px", render_cell_px, 1, 64)
        self._config_json, self.config = resolve(config_tree(scenario, config, overrides))
        self._batch = OneThreadAtATime(_core.Batch(self._config_json, 1, comm_dim, False))
        self.comm_dim = comm_dim
        n = self._batch.num_vehicles
        self.possible_agents = [f"vehicle_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._num_agents = n
        self._act_dim = self._batch.act_dim  # read once: each read of a Rust attribute costs about 1 us
        obs_space = Box(-1.0, 1.0, (self._batch.obs_dim,), np.float32)
        act_space = Box(-1.0, 1.0, (self._batch.act_dim,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = Box(-1.0, 1.0, (n * self._batch.world_obs_dim,), np.float32)
        self._rng: np.random.Generator | None = None
        self._fig = None

    # ----- spaces -----------------------------------------------------------
    def observation_space(self, agent: str) -> Box:
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> Box:
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; expected one of vehicle_0 ... vehicle_{len(self._index) - 1}")
        return agent

    # ----- episode ----------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(check_int("seed", seed, 0))
        elif self._rng is None:
            self._rng = np.random.default_rng()
        obs = self._batch.reset(int(self._rng.integers(0, 2**63)))[0]
        self.agents = list(self.possible_agents)
        zeros = dict.fromkeys(INFO_KEYS, 0.0)
        ws = self._batch.world_state(0)
        infos = {}
        for a in self.agents:
            info = dict(zeros)
            info["battery"] = float(ws["batteries"][self._index[a]])
            info["hour"] = float(ws["hour"])
            infos[a] = info
        return {a: obs[self._index[a]] for a in self.agents}, infos

    def step(self, actions: Mapping[str, Any]):
        if len(self.agents) == self._num_agents:
            # The common case, every agent alive and every action a finite
            # float32 vector, stepped and turned into dicts in Rust; anything
            # else (None back, no world moved) takes the checking path below.
            fast = self._batch.step_agent_dicts(actions, self.possible_agents, INFO_KEYS)
            if fast is not None:
                observations, rew, terms, truncs, infos, self.agents = fast
                if self.render_mode == "human":
                    self.render()
                return observations, rew, terms, truncs, infos
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict mapping agent names to arrays, got {type(actions).__name__}")
        stepped = self.agents
        live = set(stepped)
        if actions.keys() != live:
            self._explain_agents(actions, live)  # raises: unknown, done or missing agent
        act_dim = self._act_dim
        n = self._num_agents
        values = [actions[a] for a in stepped]
        try:
            # The common case in two C calls: every action a float32 row
            # (the dtype set keeps out bool rows, which np.array would cast).
            fast = {v.dtype for v in values} == _FLOAT32
            rows = np.array(values) if fast else None
        except (AttributeError, TypeError, ValueError):
            rows = None
        if rows is None or rows.dtype != np.float32 or rows.shape != (len(stepped), act_dim):
            # Rust checks NaN and clips float32 rows itself; others are checked here.
            rows = np.array(
                [
                    v if type(v) is np.ndarray and v.dtype == np.float32 and v.shape == (act_dim,)
                    else as_action(a, v, act_dim)
                    for a, v in zip(stepped, values, strict=True)
                ],
                np.float32,
            )  # fmt: skip
        if len(stepped) == n:
            batch = rows
        else:
            batch = np.zeros((n, act_dim), np.float32)
            batch[[self._index[a] for a in stepped]] = rows
        try:
            obs, r, alive, trunc, common_values, battery, sensing, penalty, cost = self._batch.step_single(batch)
        except ValueError:
            # Rust refused a non-finite value: say which agent, in the wrapper's words.
            bad = np.argwhere(~np.isfinite(batch))
            if len(bad):
                as_action(self.possible_agents[int(bad[0, 0])], batch[int(bad[0, 0])], act_dim)
            raise
        common = dict(zip(_WORLD_INFO_KEYS, common_values, strict=True))
        columns = (obs, r, alive, battery, sensing, penalty, cost)
        if len(stepped) < n:  # only the live agents' rows
            rows_of_live = [self._index[a] for a in stepped]
            columns = tuple([col[i] for i in rows_of_live] for col in columns)
        o, r, alive, battery, sensing, penalty, cost = columns
        observations = dict(zip(stepped, o, strict=True))
        rew = dict(zip(stepped, r, strict=True))
        # Every vehicle alive is the common case (always, in relaxed mode).
        terms = dict.fromkeys(stepped, False) if all(alive) else {a: not x for a, x in zip(stepped, alive, strict=True)}
        truncs = dict.fromkeys(stepped, trunc)
        infos = {}
        for a, b, s, p, c in zip(stepped, battery, sensing, penalty, cost, strict=True):
            # A copy and four stores: cheaper than {**common, ...} for 12 vehicles.
            info = common.copy()
            info["battery"], info["sensing"], info["penalty"], info["cost"] = b, s, p, c
            infos[a] = info
        self.agents = [] if trunc else [a for a in stepped if not terms[a]]
        if self.render_mode == "human":
            self.render()
        return observations, rew, terms, truncs, infos

    def _explain_agents(self, actions: Mapping[str, Any], live: set[str]) -> None:
        """Raises the error that says how ``actions`` does not match ``env.agents`` (``live``)."""
        for name in actions:
            if name not in self._index:
                raise ValueError(
                    f"unknown agent {name!r}; expected one of vehicle_0 ... vehicle_{len(self._index) - 1}"
                )
            if name not in live:
                raise ValueError(f"agent {name!r} is done and no longer in env.agents; it takes no action")
        missing = next(a for a in self.agents if a not in actions)
        raise ValueError(f"missing action for agent {missing!r}; expected one action per agent in env.agents")

    # ----- views ------------------------------------------------------------
    def state(self) -> np.ndarray:
        return self._batch.state(0)

    def world_state(self) -> dict:
        """Numpy arrays describing the world now (positions, batteries, intensities, ...)."""
        return self._batch.world_state(0)

    def event_levels(self) -> np.ndarray:
        """The map's hourly event levels, ``[24, H, W]`` uint8 (row j is y = j)."""
        return self._batch.event_levels()

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        img = self._batch.render(0, self._cell_px)
        if self.render_mode == "rgb_array":
            return img
        try:
            import matplotlib.pyplot as plt
        except ImportError:
            raise ImportError(
                "render_mode='human' draws with matplotlib, which is not installed: pip install matplotlib"
            ) from None
        if self._fig is None:
            self._fig = plt.figure("mobile_sensing_v1")
        self._fig.clf()
        ax = self._fig.add_subplot()
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"step {self.world_state()['step']}  hour {self.world_state()['hour']}:00")
        plt.pause(0.001)
        return None

    def render_png(self) -> bytes:
        """The rgb_array picture encoded as PNG bytes."""
        return bytes(self._batch.render_png(0, self._cell_px))

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None

    # ----- pickling ---------------------------------------------------------
    def __getstate__(self) -> dict:
        rng_state = None if self._rng is None else self._rng.bit_generator.state
        return {
            "init": self._init_args,
            "snapshot": self._batch.snapshot_json(),
            "agents": list(self.agents),
            "rng": rng_state,
        }

    def __setstate__(self, state: dict) -> None:
        init = dict(state["init"])
        overrides = init.pop("overrides")
        self.__init__(**init, **overrides)
        self._batch.restore_json(state["snapshot"])
        self.agents = list(state["agents"])
        if state["rng"] is not None:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = state["rng"]

    def __repr__(self) -> str:
        return f"mobile_sensing_v1(num_vehicles={len(self.possible_agents)}, comm_dim={self.comm_dim})"

    def __str__(self) -> str:
        return "mobile_sensing_v1"


def parallel_env(scenario: str | None = None, **kwargs: Any) -> MobileSensingParallelEnv:
    """The PettingZoo parallel environment (see the module docs for arguments)."""
    return MobileSensingParallelEnv(scenario, **kwargs)


def env(scenario: str | None = None, **kwargs: Any):
    """The AEC version, through PettingZoo's parallel-to-AEC converter (with
    its order-enforcing wrapper, which checks the AEC call order)."""
    return conversions.parallel_to_aec(parallel_env(scenario, **kwargs))


def raw_env(scenario: str | None = None, **kwargs: Any):
    """The AEC version without PettingZoo's order-enforcing wrapper: the
    ``raw_env`` of PettingZoo's convention (``env()`` wraps it).

    Regression: ``raw_env`` named the parallel class, where PettingZoo
    users expect an AEC environment."""
    return conversions.parallel_to_aec_wrapper(parallel_env(scenario, **kwargs))


def default_config(scenario: str = "paper") -> dict:
    """Every config field of a scenario with its value."""
    return resolve({"scenario": scenario})[1]


def config_toml(scenario: str | None = None, *, config: Any = None, **overrides: Any) -> str:
    """The resolved config as TOML text."""
    text, _ = resolve(config_tree(scenario, config, overrides))
    return _core.config_toml(text)
