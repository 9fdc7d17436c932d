"""The execution-phase protocol and the run-folder files, for any learner.

Every fleet compared with the native learners (``concomm train``) is scored
the same way (docs/metrics.md): no exploration, one fresh world per seed in
``eval_seeds`` (default 1000, 1001, 1002), ``eval_steps`` steps each (default
200), sums averaged per vehicle and step. The Python baselines
(``concomm_baselines``) and the external-library integrations
(``concomm_integrations``) all call :func:`execution_phase`, so that a
number from any of them means the same thing.

- :func:`execution_phase` runs a policy through the protocol and returns the
  metrics row's execution-phase columns.
- :func:`write_metrics` and :func:`write_summary` write ``metrics.csv`` and
  ``summary.json`` in the schema of docs/metrics.md.
- :func:`world_toml` gives the ``[world]`` part of ``config.toml``.
- ``write_atomically`` (from :mod:`mobile_sensing.files`, re-exported
  here) writes a file so that a crash leaves the old one or the new one.

A *policy* here is a callable ``policy(obs, state) -> (actions, state)``:
``obs`` is ``[M, N, obs_dim]`` float32 (M worlds, N vehicles), ``actions``
``[M, N, 2]`` in the unit box (the env's action space), ``state`` anything
the policy carries between steps (``None`` at the start), e.g. GRU states.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from ._config import config_tree, resolve
from .files import write_atomically  # noqa: F401 (re-exported: the trainers import it from here)

#: The protocol's default seeds and episode length (docs/metrics.md).
EVAL_SEEDS = (1000, 1001, 1002)
EVAL_STEPS = 200

#: The columns of ``metrics.csv``, in order (docs/metrics.md).
METRICS_COLUMNS = (
    "step", "wall_time_s", "sensing", "penalty", "avg_reward", "coverage", "train_reward",
    "critic_loss", "actor_loss", "variation_loss", "cross_entropy", "mutual_information", "updates",
    "charging_share", "stations_used", "mean_speed", "reward_spread", "q_mean", "return_mean", "message_std",
    "train_cost",
)  # fmt: skip

Policy = Callable[[np.ndarray, Any], tuple[np.ndarray, Any]]


def execution_phase(
    policy: Policy,
    config: dict,
    *,
    eval_seeds: Sequence[int] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
) -> dict:
    """Runs ``policy`` through the execution phase on the world ``config``
    (a resolved config dict, e.g. ``env.config``) and returns ``sensing``,
    ``penalty``, ``avg_reward``, ``coverage`` and the diagnostics of
    docs/metrics.md, per vehicle and step. ``q_mean`` and ``return_mean`` are
    NaN (no critic is evaluated here) and ``message_std`` is 0 (these
    policies do not communicate).

    The worlds are stepped, and every number computed, by the same Rust code
    as ``concomm eval`` (``env_core::execution`` through
    ``_core.ExecutionPhase``): this function only asks ``policy`` for the
    actions."""
    stats = execution_stats(policy, config, eval_seeds=eval_seeds, eval_steps=eval_steps)
    return {
        **{key: stats[key] for key in EXECUTION_KEYS},
        "q_mean": math.nan,
        "return_mean": math.nan,
        "message_std": 0.0,
    }


def execution_stats(
    policy: Policy,
    config: dict,
    *,
    eval_seeds: Sequence[int] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
) -> dict:
    """:func:`execution_phase`'s run, with every statistic the Rust phase
    keeps (``ExecutionPhase.stats()``: also station use, headings, visits and
    ``depletions_per_million``)."""
    seeds = [int(s) for s in eval_seeds]
    if not seeds:
        raise ValueError("eval_seeds must hold at least one seed, got none")
    steps = int(eval_steps)
    if steps < 1:
        raise ValueError(f"eval_steps must be at least 1, got {eval_steps}")
    config_json, _ = resolve(config_tree(None, dict(config), {}))
    phase = _core.ExecutionPhase(config_json, seeds, steps)
    obs, state = phase.observations(), None
    while not phase.done:
        actions, state = policy(obs, state)
        actions = np.ascontiguousarray(actions, np.float32)
        if actions.shape != obs.shape[:2] + (2,):
            raise ValueError(f"the policy returned actions of shape {actions.shape}, expected {obs.shape[:2] + (2,)}")
        phase.step(actions)
        obs = phase.observations()
    return phase.stats()


#: What :func:`execution_phase` reports from the Rust statistics, in the
#: metrics row's order (the rest of ``ExecutionPhase.stats()``: station use,
#: headings, visits, depletions, is there for callers who want it).
EXECUTION_KEYS = (
    "sensing", "penalty", "avg_reward", "coverage", "charging_share", "stations_used", "mean_speed", "reward_spread",
)  # fmt: skip


def world_toml(config: dict) -> str:
    """The world config as the ``[world]`` part of a run's ``config.toml``."""
    from .mobile_sensing_v1 import config_toml

    out = ["[world]"]
    for line in config_toml(None, config=config).splitlines():
        if line.startswith("[") and line.endswith("]"):
            line = f"[world.{line[1:-1]}]"
        out.append(line)
    return "\n".join(out) + "\n"


def write_metrics(out_dir: str | os.PathLike, rows: Sequence[dict]) -> None:
    """``metrics.csv``: one line per row, the columns of :data:`METRICS_COLUMNS`
    (a row missing one is an error that names it)."""
    lines = [",".join(METRICS_COLUMNS)]
    for k, r in enumerate(rows):
        missing = [c for c in METRICS_COLUMNS if c not in r]
        if missing:
            raise KeyError(f"metrics row {k} lacks the column(s) {missing}; expected all of {list(METRICS_COLUMNS)}")
        lines.append(",".join(f"{r[c]:.3f}" if c == "wall_time_s" else str(r[c]) for c in METRICS_COLUMNS))
    write_atomically(Path(out_dir) / "metrics.csv", ("\n".join(lines) + "\n").encode())


def write_summary(
    out_dir: str | os.PathLike,
    *,
    algo: str,
    steps: int,
    updates: int,
    eval_seeds: Sequence[int],
    result: dict,
) -> dict:
    """``summary.json`` with the native keys (learners/src/train.rs) from an
    :func:`execution_phase` result; returns what it wrote."""
    result = dict(result)
    summary = {
        "algo": algo,
        "steps": int(steps),
        "updates": int(updates),
        "eval_seeds": [int(s) for s in eval_seeds],
        "sensing_per_vehicle_step": result.pop("sensing"),
        "penalty_per_vehicle_step": result.pop("penalty"),
        "avg_reward_per_vehicle_step": result.pop("avg_reward"),
        "coverage": result.pop("coverage"),
        "diagnostics": {k: v for k, v in result.items() if v == v},  # NaN: not measured
        "note": "our world and maps; these are not the paper's numbers",
    }
    write_atomically(Path(out_dir) / "summary.json", json.dumps(summary, indent=2).encode())
    return summary
