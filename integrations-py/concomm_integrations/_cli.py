"""The command line every integration shares: the budget, the seed, the
run folder, the world and the execution-phase protocol, then the training
call with clear errors and a last line with the final result."""

from __future__ import annotations

import argparse
import inspect
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS


def positive(name: str, value: Any) -> int:
    """``value`` if it is a positive integer (not a bool), else a ValueError
    that names ``name``: the budget check of every integration."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def hyperparameter(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE a TOML literal (``lr=3e-4``, ``epochs=4``,
    ``net="small"``): the argparse type of ``--hp``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE such as lr=0.0003, got {text!r}")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        raise argparse.ArgumentTypeError(
            f"{key}: {value!r} is not a TOML value (a number, true/false, or a quoted string)"
        ) from None


def trainer_keys(train: Callable[..., Any]) -> list[str]:
    """The hyperparameters ``train`` takes by name (what ``--hp`` may set)."""
    fixed = {"total_steps", "seed", "out", "eval_every", "eval_seeds", "eval_steps", "scenario", "config"}
    params = inspect.signature(train).parameters.values()
    return sorted(p.name for p in params if p.kind == p.KEYWORD_ONLY and p.name not in fixed)


def set_torch_threads(threads: int) -> None:
    """PyTorch's intra-op threads for this process (its default, one per
    core, is the slowest setting when other work shares the cores)."""
    import torch

    torch.set_num_threads(threads)


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every integration takes."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--steps", type=int, default=20_000, help="env steps (world steps) to train for (default 20000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the worlds and of the learner (default 0)")
    ap.add_argument("--out", type=Path, default=None, help="run folder to write (default: none, print only)")
    ap.add_argument("--eval-every", type=int, default=2000, help="env steps between evaluations (default 2000)")
    ap.add_argument(
        "--eval-seeds",
        type=int,
        nargs="+",
        default=list(EVAL_SEEDS),
        help="seeds of the evaluation episodes (default 1000 1001 1002)",
    )
    ap.add_argument("--eval-steps", type=int, default=EVAL_STEPS, help="steps per evaluation episode (default 200)")
    ap.add_argument("--scenario", choices=("paper", "scale"), default=None, help="world scenario (default paper)")
    ap.add_argument("--config", default=None, help="world config file (TOML/JSON), applied after the scenario")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="PyTorch threads (default 1: on a busy 2-core machine the SB3 integration took 145 s for 2,000 steps "
        "with PyTorch's default of one thread per core and 6 s with one)",
    )
    ap.add_argument(
        "--wandb",
        default=None,
        metavar="PROJECT",
        help="also log every metrics row to this Weights & Biases project (needs wandb, not a dependency)",
    )
    ap.add_argument(
        "--hp",
        type=hyperparameter,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hyperparameter of the trainer (repeatable; VALUE is a TOML literal), e.g. --hp lr=0.0003",
    )
    return ap


def run(
    train: Callable[..., tuple[object, list[dict]]],
    args: argparse.Namespace,
    hp_into: str | None = None,
    **extra: object,
) -> int:
    """Calls ``train(steps, seed=..., out=..., eval_every=..., eval_seeds=...,
    eval_steps=..., scenario=..., config=..., **extra)`` with the ``--hp``
    values as keywords (or, with ``hp_into``, gathered into that one keyword
    as a dict: SB3's ``ppo_kwargs``); a bad value, an unknown
    hyperparameter or an unwritable folder is one ``error:`` line and exit
    status 2."""
    threads = getattr(args, "threads", 1)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        print(f"error: --threads must be a positive integer, got {threads!r}", file=sys.stderr)
        return 2
    set_torch_threads(threads)
    hp = dict(getattr(args, "hp", []) or [])
    if hp_into is not None:
        extra[hp_into] = {**(extra.get(hp_into) or {}), **hp}  # type: ignore[dict-item]
    elif hp:
        keys = trainer_keys(train)
        unknown = sorted(set(hp) - set(keys))
        if unknown:
            print(f"error: --hp {unknown[0]}: not a hyperparameter of this trainer; expected one of {', '.join(keys)}",
                  file=sys.stderr)  # fmt: skip
            return 2
        extra.update(hp)
    wandb_run = None
    if getattr(args, "wandb", None):
        from mobile_sensing import wandb_log

        from . import _run

        name = f"{train.__module__.rsplit('.', 1)[-1]}-seed{args.seed}"
        try:
            wandb_run = wandb_log.start(args.wandb, name=name, config={"steps": args.steps, "seed": args.seed, **hp})
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        _run.WANDB_RUN = wandb_run
    try:
        _, rows = train(
            args.steps,
            seed=args.seed,
            out=args.out,
            eval_every=args.eval_every,
            eval_seeds=tuple(args.eval_seeds),
            eval_steps=args.eval_steps,
            scenario=args.scenario,
            config=args.config,
            **extra,
        )
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if wandb_run is not None:
            from . import _run

            _run.WANDB_RUN = None
            wandb_run.finish()
    last = rows[-1]
    print(f"final: avg reward {last['avg_reward']:.2f} (sensing {last['sensing']:.2f}, penalty {last['penalty']:.2f})")
    return 0
