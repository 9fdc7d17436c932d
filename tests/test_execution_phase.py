"""The execution phase has one implementation, in Rust (env_core::execution):
Python's ``mobile_sensing.evaluation.execution_phase`` asks its policy for
actions and reports what ``_core.ExecutionPhase`` computed, the same code
``concomm eval`` records its episodes with."""

from __future__ import annotations

import numpy as np
import pytest

import mobile_sensing as ms
from mobile_sensing import _core, evaluation


def wander(seed: int):
    rng = np.random.default_rng(seed)
    return lambda obs, state: (rng.uniform(-1, 1, obs.shape[:2] + (2,)).astype(np.float32), state)


def test_pythons_numbers_are_the_rust_call_itself(monkeypatch):
    calls, real = [], _core.ExecutionPhase

    class Recorded:
        def __init__(self, *args):
            self.inner = real(*args)

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def stats(self):
            out = self.inner.stats()
            calls.append(out)
            return out

    monkeypatch.setattr(evaluation._core, "ExecutionPhase", Recorded)
    result = evaluation.execution_phase(wander(0), ms.VectorEnv(1).config, eval_steps=40)
    assert len(calls) == 1
    for key in evaluation.EXECUTION_KEYS:
        assert result[key] == calls[0][key], key  # reported as computed, nothing recomputed in Python
    assert np.isnan(result["q_mean"]) and result["message_std"] == 0.0


def test_the_phase_earns_what_a_vector_env_stepped_by_hand_earns():
    config = ms.VectorEnv(1).config
    seeds, steps = [1000, 1001], 50
    policy = wander(3)
    got = evaluation.execution_phase(policy, config, eval_seeds=seeds, eval_steps=steps)
    venv = ms.VectorEnv(len(seeds), config=dict(config, episode_steps=steps), threads=1)
    obs, policy, sensing, penalty = venv.reset(world_seeds=seeds), wander(3), 0.0, 0.0
    for _ in range(steps):
        actions, _ = policy(obs, None)
        obs, _, _, _, info = venv.step(actions)
        sensing += float(info["sensing"].astype(np.float64).sum())
        penalty += float(info["penalty_total"].astype(np.float64).sum())
    per = len(seeds) * steps * venv.num_vehicles
    assert got["sensing"] == pytest.approx(sensing / per, rel=1e-9)
    assert got["penalty"] == pytest.approx(penalty / per, rel=1e-9)
    assert got["avg_reward"] == got["sensing"] - got["penalty"]


def test_a_hard_mode_episode_stops_counting_when_its_fleet_has_stopped():
    config = ms.VectorEnv(1, depletion="hard", battery_capacity=6.0).config
    phase = _core.ExecutionPhase(ms._config.resolve(ms._config.config_tree(None, config, {}))[0], [5, 6], 200)
    n, steps = 12, 0
    while not phase.done:
        phase.step(np.ones((2, n, 2), np.float32))  # full speed until every battery is gone
        steps += 1
    assert steps < 200 and phase.running == [False, False]
    stats = phase.stats()
    assert stats["depletions_per_million"] > 0 and sum(stats["visits"]) < 2 * 200 * n


def test_bad_actions_are_named():
    config_json = ms._config.resolve(ms._config.config_tree(None, ms.VectorEnv(1).config, {}))[0]
    phase = _core.ExecutionPhase(config_json, [1, 2], 5)
    with pytest.raises(ValueError, match=r"shape \[2, 12, 3\]; expected \[2, 12, 2\]"):
        phase.step(np.zeros((2, 12, 3), np.float32))
    bad = np.zeros((2, 12, 2), np.float32)
    bad[1, 4, 0] = np.nan
    with pytest.raises(ValueError, match="vehicle 4.*world 1"):
        phase.step(bad)
    with pytest.raises(ValueError, match="at least one seed"):
        _core.ExecutionPhase(config_json, [], 5)
    with pytest.raises(ValueError, match="at least one step"):
        _core.ExecutionPhase(config_json, [1], 0)
