"""The BenchMARL integration: a BenchMARL task of this package, so that
BenchMARL's own algorithms train on the world, scored by the native execution
phase in the run-folder schema. BenchMARL pins TorchRL < 0.12, so it is not in
the test venv: these tests run where it is installed (``scripts/bench_external
--learners benchmarl`` makes such a venv, ``.venv-benchmarl``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("benchmarl.experiment", exc_type=ImportError)

from concomm_integrations import benchmarl as ms_benchmarl  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

TINY = dict(batch_env_steps=100, epochs=1, minibatch=50, eval_every=100, eval_seeds=(1000,), eval_steps=20)


def test_the_task_builds_the_world_of_its_yaml_with_one_vehicle_group():
    task = ms_benchmarl.task(episode_steps=7)
    assert task.config["scenario"] == "paper" and task.config["episode_steps"] == 7
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {"vehicle": [f"vehicle_{i}" for i in range(12)]}
    assert task.max_steps(env) == 7
    assert list(task.observation_spec(env)["vehicle"].keys()) == ["observation"]
    assert task.action_spec(env)["vehicle", "action"].shape == (12, 2)


@pytest.mark.parametrize("algorithm", ["mappo", "iddpg"])
def test_an_algorithm_writes_a_run_folder_with_the_metrics_schema(tmp_path, algorithm):
    out = tmp_path / "run"
    _, rows = ms_benchmarl.train(200, algorithm=algorithm, seed=0, out=out, **TINY)
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == f"benchmarl-{algorithm}" and summary["steps"] == 200
    # on-policy: 2 batches x 1 pass x 100/50 minibatches; off-policy: one update per env step
    assert summary["updates"] == (4 if algorithm == "mappo" else 200)
    assert any((out / "benchmarl").rglob("checkpoint_*.pt"))
    assert np.isfinite(rows[-1]["critic_loss"]) and np.isfinite(rows[-1]["actor_loss"])


def test_same_seed_same_run_and_no_folder_left_without_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # BenchMARL writes into the working directory when given no folder
    _, first = ms_benchmarl.train(200, seed=3, **TINY)
    _, second = ms_benchmarl.train(200, seed=3, **TINY)
    assert list(tmp_path.iterdir()) == []
    keep = [k for k in first[0] if k != "wall_time_s"]
    # Every column but the wall time, NaN equal to NaN (no critic is evaluated).
    np.testing.assert_equal([[r[k] for k in keep] for r in first], [[r[k] for k in keep] for r in second])


def test_a_hard_world_and_an_unknown_algorithm_are_refused_by_name():
    with pytest.raises(ValueError, match="depletion"):
        ms_benchmarl.train(100, depletion="hard", **TINY)
    with pytest.raises(ValueError, match="algorithm must be one of mappo"):
        ms_benchmarl.train(100, algorithm="qmix", **TINY)


@pytest.mark.parametrize("field", ["total_steps", "batch_env_steps", "epochs", "minibatch", "eval_every"])
def test_bad_budget_is_a_clear_error(field):
    kwargs = {**TINY, field: 0} if field != "total_steps" else TINY
    total = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=field):
        ms_benchmarl.train(total, **kwargs)
