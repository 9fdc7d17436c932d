"""Turning Python arguments into the world's config, and checking user input.

The layering of a config (defaults, scenario, file, keywords) and the
validation of every field are the Rust core's (``env_core::ConfigLayers``,
through ``_core.resolve_layers``); this module only reads the file, turns
keywords into dotted keys, and checks the shapes and types of arrays before
they cross into Rust, so that errors name agents and fields.
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _core
from .files import CONFIG_FILE_LIMIT, read_limited

_REAL_KINDS = "fiu"  # float, signed and unsigned integers


@dataclass(frozen=True)
class Layers:
    """A world config's layers as a Python front end gives them, for
    env-core's ``ConfigLayers`` (``_core.resolve_layers``), which applies
    them in the order every front end shares and validates once."""

    scenario: str | None
    file: dict | None
    flags: list[tuple[str, Any]]


def config_tree(
    scenario: str | None, config: str | os.PathLike | Mapping | None, overrides: Mapping[str, Any]
) -> Layers:
    """The layers of a world config: a scenario name, a config file or
    dict, and keyword overrides. Without a scenario name the config's own
    ``scenario`` applies (else ``paper``); a name that contradicts the
    config's is an error (raised by the core when resolved).

    Nested fields are given as dicts (``comm={"dropout": 0.1}``) or with a
    double underscore (``comm__dropout=0.1``); both become dotted keys.
    """
    tree: dict | None = None
    if config is not None:
        if isinstance(config, Mapping):
            tree = json.loads(json.dumps(dict(config)))
        elif isinstance(config, (str, os.PathLike)):
            path = os.fspath(config)
            try:
                raw = read_limited(path, CONFIG_FILE_LIMIT, "config file")
            except OSError as e:
                raise ValueError(f"could not read config file {path!r}: {e}") from None
            try:
                tree = json.loads(raw) if path.endswith(".json") else tomllib.loads(raw.decode())
            except (ValueError, tomllib.TOMLDecodeError) as e:
                raise ValueError(f"config file {path!r} is not valid: {e}") from None
            except RecursionError:
                raise ValueError(f"config file {path!r} is nested too deeply to read") from None
        else:
            raise TypeError(f"config must be a path or a dict, got {type(config).__name__}")
    flags: list[tuple[str, Any]] = []
    for key, value in overrides.items():
        if "." in key:
            dunder = key.replace(".", "__")
            raise ValueError(
                f"keyword {key!r}: nested keys are written {dunder}=... here (or as a dict, {key.split('.')[0]}={{...}})"
            )
        _leaves(key.replace("__", "."), _plain(value), flags)
    if isinstance((tree or {}).get("world"), Mapping) or any(k == "world" or k.startswith("world.") for k, _ in flags):
        # concomm's training configs nest the world under [world]; a world
        # config (this one) holds its keys at the top.
        raise ValueError(
            "a world config holds the world's keys at its top level (comm={...}, num_vehicles=...); "
            "the [world] table belongs to concomm's training configs, not to the env"
        )
    if scenario is not None and not isinstance(scenario, str):
        raise TypeError(f"scenario must be a string such as 'paper' or 'scale', got {type(scenario).__name__}")
    return Layers(scenario, tree, flags)


def _leaves(key: str, value: Any, out: list[tuple[str, Any]]) -> None:
    """A keyword's value as dotted leaves: a dict is walked (its keys join
    the name), anything else is one leaf."""
    if isinstance(value, dict):
        # A table merges into the one below it (an empty one changes nothing).
        for k, v in value.items():
            _leaves(f"{key}.{k}", v, out)
    else:
        out.append((key, value))


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as plain JSON values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def resolve(layers: Layers) -> tuple[str, dict]:
    """The resolved config as the JSON the core accepts, and as a dict."""
    try:
        file = None if layers.file is None else json.dumps(layers.file, allow_nan=False)
        flags = json.dumps(layers.flags, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config values must be numbers, strings, lists or tables: {e}") from None
    text = _core.resolve_layers(layers.scenario, file, flags)
    return text, json.loads(text)


def check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    value = int(value)
    if value < lo or (hi is not None and value > hi):
        raise ValueError(f"{name} must be in [{lo}, {hi if hi is not None else 'inf'}], got {value}")
    return value


def as_action(name: str, value: Any, act_dim: int) -> np.ndarray:
    """One agent's action as a fresh float32 array clipped to [-1, 1]."""
    if value is None or isinstance(value, (str, bytes, Mapping)):
        raise TypeError(f"action for {name} must be an array of {act_dim} numbers, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except Exception as e:  # noqa: BLE001 - anything numpy cannot read is a type error for us
        raise TypeError(f"action for {name} must be an array of {act_dim} numbers: {e}") from None
    if arr.dtype.kind not in _REAL_KINDS:
        raise TypeError(f"action for {name} has dtype {arr.dtype}, expected real numbers (a float or integer dtype)")
    if arr.shape != (act_dim,):
        raise ValueError(f"action for {name} has shape {arr.shape}, expected ({act_dim},)")
    wide = arr.astype(np.float64)
    bad = ~np.isfinite(wide)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"action for {name} has {wide[k]} at index {k}, expected finite numbers in [-1, 1]")
    return np.clip(wide, -1.0, 1.0).astype(np.float32)


def as_batch_actions(value: Any, shape: tuple[int, int, int]) -> np.ndarray:
    """A whole batch of actions [M, N, A] as a C-contiguous float32 array,
    checked for NaN and clipped. A float32 array of the right shape passes
    as it is: Rust checks and clips it again (then :func:`explain_bad_batch`
    names the bad entry), so the common path copies nothing."""
    if type(value) is np.ndarray and value.dtype == np.float32 and value.shape == shape:
        return np.ascontiguousarray(value)
    if value is None or isinstance(value, (str, bytes, Mapping)):
        raise TypeError(f"actions must be an array of shape {shape}, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except Exception as e:  # noqa: BLE001
        raise TypeError(f"actions must be an array of shape {shape}: {e}") from None
    if arr.dtype.kind not in _REAL_KINDS:
        raise TypeError(f"actions have dtype {arr.dtype}, expected real numbers (a float or integer dtype)")
    if arr.shape != shape:
        raise ValueError(f"actions have shape {arr.shape}, expected {shape} (num_envs, num_vehicles, act_dim)")
    if arr.dtype != np.float32:
        arr = arr.astype(np.float64)
    explain_bad_batch(arr)
    return np.ascontiguousarray(np.clip(arr, -1.0, 1.0), dtype=np.float32)


def explain_bad_batch(arr: np.ndarray) -> None:
    """Raises a ValueError naming the first non-finite entry of a batch, if any."""
    bad = ~np.isfinite(arr)
    if bad.any():
        m, n, k = (int(i) for i in np.unravel_index(int(np.argmax(bad)), arr.shape))
        raise ValueError(
            f"actions[{m}, {n}, {k}] (env {m}, vehicle_{n}) is {arr[m, n, k]}, expected finite numbers in [-1, 1]"
        )
