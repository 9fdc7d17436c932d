"""PettingZoo's own convention checks that external libraries rely on.

Regression: ``max_cycles_test`` failed (no ``max_cycles`` argument; BenchMARL
passes it too), and ``render_test`` failed after a plain install (``"human"``
was listed while matplotlib was only an extra)."""

from __future__ import annotations

import functools
import importlib.metadata

import matplotlib
import pytest
from pettingzoo.test import max_cycles_test, render_test

import mobile_sensing as ms
from mobile_sensing import mobile_sensing_v1

matplotlib.use("Agg")


def test_max_cycles_is_the_episode_length():
    max_cycles_test(mobile_sensing_v1)
    env = ms.parallel_env(max_cycles=7)
    assert env.config["episode_steps"] == 7
    with pytest.raises(ValueError, match="max_cycles=7 and episode_steps=9 disagree"):
        ms.parallel_env(max_cycles=7, episode_steps=9)
    with pytest.raises(ValueError, match="max_cycles"):
        ms.parallel_env(max_cycles=0)


def test_every_listed_render_mode_works():
    render_test(functools.partial(ms.env, num_vehicles=2, width=10, height=10, stations=[[5, 5]], max_cycles=3))


def test_the_human_mode_needs_nothing_beyond_a_plain_install():
    requires = importlib.metadata.requires("mobile_sensing") or []
    assert any(r.startswith("matplotlib") and "extra" not in r for r in requires), requires


def test_raw_env_is_the_unwrapped_aec_env_and_env_wraps_it():
    # Regression: raw_env named the parallel class (PettingZoo's raw_env is AEC).
    from pettingzoo import AECEnv
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    import mobile_sensing as ms

    raw = ms.raw_env(num_vehicles=2)
    assert isinstance(raw, AECEnv) and not isinstance(raw, OrderEnforcingWrapper)
    wrapped = ms.env(num_vehicles=2)
    assert isinstance(wrapped, OrderEnforcingWrapper)
    raw.reset(seed=0)
    assert raw.agent_selection == "vehicle_0"
