"""What MADDPG and MAPPO share: hyperparameter checks, seeding, the
execution-phase evaluation protocol of the native learners, the run folder
(config.toml, metrics.csv in the schema of docs/metrics.md, checkpoint),
atomic checkpoints and a progress bar."""

from __future__ import annotations

import abc
import hashlib
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.utils import set_random_seed

import mobile_sensing as ms
from mobile_sensing import _core
from mobile_sensing.evaluation import (
    METRICS_COLUMNS,
    execution_phase,
    execution_stats,
    world_toml,
    write_atomically,
    write_metrics,
    write_summary,
)
from mobile_sensing.files import memory_limit, read_limited
from mobile_sensing.run_folder import claim

# Version 2 added the training state (replay, worlds, RNG) for exact resume;
# version 3 a checksum of everything saved (`content_sha256`).
FORMAT_VERSION = 3
READABLE_VERSIONS = (2, 3)
CHECKPOINT_KEYS = (
    "format_version",
    "algo",
    "hyperparameters",
    "world_config",
    "num_timesteps",
    "updates",
    "rows",
    "state",
)
# The run-folder files and the protocol live with the env, so that the
# integrations of external libraries write and score runs the same way.
METRICS_COLUMNS = list(METRICS_COLUMNS)


def check(name: str, value: Any, kind: type, lo: float, hi: float, *, lo_open: bool = False) -> Any:
    """``value`` if it is a ``kind`` in the range, else a ValueError naming ``name``."""
    ok_type = isinstance(value, (int, float)) if kind is float else isinstance(value, int)
    if isinstance(value, bool) or not ok_type:
        raise ValueError(f"{name} must be a{'n integer' if kind is int else ' number'}, got {value!r}")
    v = kind(value)
    bad = not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo)
    if bad:
        raise ValueError(f"{name} must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    return v


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def content_sha256(obj: Any) -> str:
    """SHA-256 of a checkpoint's contents: every tensor's dtype, shape and
    bytes, and every plain value, walked in a fixed order. Stored in the
    checkpoint, it catches a flipped bit in the weights, which unpickling
    alone accepts (regression)."""
    h = hashlib.sha256()

    def walk(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous().reshape(-1)
            h.update(f"T{t.dtype}{tuple(x.shape)}".encode())
            h.update(t.view(torch.uint8).numpy().data)
        elif isinstance(x, np.ndarray):
            h.update(f"A{x.dtype}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).data)
        elif isinstance(x, dict):
            h.update(f"D{len(x)}".encode())
            for k in sorted(x, key=repr):
                h.update(repr(k).encode())
                walk(x[k])
        elif isinstance(x, (list, tuple)):
            h.update(f"L{len(x)}".encode())
            for v in x:
                walk(v)
        elif isinstance(x, (bytes, bytearray)):
            h.update(b"B%d" % len(x))
            h.update(x)
        else:
            h.update(f"V{x!r}".encode())

    walk(obj)
    return h.hexdigest()


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The dict saved by ``BaseAlgorithm.save``, read with ``weights_only=True``:
    tensors and plain data only, so a crafted file cannot run code on load."""
    try:
        # Bounded and regular before torch reads it (a pipe blocked forever).
        data = read_limited(path, memory_limit(), "checkpoint")
    except FileNotFoundError:
        raise ValueError(f"checkpoint {os.fspath(path)!r} does not exist") from None
    except OSError as e:
        raise ValueError(str(e)) from None
    try:
        blob = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupted or unsafe file
        first_line = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise ValueError(
            f"checkpoint {os.fspath(path)!r} is corrupted, not a checkpoint, or holds more than tensors "
            f"and plain data (refused without running it): {first_line}"
        ) from None
    if not isinstance(blob, dict):
        raise ValueError(f"checkpoint {os.fspath(path)!r} holds a {type(blob).__name__}, expected a dict")
    missing = [k for k in CHECKPOINT_KEYS if k not in blob]
    if missing:
        raise ValueError(
            f"checkpoint {os.fspath(path)!r} is not a baselines checkpoint: it lacks {', '.join(missing)} "
            f"(expected the dict that MADDPG/MAPPO.save writes)"
        )
    if blob["format_version"] not in READABLE_VERSIONS:
        raise ValueError(
            f"checkpoint {os.fspath(path)!r} has format version {blob['format_version']!r}; "
            f"this build reads {' and '.join(map(str, READABLE_VERSIONS))}"
        )
    if blob["format_version"] >= 3:
        stored = blob.pop("content_sha256", None)
        if stored != content_sha256(blob):
            raise ValueError(
                f"checkpoint {os.fspath(path)!r} is corrupted: its contents do not match the checksum it carries "
                f"(a flipped byte or a partial copy)"
            )
    return blob


class Progress:
    """One line on a terminal, redrawn in place; a line per tenth otherwise."""

    def __init__(self, on: bool, total: int, name: str) -> None:
        self.on, self.total, self.name = on, total, name
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self.last = 0.0
        self.next_line = 0
        self.reward: float | None = None

    def update(self, step: int, force: bool = False) -> None:
        if not self.on:
            return
        now = time.perf_counter()
        if self.tty and (force or now - self.last > 0.2) or (not self.tty and (force or step >= self.next_line)):
            rate = step / max(now - self.start, 1e-9)
            eta = (self.total - step) / rate if rate > 0 else 0.0
            bar = "#" * int(24 * step / self.total)
            extra = f"  eval reward {self.reward:.2f}" if self.reward is not None else ""
            line = f"{self.name:<8}[{bar:<24}] {step}/{self.total} steps  {rate:.0f} steps/s  ETA {eta:.0f}s{extra}"
            print(("\r" if self.tty else "") + line, end="" if self.tty else "\n", file=sys.stderr, flush=True)
            self.last = now
            self.next_line = step + max(self.total // 10, 1)

    def close(self) -> None:
        if self.on:
            self.update(self.total, force=True)
            if self.tty:
                print(file=sys.stderr)


class BaseAlgorithm(abc.ABC):
    """Shared machinery; subclasses set ``algo`` and ``DEFAULTS`` and
    implement ``_setup``, ``_train_steps``, ``_act`` and the state dicts."""

    algo = "base"
    DEFAULTS: dict[str, Any] = {}
    # Hyperparameters added since checkpoint format 2, with the values that
    # reproduce what older checkpoints were trained with.
    ADDED_SINCE_FORMAT_2: dict[str, Any] = {}

    def __init__(self, env: ms.VectorEnv, **hyperparameters: Any) -> None:
        if not isinstance(env, ms.VectorEnv):
            raise TypeError(f"env must be a mobile_sensing.VectorEnv, got {type(env).__name__}")
        if env.comm_dim != 0:
            raise ValueError(
                f"{self.algo} does not communicate: make the VectorEnv with comm_dim=0, got {env.comm_dim}"
            )
        unknown = sorted(set(hyperparameters) - set(self.DEFAULTS))
        if unknown:
            raise ValueError(f"unknown hyperparameter {unknown[0]!r}; expected one of {sorted(self.DEFAULTS)}")
        self.hp = {**self.DEFAULTS, **hyperparameters}
        self._validate()
        self.env = env
        self.n, self.obs_dim, self.state_dim = env.num_vehicles, env.obs_dim, env.state_dim
        self.num_timesteps = 0
        self.updates = 0
        #: An SB3 logger (``stable_baselines3.common.logger.configure``); each
        #: metrics row is recorded to it when set (e.g. TensorBoard).
        self.logger = None
        self.rows: list[dict] = []
        self._recent: dict[str, float] = {}
        self._wall_before = 0.0
        self._last_checkpoint = 0
        self.seed(self.hp["seed"])
        self._setup()

    # ----- validation -------------------------------------------------------
    def _validate(self) -> None:
        h = self.hp
        check("seed", h["seed"], int, 0, 2**63 - 1)
        if h["policy"] not in ("gru", "mlp"):
            raise ValueError(f"policy must be 'gru' or 'mlp', got {h['policy']!r}")
        check("hidden", h["hidden"], int, 1, 4096)
        check("gamma", h["gamma"], float, 0.0, 0.999999)
        check("max_grad_norm", h["max_grad_norm"], float, 0.0, 1e9)
        check("eval_every", h["eval_every"], int, 1, 2**40)
        check("eval_steps", h["eval_steps"], int, 1, 2**24)
        check("checkpoint_every", h["checkpoint_every"], int, 0, 2**40)
        seeds = h["eval_seeds"]
        if not isinstance(seeds, (list, tuple)) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
            raise ValueError(f"eval_seeds must be a non-empty list of non-negative integers, got {seeds!r}")

    def seed(self, seed: int) -> None:
        set_random_seed(seed)
        torch.use_deterministic_algorithms(True)
        self.rng = np.random.default_rng(seed)

    # ----- evaluation (docs/metrics.md) -------------------------------------
    def _deterministic_policy(self, obs, state):
        """The policy both evaluations run: no exploration noise."""
        return self.predict(obs, state=state, deterministic=True)

    def evaluate(self) -> dict:
        """The native execution phase (``mobile_sensing.evaluation``): no
        exploration, world m reset with ``eval_seeds[m]``, ``eval_steps``
        steps, means per vehicle and step."""
        return execution_phase(
            self._deterministic_policy,
            self.env.config,
            eval_seeds=self.hp["eval_seeds"],
            eval_steps=self.hp["eval_steps"],
        )

    def evaluate_as_concomm(
        self, episodes: int | None = None, steps: int | None = None, world: dict | None = None
    ) -> dict:
        """What ``concomm eval --json`` reports for a native policy, for this
        model: ``episodes`` episodes (the run's eval seeds first, then seed
        10000 + i for the i-th, the native rule), ``steps`` each (default
        ``eval_steps``), on the run's world with ``world``'s keys changed
        (``shield``, ``depletion_penalty``)."""
        seeds = list(self.hp["eval_seeds"])
        n = check("episodes", episodes, int, 1, 100_000) if episodes is not None else len(seeds)
        seeds = [seeds[i] if i < len(seeds) else 10_000 + i for i in range(n)]
        steps = check("steps", steps, int, 1, 2**24) if steps is not None else self.hp["eval_steps"]
        config = dict(self.env.config, **(world or {}))
        stats = execution_stats(self._deterministic_policy, config, eval_seeds=seeds, eval_steps=steps)
        return {
            "algo": self.algo,
            "messages": "none",
            "episodes": n,
            "steps": steps,
            "sensing_per_vehicle_step": stats["sensing"],
            "penalty_per_vehicle_step": stats["penalty"],
            "depletions_per_million_vehicle_steps": stats["depletions_per_million"],
            "avg_reward_per_vehicle_step": stats["avg_reward"],
            "coverage": stats["coverage"],
        }

    # ----- learning loop ----------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback=None,
        progress_bar: bool = True,
        out: str | os.PathLike | None = None,
        overwrite: bool = False,
    ):
        """Trains until ``total_timesteps`` environment steps (summed over the
        vector env's worlds), evaluating every ``eval_every`` steps. With
        ``out``, writes the run folder, with a checkpoint every
        ``checkpoint_every`` steps and at the end; a folder that already
        holds another run is refused unless ``overwrite`` (a model made by
        :meth:`resume` continues its own folder). ``callback(locals,
        globals)`` returning False stops early (SB3's old-style callback)."""
        total = check("total_timesteps", total_timesteps, int, 1, 2**40)
        out_dir = Path(out) if out is not None else None
        lock = None
        if out_dir is not None:
            # Only into a new, empty or run folder, and one writer at a time
            # (regression: two trainings into one folder both finished, and
            # one run was silently lost).
            lock = claim(out_dir, "checkpoint.pt")
        try:
            return self._learn(total, callback, progress_bar, out_dir, overwrite)
        finally:
            if lock is not None:
                lock.release()

    def _learn(self, total: int, callback, progress_bar: bool, out_dir: Path | None, overwrite: bool):
        if out_dir is not None:
            existing = out_dir / "checkpoint.pt"
            if existing.exists() and self.num_timesteps == 0 and not overwrite:
                # Regression: a retrain into an old folder left a config.toml of
                # one run beside the checkpoint of another.
                raise FileExistsError(
                    f"{os.fspath(out_dir)} already holds a run; continue it with --resume (Model.resume), "
                    "replace it with --overwrite (overwrite=True), or choose another folder"
                )
            out_dir.mkdir(parents=True, exist_ok=True)
            if self.num_timesteps == 0:
                for name in ("checkpoint.pt", "metrics.csv", "summary.json"):
                    (out_dir / name).unlink(missing_ok=True)
                # The replaced run's TensorBoard files would show beside this one's.
                for events in out_dir.glob("events.out.tfevents.*.concomm"):
                    events.unlink()
            write_atomically(out_dir / "config.toml", self.config_toml().encode())
        # TensorBoard event files in the run folder, from the writer concomm
        # train uses; a resumed sitting starts a file of its own whose START
        # drops what a killed sitting logged past the checkpoint.
        events = None
        if out_dir is not None:
            events = _core.EventWriter(str(out_dir), self.num_timesteps or None)
        bar = Progress(progress_bar, total, self.algo)
        started = time.perf_counter()
        next_eval = (self.num_timesteps // self.hp["eval_every"] + 1) * self.hp["eval_every"]
        while self.num_timesteps < total:
            self._train_steps(min(next_eval, total))
            if self.num_timesteps >= next_eval or self.num_timesteps >= total:
                row = {"step": self.num_timesteps, "wall_time_s": self._wall_before + time.perf_counter() - started}
                row.update(self.evaluate())
                row.update(self._pop_recent())
                row["updates"] = self.updates
                self.rows.append(row)
                bar.reward = row["avg_reward"]
                if self.logger is not None:
                    for key, value in row.items():
                        self.logger.record(f"{self.algo}/{key}", value)
                    self.logger.dump(self.num_timesteps)
                # A rollout may pass several eval points at once: one row, then the next point ahead.
                next_eval = (self.num_timesteps // self.hp["eval_every"] + 1) * self.hp["eval_every"]
                if events is not None:
                    events.write(row["step"], [(c, float(row[c])) for c in METRICS_COLUMNS])
                if out_dir is not None:
                    self._write_metrics(out_dir)
                    every = self.hp["checkpoint_every"]
                    if every and self.num_timesteps // every > self._last_checkpoint // every:
                        self.save(out_dir / "checkpoint.pt")
                        self._last_checkpoint = self.num_timesteps
            bar.update(self.num_timesteps)
            if callback is not None and callback(locals(), globals()) is False:
                break
        bar.close()
        self._wall_before += time.perf_counter() - started
        if out_dir is not None:
            self.save(out_dir / "checkpoint.pt")
            write_summary(
                out_dir,
                algo=self.algo,
                steps=self.num_timesteps,
                updates=self.updates,
                eval_seeds=self.hp["eval_seeds"],
                result=self.evaluate(),
            )
        return self

    def _check_finite(self, what: str, loss: torch.Tensor) -> None:
        """Stops before an optimiser step that would write NaN into the weights."""
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"non-finite {self.algo} {what} loss ({loss.item()}) at update {self.updates}: "
                "stopped before the optimiser step, so the weights are still finite"
            )

    def _add_recent(self, **values: float) -> None:
        for k, v in values.items():
            s, c = self._recent.get(k, (0.0, 0))
            self._recent[k] = (s + float(v), c + 1)

    def _pop_recent(self) -> dict:
        row = {k: 0.0 for k in ("train_reward", "critic_loss", "actor_loss", "train_cost")}
        row.update({k: s / max(c, 1) for k, (s, c) in self._recent.items()})
        row.update(variation_loss=0.0, cross_entropy=0.0, mutual_information=0.0)
        self._recent = {}
        return row

    def _write_metrics(self, out_dir: Path) -> None:
        write_metrics(out_dir, self.rows)

    def config_toml(self) -> str:
        head = [f"algo = {toml_value(self.algo)}"] + [f"{k} = {toml_value(v)}" for k, v in sorted(self.hp.items())]
        return "\n".join(head) + "\n\n" + world_toml(self.env.config)

    # ----- saving -----------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Weights, optimisers, hyperparameters, world config and step, atomically."""
        blob = {
            "format_version": FORMAT_VERSION,
            "algo": self.algo,
            "hyperparameters": self.hp,
            "world_config": self.env.config,
            "num_timesteps": self.num_timesteps,
            "updates": self.updates,
            "rows": self.rows,
            "state": self._state_dict(),
            "training": {
                "num_envs": self.env.num_envs,
                "rng": self.rng.bit_generator.state,
                "worlds": self.env.snapshot(),
                "recent": dict(self._recent),
                "wall_before": self._wall_before,
                "algo": self._training_state(),
            },
        }
        blob["content_sha256"] = content_sha256(blob)
        buf = io.BytesIO()
        torch.save(blob, buf)
        write_atomically(Path(path), buf.getvalue())

    @classmethod
    def _load(cls, path: str | os.PathLike, env: ms.VectorEnv | None):
        blob = read_checkpoint(path)
        if "format_version" not in blob:
            raise ValueError(f"checkpoint {os.fspath(path)!r} is not a {cls.__name__} checkpoint")
        if blob["algo"] != cls.algo:
            raise ValueError(f"checkpoint {os.fspath(path)!r} holds a {blob['algo']} model, not {cls.algo}")
        if env is None:
            env = ms.VectorEnv(1, None, config=blob["world_config"])
        model = cls(env, **{**cls.ADDED_SINCE_FORMAT_2, **blob["hyperparameters"]})
        try:
            model._load_state_dict(blob["state"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise ValueError(f"checkpoint {os.fspath(path)!r}: its weights do not fit a {cls.__name__}: {e}") from None
        # Rows saved before the `train_cost` column existed hold no such sum.
        rows = [{"train_cost": math.nan, **row} for row in blob["rows"]]
        model.num_timesteps, model.updates, model.rows = blob["num_timesteps"], blob["updates"], rows
        model._last_checkpoint = model.num_timesteps
        return model, blob

    @classmethod
    def load(cls, path: str | os.PathLike, env: ms.VectorEnv | None = None):
        """A saved model; ``env`` defaults to a 1-world VectorEnv of the saved world config."""
        return cls._load(path, env)[0]

    @classmethod
    def resume(cls, path: str | os.PathLike):
        """A saved model with its whole training state (replay buffer, worlds,
        random generator, hidden states), on a VectorEnv like the one it
        trained on: ``learn`` then continues bit for bit as if never stopped."""
        blob = read_checkpoint(path)
        training = blob.get("training")
        if not isinstance(training, dict):
            raise ValueError(f"checkpoint {os.fspath(path)!r} holds no training state to resume from")
        env = ms.VectorEnv(training["num_envs"], None, config=blob["world_config"])
        model, _ = cls._load(path, env)
        try:
            env.restore(training["worlds"])
            model.rng.bit_generator.state = training["rng"]
            model._recent = dict(training["recent"])
            model._wall_before = float(training["wall_before"])
            model._load_training_state(training["algo"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise ValueError(f"checkpoint {os.fspath(path)!r}: its training state is broken: {e}") from None
        return model

    # ----- what each algorithm provides -------------------------------------
    @abc.abstractmethod
    def _setup(self) -> None:
        """Builds networks, optimisers and buffers."""

    @abc.abstractmethod
    def _train_steps(self, until: int) -> None:
        """Collects and learns until ``num_timesteps >= until`` (or a little past)."""

    @abc.abstractmethod
    def predict(self, obs: np.ndarray, state=None, deterministic: bool = True):
        """Actions ``[M, N, 2]`` for observations ``[M, N, obs_dim]``, and the next recurrent state."""

    @abc.abstractmethod
    def _state_dict(self) -> dict:
        """Everything to save."""

    @abc.abstractmethod
    def _load_state_dict(self, state: dict) -> None:
        """Restores ``_state_dict`` output."""

    @abc.abstractmethod
    def _training_state(self) -> dict:
        """What training needs beyond the weights to continue exactly
        (replay, current observations and hidden states), as tensors."""

    @abc.abstractmethod
    def _load_training_state(self, state: dict) -> None:
        """Restores ``_training_state`` output."""
