"""scripts/map_oracle.py: the privileged reference fleet that says how far
the learners are from what the world holds."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import mobile_sensing as ms
from mobile_sensing.evaluation import execution_phase

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

import map_oracle  # noqa: E402


def test_parking_spots_do_not_share_a_sensing_disk_and_stay_near_stations():
    level = np.random.default_rng(0).uniform(0, 4, (20, 20))
    stations = np.array([[5.0, 5.0], [14.0, 14.0]])
    spots = map_oracle.parking_spots(level, stations, 6, reach=4.0, radius=2.0)
    assert spots.shape == (6, 2)
    near = np.min(np.hypot(spots[:, None, 0] - stations[:, 0], spots[:, None, 1] - stations[:, 1]), axis=1)
    assert (near <= 4.0).all()
    gaps = np.hypot(spots[:, None, 0] - spots[:, 0], spots[:, None, 1] - spots[:, 1])[np.triu_indices(6, 1)]
    assert gaps.min() > 2.0, "two disks of radius 2 whose centres are 2 apart share points"


def test_the_oracle_parks_recharges_and_beats_a_fleet_that_stands_still():
    env = ms.parallel_env(num_vehicles=4, width=20, height=20, stations=[[5, 5], [14, 14]], episode_steps=120)
    config = env.config
    mean_level = np.asarray(env.event_levels(), float).mean(axis=0) + 0.5
    spots = map_oracle.parking_spots(mean_level, np.asarray(config["stations"], float), 4, 4.0, 2.0)
    oracle = execution_phase(map_oracle.oracle_policy(config, spots), config, eval_steps=120)

    def still(obs, state):
        return np.zeros(obs.shape[:2] + (2,), np.float32), state

    stay = execution_phase(still, config, eval_steps=120)
    assert oracle["penalty"] == 0.0, "it recharges before the battery runs out"
    assert stay["penalty"] > 0.0, "standing still for 120 steps empties a 40-unit battery"
    assert oracle["sensing"] > stay["sensing"]
    assert oracle["mean_speed"] < 0.5, "it parks"


def test_the_oracle_refuses_a_world_whose_stations_it_cannot_know():
    # The `scale` scenario draws its stations at random per episode: parking
    # spots picked before the episode would be near no station.
    with pytest.raises(ValueError, match="16 stations at random"):
        map_oracle.evaluate(ms.parallel_env("scale"))


def test_the_campaigns_oracle_trial_writes_a_reference_summary(tmp_path):
    import reproduce

    trials = reproduce.plan_trials(reproduce.load_experiments(), reproduce.load_budget("smoke"), tmp_path, tmp_path)
    (trial,) = [t for t in trials if t["id"] == "libraries/oracle/0"]  # the procedural map: no data files needed
    rows = []
    reproduce.run_reference(trial, rows.append)
    summary = json.loads((tmp_path / "libraries" / "oracle" / "0" / "summary.json").read_text())
    assert summary["algo"] == "oracle" and summary["steps"] == 0 and summary["seed"] == 0
    assert summary["avg_reward_per_vehicle_step"] == pytest.approx(
        summary["sensing_per_vehicle_step"] - summary["penalty_per_vehicle_step"]
    )
    assert rows == [{"avg_reward": summary["avg_reward_per_vehicle_step"], "step": 0.0}]
    assert reproduce.is_complete(trial)
