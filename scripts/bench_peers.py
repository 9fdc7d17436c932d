"""The mobile-sensing world against the simulators a MARL user would pick
instead, in one run, interleaved A/B (ours, peer, ours, peer, ...):

- the PettingZoo dict API (``parallel_env``) against mpe2's
  ``simple_spread_v4`` (``_v3`` before mpe2 1.2; N = 12, continuous actions), both one world through
  the dict API;
- ``VectorEnv(64)`` against VMAS (navigation, dispersion, sampling; 64 envs,
  12 agents, CPU, PyTorch) and JaxMARL's MPE ``simple_spread_v3`` (12 agents,
  continuous, ``jax.jit(jax.vmap(step))`` over 64 envs; its compile time is
  reported apart and not counted).

Each round times ours and the peer for ``--seconds`` each, with random
actions drawn beforehand; the table gives agent-steps per second (median over
rounds) and the min and median of the per-round ratios ours / peer.

The peers are optional and not in the test venv; install them into a venv
of their own (their pins clash with the test venv's Gymnasium):

    python -m venv .venv-peers
    .venv-peers/bin/pip install -r requirements-peers.txt ./py-env
    .venv-peers/bin/python scripts/bench_peers.py [--rounds 5] [--seconds 1]

A peer that is not installed is skipped and named.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_steppers import dict_stepper, parallel_stepper, rate, vector_stepper  # noqa: E402

ENVS = 64
AGENTS = 12


PEER_VERSIONS: list[str] = []


def mpe2_spread() -> tuple[Callable[[], None], int]:
    try:
        from mpe2 import simple_spread_v4 as spread  # mpe2 >= 1.2 renamed v3 to v4
    except ImportError:
        from mpe2 import simple_spread_v3 as spread
    PEER_VERSIONS.append(f"mpe2 {importlib.metadata.version('mpe2')}: {spread.__name__}")

    env = spread.parallel_env(N=AGENTS, continuous_actions=True, max_cycles=200)
    return parallel_stepper(env, low=0.0, high=1.0, act_dim=5)  # MPE's continuous box


def vmas_scenario(name: str) -> Callable[[], tuple[Callable[[], None], int]]:
    def build():
        import torch
        import vmas

        env = vmas.make_env(name, num_envs=ENVS, device="cpu", continuous_actions=True, n_agents=AGENTS, seed=0)
        env.reset()
        gen = torch.Generator().manual_seed(0)
        n = len(env.agents)
        acts = [[torch.rand(ENVS, 2, generator=gen) * 2 - 1 for _ in range(n)] for _ in range(8)]
        k = [0]

        def step():
            with torch.no_grad():
                env.step(acts[k[0] % 8])
            k[0] += 1

        return step, ENVS * n

    return build


def jaxmarl_spread() -> tuple[Callable[[], None], int]:
    import jax
    import jaxmarl

    env = jaxmarl.make("MPE_simple_spread_v3", num_agents=AGENTS, num_landmarks=AGENTS, action_type="Continuous")
    keys = jax.random.split(jax.random.PRNGKey(0), ENVS)
    _, state = jax.vmap(env.reset)(keys)
    act_dim = env.action_space(env.agents[0]).shape[0]
    actions = {a: jax.random.uniform(jax.random.PRNGKey(i + 1), (ENVS, act_dim)) for i, a in enumerate(env.agents)}

    # The peer at its best: key splitting, stepping (with its auto-reset)
    # and the vmap over envs all inside one jitted call.
    @jax.jit
    def step_all(keys, state):
        keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
        _, state, _, _, _ = jax.vmap(env.step)(keys, state, actions)
        return keys, state

    compile_start = time.perf_counter()
    jax.block_until_ready(step_all(keys, state))
    JAX_COMPILE_S.append(time.perf_counter() - compile_start)
    holder = [keys, state]

    def step():
        holder[0], holder[1] = step_all(holder[0], holder[1])
        jax.block_until_ready(holder[1])

    return step, ENVS * len(env.agents)


JAX_COMPILE_S: list[float] = []


def torch_thread_settings() -> list[int]:
    import torch

    return sorted({1, torch.get_num_threads()})


@contextlib.contextmanager
def torch_threads(threads: int | None):
    """Runs the block with PyTorch at ``threads`` threads (None: untouched)."""
    if threads is None:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# (peer name, what it simulates per agent-step, builder, which of ours it faces)
PEERS = [
    ("mpe2 simple_spread (dict API, 1 world)", mpe2_spread, "dict"),
    ("VMAS navigation (64 envs, CPU)", vmas_scenario("navigation"), "vector"),
    ("VMAS dispersion (64 envs, CPU)", vmas_scenario("dispersion"), "vector"),
    ("VMAS sampling (64 envs, CPU)", vmas_scenario("sampling"), "vector"),
    ("JaxMARL MPE simple_spread_v3 (jit + vmap, 64 envs, CPU)", jaxmarl_spread, "vector"),
]
OURS = {
    "dict": ("ours: parallel_env dict API (1 world)", dict_stepper),
    "vector": ("ours: VectorEnv(64)", lambda: vector_stepper(ENVS)),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="A/B rounds per peer (default 5)")
    p.add_argument("--seconds", type=float, default=1.0, help="seconds per timing (default 1)")
    p.add_argument("--only", default="", help="run only the peers whose name contains this text")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.seconds <= 0:
        p.error("--rounds must be at least 1 and --seconds positive")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    ours_built = {}
    rows = []
    for name, build, side in PEERS:
        if args.only and args.only.lower() not in name.lower():
            continue
        try:
            peer_step, peer_n = build()
        except ImportError as e:
            print(f"skipped {name}: {e.name} is not installed (see requirements-peers.txt)")
            continue
        if side not in ours_built:
            ours_built[side] = OURS[side][1]()
        our_step, our_n = ours_built[side]
        # PyTorch peers run at each thread setting in every round (one
        # thread and the default); the faster setting is the one reported.
        settings = torch_thread_settings() if name.startswith("VMAS") else [None]
        ours_r: list[float] = []
        peer_r: dict[int | None, list[float]] = {t: [] for t in settings}
        for r in range(args.rounds):
            ours_r.append(rate(our_step, our_n, args.seconds))
            for threads in settings:
                with torch_threads(threads):
                    peer_r[threads].append(rate(peer_step, peer_n, args.seconds))
            print(f"  {name}: round {r + 1}/{args.rounds}".ljust(90), end="\r", flush=True, file=sys.stderr)
        best = max(settings, key=lambda t: statistics.median(peer_r[t]))
        note = "" if best is None else f" (torch {best} thread{'s' * (best > 1)})"
        peer_best = peer_r[best]
        ratios = [a / b for a, b in zip(ours_r, peer_best, strict=True)]
        rows.append(
            (
                name + note,
                OURS[side][0],
                statistics.median(ours_r),
                statistics.median(peer_best),
                min(ratios),
                statistics.median(ratios),
            )
        )
    print(" " * 90, end="\r", file=sys.stderr)
    print("| peer | ours | ours agent-steps/s | peer agent-steps/s | ratio min | ratio median |")
    print("|---|---|---|---|---|---|")
    for name, ours, a, b, lo, med in rows:
        print(f"| {name} | {ours} | {a:,.0f} | {b:,.0f} | {lo:.1f}x | {med:.1f}x |")
    for line in PEER_VERSIONS:
        print(f"\n{line}")
    if JAX_COMPILE_S:
        print(f"\nJaxMARL compile (jit of the vmapped step, not counted above): {JAX_COMPILE_S[0]:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
