"""PettingZoo's own API tests and our stricter multi-step checks."""

import numpy as np
import pytest
from conftest import random_actions
from pettingzoo.test import api_test, parallel_api_test, render_test, state_test
from pettingzoo.utils import conversions

import mobile_sensing as ms


def test_parallel_api():
    parallel_api_test(ms.parallel_env(episode_steps=60), num_cycles=200)


def test_parallel_api_hard_mode_with_messages():
    env = ms.parallel_env(depletion="hard", battery_capacity=6.0, comm_dim=3, episode_steps=100)
    parallel_api_test(env, num_cycles=150)


def test_aec_api():
    api_test(conversions.parallel_to_aec(ms.parallel_env(episode_steps=40)), num_cycles=100)
    api_test(ms.env(comm_dim=2, episode_steps=40), num_cycles=50)


def test_render_modes():
    render_test(lambda render_mode=None: ms.env(render_mode=render_mode, render_cell_px=4))


def test_state():
    state_test(ms.env(), ms.parallel_env())


def test_metadata_and_names():
    env = ms.parallel_env()
    assert env.metadata["name"] == "mobile_sensing_v1"
    assert env.metadata["is_parallelizable"]
    assert set(env.metadata["render_modes"]) == {"rgb_array", "human"}
    assert env.possible_agents == [f"vehicle_{i}" for i in range(12)]
    assert env.observation_space("vehicle_3") is env.observation_space("vehicle_3")
    assert env.action_space("vehicle_3").shape == (2,)
    assert ms.parallel_env(comm_dim=4).observation_space("vehicle_0").shape == (33 + 4,)


def rollout(env, seed, steps, action_seed=7):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace = [np.stack([obs[a] for a in env.possible_agents])]
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, term, trunc, info = env.step(random_actions(env, rng))
        trace.append(np.array([rew[a] for a in sorted(rew)], np.float64))
        trace.append(np.stack([obs[a] for a in sorted(obs)]))
        trace.append(np.array([[info[a][k] for k in sorted(info[a])] for a in sorted(info)]))
    return trace


@pytest.mark.parametrize("kwargs", [{}, {"depletion": "hard", "comm_dim": 2, "comm": {"dropout": 0.3}}])
def test_same_seed_gives_identical_full_rollouts(kwargs):
    a = rollout(ms.parallel_env(**kwargs), seed=42, steps=250)
    b = rollout(ms.parallel_env(**kwargs), seed=42, steps=250)
    assert len(a) == len(b) and len(a) > 45  # hard mode: random velocities stop every vehicle in ~17 steps
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = rollout(ms.parallel_env(**kwargs), seed=43, steps=250)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_reset_without_seed_continues_the_seeded_sequence():
    a, b = ms.parallel_env(), ms.parallel_env()
    a.reset(seed=5)
    b.reset(seed=5)
    oa, _ = a.reset()
    ob, _ = b.reset()
    np.testing.assert_array_equal(oa["vehicle_0"], ob["vehicle_0"])


def test_every_observation_is_in_its_space_with_exact_dtype():
    env = ms.parallel_env(comm_dim=3, depletion="hard", battery_capacity=10.0, episode_steps=80)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    for _ in range(80):
        for a, o in obs.items():
            space = env.observation_space(a)
            assert o.dtype == np.float32 and o.shape == space.shape
            assert not np.isnan(o).any()
            assert space.contains(o), f"{a}: {o}"
        state = env.state()
        assert state.dtype == np.float32 and env.state_space.contains(state)
        if not env.agents:
            break
        obs, *_ = env.step(random_actions(env, rng))


def test_agents_empty_at_truncation_and_infos_have_fixed_numeric_keys():
    env = ms.parallel_env(episode_steps=5)
    _, infos = env.reset(seed=0)
    keys = set(infos["vehicle_0"])
    for step in range(5):
        assert env.agents
        _, _, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
        assert all(set(i) == keys for i in infos.values())
        assert all(isinstance(v, float) for i in infos.values() for v in i.values())
        assert all(trunc.values()) == (step == 4)
        assert not any(term.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_rewards_sum_to_team_reward_minus_penalties():
    env = ms.parallel_env(battery_capacity=5.0)
    rng = np.random.default_rng(2)
    env.reset(seed=9)
    saw_penalty = False
    for _ in range(40):
        _, rew, _, _, info = env.step(random_actions(env, rng))
        i = info["vehicle_0"]
        saw_penalty |= i["penalty_total"] > 0
        assert sum(rew.values()) == pytest.approx(i["team_sensing_reward"] - i["penalty_total"], rel=1e-4, abs=1e-3)
    assert saw_penalty


def test_rgb_array_picture():
    env = ms.parallel_env(render_mode="rgb_array", render_cell_px=5)
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8
    assert img.std() > 10, "the picture should show a heat map, not a flat colour"
    png = env.render_png()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_world_state_describes_the_world():
    env = ms.parallel_env()
    env.reset(seed=0)
    ws = env.unwrapped.world_state()
    assert ws["positions"].shape == (12, 2) and ws["batteries"].shape == (12,)
    assert ws["intensities"].shape == (40, 40) and ws["stations"].shape == (5, 2)
    assert ws["step"] == 0 and 0 <= ws["hour"] < 24
    noise = ws["intensities"] - ws["levels"]
    assert (noise >= 0).all() and (noise < 1).all()
