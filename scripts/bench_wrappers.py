"""How much of a wrapped step is the env's own: the PettingZoo dict API of
``mobile_sensing_v1`` alone, then through TorchRL's ``PettingZooWrapper``
and through RLlib's ``ParallelPettingZooEnv``, interleaved in one process
(ours, wrapped, ours, wrapped, ...), with random actions drawn beforehand.

    python scripts/bench_wrappers.py [--rounds 5] [--seconds 1]

"env share" is the dict step's time over the wrapped step's: the rest is
the library's wrapper (spec checks, TensorDict building, dict conversions).
A library that is not installed here is skipped and named (RLlib lives in
its own venv, ``.venv-rllib``: run the script with its interpreter).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_steppers import dict_stepper, rate  # noqa: E402


def torchrl_step(infos: bool = True) -> Callable[[], None]:
    import torch

    from concomm_integrations import torchrl as ms_torchrl

    env = ms_torchrl.make_env(seed=0, infos=infos)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    shape = env.full_action_spec[ms_torchrl.GROUP, "action"].shape
    actions = [torch.rand(shape, generator=gen) * 2 - 1 for _ in range(16)]
    k = [0]
    holder = [td]

    def step():
        td = holder[0]
        td[ms_torchrl.GROUP, "action"] = actions[k[0] % 16]
        out = env.step(td)
        nxt = out["next"]
        holder[0] = env.reset() if bool(nxt["done"].any()) else nxt
        k[0] += 1

    return step


def rllib_step() -> Callable[[], None]:
    from concomm_integrations import rllib as ms_rllib

    env = ms_rllib.make_env({})
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    agents = list(env.possible_agents)
    acts = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in agents} for _ in range(16)]
    k = [0]

    def step():
        _, _, terms, truncs, _ = env.step(acts[k[0] % 16])
        if terms["__all__"] or truncs["__all__"]:
            env.reset()
        k[0] += 1

    return step


WRAPPERS = [
    ("TorchRL PettingZooWrapper", torchrl_step),
    ("TorchRL PettingZooWrapper, make_env(infos=False)", lambda: torchrl_step(infos=False)),
    ("RLlib ParallelPettingZooEnv", rllib_step),
]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="A/B rounds per wrapper (default 5)")
    p.add_argument("--seconds", type=float, default=1.0, help="seconds per timing (default 1)")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.seconds <= 0:
        p.error("--rounds must be at least 1 and --seconds positive")
    ours, n = dict_stepper()
    print("| wrapper | dict step (us) | wrapped step (us) | env share (median) | env share (min) |")
    print("|---|---|---|---|---|")
    for name, build in WRAPPERS:
        try:
            wrapped = build()
        except ImportError as e:
            missing = getattr(e.__cause__, "name", None) or e.name
            print(f"| {name} | skipped: {missing} is not installed here | | | |")
            continue
        a, b = [], []
        for r in range(args.rounds):
            # Microseconds per world step, from agent-steps per second.
            a.append(n / rate(ours, n, args.seconds) * 1e6)
            b.append(n / rate(wrapped, n, args.seconds) * 1e6)
            print(f"  {name}: round {r + 1}/{args.rounds}".ljust(60), end="\r", file=sys.stderr, flush=True)
        print(" " * 60, end="\r", file=sys.stderr)
        shares = [x / y for x, y in zip(a, b, strict=True)]
        print(
            f"| {name} | {statistics.median(a):.1f} | {statistics.median(b):.1f} "
            f"| {statistics.median(shares):.0%} | {min(shares):.0%} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
