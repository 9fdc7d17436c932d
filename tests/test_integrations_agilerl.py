"""The AgileRL integration: IPPO with one actor and critic shared by every
vehicle trains through AgileRL's single-env vectoriser and writes the
run-folder schema, scored by the native execution phase. AgileRL pins its own
PettingZoo and TensorDict, so it is not in the test venv: these tests run where
it is installed (``scripts/bench_external --learners agilerl`` makes such a
venv, ``.venv-agilerl``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("agilerl.algorithms.ippo", exc_type=ImportError)

from concomm_integrations import agilerl as ms_agilerl  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

TINY = dict(learn_step=100, epochs=1, eval_every=100, eval_seeds=(1000,), eval_steps=20)


def test_vectorised_env_steps_every_vehicle_with_a_batch_axis():
    env = ms_agilerl.make_vec_env({"episode_steps": 5})
    obs, _ = env.reset(seed=0)
    assert len(obs) == 12 and all(o.shape == (1, 33) for o in obs.values())
    _, rewards, terms, truncs, _ = env.step({a: np.zeros((1, 2), np.float32) for a in obs})
    assert set(rewards) == set(obs) and not any(t[0] for t in terms.values())
    env.close()


def test_ippo_writes_a_run_folder_with_the_metrics_schema(tmp_path):
    out = tmp_path / "run"
    agent, rows = ms_agilerl.train_ippo(200, seed=0, out=out, **TINY)
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    # 2 rollouts x 1 epoch x ceil(100 env steps x 12 vehicles / minibatch of 3000 transitions)
    assert summary["algo"] == "agilerl-ippo" and summary["steps"] == 200 and summary["updates"] == 2
    assert (out / "agilerl_checkpoint.pt").is_file()
    again = ms_agilerl.evaluate(agent, ms_agilerl.env_config(), eval_seeds=(1000,), eval_steps=20)
    assert again["avg_reward"] == pytest.approx(summary["avg_reward_per_vehicle_step"], abs=1e-9)


def test_same_seed_same_run():
    _, first = ms_agilerl.train_ippo(200, seed=3, **TINY)
    _, second = ms_agilerl.train_ippo(200, seed=3, **TINY)
    keep = [k for k in first[0] if k != "wall_time_s"]
    # Every column but the wall time, NaN equal to NaN (no critic is evaluated).
    np.testing.assert_equal([[r[k] for k in keep] for r in first], [[r[k] for k in keep] for r in second])
    assert np.isfinite(first[-1]["critic_loss"]) and np.isfinite(first[-1]["actor_loss"])


def test_a_hard_depletion_world_is_refused_by_name():
    with pytest.raises(ValueError, match="depletion"):
        ms_agilerl.train_ippo(100, depletion="hard", **TINY)


@pytest.mark.parametrize("field", ["total_steps", "learn_step", "epochs", "minibatch_agent_steps", "eval_every"])
def test_bad_budget_is_a_clear_error(field):
    kwargs = {**TINY, field: 0} if field != "total_steps" else TINY
    total = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=field):
        ms_agilerl.train_ippo(total, **kwargs)
