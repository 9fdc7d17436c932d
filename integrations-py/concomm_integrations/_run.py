"""The run folder every integration writes (docs/metrics.md), in one place:
``config.toml`` and ``versions.json`` when training starts, one ``metrics.csv`` row per
evaluation (with a progress line on stderr) and the same row in a
TensorBoard event file (``tensorboard --logdir results/``, written by the
Rust writer ``concomm train`` uses), ``summary.json`` at the end."""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from mobile_sensing import _core
from mobile_sensing.evaluation import METRICS_COLUMNS, world_toml, write_atomically, write_metrics, write_summary
from mobile_sensing.mobile_sensing_v1 import parallel_env
from mobile_sensing.run_folder import claim
from mobile_sensing.wandb_log import log_row

#: The packages whose versions decide an integration's results, by the first
#: part of its ``algo`` name: the library, the ones it trains with, and the
#: env's own (``versions.json``; the report compares them across runs).
LIBRARY_PACKAGES = {
    "sb3": ("stable-baselines3", "supersuit"),
    "torchrl": ("torchrl", "tensordict"),
    "rllib": ("ray", "gymnasium"),
    "agilerl": ("agilerl", "tensordict"),
    "benchmarl": ("benchmarl", "torchrl", "tensordict"),
    "tianshou": ("tianshou",),
}
COMMON_PACKAGES = ("torch", "numpy", "pettingzoo")


def library_versions(algo: str) -> dict:
    """The Python version and the installed version of each package that
    decides ``algo``'s results (None for one not installed)."""

    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    names = LIBRARY_PACKAGES.get(algo.split("-")[0], ()) + COMMON_PACKAGES
    return {"python": platform.python_version(), "packages": {n: version(n) for n in names}}


#: The wandb run every RunLog of this process logs to (``--wandb``; see
#: :func:`concomm_integrations._cli.run`), or None.
WANDB_RUN = None


def env_config(**env_kwargs) -> dict:
    """The resolved world config of ``parallel_env(**env_kwargs)``: what an
    integration's ``evaluate`` scores on and its run folder records."""
    env = parallel_env(**env_kwargs)
    config = dict(env.config)
    env.close()
    return config


def require_relaxed(config: dict, library: str, why: str) -> None:
    """A ``ValueError`` unless the world of ``config`` has the relaxed
    depletion mode, saying why ``library`` needs it."""
    if config["depletion"] != "relaxed":
        raise ValueError(f'the {library} integration needs depletion = "relaxed", got {config["depletion"]!r}: {why}')


class RunLog:
    """Rows and files of one integration's run. With ``out=None`` it keeps
    the rows and prints progress, and writes nothing."""

    def __init__(
        self,
        out: str | os.PathLike | None,
        *,
        algo: str,
        seed: int,
        total_steps: int,
        hyper: dict,
        world_config: dict,
        head: tuple[str, ...] = (),
    ):
        self.out = Path(out) if out is not None else None
        self.algo, self.total_steps = algo, total_steps
        self.rows: list[dict] = []
        self.started = time.perf_counter()
        self.lock = None
        self.events = None
        if self.out is not None:
            # Only into a new, empty or run folder, one writer at a time; the
            # operating system releases the lock when the process ends.
            self.lock = claim(self.out)
            lines = [f'algo = "{algo}"', f"seed = {seed}", f"total_steps = {total_steps}", *head]
            # The library's own settings, as comments: they are not concomm keys.
            prefix = algo.split("-")[-1]
            lines += [f"# {prefix}.{k} = {v!r}" for k, v in hyper.items()]
            text = "\n".join(lines) + "\n\n" + world_toml(world_config)
            write_atomically(self.out / "config.toml", text.encode())
            versions = json.dumps(library_versions(algo), indent=2, sort_keys=True) + "\n"
            write_atomically(self.out / "versions.json", versions.encode())

    def __getstate__(self) -> dict:
        # A pickled or copied log (BenchMARL pickles its callbacks, and logs
        # through the copy) leaves the open event file with the original and
        # opens its own at its first row; the lock stays a record too.
        state = dict(self.__dict__)
        state["events"] = None
        return state

    def row(
        self, step: int, result: dict, *, train_reward: float, critic_loss: float, actor_loss: float, updates: int
    ) -> dict:
        """Adds the metrics row of an evaluation at env step ``step``
        (``result`` from the execution phase), writes ``metrics.csv`` and
        prints a progress line. The ConComm-only columns are 0; ``train_cost``
        is NaN: the library's own loop steps the training worlds, and its
        infos' ``cost`` is not summed here."""
        row = {"step": step, "wall_time_s": time.perf_counter() - self.started, **result}
        row.update(
            train_reward=train_reward,
            critic_loss=critic_loss,
            actor_loss=actor_loss,
            variation_loss=0.0,
            cross_entropy=0.0,
            mutual_information=0.0,
            updates=updates,
            train_cost=math.nan,
        )
        self.rows.append(row)
        if self.out is not None:
            write_metrics(self.out, self.rows)
        if WANDB_RUN is not None:
            log_row(WANDB_RUN, row)
        if self.out is not None:
            if self.events is None:
                self.events = _core.EventWriter(str(self.out))
            self.events.write(step, [(c, float(row[c])) for c in METRICS_COLUMNS])
        print(
            f"{self.algo}: {step}/{self.total_steps} env steps, avg reward {row['avg_reward']:.2f}, "
            f"{row['wall_time_s']:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        return row

    def finish(self, *, steps: int, updates: int, eval_seeds: tuple[int, ...], result: dict) -> None:
        """Writes ``summary.json`` from the final evaluation."""
        if self.out is not None:
            write_summary(self.out, algo=self.algo, steps=steps, updates=updates, eval_seeds=eval_seeds, result=result)
        if self.lock is not None:
            self.lock.release()
