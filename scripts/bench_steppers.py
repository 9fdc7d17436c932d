"""The world stepped the way the benchmarks step it, in one place: random
unit-box actions drawn beforehand and cycled, episodes reset when they end.
Each builder returns ``(step, agent_steps)``: a function that advances the
world by one step, and how many agent-steps that step is."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

import mobile_sensing as ms

Stepper = tuple[Callable[[], None], int]


def rate(step: Callable[[], None], agent_steps: int, seconds: float) -> float:
    """Agent-steps per second of ``step`` over about ``seconds`` (after one
    warm-up call)."""
    step()
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        n += 1
    return n * agent_steps / elapsed


def dict_stepper(scenario: str = "paper") -> Stepper:
    """One world through the PettingZoo dict API (16 action dicts cycled)."""
    return parallel_stepper(ms.parallel_env(scenario), low=-1.0, high=1.0, act_dim=2)


def parallel_stepper(env, *, low: float, high: float, act_dim: int) -> Stepper:
    """Any PettingZoo parallel env through its dict API, with 16 action
    dicts of uniform values in [low, high]^act_dim cycled."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    agents = list(env.possible_agents)
    acts = [{a: rng.uniform(low, high, act_dim).astype(np.float32) for a in agents} for _ in range(16)]
    k = [0]

    def step():
        if not env.agents:
            env.reset()
        env.step(acts[k[0] % 16])
        k[0] += 1

    return step, len(agents)


def vector_stepper(m: int, scenario: str = "paper", threads: int | None = None) -> Stepper:
    """``VectorEnv(m, threads=threads)`` (8 action arrays cycled; it resets
    worlds itself)."""
    v = ms.VectorEnv(m, scenario, threads=threads)
    v.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (m, v.num_vehicles, 2)).astype(np.float32) for _ in range(8)]
    k = [0]

    def step():
        v.step(acts[k[0] % 8])
        k[0] += 1

    return step, m * v.num_vehicles


def gym_vector_stepper(m: int, scenario: str = "paper") -> Stepper:
    """``GymVectorEnv(m)``, Gymnasium's vector API over the same worlds (8
    action arrays cycled, one row per vehicle)."""
    from mobile_sensing.gym_vector import GymVectorEnv

    v = GymVectorEnv(m, scenario)
    v.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (v.num_envs, 2)).astype(np.float32) for _ in range(8)]
    k = [0]

    def step():
        v.step(acts[k[0] % 8])
        k[0] += 1

    return step, v.num_envs
