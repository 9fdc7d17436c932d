"""The stable-baselines3 integration (concomm_integrations.sb3) and
the shared execution-phase protocol (mobile_sensing.evaluation)."""

import csv
import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from concomm_integrations import sb3 as ms_sb3
from mobile_sensing.evaluation import METRICS_COLUMNS, execution_phase

TINY = dict(num_vehicles=3, width=16, height=16, stations=[[8, 8]], episode_steps=50)


@pytest.fixture(autouse=True)
def one_torch_thread():
    torch.set_num_threads(1)


def ppo_parameters(seed: int) -> list[torch.Tensor]:
    venv = ms_sb3.vec_env(2, **TINY)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=seed, verbose=0)
    model.learn(total_timesteps=192)
    venv.close()
    return [p.detach().clone() for p in model.policy.parameters()]


def test_ppo_seed_is_accepted_and_reproduces_training():
    # Regression: SuperSuit's SB3 wrapper has no seed(), so PPO(seed=...) failed.
    first, again = ppo_parameters(3), ppo_parameters(3)
    assert all(torch.equal(a, b) for a, b in zip(first, again, strict=True))


def test_seed_reaches_the_worlds():
    venv = ms_sb3.vec_env(2, **TINY)
    venv.seed(11)
    a = venv.reset()
    venv.seed(11)
    b = venv.reset()
    venv.seed(12)
    c = venv.reset()
    assert a.shape == (6, venv.observation_space.shape[0])
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # Copy i is seeded with seed + i: the two worlds differ.
    assert not np.array_equal(a[:3], a[3:])


def test_hard_mode_episode_that_ends_by_termination_ends():
    # Regression: SuperSuit's black_death_v3 ends an episode only when every
    # agent is terminated *and* truncated, so this episode never ended.
    venv = ms_sb3.vec_env(1, **{**TINY, "episode_steps": 100}, depletion="hard", battery_capacity=3.0)
    venv.seed(0)
    venv.reset()
    full_speed = np.tile(np.array([[1.0, 0.0]], np.float32), (3, 1))
    steps, dones = 0, np.zeros(3, bool)
    while not dones.all() and steps < 99:
        _, rewards, dones, _ = venv.step(full_speed)
        steps += 1
    assert dones.all() and steps < 10, f"every vehicle stops within a few steps; ended at step {steps}"
    assert rewards.shape == (3,) and np.isfinite(rewards).all()
    # After the episode the vector env has reset: every vehicle is back.
    obs, _, dones, _ = venv.step(np.zeros((3, 2), np.float32))
    assert not dones.any() and np.abs(obs).sum() > 0


def test_black_death_keeps_stopped_vehicles_with_zero_observations():
    import mobile_sensing as ms

    env = ms_sb3.BlackDeath(ms.parallel_env(**TINY, depletion="hard", battery_capacity=3.0, battery_idle=0.0))
    env.reset(seed=0)
    # Vehicle 0 drives at full speed and stops; the others stand still (no idle use).
    acts = {a: np.zeros(2, np.float32) for a in env.possible_agents}
    acts["vehicle_0"] = np.array([1.0, 0.0], np.float32)
    for _ in range(5):
        obs, rewards, terms, truncs, _ = env.step(acts)
    assert set(obs) == set(env.possible_agents)
    assert terms["vehicle_0"] and not terms["vehicle_1"]
    assert rewards["vehicle_0"] == 0.0 and not obs["vehicle_0"].any()
    assert env.agents == env.possible_agents


def test_train_writes_the_shared_run_folder_and_its_score_reproduces(tmp_path):
    out = tmp_path / "run"
    model, rows = ms_sb3.train_ppo(
        600, seed=0, out=out, copies=2, eval_every=300, ppo_kwargs={"n_steps": 64, "batch_size": 64}, **TINY
    )
    with (out / "metrics.csv").open() as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == METRICS_COLUMNS
        lines = list(reader)
    steps = [int(r["step"]) for r in lines]
    assert steps == sorted(set(steps)) and steps[-1] >= 600, steps
    assert int(lines[-1]["updates"]) > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "sb3-ppo" and summary["steps"] == steps[-1]
    assert "[world]" in (out / "config.toml").read_text()
    # The saved model, scored again with the shared protocol, gives the summary's number.
    venv = ms_sb3.vec_env(1, **TINY)
    loaded = PPO.load(out / "model.zip", env=venv)
    again = ms_sb3.evaluate(loaded, venv.env_config)
    assert again["avg_reward"] == pytest.approx(summary["avg_reward_per_vehicle_step"], abs=1e-9)
    assert rows[-1]["avg_reward"] == pytest.approx(again["avg_reward"], abs=1e-9)


def test_execution_phase_speed_follows_the_action_mapping():
    # Regression: the Python diagnostics read every mapping as polar, so a
    # cartesian fleet standing still (u = 0) reported half of S_max.
    import mobile_sensing as ms

    def still(obs, state):
        return np.zeros(obs.shape[:2] + (2,), np.float32), state

    cartesian = ms.parallel_env(**TINY).config
    assert execution_phase(still, cartesian, eval_steps=5)["mean_speed"] == 0.0
    polar = ms.parallel_env(**TINY, action_mapping="polar").config

    def polar_still(obs, state):
        a = np.zeros(obs.shape[:2] + (2,), np.float32)
        a[..., 0] = -1.0
        return a, state

    assert execution_phase(polar_still, polar, eval_steps=5)["mean_speed"] == 0.0

    # Inside the action dead zone a short move stands still, and the
    # diagnostics say so (they read the world's mapping, zone included).
    zoned = ms.parallel_env(**TINY, action_deadzone=0.3).config

    def creep(obs, state):
        return np.full(obs.shape[:2] + (2,), 0.2, np.float32), state  # |u| = 0.28

    assert execution_phase(creep, zoned, eval_steps=5)["mean_speed"] == 0.0
    assert execution_phase(creep, cartesian, eval_steps=5)["mean_speed"] > 0.25


def test_execution_phase_names_bad_input():
    import mobile_sensing as ms

    config = ms.parallel_env(**TINY).config
    with pytest.raises(ValueError, match=r"shape \(3, 3, 1\), expected \(3, 3, 2\)"):
        execution_phase(lambda obs, s: (np.zeros((3, 3, 1)), s), config, eval_steps=2)
    with pytest.raises(ValueError, match="eval_seeds"):
        execution_phase(lambda obs, s: (np.zeros((0, 3, 2)), s), config, eval_seeds=[])
    with pytest.raises(ValueError, match="copies must be a positive integer, got 0"):
        ms_sb3.vec_env(0, **TINY)
