"""Agent-steps per second of the mobile-sensing world, in one run:

- the PettingZoo dict API (``parallel_env``),
- ``VectorEnv`` with M = 1, 16 and 64 worlds (and 64 with ``threads=1``
  and ``threads=2``), and ``GymVectorEnv(64)``, Gymnasium's vector API over
  the same worlds (its cost over ``VectorEnv(64)`` is the wrapper's),
- the pure-NumPy reference (``mobile_sensing.reference``) stepping the same
  scenario with the same work per step (movement, battery, charging,
  sensing, rewards, observations), vectorised over vehicles;

then ``VectorEnv(64)`` with ``threads`` None (the default), 2 and 1 in
interleaved rounds (``--rounds``), each setting's median and its ratio to
the default: one pass per setting, as above, ranks whichever ran in a
quieter moment of a noisy machine.

Usage: python scripts/bench_env.py [--scenario paper|scale] [--seconds 2] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import numpy as np

import mobile_sensing as ms
from mobile_sensing.reference import ReferenceWorld

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_steppers import dict_stepper, gym_vector_stepper, rate, vector_stepper  # noqa: E402


def bench_dict(scenario: str, seconds: float) -> float:
    return rate(*dict_stepper(scenario), seconds)


def bench_vector(scenario: str, m: int, seconds: float, threads: int | None = None) -> float:
    return rate(*vector_stepper(m, scenario, threads), seconds)


def bench_reference(scenario: str, seconds: float) -> float:
    env = ms.parallel_env(scenario)
    ref = ReferenceWorld(env.config, env.event_levels(), env.world_state()["stations"])
    n_veh = len(env.possible_agents)
    ref.reset(0, n_veh)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (n_veh, 2)).astype(np.float32) for _ in range(16)]
    k = [0]

    def step():
        ref.step(acts[k[0] % 16])
        k[0] += 1

    return rate(step, n_veh, seconds)


def interleaved_threads(scenario: str, seconds: float, rounds: int) -> dict[str, list[float]]:
    """``VectorEnv(64)`` at each ``threads`` setting, one measurement of each
    per round, the settings' order rotated every round."""
    settings = {"threads=None (default)": None, "threads=2": 2, "threads=1": 1}
    steppers = {name: vector_stepper(64, scenario, t) for name, t in settings.items()}
    names = list(settings)
    out: dict[str, list[float]] = {name: [] for name in names}
    for k in range(rounds):
        for name in names[k % len(names) :] + names[: k % len(names)]:
            out[name].append(rate(*steppers[name], seconds))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper", choices=["paper", "scale"])
    p.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the threads comparison (0: none)")
    a = p.parse_args()
    print(f"scenario {a.scenario}, {os.cpu_count()} cores, numpy {np.__version__}")
    ref = bench_reference(a.scenario, a.seconds)
    rows = [("NumPy reference (1 world)", ref), ("dict API parallel_env", bench_dict(a.scenario, a.seconds))]
    for m in (1, 16, 64):
        rows.append((f"VectorEnv({m})", bench_vector(a.scenario, m, a.seconds)))
    rows.append(("GymVectorEnv(64)", rate(*gym_vector_stepper(64, a.scenario), a.seconds)))
    # The rows to hold against criterion's `VecWorld::step_unit_into` (the
    # same work in Rust): `cargo bench -p env-core --bench step`.
    for threads in (1, 2):
        rows.append((f"VectorEnv(64, threads={threads})", bench_vector(a.scenario, 64, a.seconds, threads)))
    print(f"\n{'path':<28} {'agent-steps/s':>15} {'x NumPy ref':>12}")
    for name, per_s in rows:
        print(f"{name:<28} {per_s:>15,.0f} {per_s / ref:>12.1f}")
    if a.rounds > 0:
        found = interleaved_threads(a.scenario, a.seconds, a.rounds)
        default = statistics.median(found["threads=None (default)"])
        print(f"\nVectorEnv(64), {a.rounds} interleaved rounds of {a.seconds:g} s")
        print(f"{'threads':<28} {'median':>15} {'x default':>10}   rounds")
        for name, rates in found.items():
            median = statistics.median(rates)
            each = ", ".join(f"{r / 1e6:.2f}M" for r in rates)
            print(f"{name:<28} {median:>15,.0f} {median / default:>10.3f}   {each}")


if __name__ == "__main__":
    main()
